//! Telemetry traces: stored as little-endian `f64` rows of the ten CSV columns, served as CSV or
//! columnar JSON. Both keep every value exactly (shortest round-trip formatting).

use sim_engine::Sample;

/// Columns per sample.
pub const COLUMNS: [&str; 10] = [
    "t", "phi_d", "phi", "e", "dphi", "delta", "ddelta", "u_eq", "s", "tau_d",
];

/// Append one sample to an encoded trace.
pub fn push(buf: &mut Vec<u8>, s: &Sample) {
    for v in s.fields() {
        buf.extend_from_slice(&v.to_le_bytes());
    }
}

/// Decode rows.
pub fn rows(buf: &[u8]) -> impl Iterator<Item = [f64; 10]> + '_ {
    buf.chunks_exact(80).map(|row| {
        let mut out = [0.0; 10];
        for (o, b) in out.iter_mut().zip(row.chunks_exact(8)) {
            let mut a = [0u8; 8];
            a.copy_from_slice(b);
            *o = f64::from_le_bytes(a);
        }
        out
    })
}

/// Decode into samples.
pub fn samples(buf: &[u8]) -> Vec<Sample> {
    rows(buf)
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
        })
        .collect()
}

/// The trace as CSV with the header `t,phi_d,...,tau_d`.
pub fn to_csv(buf: &[u8]) -> String {
    let mut out = String::with_capacity(buf.len() * 3);
    out.push_str(Sample::CSV_HEADER);
    out.push('\n');
    for r in rows(buf) {
        for (i, v) in r.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            out.push_str(&v.to_string());
        }
        out.push('\n');
    }
    out
}

/// The trace as a JSON object of columns: `{"t": [...], "phi_d": [...], ...}`.
pub fn to_json(buf: &[u8]) -> serde_json::Value {
    let n = buf.len() / 80;
    let mut cols: Vec<Vec<f64>> = (0..10).map(|_| Vec::with_capacity(n)).collect();
    for r in rows(buf) {
        for (c, v) in cols.iter_mut().zip(r) {
            c.push(v);
        }
    }
    let mut obj = serde_json::Map::new();
    for (name, c) in COLUMNS.iter().zip(cols) {
        obj.insert((*name).to_string(), serde_json::Value::from(c));
    }
    serde_json::Value::Object(obj)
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
        };
        let mut buf = Vec::new();
        push(&mut buf, &s);
        push(&mut buf, &s);
        let r: Vec<[f64; 10]> = rows(&buf).collect();
        assert_eq!(r, vec![s.fields(), s.fields()]);
        assert_eq!(samples(&buf), vec![s, s]);
        let csv = to_csv(&buf);
        let line = csv.lines().nth(1).expect("row");
        let parsed: Vec<f64> = line.split(',').map(|x| x.parse().expect("f64")).collect();
        assert_eq!(parsed, s.fields().to_vec());
        assert_eq!(csv.lines().next(), Some(Sample::CSV_HEADER));
        let j = to_json(&buf);
        assert_eq!(j["phi_d"][1].as_f64(), Some(1.0 / 3.0));
    }
}
