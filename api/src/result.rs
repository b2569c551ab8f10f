//! What a run returns: status, tracking metrics and the solver's statistics, as JSON.

use crate::JobStatus;
use serde::{Deserialize, Serialize};
use sim_engine::{FourierFit, Metrics, Outcome, Status};
use utoipa::ToSchema;

/// A metric's value as a number (`None`: null).
trait MetricValue {
    fn number(self) -> Option<f64>;
}

impl MetricValue for f64 {
    fn number(self) -> Option<f64> {
        Some(self)
    }
}

impl MetricValue for Option<f64> {
    fn number(self) -> Option<f64> {
        self
    }
}

impl MetricValue for u64 {
    fn number(self) -> Option<f64> {
        Some(self as f64)
    }
}

/// [`METRIC_KEYS`], [`MOTOR_METRIC_KEYS`] and [`MetricsReport::get`] from one list of the
/// report's fields, by where each is: the engine's [`Metrics`], its [`sim_engine::MotorMetrics`],
/// or the report itself. A metric's name on the wire is its field's name.
macro_rules! metric_keys {
    (
        tracking: [$($tracking:ident),* $(,)?],
        motor: [$($motor:ident),* $(,)?],
        cost: [$($cost:ident),* $(,)?] $(,)?
    ) => {
        /// The metric names a table can be sorted by, in column order: [`MetricsReport`]'s fields.
        pub const METRIC_KEYS: [&str; [$(stringify!($tracking),)* $(stringify!($motor),)* $(stringify!($cost)),*].len()] =
            [$(stringify!($tracking),)* $(stringify!($motor),)* $(stringify!($cost)),*];

        /// The metrics of [`METRIC_KEYS`] that only a run on the electromechanical plant reports
        /// (its voltage and current); a reduced-plant run leaves them out.
        pub const MOTOR_METRIC_KEYS: [&str; [$(stringify!($motor)),*].len()] =
            [$(stringify!($motor)),*];

        impl MetricsReport {
            /// One metric by its name on the wire (`None`: `null`, or no such metric).
            pub fn get(&self, key: &str) -> Option<f64> {
                match key {
                    $(stringify!($tracking) => self.tracking.$tracking.number(),)*
                    $(stringify!($motor) => self.tracking.motor.and_then(|m| m.$motor.number()),)*
                    $(stringify!($cost) => self.$cost.number(),)*
                    _ => None,
                }
            }
        }
    };
}

metric_keys!(
    tracking: [
        max_abs_error_rad,
        max_abs_error_after_transient_rad,
        rms_error_rad,
        iae_rad_s,
        ise_rad2_s,
        itae_rad_s2,
        settling_time_s,
        overshoot_rad,
        overshoot_ratio,
        max_rel_error_after_transient,
        peak_abs_delta_m,
        peak_abs_u_eq_m_s2,
        rms_u_eq_m_s2,
        total_variation_u_eq_m_s2,
        window_s,
    ],
    motor: [peak_abs_v_in_v, rms_v_in_v, peak_abs_current_a, rms_current_a],
    cost: [steps, rhs_evals],
);

impl MetricsReport {
    /// Every metric by its name on the wire, in [`METRIC_KEYS`] order (`None`: `null`, e.g. a
    /// run that never settled).
    pub fn values(&self) -> Vec<(&'static str, Option<f64>)> {
        METRIC_KEYS.iter().map(|k| (*k, self.get(k))).collect()
    }
}

/// Tracking metrics (units in the names; windowed ones cover `[metrics.transient_s, end]`, where
/// the end is where the run stopped: a run that did not succeed has the metrics of the time it
/// ran, over the `window_s` it reached, and `end_time_s` says where it stopped), the motor's on the
/// electromechanical plant, and what the run cost. A window metric of an empty window (the run
/// ended at or before `metrics.transient_s`) is null: nothing measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MetricsReport {
    /// The engine's metrics of the run.
    #[serde(flatten)]
    pub tracking: Metrics,
    /// Integrator steps taken (accepted).
    pub steps: u64,
    /// Right-hand-side evaluations by the integrator.
    pub rhs_evals: u64,
}

/// What the integrator did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SolverReport {
    /// The solver that ran: `rk4`, `dopri5` or `rodas5p` (under `auto`, the one it chose).
    pub kind: String,
    /// The RK4 step, or the last adaptive step (s).
    pub dt_s: f64,
    /// Smallest accepted step (s).
    pub min_dt_s: f64,
    /// Largest accepted step (s).
    pub max_dt_s: f64,
    /// The scenario's explicit-step stability bound for this method (s).
    pub stability_bound_s: f64,
    /// Rejected adaptive steps.
    pub rejected_steps: u64,
    /// Extra evaluations for telemetry at interpolated states.
    pub telemetry_evals: u64,
    /// Jacobians evaluated (`rodas5p`; 0 for the explicit methods).
    #[serde(default)]
    pub jacobians: u64,
    /// `rodas5p`: when it found the closed loop's fast mode growing without being able to carry
    /// its ringing, and from then on followed it instead of stepping over it (s); absent when it
    /// never did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fast_modes_followed_from_s: Option<f64>,
}

/// The quality of a `fourier_fit` reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FitReport {
    /// RMS residual over the samples (rad).
    pub residual_rms_rad: f64,
    /// Largest absolute residual (rad).
    pub residual_max_rad: f64,
    /// Harmonics used.
    pub harmonics: usize,
}

/// What became of the live telemetry of a run streamed to a Rerun viewer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ViewerReport {
    /// Where it streamed.
    pub url: String,
    /// Samples handed to the viewer's stream.
    pub samples_sent: u64,
    /// Samples not delivered: dropped while the viewer was slow, absent or gone, plus every sent
    /// sample when the final flush was not confirmed.
    pub samples_dropped: u64,
    /// Whether the viewer confirmed the final flush.
    pub delivered: bool,
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunResult {
    /// How it ended: `succeeded`, `diverged` (`diverged_at_s` says when), `cancelled`, or
    /// `failed` (a limit was reached; `message` says which).
    pub status: JobStatus,
    /// For anything but success: what happened, e.g. `diverged at t = 0.4719 s: ...`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    /// When it diverged (s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub diverged_at_s: Option<f64>,
    /// Simulated time reached (s).
    pub end_time_s: f64,
    /// Metrics over what was simulated.
    pub metrics: MetricsReport,
    /// Integrator statistics.
    pub solver: SolverReport,
    /// Fit quality of a fitted reference.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference_fit: Option<FitReport>,
    /// Live streaming to a viewer, when the server streams.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viewer: Option<ViewerReport>,
    /// The digital controller, for a sampled run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampling: Option<SamplingReport>,
    /// What the result does not say, in words: e.g. that its metrics window was empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

/// The warning of a run that reached its end with an empty metrics window.
pub const EMPTY_WINDOW_WARNING: &str = "the metrics window is empty: duration_s does not exceed \
    metrics.transient_s, so the metrics after the transient are null; lengthen duration_s or \
    shorten metrics.transient_s";

/// What a sampled run says about its controller period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SamplingReport {
    /// The controller period (s).
    pub period_s: f64,
    /// Controller updates (sensor readings) the run made.
    pub updates: u64,
    /// The linearised sampled loop is stable at every period below this one, frozen at angles
    /// across the reference's range (s); `0`: not even the continuous loop is; `null`: stable at
    /// every period up to 1 s.
    pub max_stable_period_s: Option<f64>,
    /// Whether the linearised loop is stable at `period_s` itself. Above `max_stable_period_s`
    /// it can be again, in bands where the plant's own modes alias.
    pub stable_at_period: bool,
    /// The angles the loop was linearised at span this range (rad).
    pub phi_range_rad: [f64; 2],
}

impl RunResult {
    /// The wire form of an engine outcome.
    pub fn from_outcome(out: &Outcome, fit: Option<&FourierFit>) -> Self {
        let (status, message, diverged_at_s) = match &out.status {
            Status::Succeeded => (JobStatus::Succeeded, None, None),
            Status::Diverged { at_s, reason } => (
                JobStatus::Diverged,
                Some(format!("diverged at t = {at_s:.6} s: {reason}")),
                Some(*at_s),
            ),
            Status::Cancelled { at_s } => (
                JobStatus::Cancelled,
                Some(format!("cancelled at t = {at_s:.6} s")),
                None,
            ),
            Status::StepLimit { at_s } => (
                JobStatus::Failed,
                Some(format!(
                    "step limit of the adaptive solver reached at t = {at_s:.6} s; loosen rtol/atol \
                     or use smooth switching"
                )),
                None,
            ),
        };
        let m = &out.metrics;
        let st = &out.stats;
        let mut warnings = Vec::new();
        if status == JobStatus::Succeeded && m.window_s == 0.0 {
            warnings.push(EMPTY_WINDOW_WARNING.to_string());
        }
        RunResult {
            status,
            message,
            diverged_at_s,
            end_time_s: out.end_time_s,
            metrics: MetricsReport {
                tracking: out.metrics,
                steps: st.steps,
                rhs_evals: st.rhs_evals,
            },
            solver: SolverReport {
                kind: st.method.as_str().to_string(),
                dt_s: st.dt_s,
                min_dt_s: st.min_dt_s,
                max_dt_s: st.max_dt_s,
                stability_bound_s: st.stability_bound_s,
                rejected_steps: st.rejected_steps,
                telemetry_evals: st.telemetry_evals,
                jacobians: st.jacobians,
                fast_modes_followed_from_s: st.fast_modes_followed_from_s,
            },
            reference_fit: fit.map(|f| FitReport {
                residual_rms_rad: f.residual_rms_rad,
                residual_max_rad: f.residual_max_rad,
                harmonics: f.series.cos.len(),
            }),
            viewer: None,
            sampling: out.sampling.map(|r| SamplingReport {
                period_s: r.period_s,
                updates: r.updates,
                max_stable_period_s: r.range.max_stable_s,
                stable_at_period: r.stable_at_period,
                phi_range_rad: [r.range.phi_range_rad.0, r.range.phi_range_rad.1],
            }),
            warnings,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{METRIC_KEYS, MOTOR_METRIC_KEYS, MetricsReport};
    use sim_engine::{Metrics, MotorMetrics};

    /// A report with every metric set, each to a value of its own.
    fn full() -> MetricsReport {
        MetricsReport {
            tracking: Metrics {
                max_abs_error_rad: 1.0,
                max_abs_error_after_transient_rad: Some(2.0),
                rms_error_rad: Some(3.0),
                iae_rad_s: Some(4.0),
                ise_rad2_s: Some(5.0),
                itae_rad_s2: Some(6.0),
                settling_time_s: Some(7.0),
                overshoot_rad: Some(8.0),
                overshoot_ratio: Some(9.0),
                max_rel_error_after_transient: Some(10.0),
                peak_abs_delta_m: 11.0,
                peak_abs_u_eq_m_s2: 12.0,
                rms_u_eq_m_s2: Some(13.0),
                total_variation_u_eq_m_s2: Some(14.0),
                window_s: 15.0,
                motor: Some(MotorMetrics {
                    peak_abs_v_in_v: 16.0,
                    rms_v_in_v: Some(17.0),
                    peak_abs_current_a: 18.0,
                    rms_current_a: Some(19.0),
                }),
            },
            steps: 20,
            rhs_evals: 21,
        }
    }

    /// The names are the report's JSON fields, every one of them, in the struct's order (each
    /// field holds its position), and `get` reads what the JSON holds under each.
    #[test]
    fn the_metric_names_are_the_reports_fields_and_get_reads_them() {
        let m = full();
        let json = serde_json::to_value(m).unwrap_or_default();
        let mut fields: Vec<&str> = json
            .as_object()
            .map(|o| o.keys().map(String::as_str).collect())
            .unwrap_or_default();
        fields.sort_unstable();
        let mut names = METRIC_KEYS.to_vec();
        names.sort_unstable();
        assert_eq!(fields, names);
        for (i, k) in METRIC_KEYS.iter().enumerate() {
            assert_eq!(m.get(k), json[k].as_f64(), "{k}");
            assert_eq!(m.get(k), Some((i + 1) as f64), "{k} is field {i}");
        }
        assert_eq!(m.get("no_such_metric"), None);
        let mut m = m;
        m.tracking.settling_time_s = None;
        assert_eq!(m.get("settling_time_s"), None);
        assert_eq!(m.values()[6], ("settling_time_s", None));
        m.tracking.motor = None;
        let json = serde_json::to_value(m).unwrap_or_default();
        for k in MOTOR_METRIC_KEYS {
            assert_eq!(m.get(k), None, "{k}");
            assert!(json.get(k).is_none(), "a reduced-plant run leaves {k} out");
        }
        let back: MetricsReport = serde_json::from_value(json).unwrap_or(full());
        assert_eq!(back, m, "the report reads back as it was written");
    }
}
