//! Telemetry traces as the store keeps them: little-endian `f64` rows of the ten CSV columns
//! (twelve on the electromechanical plant: the motor's voltage and current follow; see
//! [`Layout`]), written [`CHUNK_ROWS`] rows to a chunk. `routes::trace` serves them as CSV or
//! columnar JSON.

use sim_engine::metrics::MotorSample;
use sim_engine::{Sample, Scenario};

/// Columns of every sample.
pub const COLUMNS: [&str; 10] = [
    "t", "phi_d", "phi", "e", "dphi", "delta", "ddelta", "u_eq", "s", "tau_d",
];

/// The columns a sample on the electromechanical plant adds ([`Sample::MOTOR_CSV_HEADER`]).
pub const MOTOR_COLUMNS: [&str; 2] = ["v_in_v", "current_a"];

/// Bytes per encoded sample: ten `f64`.
pub const ROW_BYTES: usize = 80;

/// Most columns a row has.
const MAX_COLUMNS: usize = COLUMNS.len() + MOTOR_COLUMNS.len();

/// The columns of a trace's rows: the ten of every sample, and the motor's two when the run was
/// on the electromechanical plant. Every row of a trace has the same layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Layout {
    /// Rows end with the motor's voltage and current.
    pub motor: bool,
}

impl Layout {
    /// The layout of a run of `scenario`: with the motor's columns on the electromechanical
    /// plant.
    pub fn of(scenario: &Scenario) -> Self {
        Self {
            motor: scenario.motor.is_some(),
        }
    }

    /// Bytes per row.
    pub fn row_bytes(self) -> usize {
        8 * self.width()
    }

    /// The layout whose rows have `n` bytes, if there is one.
    pub fn from_row_bytes(n: usize) -> Option<Self> {
        [Self { motor: false }, Self { motor: true }]
            .into_iter()
            .find(|l| l.row_bytes() == n)
    }

    /// Columns per row.
    pub fn width(self) -> usize {
        COLUMNS.len() + if self.motor { MOTOR_COLUMNS.len() } else { 0 }
    }

    /// The column names, in order.
    pub fn columns(self) -> impl Iterator<Item = &'static str> {
        let motor: &[&str] = if self.motor { &MOTOR_COLUMNS } else { &[] };
        COLUMNS.iter().chain(motor).copied()
    }

    /// The CSV header line (without its newline).
    pub fn csv_header(self) -> String {
        if self.motor {
            format!("{},{}", Sample::CSV_HEADER, Sample::MOTOR_CSV_HEADER)
        } else {
            Sample::CSV_HEADER.to_string()
        }
    }
}

/// Samples per read of the store while a trace is served, and per stored piece in the SQLite
/// store (which cannot read part of a value, so it keeps a trace as rows of this many samples:
/// 640 KiB each, 768 KiB with the motor's columns).
pub const CHUNK_ROWS: u64 = 8192;

/// Append one sample to an encoded trace of `layout` (a sample without the motor's values has
/// NaN in their columns).
pub fn push(buf: &mut Vec<u8>, layout: Layout, s: &Sample) {
    for v in s.fields() {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    if layout.motor {
        let m = s.motor.map_or([f64::NAN; 2], |m| [m.v_in, m.current_a]);
        for v in m {
            buf.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// Decode rows of `layout`: each row's first [`Layout::width`] values (the rest are NaN).
pub fn rows(buf: &[u8], layout: Layout) -> impl Iterator<Item = [f64; MAX_COLUMNS]> + '_ {
    buf.chunks_exact(layout.row_bytes()).map(|row| {
        let mut out = [f64::NAN; MAX_COLUMNS];
        for (o, b) in out.iter_mut().zip(row.chunks_exact(8)) {
            let mut a = [0u8; 8];
            a.copy_from_slice(b);
            *o = f64::from_le_bytes(a);
        }
        out
    })
}

/// Decode into samples.
pub fn samples(buf: &[u8], layout: Layout) -> Vec<Sample> {
    rows(buf, layout)
        .map(|r| Sample {
            t: r[0],
            phi_d: r[1],
            phi: r[2],
            e: r[3],
            dphi: r[4],
            delta: r[5],
            ddelta: r[6],
            u_eq: r[7],
            s: r[8],
            tau_d: r[9],
            motor: layout.motor.then_some(MotorSample {
                v_in: r[10],
                current_a: r[11],
            }),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_every_bit() {
        let s = Sample {
            t: 0.1,
            phi_d: 1.0 / 3.0,
            phi: -2e-300,
            e: f64::MIN_POSITIVE,
            dphi: 12345.678,
            delta: -1e-7,
            ddelta: 0.0,
            u_eq: 7e6,
            s: -0.5,
            tau_d: 1.25,
            motor: None,
        };
        let mut buf = Vec::new();
        let layout = Layout::default();
        push(&mut buf, layout, &s);
        push(&mut buf, layout, &s);
        assert_eq!(buf.len(), 2 * ROW_BYTES);
        assert_eq!(layout.row_bytes(), ROW_BYTES);
        let r: Vec<[f64; 10]> = rows(&buf, layout)
            .map(|r| r[..10].try_into().expect("ten"))
            .collect();
        assert_eq!(r, vec![s.fields(), s.fields()]);
        assert_eq!(samples(&buf, layout), vec![s, s]);

        // With the motor's columns: twelve to a row, read back the same.
        let m = Sample {
            motor: Some(MotorSample {
                v_in: -23.999999999999996,
                current_a: 1e-310,
            }),
            ..s
        };
        let mut buf = Vec::new();
        let layout = Layout { motor: true };
        push(&mut buf, layout, &m);
        push(&mut buf, layout, &m);
        assert_eq!(buf.len(), 2 * layout.row_bytes());
        assert_eq!(Layout::from_row_bytes(96), Some(layout));
        assert_eq!(Layout::from_row_bytes(ROW_BYTES), Some(Layout::default()));
        assert_eq!(samples(&buf, layout), vec![m, m]);
        assert_eq!(
            layout.columns().collect::<Vec<_>>().join(","),
            layout.csv_header()
        );
    }
}
