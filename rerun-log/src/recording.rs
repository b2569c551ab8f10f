//! The content of a recording: static parts, telemetry columns, the linkage.

use rerun::blueprint::{
    Blueprint, BlueprintActivation, Horizontal, Spatial2DView, TextDocumentView, TimeSeriesView,
    Vertical,
};
use rerun::external::re_log_types::BlueprintActivationCommand;
use rerun::log::LogMsg;
use rerun::{
    LineStrips2D, Points2D, RecordingStream, RecordingStreamBuilder, RecordingStreamResult,
    Scalars, SeriesLines, TextDocument, TimeColumn,
};
use sim_engine::{Geometry, Sample};
use std::path::Path;
use std::sync::OnceLock;

/// Application id of every seasim recording.
pub const APP_ID: &str = "seasim";

/// The timeline every temporal value is on (seconds of simulated time).
pub const TIMELINE: &str = "sim_time";

/// One telemetry series: its entity path, display name, colour and how to read it from a sample.
#[derive(Debug, Clone, Copy)]
pub struct Series {
    /// Entity path, e.g. `joint/phi`.
    pub path: &'static str,
    /// Name shown in the legend (with unit).
    pub name: &'static str,
    /// RGB colour.
    pub color: [u8; 3],
    /// The value of a sample.
    pub get: fn(&Sample) -> f64,
}

/// The series of a recording.
pub const SERIES: [Series; 7] = [
    Series {
        path: "joint/phi",
        name: "phi (rad)",
        color: [31, 119, 180],
        get: |s| s.phi,
    },
    Series {
        path: "joint/phi_d",
        name: "phi_d (rad)",
        color: [60, 60, 60],
        get: |s| s.phi_d,
    },
    Series {
        path: "joint/error",
        name: "e = phi_d - phi (rad)",
        color: [214, 39, 40],
        get: |s| s.e,
    },
    Series {
        path: "actuator/delta",
        name: "Delta (m)",
        color: [44, 160, 44],
        get: |s| s.delta,
    },
    Series {
        path: "control/u_eq",
        name: "U_eq (m/s^2)",
        color: [148, 103, 189],
        get: |s| s.u_eq,
    },
    Series {
        path: "control/s",
        name: "s (rad/s)",
        color: [255, 127, 14],
        get: |s| s.s,
    },
    Series {
        path: "disturbance/tau_d",
        name: "tau_D (N m)",
        color: [140, 86, 75],
        get: |s| s.tau_d,
    },
];

/// The motor's series, logged for runs on the electromechanical plant (their samples carry the
/// motor's voltage and current).
pub const MOTOR_SERIES: [Series; 2] = [
    Series {
        path: "motor/v_in",
        name: "V_in (V)",
        color: [23, 190, 207],
        get: |s| s.motor.map_or(f64::NAN, |m| m.v_in),
    },
    Series {
        path: "motor/current",
        name: "I (A)",
        color: [188, 189, 34],
        get: |s| s.motor.map_or(f64::NAN, |m| m.current_a),
    },
];

/// What identifies a run in the viewer.
#[derive(Debug, Clone)]
pub struct JobMeta {
    /// Recording id: the job's UUID (or any string for local runs).
    pub recording_id: String,
    /// Recording name.
    pub name: String,
    /// The scenario JSON, shown as a document.
    pub scenario_json: String,
    /// The plant geometry, for drawing the linkage.
    pub geometry: Geometry,
    /// Telemetry rate (Hz), to decimate the linkage.
    pub telemetry_hz: f64,
}

impl JobMeta {
    /// A recording stream builder with this run's ids.
    pub fn builder(&self) -> RecordingStreamBuilder {
        RecordingStreamBuilder::new(APP_ID)
            .recording_id(self.recording_id.clone())
            .recording_name(self.name.clone())
    }
}

fn blueprint() -> Blueprint {
    let series = |name: &str, paths: &[&str]| {
        TimeSeriesView::new(name).with_contents(paths.iter().map(|p| format!("/{p}")))
    };
    Blueprint::new(Horizontal::new([
        Vertical::new([
            series("Joint angle", &["joint/phi", "joint/phi_d"]).into(),
            series("Tracking error", &["joint/error"]).into(),
            series("Spring deflection", &["actuator/delta"]).into(),
        ])
        .into(),
        Vertical::new([
            series("Control", &["control/u_eq"]).into(),
            series("Sliding variable", &["control/s"]).into(),
            series("Disturbance", &["disturbance/tau_d"]).into(),
        ])
        .into(),
        Vertical::new([
            Spatial2DView::new("Linkage").with_origin("/linkage").into(),
            TextDocumentView::new("Scenario")
                .with_origin("/scenario")
                .into(),
        ])
        .into(),
    ]))
}

/// The blueprint's messages, made once. `Blueprint::send` builds them through a temporary memory
/// stream whose two threads the SDK 0.36 never ends (measured: two more threads after every call), so
/// the messages are built once per process and re-sent to each recording.
fn blueprint_msgs() -> Option<&'static (Vec<LogMsg>, BlueprintActivationCommand)> {
    static BP: OnceLock<Option<(Vec<LogMsg>, BlueprintActivationCommand)>> = OnceLock::new();
    BP.get_or_init(|| {
        let (rec, storage) = RecordingStreamBuilder::new(APP_ID).memory().ok()?;
        blueprint()
            .send(
                &rec,
                BlueprintActivation {
                    make_active: true,
                    make_default: true,
                },
            )
            .ok()?;
        rec.flush_blocking().ok()?;
        let mut msgs = Vec::new();
        let mut cmd = None;
        for m in storage.take() {
            match m {
                LogMsg::BlueprintActivationCommand(c) => cmd = Some(c),
                m if !m.store_id().is_recording() => msgs.push(m),
                _ => {}
            }
        }
        Some((msgs, cmd?))
    })
    .as_ref()
}

/// A series' name, colour and width, static.
fn log_style(rec: &RecordingStream, s: &Series) -> RecordingStreamResult<()> {
    rec.log_static(
        s.path,
        &SeriesLines::new()
            .with_names([s.name])
            .with_colors([s.color])
            .with_widths([1.5]),
    )
}

/// Log the parts that do not change: the scenario, the series' names and colours, the pelvis, and
/// the blueprint.
pub fn log_static(rec: &RecordingStream, meta: &JobMeta) -> RecordingStreamResult<()> {
    rec.log_static(
        "scenario",
        &TextDocument::new(format!("```json\n{}\n```", meta.scenario_json))
            .with_media_type(rerun::MediaType::markdown()),
    )?;
    for s in &SERIES {
        log_style(rec, s)?;
    }
    let lk = meta.geometry.linkage(0.0);
    // y up in the data; the 2-D view's y axis points down, so flip y for drawing.
    let p = |q: [f64; 2]| [q[0] as f32, -q[1] as f32];
    rec.log_static(
        "linkage/pelvis",
        &Points2D::new([p(lk.a), p(lk.b), p(lk.e)])
            .with_labels(["A", "B", "E"])
            .with_radii([0.003])
            .with_colors([[90, 90, 90]]),
    )?;
    if let Some((msgs, cmd)) = blueprint_msgs() {
        rec.send_blueprint(msgs.clone(), cmd.clone());
    }
    Ok(())
}

/// Log a batch of samples: every series as one column chunk on `sim_time`, and the linkage at up to
/// 50 Hz.
pub fn log_samples(
    rec: &RecordingStream,
    meta: &JobMeta,
    samples: &[Sample],
) -> RecordingStreamResult<()> {
    if samples.is_empty() {
        return Ok(());
    }
    let times = || TimeColumn::new_duration_secs(TIMELINE, samples.iter().map(|s| s.t));
    // A run's samples all carry the motor or none do; its series' names go with the first batch
    // that has them (static, so logging them again is harmless).
    let motor: &[Series] = if samples[0].motor.is_some() {
        &MOTOR_SERIES
    } else {
        &[]
    };
    for s in motor {
        log_style(rec, s)?;
    }
    for s in SERIES.iter().chain(motor) {
        rec.send_columns(
            s.path,
            [times()],
            Scalars::update_fields()
                .with_scalars(samples.iter().map(s.get))
                .columns_of_unit_batches()?,
        )?;
    }
    let every = (meta.telemetry_hz / 50.0).round().max(1.0) as usize;
    let p = |q: [f64; 2]| [q[0] as f32, -q[1] as f32];
    let frames: Vec<&Sample> = samples
        .iter()
        .filter(|s| ((s.t * meta.telemetry_hz).round() as usize).is_multiple_of(every))
        .collect();
    if frames.is_empty() {
        return Ok(());
    }
    let ftimes = || TimeColumn::new_duration_secs(TIMELINE, frames.iter().map(|s| s.t));
    let mut strips: Vec<Vec<[f32; 2]>> = Vec::with_capacity(frames.len() * 2);
    let mut points: Vec<[f32; 2]> = Vec::with_capacity(frames.len() * 3);
    for s in &frames {
        let lk = meta.geometry.linkage(s.phi);
        strips.push(vec![p(lk.e), p(lk.d), p(lk.c)]);
        strips.push(vec![p(lk.b), p(lk.c)]);
        points.extend([p(lk.f), p(lk.d), p(lk.c)]);
    }
    rec.send_columns(
        "linkage/leg",
        [ftimes()],
        LineStrips2D::update_fields()
            .with_strips(strips)
            .with_colors([[31, 119, 180], [214, 39, 40]].repeat(frames.len()))
            .columns(std::iter::repeat_n(2usize, frames.len()))?,
    )?;
    rec.send_columns(
        "linkage/points",
        [ftimes()],
        Points2D::update_fields()
            .with_positions(points)
            .columns(std::iter::repeat_n(3usize, frames.len()))?,
    )?;
    Ok(())
}

/// Write a complete recording of a run to `path` (overwriting it).
pub fn write_rrd(path: &Path, meta: &JobMeta, samples: &[Sample]) -> Result<(), String> {
    let rec = meta
        .builder()
        .save(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    log_static(&rec, meta).map_err(|e| e.to_string())?;
    log_samples(&rec, meta, samples).map_err(|e| e.to_string())?;
    rec.flush_blocking()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}
