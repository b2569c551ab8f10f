//! What a recording says about its run: the recording's name, its properties (the viewer's
//! recording list and selection panel) and the Markdown summary in the Scenario view.

use rerun::components::{Scalar, Text};
use rerun::{AnyValues, RecordingStream, RecordingStreamResult};
use seasim_api::RunResult;
use sim_engine::{Disturbance, Law, PulseShape, Reference, Scenario, Switching};
use std::fmt::Write as _;

/// A run's scenario in words and numbers, read once from the compiled scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct About {
    /// The controller's gains by name (the sliding-mode law's, or the PID's).
    pub gains: Vec<(&'static str, f64)>,
    /// The controller: law, switching function, continuous or sampled.
    pub controller: String,
    /// The reference in words.
    pub reference: String,
    /// One line per disturbance part (empty: none).
    pub disturbances: Vec<String>,
    /// The plant in words.
    pub plant: String,
    /// Simulated time (s).
    pub duration_s: f64,
    /// Telemetry rate (Hz).
    pub telemetry_hz: f64,
    /// Start of the metrics' window (s).
    pub transient_s: f64,
    /// The run is on the electromechanical plant (its samples carry voltage and current).
    pub motor: bool,
    /// The controller's sampling period (s), for a sampled controller.
    pub sampled_period_s: Option<f64>,
}

fn g(x: f64) -> String {
    // Shortest form that reads back to the same f64.
    format!("{x}")
}

impl About {
    /// Read `s`.
    pub fn of(s: &Scenario) -> Self {
        let switching = match s.switching {
            Switching::Sign => "sign(s)".to_string(),
            Switching::Sat { eps } => format!("sat(s / {})", g(eps)),
            Switching::Tanh { eps } => format!("tanh(s / {})", g(eps)),
        };
        let (gains, law) = match &s.law {
            Law::Smc => (
                vec![
                    ("c", s.gains.c),
                    ("rho", s.gains.rho),
                    ("k1", s.gains.k1),
                    ("k2", s.gains.k2),
                    ("lambda", s.gains.lambda),
                ],
                format!("backstepping sliding mode, switching {switching}"),
            ),
            Law::Pid(p) => (
                vec![
                    ("kp", p.kp),
                    ("ki", p.ki),
                    ("kd", p.kd),
                    ("kp_delta", p.kp_delta),
                    ("kd_delta", p.kd_delta),
                ],
                "cascaded PID".to_string(),
            ),
        };
        let controller = match &s.sampling {
            Some(sm) => format!(
                "{law}; sampled every {} ms, zero-order hold",
                g(sm.period_s * 1e3)
            ),
            None => format!("{law}; continuous"),
        };
        let reference = match &s.reference {
            Reference::Fourier(f) => format!(
                "Fourier series, period {} s, {} harmonics",
                g(f.period_s),
                f.cos.len().max(f.sin.len())
            ),
            Reference::SmoothStep(st) => format!(
                "smooth step {} -> {} rad at {} s over {} s",
                g(st.initial_rad),
                g(st.final_rad),
                g(st.start_s),
                g(st.rise_s)
            ),
        };
        let shape = |sh: &PulseShape| match sh {
            PulseShape::Rect => "rectangular",
            PulseShape::HalfSine => "half-sine",
        };
        let disturbances = s
            .disturbance
            .parts
            .iter()
            .map(|d| match d {
                Disturbance::Constant { torque_nm } => format!("constant {} N m", g(*torque_nm)),
                Disturbance::Step { torque_nm, start_s } => {
                    format!("step {} N m at {} s", g(*torque_nm), g(*start_s))
                }
                Disturbance::Pulse {
                    shape: sh,
                    torque_nm,
                    start_s,
                    width_s,
                } => format!(
                    "{} pulse {} N m at {} s for {} s",
                    shape(sh),
                    g(*torque_nm),
                    g(*start_s),
                    g(*width_s)
                ),
                Disturbance::Periodic {
                    shape: sh,
                    torque_nm,
                    period_s,
                    start_s,
                    width_s,
                } => format!(
                    "{} pulses {} N m every {} s from {} s, {} s wide",
                    shape(sh),
                    g(*torque_nm),
                    g(*period_s),
                    g(*start_s),
                    g(*width_s)
                ),
                Disturbance::Sinusoid {
                    amplitude_nm,
                    frequency_hz,
                    phase_rad,
                } => format!(
                    "sinusoid {} N m at {} Hz, phase {} rad",
                    g(*amplitude_nm),
                    g(*frequency_hz),
                    g(*phase_rad)
                ),
                Disturbance::Noise(_) => "band-limited noise".to_string(),
            })
            .collect();
        let plant = match &s.motor {
            Some(m) => format!(
                "electromechanical (R = {} ohm, L = {} H, drive {}), k = {} N/m",
                g(m.r_ohm),
                g(m.l_h),
                m.v_max
                    .map_or("unlimited".to_string(), |v| format!("up to {} V", g(v))),
                g(s.plant.k)
            ),
            None => format!("reduced (eq. 25), k = {} N/m", g(s.plant.k)),
        };
        Self {
            gains,
            controller,
            reference,
            disturbances,
            plant,
            duration_s: s.duration_s,
            telemetry_hz: s.telemetry_hz,
            transient_s: s.metrics.transient_s,
            motor: s.motor.is_some(),
            sampled_period_s: s.sampling.as_ref().map(|sm| sm.period_s),
        }
    }

    /// The gains as `c 10, rho 3, ...`.
    pub fn gains_text(&self) -> String {
        self.gains
            .iter()
            .map(|(k, v)| format!("{k} {}", g(*v)))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The disturbances in words, `none` without any.
    pub fn disturbances_text(&self) -> String {
        if self.disturbances.is_empty() {
            "none".to_string()
        } else {
            self.disturbances.join("; ")
        }
    }

    /// The recording's name: the scenario's, or `seasim run` with the gains.
    pub fn recording_name(&self, name: Option<&str>) -> String {
        match name {
            Some(n) if !n.trim().is_empty() => n.to_string(),
            _ => format!("seasim run ({})", self.gains_text()),
        }
    }

    /// The Markdown summary: a table of the scenario, the result when there is one, then the JSON.
    pub fn markdown(&self, name: &str, scenario_json: &str, end: Option<&RunResult>) -> String {
        let disturbances = self.disturbances_text();
        let mut md = format!(
            "# {name}\n\n\
             | | |\n|---|---|\n\
             | Gains | {} |\n\
             | Controller | {} |\n\
             | Reference | {} |\n\
             | Disturbances | {disturbances} |\n\
             | Plant | {} |\n\
             | Run | {} s, telemetry {} Hz, metrics after {} s |\n",
            self.gains_text(),
            self.controller,
            self.reference,
            self.plant,
            g(self.duration_s),
            g(self.telemetry_hz),
            g(self.transient_s),
        );
        match end {
            Some(r) => {
                let _ = write!(md, "\n## Result: {}\n\n", status_text(r));
                md.push_str("| metric | value |\n|---|---|\n");
                for (k, v) in r.metrics.values() {
                    if let Some(v) = v {
                        let _ = writeln!(md, "| {k} | {} |", short(v));
                    }
                }
                let _ = write!(
                    md,
                    "\nThe Control view's scale is set by peak |U_eq| = {} m/s^2; \"U_eq after \
                     the transient\" shows t >= {} s.\n",
                    short(r.metrics.tracking.peak_abs_u_eq_m_s2),
                    g(self.transient_s)
                );
            }
            None => md.push_str("\n## Result\n\nrunning\n"),
        }
        let _ = write!(md, "\n## Scenario JSON\n\n```json\n{scenario_json}\n```\n");
        md
    }

    /// Send the recording's name and the scenario's properties.
    pub fn send_properties(&self, rec: &RecordingStream, name: &str) -> RecordingStreamResult<()> {
        rec.send_recording_name(name)?;
        let gains = self.gains.iter().fold(AnyValues::default(), |a, (k, v)| {
            a.with_component::<Scalar>(*k, [*v])
        });
        rec.send_property("gains", &gains)?;
        let text =
            |a: AnyValues, k: &'static str, v: &str| a.with_component::<Text>(k, [v.to_string()]);
        let scenario = AnyValues::default();
        let scenario = text(scenario, "controller", &self.controller);
        let scenario = text(scenario, "reference", &self.reference);
        let scenario = text(scenario, "disturbances", &self.disturbances_text());
        let scenario = text(scenario, "plant", &self.plant)
            .with_component::<Scalar>("duration_s", [self.duration_s]);
        rec.send_property("scenario", &scenario)
    }
}

/// `succeeded`, or the result's message (`diverged at t = 0.4719 s: ...`).
pub fn status_text(r: &RunResult) -> String {
    r.message
        .clone()
        .unwrap_or_else(|| r.status.as_str().to_string())
}

/// Four significant digits.
fn short(x: f64) -> String {
    if x == 0.0 || (1e-3..1e5).contains(&x.abs()) {
        let s = format!("{x:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    } else {
        format!("{x:.3e}")
    }
}

/// Send the result's properties: status, end time, steps and every metric it has.
pub fn send_result(rec: &RecordingStream, r: &RunResult) -> RecordingStreamResult<()> {
    let mut result = AnyValues::default()
        .with_component::<Text>("status", [status_text(r)])
        .with_component::<Scalar>("end_time_s", [r.end_time_s])
        .with_component::<Text>("solver", [r.solver.kind.clone()])
        .with_component::<Scalar>("rejected_steps", [r.solver.rejected_steps as f64]);
    for (k, v) in r.metrics.values() {
        if let Some(v) = v {
            result = result.with_component::<Scalar>(k, [v]);
        }
    }
    rec.send_property("result", &result)
}
