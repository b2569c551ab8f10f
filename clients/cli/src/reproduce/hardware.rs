//! The "before hardware" section of `seasim reproduce`: the paper's law continuous and sampled
//! at several periods, the digital gain set and the PID baseline, each on the reduced and the
//! electromechanical plant, nominal, with plant `B` and `m` 20 % off and under heel strikes; for
//! each the largest controller period that still tracks and the margin to heel strikes.

use crate::CliError;
use serde::Serialize;
use sim_engine::margin::{MarginCriterion, margin};
use sim_engine::plant::MotorParams;
use sim_engine::sampling::{Sampling, SensorNoise};
use sim_engine::{
    Disturbance, Gains, Law, Outcome, PidGains, PulseShape, Recorder, Sample, Scenario, Solver,
    Status, simulate,
};
use std::fmt::Write as _;

/// A run tracks when it ends succeeded with its error after the transient within this (rad).
pub const TRACKS_RAD: f64 = 0.02;
/// The sensor noise of every sampled run: a 14-bit joint encoder, the deflection to a micrometre.
pub const NOISE: SensorNoise = SensorNoise {
    phi_rad: 1e-4,
    dphi_rad_s: 0.05,
    delta_m: 1e-6,
    ddelta_m_s: 1e-3,
};
/// The seed of every noisy run.
const SEED: u64 = 1;
/// Periods the search for the largest one that tracks starts from, in this order (s); it then
/// bisects between the last that tracks and the first that does not.
const PERIOD_GRID_S: [f64; 5] = [1e-5, 1e-4, 1e-3, 1e-2, 1e-1];
/// Geometric bisection steps after the grid: the bracket ends within 10^(1/64), 3.7 %.
const PERIOD_BISECTIONS: u32 = 6;

/// One heel strike per gait cycle: a 1 N m half-sine of 30 ms, the first at 0.3 s.
pub fn heel_strike() -> Disturbance {
    Disturbance::Periodic {
        shape: PulseShape::HalfSine,
        torque_nm: 1.0,
        period_s: 1.2,
        start_s: 0.3,
        width_s: 0.03,
    }
}

/// A controller configuration.
#[derive(Debug, Clone, Copy)]
struct Config {
    name: &'static str,
    law: Law,
    gains: Gains,
    /// `None`: continuous.
    period_s: Option<f64>,
}

fn configs() -> Vec<Config> {
    let paper = |name, period_s| Config {
        name,
        law: Law::Smc,
        gains: Gains::default(),
        period_s,
    };
    vec![
        paper("paper's law, continuous", None),
        paper("paper's law, 100 kHz", Some(1e-5)),
        paper("paper's law, 10 kHz", Some(1e-4)),
        paper("paper's law, 1 kHz", Some(1e-3)),
        Config {
            name: "digital gain set, 1 kHz",
            law: Law::Smc,
            gains: Gains::digital(),
            period_s: Some(1e-3),
        },
        Config {
            name: "cascaded PID, 1 kHz",
            law: Law::Pid(PidGains::default()),
            gains: Gains::default(),
            period_s: Some(1e-3),
        },
    ]
}

/// The plants: the reduced one and the electromechanical one with docs/model.md's motor, no supply
/// limit.
fn plants() -> [(&'static str, Option<MotorParams>); 2] {
    [
        ("reduced", None),
        ("electromechanical", Some(MotorParams::default())),
    ]
}

/// How one run ended: its error after the transient, or why it has none.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    /// `succeeded`, `diverged`, ...
    pub status: &'static str,
    /// Largest error after the transient (rad), for a run that ran to the end.
    pub error_after_transient_rad: Option<f64>,
    /// When it diverged (s).
    pub diverged_at_s: Option<f64>,
}

impl Verdict {
    fn of(out: &Outcome) -> Self {
        Self {
            status: out.status.as_str(),
            error_after_transient_rad: out
                .metrics
                .max_abs_error_after_transient_rad
                .filter(|_| out.status == Status::Succeeded),
            diverged_at_s: match out.status {
                Status::Diverged { at_s, .. } => Some(at_s),
                _ => None,
            },
        }
    }

    fn cell(&self) -> String {
        match (self.error_after_transient_rad, self.diverged_at_s) {
            (Some(e), _) => format!("{e:.2e}"),
            (None, Some(t)) => format!("diverges at {t:.2e} s"),
            (None, None) => self.status.to_string(),
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The controller.
    pub controller: &'static str,
    /// The plant.
    pub plant: &'static str,
    /// The plant as the controller believes it.
    pub nominal: Verdict,
    /// Plant `B` and `m` 20 % above the nominal.
    pub mismatch: Verdict,
    /// Under heel strikes.
    pub heel_strikes: Verdict,
    /// The largest period at which the controller, sampled with sensor noise, still tracks the
    /// nominal plant within [`TRACKS_RAD`] (s); `None`: not even at the grid's first period.
    pub largest_period_tracking_s: Option<f64>,
    /// The stability range's edge for the sampled loop (reduced plant, linearised; s).
    pub stable_period_max_s: Option<f64>,
    /// The largest scale of the heel strikes the configuration takes within [`TRACKS_RAD`].
    pub heel_strike_margin: f64,
    /// The error trace under heel strikes, for the figure (not written to JSON).
    #[serde(skip)]
    pub heel_samples: Vec<Sample>,
}

/// One of the section's scenarios, by RK4 at its automatic step like the rest of the report.
fn scenario(c: &Config, motor: Option<MotorParams>, period_s: Option<f64>) -> Scenario {
    Scenario {
        solver: Solver::Rk4 { dt_s: None },
        law: c.law,
        gains: c.gains,
        motor,
        sampling: period_s.map(|period_s| Sampling {
            period_s,
            sensor_noise: NOISE,
            seed: SEED,
        }),
        ..Scenario::default()
    }
}

/// A run of one of the section's scenarios; the engine refusing one is a fault of this module,
/// reported as the command's error.
fn run_with(sc: &Scenario, obs: &mut dyn sim_engine::Observer) -> Result<Outcome, CliError> {
    simulate(sc, obs).map_err(|e| CliError::Other(format!("reproduce, before hardware: {e}")))
}

fn run(sc: &Scenario) -> Result<Outcome, CliError> {
    run_with(sc, &mut ())
}

fn tracks(sc: &Scenario) -> Result<bool, CliError> {
    let out = run(sc)?;
    Ok(out.status == Status::Succeeded
        && out
            .metrics
            .max_abs_error_after_transient_rad
            .is_some_and(|e| e <= TRACKS_RAD))
}

/// The largest period (on the grid, then bisected) at which `c` sampled still tracks.
fn largest_tracking_period(
    c: &Config,
    motor: Option<MotorParams>,
) -> Result<Option<f64>, CliError> {
    let at = |t: f64| tracks(&scenario(c, motor, Some(t)));
    let mut lo = None;
    let mut hi = None;
    for t in PERIOD_GRID_S {
        if at(t)? {
            lo = Some(t);
        } else {
            hi = Some(t);
            break;
        }
    }
    let (Some(mut lo), Some(mut hi)) = (lo, hi) else {
        return Ok(lo);
    };
    for _ in 0..PERIOD_BISECTIONS {
        let mid = (lo * hi).sqrt();
        if at(mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Some(lo))
}

/// Every row: each configuration on each plant.
pub fn rows() -> Result<Vec<Row>, CliError> {
    let mut rows = Vec::new();
    for c in configs() {
        for (plant, motor) in plants() {
            if motor.is_some() && c.period_s.is_none() && matches!(c.law, Law::Pid(_)) {
                continue;
            }
            let base = scenario(&c, motor, c.period_s);
            let mut mismatch = base.clone();
            mismatch.plant.b *= 1.2;
            mismatch.plant.m *= 1.2;
            let mut heel = base.clone();
            heel.disturbance.parts.push(heel_strike());
            let mut rec = Recorder::default();
            let heel_out = run_with(&heel, &mut rec)?;
            let criterion = MarginCriterion {
                disturbance: 0,
                tolerance_rad: TRACKS_RAD,
                rel_tol: 0.01,
                max_scale: 1e3,
            };
            let heel_strike_margin = margin(&heel, criterion, |_| Box::new(()))
                .map_err(|e| CliError::Other(format!("reproduce, before hardware: {e}")))?
                .margin;
            let sampled = scenario(&c, motor, Some(c.period_s.unwrap_or(1e-3)));
            rows.push(Row {
                controller: c.name,
                plant,
                nominal: Verdict::of(&run(&base)?),
                mismatch: Verdict::of(&run(&mismatch)?),
                heel_strikes: Verdict::of(&heel_out),
                largest_period_tracking_s: largest_tracking_period(&c, motor)?,
                stable_period_max_s: sampled
                    .linearised(&sim_engine::Memo::new())
                    .range()
                    .max_stable_s,
                heel_strike_margin,
                heel_samples: rec.samples,
            });
        }
    }
    Ok(rows)
}

/// The section of `report.md`.
pub fn markdown(rows: &[Row]) -> String {
    let mut md = String::from("\n## Before hardware\n\n");
    let _ = write!(
        md,
        "Each configuration on the default gait for 6 s; sampled runs read the state through \
         sensors with white noise (RMS {} rad, {} rad/s, {} m, {} m/s; seed {SEED}) and hold their \
         output. Mismatch: plant `B` and `m` 20 % above the nominal. Heel strikes: a 1 N m \
         half-sine of 30 ms once per gait cycle. Errors are the largest after the first second \
         (rad). \"Tracks\" means the run ends succeeded within {TRACKS_RAD} rad. The largest \
         period that tracks is searched on the grid {:?} s and bisected to 4 %; the stability \
         range's edge is the linearised sampled loop's (reduced plant); the heel-strike margin is \
         the largest scale of the strikes that still tracks (`seasim margin`).\n\n",
        NOISE.phi_rad, NOISE.dphi_rad_s, NOISE.delta_m, NOISE.ddelta_m_s, PERIOD_GRID_S
    );
    md.push_str(
        "| controller | plant | nominal | B, m +20 % | heel strikes | largest period that tracks \
         | stability range edge | heel-strike margin |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let tracks_continuous = r
            .nominal
            .error_after_transient_rad
            .is_some_and(|e| e <= TRACKS_RAD);
        let period = match r.largest_period_tracking_s {
            Some(t) => format!("{t:.2e} s"),
            None if tracks_continuous || r.controller.starts_with("paper") => {
                format!("< {:.0e} s", PERIOD_GRID_S[0])
            }
            None => format!("none: not within {TRACKS_RAD} rad"),
        };
        let edge = r
            .stable_period_max_s
            .map_or_else(|| "above 1 s".to_string(), |t| format!("{t:.2e} s"));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {period} | {edge} | {:.3} |",
            r.controller,
            r.plant,
            r.nominal.cell(),
            r.mismatch.cell(),
            r.heel_strikes.cell(),
            r.heel_strike_margin
        );
    }
    md.push_str(
        "\n`hardware.png` and `hardware.svg` show the error under heel strikes of every \
         configuration that runs to the end.\n",
    );
    md
}
