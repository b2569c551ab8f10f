//! The content of a recording: its name and properties, the scenario's summary, telemetry
//! columns, the leg, and the blueprint of what it holds.

use crate::blueprint::{self, Class, Layout, Legend, View};
use crate::leg;
use crate::summary::{About, send_result};
use rerun::{
    RecordingStream, RecordingStreamBuilder, RecordingStreamResult, Scalars, SeriesLines,
    TextDocument, TimeColumn,
};
use seasim_api::RunResult;
use sim_engine::{Geometry, Sample, Scenario};
use std::path::Path;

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

impl Series {
    /// The series at `path`, shown as `name` in `color`, with the values `get` reads.
    const fn new(
        path: &'static str,
        name: &'static str,
        color: [u8; 3],
        get: fn(&Sample) -> f64,
    ) -> Self {
        Series {
            path,
            name,
            color,
            get,
        }
    }
}

/// The series of a recording.
pub const SERIES: [Series; 7] = [
    Series::new("joint/phi", "phi (rad)", [31, 119, 180], |s| s.phi),
    Series::new("joint/phi_d", "phi_d (rad)", [60, 60, 60], |s| s.phi_d),
    Series::new("joint/error", "e = phi_d - phi (rad)", [214, 39, 40], |s| {
        s.e
    }),
    Series::new("actuator/delta_mm", "Delta (mm)", [44, 160, 44], |s| {
        s.delta * 1e3
    }),
    Series::new("control/u_eq", "U_eq (m/s^2)", [148, 103, 189], |s| s.u_eq),
    Series::new("control/s", "s (rad/s)", [255, 127, 14], |s| s.s),
    Series::new("disturbance/tau_d", "tau_D (N m)", [140, 86, 75], |s| {
        s.tau_d
    }),
];

/// The motor's series, logged for runs on the electromechanical plant (their samples carry the
/// motor's voltage and current).
pub const MOTOR_SERIES: [Series; 2] = [
    Series::new("motor/v_in", "V_in (V)", [23, 190, 207], |s| {
        s.motor.map_or(f64::NAN, |m| m.v_in)
    }),
    Series::new("motor/current", "I (A)", [188, 189, 34], |s| {
        s.motor.map_or(f64::NAN, |m| m.current_a)
    }),
];

/// What identifies a run in the viewer and what its recording shows.
#[derive(Debug, Clone)]
pub struct JobMeta {
    /// Application id: [`APP_ID`], or a sweep's (its points are listed together).
    pub application_id: String,
    /// Recording id: the job's UUID (or any string for local runs).
    pub recording_id: String,
    /// Recording name.
    pub name: String,
    /// The scenario JSON, shown below the summary.
    pub scenario_json: String,
    /// The scenario in words and numbers.
    pub about: About,
    /// The plant geometry, for drawing the leg.
    pub geometry: Geometry,
    /// Named values the recording is one point of (a sweep point's axis values), sent as the
    /// `sweep` property.
    pub point: Vec<(String, f64)>,
}

impl JobMeta {
    /// A run of `scenario` named `name` (default: `seasim run` with its gains).
    pub fn new(
        recording_id: impl Into<String>,
        name: Option<&str>,
        scenario_json: impl Into<String>,
        scenario: &Scenario,
    ) -> Self {
        let about = About::of(scenario);
        Self {
            application_id: APP_ID.to_string(),
            recording_id: recording_id.into(),
            name: about.recording_name(name),
            scenario_json: scenario_json.into(),
            about,
            geometry: Geometry::new(scenario.plant),
            point: Vec::new(),
        }
    }

    /// A recording stream builder with this run's ids.
    pub fn builder(&self) -> RecordingStreamBuilder {
        RecordingStreamBuilder::new(app_id(&self.application_id))
            .recording_id(self.recording_id.clone())
            .recording_name(self.name.clone())
    }

    /// The layout of this run's views: only views of what the run has. With the run's samples
    /// (a recording of a whole run), each time series view whose data the viewer would label
    /// poorly gets a range that it labels well ([`blueprint::labelled_range`]).
    pub fn layout(&self, samples: &[Sample]) -> Layout {
        let a = &self.about;
        let one = |name: String, path: &str| View::series(name, &[path], Legend::Hidden);
        let control = match a.sampled_period_s {
            Some(t) => format!("Control U_eq, held {} ms (m/s^2)", t * 1e3),
            None => "Control U_eq (m/s^2)".to_string(),
        };
        let mut left = vec![
            View::series(
                "Joint angle phi, phi_d (rad)",
                &["/joint/phi", "/joint/phi_d"],
                Legend::TopRight,
            ),
            one("Tracking error e (rad)".into(), "/joint/error"),
            one("Spring deflection Delta (mm)".into(), "/actuator/delta_mm"),
        ];
        let mut middle = vec![
            one(control, "/control/u_eq"),
            View {
                from: Some((TIMELINE, (a.transient_s * 1e9).round() as i64)),
                ..one(
                    format!("U_eq after the transient, t >= {} s (m/s^2)", a.transient_s),
                    "/control/u_eq",
                )
            },
            one("Sliding variable s (rad/s)".into(), "/control/s"),
        ];
        if !a.disturbances.is_empty() {
            middle.push(one("Disturbance tau_D (N m)".into(), "/disturbance/tau_d"));
        }
        if a.motor {
            left.push(one("Motor voltage V_in (V)".into(), "/motor/v_in"));
            middle.push(one("Motor current I (A)".into(), "/motor/current"));
        }
        let column = |views: Vec<View>| {
            let rows = views.len();
            Layout::Vertical(
                views
                    .into_iter()
                    .map(|v| Layout::View(with_range(v, samples, rows)))
                    .collect(),
                vec![],
            )
        };
        Layout::Horizontal(
            vec![
                column(left),
                column(middle),
                Layout::Vertical(
                    vec![
                        Layout::View(View {
                            bounds: Some(leg::bounds(&self.geometry)),
                            ..View::new(Class::Spatial2D, "Leg (ghost: phi_d)", &["/leg"])
                        }),
                        Layout::View(View::new(Class::TextDocument, "Scenario", &["/scenario"])),
                    ],
                    vec![1.2, 1.0],
                ),
            ],
            vec![1.0, 1.0, 1.0],
        )
    }
}

/// `v`, one of `rows` views in its column, with the scalar range its data over its visible time
/// needs, if any.
fn with_range(v: View, samples: &[Sample], rows: usize) -> View {
    let from_s = v.from.map_or(f64::NEG_INFINITY, |(_, ns)| ns as f64 * 1e-9);
    let series: Vec<&Series> = SERIES
        .iter()
        .chain(&MOTOR_SERIES)
        .filter(|s| {
            v.contents
                .iter()
                .any(|c| c.trim_start_matches('/') == s.path)
        })
        .collect();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for smp in samples.iter().filter(|smp| smp.t >= from_s) {
        for s in &series {
            let x = (s.get)(smp);
            if x.is_finite() {
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
    }
    View {
        range: blueprint::labelled_range(lo, hi, rows),
        ..v
    }
}

/// The SDK's application id for `id` (which it normalises: dots and characters it does not take
/// become `-`); [`APP_ID`] for an empty one.
pub(crate) fn app_id(id: &str) -> rerun::ApplicationId {
    rerun::ApplicationId::try_new(id).unwrap_or_else(|_| APP_ID.into())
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

/// The summary document, with the result when there is one.
fn log_summary(
    rec: &RecordingStream,
    meta: &JobMeta,
    end: Option<&RunResult>,
) -> RecordingStreamResult<()> {
    rec.log_static(
        "scenario",
        &TextDocument::new(meta.about.markdown(&meta.name, &meta.scenario_json, end))
            .with_media_type(rerun::MediaType::markdown()),
    )
}

/// Log the parts that do not change: name and properties, the summary, the series' names and
/// colours, the pelvis, and the blueprint (for a live stream: no samples yet).
pub fn log_static(rec: &RecordingStream, meta: &JobMeta) -> RecordingStreamResult<()> {
    log_parts(rec, meta, &[], None)
}

/// [`log_static`] for a run whose samples and end are known: the blueprint fits the data and the
/// summary has the result.
fn log_parts(
    rec: &RecordingStream,
    meta: &JobMeta,
    samples: &[Sample],
    end: Option<&RunResult>,
) -> RecordingStreamResult<()> {
    meta.about.send_properties(rec, &meta.name)?;
    if !meta.point.is_empty() {
        let point = meta
            .point
            .iter()
            .filter_map(|(k, v)| Some((rerun::ComponentIdentifier::try_new(k.as_str()).ok()?, *v)))
            .fold(rerun::AnyValues::default(), |a, (k, v)| {
                a.with_component::<rerun::components::Scalar>(k, [v])
            });
        rec.send_property("sweep", &point)?;
    }
    if let Some(end) = end {
        send_result(rec, end)?;
    }
    log_summary(rec, meta, end)?;
    let motor: &[Series] = if meta.about.motor { &MOTOR_SERIES } else { &[] };
    for s in SERIES.iter().chain(motor) {
        log_style(rec, s)?;
    }
    leg::log_static(rec, &meta.geometry)?;
    blueprint::send(rec, &meta.application_id, &meta.layout(samples), TIMELINE)?;
    Ok(())
}

/// Log what is known once the run has ended: the result's properties and the summary with it.
pub fn log_end(
    rec: &RecordingStream,
    meta: &JobMeta,
    end: &RunResult,
) -> RecordingStreamResult<()> {
    send_result(rec, end)?;
    log_summary(rec, meta, Some(end))
}

/// Log a batch of samples: every series as one column chunk on `sim_time`, and the leg at up to
/// [`leg::FRAME_HZ`].
pub fn log_samples(
    rec: &RecordingStream,
    meta: &JobMeta,
    samples: &[Sample],
) -> RecordingStreamResult<()> {
    if samples.is_empty() {
        return Ok(());
    }
    let times = || TimeColumn::new_duration_secs(TIMELINE, samples.iter().map(|s| s.t));
    let motor: &[Series] = if meta.about.motor { &MOTOR_SERIES } else { &[] };
    for s in SERIES.iter().chain(motor) {
        rec.send_columns(
            s.path,
            [times()],
            Scalars::update_fields()
                .with_scalars(samples.iter().map(s.get))
                .columns_of_unit_batches()?,
        )?;
    }
    leg::log_frames(rec, &meta.geometry, meta.about.telemetry_hz, samples)
}

/// Log a whole run into `rec`: static parts, samples and, when given, its result.
pub fn log_run(
    rec: &RecordingStream,
    meta: &JobMeta,
    samples: &[Sample],
    end: Option<&RunResult>,
) -> RecordingStreamResult<()> {
    log_parts(rec, meta, samples, end)?;
    log_samples(rec, meta, samples)
}

/// Write a complete recording of a run to `path` (overwriting it).
pub fn write_rrd(
    path: &Path,
    meta: &JobMeta,
    samples: &[Sample],
    end: Option<&RunResult>,
) -> Result<(), String> {
    let rec = meta
        .builder()
        .save(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    log_run(&rec, meta, samples, end).map_err(|e| e.to_string())?;
    rec.flush_blocking()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{JobMeta, Layout};
    use crate::blueprint::Class;
    use sim_engine::plant::MotorParams;
    use sim_engine::sampling::{Sampling, SensorNoise};
    use sim_engine::{Disturbance, Scenario};

    /// The time series views' names, in layout order.
    fn series_views(l: &Layout) -> Vec<String> {
        match l {
            Layout::View(v) if v.class == Class::TimeSeries => vec![v.name.clone()],
            Layout::View(_) => vec![],
            Layout::Horizontal(c, _) | Layout::Vertical(c, _) => {
                c.iter().flat_map(series_views).collect()
            }
        }
    }

    #[test]
    fn a_recording_has_views_of_what_its_run_has_and_no_others() {
        let paper = series_views(&JobMeta::new("p", None, "{}", &Scenario::default()).layout(&[]));
        assert_eq!(
            paper,
            [
                "Joint angle phi, phi_d (rad)",
                "Tracking error e (rad)",
                "Spring deflection Delta (mm)",
                "Control U_eq (m/s^2)",
                "U_eq after the transient, t >= 1 s (m/s^2)",
                "Sliding variable s (rad/s)",
            ]
        );
        let mut sc = Scenario::default();
        sc.disturbance
            .parts
            .push(Disturbance::Constant { torque_nm: 0.1 });
        sc.motor = Some(MotorParams::default());
        sc.sampling = Some(Sampling {
            period_s: 1e-3,
            sensor_noise: SensorNoise::default(),
            seed: 0,
        });
        let all = series_views(&JobMeta::new("a", None, "{}", &sc).layout(&[]));
        for name in [
            "Disturbance tau_D (N m)",
            "Motor voltage V_in (V)",
            "Motor current I (A)",
            "Control U_eq, held 1 ms (m/s^2)",
        ] {
            assert!(all.iter().any(|v| v == name), "{name} in {all:?}");
        }
        assert!(!all.iter().any(|v| v == "Control U_eq (m/s^2)"));
    }

    #[test]
    fn a_run_without_a_name_is_named_by_its_gains() {
        let sc = Scenario::default();
        assert_eq!(
            JobMeta::new("p", None, "{}", &sc).name,
            "seasim run (c 10, rho 3, k1 1, k2 5, lambda 1)"
        );
        assert_eq!(
            JobMeta::new("p", Some("  "), "{}", &sc).name,
            JobMeta::new("p", None, "{}", &sc).name
        );
        assert_eq!(JobMeta::new("p", Some("gait A"), "{}", &sc).name, "gait A");
    }
}
