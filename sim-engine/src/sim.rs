//! A scenario in, an outcome out: the closed loop of plant and controller, driven by an integrator
//! (the loops are in the private `run` module), with telemetry going to an [`Observer`] the caller
//! supplies.

use crate::controller::{ControlOutput, Controller, Gains, Switching, SwitchingLaw};
use crate::disturbance::Profile;
use crate::error::{EngineError, Refusal};
use crate::memo::Memo;
use crate::metrics::{Metrics, MetricsConfig, MotorSample};
use crate::params::{Geometry, PlantParams};
use crate::pid::{Pid, PidGains};
pub use crate::plant::X;
use crate::plant::{Drive, Electromechanical, MotorParams, Plant};
use crate::reference::Reference;
use crate::run::{
    Adaptive, Between, ClosedLoop, Digital, Driven, HeldEm, HeldOutput, Loop, PidLaw, Smc, SmcEm,
    run_dopri5, run_rk4, run_rodas5p, run_sampled,
};
use crate::sampling::{Feedback, Linearised, PeriodRange, Sampling};
use crate::stability::{
    Method, PHI_MARGIN_RAD, StabilityBound, max_stable_step, spectral_radius, stability_bound,
};

/// The tolerances [`Solver::Auto`] (the default) and the adaptive solvers take when none are given:
/// on the paper's scenario they keep `phi` within 1e-6 rad of RK4 at 1e-6 s.
pub const DEFAULT_RTOL: f64 = 1e-6;
/// See [`DEFAULT_RTOL`] (in each state component's unit).
pub const DEFAULT_ATOL: f64 = 1e-9;

/// How to integrate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solver {
    /// The fastest solver that controls its error to `rtol` and `atol` for this scenario
    /// ([`Scenario::chosen_solver`]): Rodas5P where it runs (the continuous sliding-mode law on the
    /// reduced plant), Dormand-Prince elsewhere.
    Auto {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance (in each state component's unit).
        atol: f64,
    },
    /// Classic RK4 with a fixed step. `None`: the engine picks a step safely under the stability
    /// bound that divides the telemetry period evenly.
    Rk4 {
        /// Step (s).
        dt_s: Option<f64>,
    },
    /// Adaptive Dormand-Prince 5(4) with dense output.
    Dopri5 {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance (in each state component's unit).
        atol: f64,
        /// Largest step allowed (s); `None`: the telemetry period.
        max_dt_s: Option<f64>,
    },
    /// Adaptive Rodas5P, linearly implicit with the exact Jacobian (see [`crate::rosenbrock`]):
    /// its step is set by the tolerances, not by the closed loop's fast mode. The continuous
    /// sliding-mode law on the reduced plant only; other scenarios are refused.
    Rodas5p {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance (in each state component's unit).
        atol: f64,
        /// Largest step allowed (s); `None`: no limit but the run's breakpoints.
        max_dt_s: Option<f64>,
    },
}

/// Which integrator ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverKind {
    /// Fixed-step RK4.
    Rk4,
    /// Adaptive Dormand-Prince 5(4).
    Dopri5,
    /// Adaptive Rodas5P.
    Rodas5p,
}

impl SolverKind {
    /// The name a scenario's `solver.kind` gives it.
    pub fn as_str(self) -> &'static str {
        match self {
            SolverKind::Rk4 => "rk4",
            SolverKind::Dopri5 => "dopri5",
            SolverKind::Rodas5p => "rodas5p",
        }
    }
}

impl Default for Solver {
    /// [`Solver::Auto`] at [`DEFAULT_RTOL`] and [`DEFAULT_ATOL`].
    fn default() -> Self {
        Solver::Auto {
            rtol: DEFAULT_RTOL,
            atol: DEFAULT_ATOL,
        }
    }
}

/// The most integrator steps (RK4 steps or controller periods before a run, any solver's steps
/// during one) of a scenario that sets no limit of its own: 23 minutes of the paper's loop at
/// RK4's automatic step (6.8e-6 s); the adaptive solvers take far fewer.
pub const DEFAULT_MAX_STEPS: u64 = 200_000_000;

/// A run ends as diverged when the state leaves these bounds (or stops being finite).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DivergenceLimits {
    /// `|phi|` limit (rad).
    pub phi_rad: f64,
    /// `|dphi|` limit (rad/s).
    pub dphi_rad_s: f64,
    /// `|Delta|` limit (m).
    pub delta_m: f64,
    /// `|dDelta|` limit (m/s).
    pub ddelta_m_s: f64,
}

impl Default for DivergenceLimits {
    /// Far outside anything the linkage can do: a leg that swings past 2 pi, a spring stretched by
    /// 1 m.
    fn default() -> Self {
        Self {
            phi_rad: 2.0 * std::f64::consts::TAU,
            dphi_rad_s: 1e3,
            delta_m: 1.0,
            ddelta_m_s: 1e3,
        }
    }
}

/// Which controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Law {
    /// The paper's backstepping sliding-mode law, with the scenario's `gains` and `switching`.
    #[default]
    Smc,
    /// The cascaded PID baseline (see [`crate::pid`]).
    Pid(PidGains),
}

/// Everything a run needs. `Scenario::default()` is the paper's Fig. 2 run.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Simulated time (s).
    pub duration_s: f64,
    /// The true plant.
    pub plant: PlantParams,
    /// The motor and drive of the electromechanical plant (docs/model.md section 5); `None`: the
    /// reduced plant of eq. 25. The controller believes the reduced plant either way.
    pub motor: Option<MotorParams>,
    /// The controller's nominal model.
    pub nominal: PlantParams,
    /// Which controller runs.
    pub law: Law,
    /// Controller gains of the sliding-mode law.
    pub gains: Gains,
    /// Switching function.
    pub switching: Switching,
    /// Reference trajectory.
    pub reference: Reference,
    /// Disturbance torque.
    pub disturbance: Profile,
    /// Initial `(phi, dphi, Delta, dDelta)` (rad, rad/s, m, m/s).
    pub initial_state: [f64; 4],
    /// Integrator.
    pub solver: Solver,
    /// Telemetry rate (Hz), > 0.
    pub telemetry_hz: f64,
    /// Metric settings.
    pub metrics: MetricsConfig,
    /// Largest number of integrator steps (accepted and rejected) a run may take.
    pub max_steps: u64,
    /// Divergence detection.
    pub divergence: DivergenceLimits,
    /// A digital controller: sampled, with sensor noise and a zero-order hold. `None`: the
    /// controller acts continuously.
    pub sampling: Option<Sampling>,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            duration_s: 6.0,
            plant: PlantParams::default(),
            motor: None,
            nominal: PlantParams::default(),
            law: Law::Smc,
            gains: Gains::default(),
            switching: Switching::Sign,
            reference: Reference::default_gait(),
            disturbance: Profile::default(),
            initial_state: [0.0; 4],
            solver: Solver::default(),
            telemetry_hz: 1000.0,
            metrics: MetricsConfig::default(),
            max_steps: DEFAULT_MAX_STEPS,
            divergence: DivergenceLimits::default(),
            sampling: None,
        }
    }
}

impl Scenario {
    /// The sliding-mode controller of this scenario (what runs when `law` is [`Law::Smc`]).
    pub fn controller(&self) -> Controller {
        Controller {
            nominal: Geometry::new(self.nominal),
            gains: self.gains,
            switching: self.switching,
        }
    }

    /// The explicit-step stability bound of this scenario for `method`, over the angles the reference
    /// and the initial state span.
    pub fn stability_bound(&self, method: Method, memo: &Memo) -> StabilityBound {
        let (lo, hi) = self.phi_span(memo);
        stability_bound(method, &self.controller(), lo, hi, memo)
    }

    /// The RK4 step this scenario runs with: the given one, checked against the stability bound, or
    /// one picked safely under it (80 % of the bound, rounded down to divide the telemetry period;
    /// on the electromechanical plant also within [`STEP_PHASE_ADVANCE`] over the armature's rate).
    ///
    /// A sampled run integrates the plant alone between samples (its input is held), so its step
    /// is bounded by the plant's own modes instead: see [`Scenario::sampled_step`].
    pub fn rk4_step(&self, memo: &Memo) -> Result<(f64, StabilityBound), EngineError> {
        if let Some(sampling) = &self.sampling {
            return self.sampled_step(sampling, memo);
        }
        if let Law::Pid(gains) = self.law {
            return self.pid_step(gains, memo);
        }
        let mut bound = self.stability_bound(Method::Rk4, memo);
        if let Some((dt_max, _)) = self.electrical_mode(Method::Rk4) {
            bound.dt_max_s = bound.dt_max_s.min(dt_max);
        }
        if !(bound.dt_max_s > 0.0 && bound.g_max.is_finite()) {
            return Err(EngineError::new(
                Refusal::NominalTooExtreme,
                format!(
                    "the nominal model gives the closed loop no stable RK4 step (max |g| = {:e} \
                     rad/s^2 per m); its parameters are too extreme to simulate",
                    bound.g_max
                ),
            ));
        }
        let dt = if let Solver::Rk4 { dt_s: Some(dt) } = self.solver {
            if dt > bound.dt_max_s {
                return Err(EngineError::new(
                    Refusal::StepAboveBound,
                    format!(
                        "{dt:e} s is above the RK4 stability bound of {:.4e} s for this \
                         scenario (max |g| = {:.4e} rad/s^2 per m); use a step under the \
                         bound or leave dt_s out to let the engine choose",
                        bound.dt_max_s, bound.g_max
                    ),
                ));
            }
            dt
        } else {
            let period = 1.0 / self.telemetry_hz;
            // On the electromechanical plant the armature's mode is real: a step near its
            // bound is stable but misses the current's fast rises, so the step also keeps to
            // `STEP_PHASE_ADVANCE` over its rate.
            let wanted = match self.electrical_mode(Method::Rk4) {
                Some((_, rate)) => (0.8 * bound.dt_max_s).min(STEP_PHASE_ADVANCE / rate),
                None => 0.8 * bound.dt_max_s,
            };
            let per_sample = (period / wanted).ceil().max(1.0);
            period / per_sample
        };
        self.within_max_steps((self.duration_s / dt).ceil(), dt)?;
        Ok((dt, bound))
    }

    /// Refuse what [`simulate`] would refuse, without running: an RK4 step above its stability
    /// bound, more RK4 steps or controller periods than `max_steps`, or a scenario Rodas5P does
    /// not run. (The adaptive solvers' step counts are not known before the run: a run that needs
    /// more than `max_steps` ends as [`Status::StepLimit`].) The bounds it computes are kept in
    /// `memo`.
    pub fn check(&self, memo: &Memo) -> Result<(), EngineError> {
        if self.motor.is_some() && self.sampling.is_none() && matches!(self.law, Law::Pid(_)) {
            return Err(pid_on_motor_error());
        }
        match (self.chosen_solver(), &self.sampling) {
            (Solver::Rk4 { .. }, _) => self.rk4_step(memo).map(|_| ()),
            (Solver::Rodas5p { .. }, _) => self.rodas5p_supported(),
            // Dormand-Prince.
            (_, Some(sampling)) => self.sampled_intervals(sampling).map(|_| ()),
            (_, None) => Ok(()),
        }
    }

    /// The solver that runs: the scenario's own, or for [`Solver::Auto`] the fastest one that
    /// controls its error to the tolerances here. That is Rodas5P wherever it runs: on the
    /// continuous sliding-mode loop its step follows the tolerances, where the explicit methods'
    /// steps are pinned under the fast mode's stability bound (the paper's run takes 320 steps
    /// against RK4's 882 000). Everywhere else (a sampled controller, the electromechanical
    /// plant, the PID) it is Dormand-Prince, the other solver with error control.
    pub fn chosen_solver(&self) -> Solver {
        match self.solver {
            Solver::Auto { rtol, atol } if self.rodas5p_supported().is_ok() => Solver::Rodas5p {
                rtol,
                atol,
                max_dt_s: None,
            },
            Solver::Auto { rtol, atol } => Solver::Dopri5 {
                rtol,
                atol,
                max_dt_s: None,
            },
            solver => solver,
        }
    }

    /// Rodas5P runs the continuous sliding-mode law on the reduced plant, whose Jacobian the
    /// engine has exactly; anything else is refused, naming what to change.
    pub fn rodas5p_supported(&self) -> Result<(), EngineError> {
        let what = if self.sampling.is_some() {
            Some("a sampled controller (its held output makes each period a separate problem)")
        } else if self.motor.is_some() {
            Some("the electromechanical plant")
        } else if matches!(self.law, Law::Pid(_)) {
            Some("the PID controller")
        } else {
            None
        };
        match what {
            None => Ok(()),
            Some(what) => Err(EngineError::new(
                Refusal::SolverNotApplicable,
                format!(
                    "rodas5p does not run {what} yet; use auto (which runs dopri5 here), rk4 or \
                     dopri5 for this scenario"
                ),
            )),
        }
    }

    /// The number of controller periods a sampled run spans (the last one may be cut short by
    /// the duration). Each takes one integrator step at least, so it must be within `max_steps`.
    pub fn sampled_intervals(&self, sampling: &Sampling) -> Result<u64, EngineError> {
        let intervals = (self.duration_s / sampling.period_s * (1.0 - 1e-12))
            .ceil()
            .max(1.0);
        if intervals > self.max_steps as f64 {
            return Err(EngineError::new(
                Refusal::TooManyPeriods,
                format!(
                    "{} s at a period of {:e} s is {intervals:.0} controller periods, each at \
                     least one integrator step, over the limit of {} steps",
                    self.duration_s, sampling.period_s, self.max_steps
                ),
            ));
        }
        Ok(intervals as u64)
    }

    /// The angles a run is expected to span: the reference's range and the initial angle (rad).
    fn phi_span(&self, memo: &Memo) -> (f64, f64) {
        let (lo, hi) = self.reference.range(self.duration_s, memo);
        let phi0 = self.initial_state[0];
        (lo.min(phi0), hi.max(phi0))
    }

    /// The plant's own explicit-step bound for `method` with its input held, over the angles the
    /// run spans (widened by [`PHI_MARGIN_RAD`]), and the fastest of its modes `max |mu|` (rad/s).
    pub fn plant_bound(&self, method: Method, memo: &Memo) -> (StabilityBound, f64) {
        let (lo, hi) = self.phi_span(memo);
        let (lo, hi) = (lo - PHI_MARGIN_RAD, hi + PHI_MARGIN_RAD);
        let plant = Plant::new(Geometry::new(self.plant));
        let mut dt_max_s = f64::INFINITY;
        let mut mu_max = 0.0_f64;
        let n = 16;
        for i in 0..=n {
            let phi = lo + (hi - lo) * f64::from(i) / f64::from(n);
            let a = plant.jacobian(&X::new(phi, 0.0, plant.static_deflection(phi), 0.0));
            dt_max_s = dt_max_s.min(max_stable_step(method, &a));
            mu_max = mu_max.max(spectral_radius(&a));
        }
        if let Some((dt_max, rate)) = self.electrical_mode(method) {
            dt_max_s = dt_max_s.min(dt_max);
            mu_max = mu_max.max(rate);
        }
        let g_max = self.stability_bound(method, memo).g_max;
        (
            StabilityBound {
                dt_max_s,
                g_max,
                phi_range_rad: (lo, hi),
            },
            mu_max,
        )
    }

    /// On the electromechanical plant, the armature's electrical mode `-R / L_m`: the explicit
    /// step it allows for `method` (s) and its rate (1/s). It is real and, for Table I's motor
    /// (about 1200 1/s), far faster than the link's modes; with a small inductance it sets the step.
    pub fn electrical_mode(&self, method: Method) -> Option<(f64, f64)> {
        self.motor.map(|m| {
            let rate = m.r_ohm / m.l_h;
            let a = nalgebra::Matrix4::from_diagonal_element(-rate);
            (max_stable_step(method, &a), rate)
        })
    }

    /// The cascaded PID of this scenario, with the nominal model.
    pub fn pid(&self, gains: PidGains) -> Pid {
        Pid {
            nominal: Geometry::new(self.nominal),
            gains,
        }
    }

    /// The RK4 step of a sampled run: the given one or [`STEP_PHASE_ADVANCE`] over the plant's
    /// fastest mode, shortened so that a whole number of steps spans the controller period, and
    /// checked against the plant's own stability bound.
    pub fn sampled_step(
        &self,
        sampling: &Sampling,
        memo: &Memo,
    ) -> Result<(f64, StabilityBound), EngineError> {
        let (bound, mu_max) = self.plant_bound(Method::Rk4, memo);
        let intervals = self.sampled_intervals(sampling)?;
        let period = sampling.period_s.min(self.duration_s);
        let what = "the plant alone, which a sampled run integrates between samples";
        let dt = self.fixed_step(&bound, mu_max, period, what)?;
        let steps = intervals as f64 * (period / dt).round();
        self.within_max_steps(steps, dt)?;
        Ok((dt, bound))
    }

    /// The RK4 step of a continuous PID: as for a sampled run, with the closed loop's modes and
    /// bound, the step dividing the telemetry period.
    fn pid_step(&self, gains: PidGains, memo: &Memo) -> Result<(f64, StabilityBound), EngineError> {
        let (bound, mu_max) = self.closed_loop_bound(Method::Rk4, gains, memo);
        let what = "the PID's closed loop";
        let dt = self.fixed_step(&bound, mu_max, 1.0 / self.telemetry_hz, what)?;
        self.within_max_steps((self.duration_s / dt).ceil(), dt)?;
        Ok((dt, bound))
    }

    /// The given RK4 step, checked against `bound`, or [`STEP_PHASE_ADVANCE`] over the fastest
    /// mode `mu_max` (rad/s) within 80 % of the bound, shortened to divide `divide` (s).
    fn fixed_step(
        &self,
        bound: &StabilityBound,
        mu_max: f64,
        divide: f64,
        what: &str,
    ) -> Result<f64, EngineError> {
        let wanted = match self.solver {
            Solver::Rk4 { dt_s: Some(dt) } => {
                if dt > bound.dt_max_s {
                    return Err(EngineError::new(
                        Refusal::StepAboveBound,
                        format!(
                            "{dt:e} s is above the RK4 stability bound of {what}, {:.4e} s; use \
                             a step under it or leave dt_s out",
                            bound.dt_max_s
                        ),
                    ));
                }
                dt
            }
            _ => (STEP_PHASE_ADVANCE / mu_max).min(0.8 * bound.dt_max_s),
        };
        if !(wanted > 0.0 && wanted.is_finite()) {
            return Err(EngineError::new(
                Refusal::PlantTooExtreme,
                format!(
                    "{what} has no stable RK4 step; its parameters are too extreme to simulate"
                ),
            ));
        }
        Ok(divide / (divide / wanted).ceil().max(1.0))
    }

    fn within_max_steps(&self, steps: f64, dt: f64) -> Result<(), EngineError> {
        if steps > self.max_steps as f64 {
            return Err(EngineError::new(
                Refusal::TooManySteps,
                format!(
                    "needs {steps:.0} RK4 steps of {dt:.4e} s, over the limit of {}",
                    self.max_steps
                ),
            ));
        }
        Ok(())
    }

    /// The closed loop of a continuous PID, linearised: its explicit-step bound for `method` and
    /// its fastest mode (rad/s). The error integral is left out: its mode is slow.
    pub fn closed_loop_bound(
        &self,
        method: Method,
        gains: PidGains,
        memo: &Memo,
    ) -> (StabilityBound, f64) {
        let (lo, hi) = self.phi_span(memo);
        let pid = self.pid(gains);
        let plant = Plant::new(Geometry::new(self.plant));
        let (dt_max_s, mu_max) =
            Linearised::new(&plant, &Feedback::Pid(&pid), lo, hi).closed_loop_step(method);
        (
            StabilityBound {
                dt_max_s,
                g_max: self.stability_bound(method, memo).g_max,
                phi_range_rad: (lo, hi),
            },
            mu_max,
        )
    }

    /// The sampled loop of this scenario, linearised over the angles it spans: see
    /// [`crate::sampling`].
    pub fn linearised(&self, memo: &Memo) -> Linearised {
        let (lo, hi) = self.phi_span(memo);
        let plant = Plant::new(Geometry::new(self.plant));
        match self.law {
            Law::Smc => Linearised::new(&plant, &Feedback::Smc(&self.controller()), lo, hi),
            Law::Pid(gains) => Linearised::new(&plant, &Feedback::Pid(&self.pid(gains)), lo, hi),
        }
    }
}

/// The fastest mode's phase advance per step, `|mu| h`, that the RK4 step of a sampled run or a
/// continuous PID aims at: RK4's local error is then about `(|mu| h)^5 / 120 ~ 3e-9` of the state.
pub const STEP_PHASE_ADVANCE: f64 = 0.05;

/// One telemetry sample: the CSV columns `t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d`. With the
/// `serde` feature it is a JSON object of those fields, and `v_in_v` and `current_a` on the
/// electromechanical plant (the live stream's samples).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// Reference (rad).
    pub phi_d: f64,
    /// Joint angle (rad).
    pub phi: f64,
    /// Tracking error `phi_d - phi` (rad).
    pub e: f64,
    /// Joint velocity (rad/s).
    pub dphi: f64,
    /// Spring deflection `Delta` (m).
    pub delta: f64,
    /// Its rate (m/s).
    pub ddelta: f64,
    /// Control input (m/s^2).
    pub u_eq: f64,
    /// Sliding variable (rad/s).
    pub s: f64,
    /// Disturbance torque (N m).
    pub tau_d: f64,
    /// The motor's voltage and current, on the electromechanical plant.
    #[cfg_attr(feature = "serde", serde(flatten))]
    pub motor: Option<MotorSample>,
}

impl Sample {
    /// The CSV header matching [`Sample::fields`].
    pub const CSV_HEADER: &'static str = "t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d";

    /// The columns a run on the electromechanical plant adds after [`Sample::CSV_HEADER`]'s:
    /// the motor's voltage (V) and current (A).
    pub const MOTOR_CSV_HEADER: &'static str = "v_in_v,current_a";

    /// The sample's fields in CSV column order.
    pub fn fields(&self) -> [f64; 10] {
        [
            self.t,
            self.phi_d,
            self.phi,
            self.e,
            self.dphi,
            self.delta,
            self.ddelta,
            self.u_eq,
            self.s,
            self.tau_d,
        ]
    }
}

/// Where a run stands, reported every [`CHECK_EVERY_STEPS`] steps and at every
/// [`CHECK_EVERY_FRACTION`] of the simulated time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Simulated time reached (s).
    pub t_s: f64,
    /// `t_s / duration_s`.
    pub fraction: f64,
    /// Steps taken so far.
    pub steps: u64,
}

/// How often (in integrator steps) the run reports progress and asks whether to stop: about 1 ms of
/// wall time at RK4's step on the paper's loop.
pub const CHECK_EVERY_STEPS: u64 = 1024;

/// The run also reports progress and asks whether to stop at the first step end past each such
/// fraction of the duration: Rodas5P takes the paper's 6 s in 320 steps, so a step count alone
/// would say nothing until the end.
pub const CHECK_EVERY_FRACTION: f64 = 0.01;

/// The caller's side of a run: telemetry, progress, cancellation. Every method has a do-nothing
/// default, and `()` observes nothing.
pub trait Observer {
    /// A telemetry sample, at the scenario's fixed rate.
    fn sample(&mut self, _sample: &Sample) {}
    /// Progress, every [`CHECK_EVERY_STEPS`] steps and every [`CHECK_EVERY_FRACTION`] of the
    /// duration.
    fn progress(&mut self, _progress: &Progress) {}
    /// Whether the run should stop now (checked with progress).
    fn cancelled(&mut self) -> bool {
        false
    }
}

impl Observer for () {}

/// An observer that keeps every sample.
#[derive(Debug, Default, Clone)]
pub struct Recorder {
    /// The samples so far.
    pub samples: Vec<Sample>,
}

impl Observer for Recorder {
    fn sample(&mut self, sample: &Sample) {
        self.samples.push(*sample);
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Ran to the end.
    Succeeded,
    /// The state became non-finite or left the [`DivergenceLimits`].
    Diverged {
        /// When (s).
        at_s: f64,
        /// What happened.
        reason: String,
    },
    /// The observer asked to stop.
    Cancelled {
        /// When (s).
        at_s: f64,
    },
    /// The adaptive solver needed more than `max_steps` steps.
    StepLimit {
        /// When (s).
        at_s: f64,
    },
}

impl Status {
    /// The status as one word: `succeeded`, `diverged`, `cancelled` or `failed`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Status::Succeeded => "succeeded",
            Status::Diverged { .. } => "diverged",
            Status::Cancelled { .. } => "cancelled",
            Status::StepLimit { .. } => "failed",
        }
    }
}

/// What the integrator did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverStats {
    /// Which method ran.
    pub method: SolverKind,
    /// The fixed RK4 step, or the last adaptive step (s).
    pub dt_s: f64,
    /// Smallest accepted step (s).
    pub min_dt_s: f64,
    /// Largest accepted step (s).
    pub max_dt_s: f64,
    /// The scenario's stability bound for the method (s).
    pub stability_bound_s: f64,
    /// Accepted steps.
    pub steps: u64,
    /// Rejected steps (adaptive only).
    pub rejected_steps: u64,
    /// Right-hand-side evaluations by the integrator.
    pub rhs_evals: u64,
    /// Right-hand-side evaluations for telemetry at interpolated states.
    pub telemetry_evals: u64,
    /// Jacobians evaluated (the linearly implicit solver only; each is one evaluation over
    /// [`Dual`](crate::dual::Dual)s, which also gives `f` and `df/dt`).
    pub jacobians: u64,
    /// Rodas5P: when it found a fast mode growing whose eigenvectors it could not compute, and
    /// from then on followed the fast modes instead of stepping over them and carrying their
    /// ringing (see [`crate::rosenbrock::Ringing`]); `None` when it never did.
    pub fast_modes_followed_from_s: Option<f64>,
}

/// The result of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// How it ended.
    pub status: Status,
    /// Metrics over what was simulated (up to the end, or to where it stopped).
    pub metrics: Metrics,
    /// Integrator statistics.
    pub stats: SolverStats,
    /// Simulated time reached (s).
    pub end_time_s: f64,
    /// The digital controller's report, for a sampled run.
    pub sampling: Option<SampledReport>,
}

/// What a sampled run reports about its controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledReport {
    /// The controller period (s).
    pub period_s: f64,
    /// Controller updates (samples read).
    pub updates: u64,
    /// The first interval of periods where the sampled loop is stable (linearised): see
    /// [`crate::sampling`].
    pub range: PeriodRange,
    /// Whether the linearised sampled loop is stable at `period_s` itself.
    pub stable_at_period: bool,
}

/// Run `scenario`, reporting telemetry, progress and asking about cancellation through `obs`.
///
/// Errors only for scenarios that cannot be run as given (a fixed step above the stability bound, a
/// step count over the limit); everything that happens during a run, divergence included, is in the
/// returned [`Outcome`].
pub fn simulate(scenario: &Scenario, obs: &mut dyn Observer) -> Result<Outcome, EngineError> {
    simulate_in(scenario, obs, &Memo::new())
}

/// [`simulate`], keeping the stability bounds and reference ranges it computes in `memo`: a
/// caller that runs many scenarios sharing plants and references passes one memo to them all.
pub fn simulate_in(
    scenario: &Scenario,
    obs: &mut dyn Observer,
    memo: &Memo,
) -> Result<Outcome, EngineError> {
    let solver = scenario.chosen_solver();
    if let Solver::Rodas5p { .. } = solver {
        scenario.rodas5p_supported()?;
    }
    let plant = Plant::new(Geometry::new(scenario.plant));
    // Through `black_box`, so that the loop computes with the law's own `eps`, never with the
    // bytes of `scenario.switching` it was made from (see `SwitchingLaw`).
    let law = std::hint::black_box(scenario.switching.law());
    if let Some(motor) = scenario.motor {
        return simulate_electromechanical(
            scenario,
            solver,
            Electromechanical::new(plant, motor),
            obs,
            memo,
        );
    }
    if let Some(sampling) = &scenario.sampling {
        let (digital, c) = digital(scenario, law);
        let held = HeldOutput {
            plant,
            c,
            held: ControlOutput::default(),
        };
        let mut sys = Driven::new(held, scenario);
        let plan = sampled_plan(scenario, solver, sampling, memo)?;
        return Ok(run_sampled(
            scenario, sampling, &mut sys, digital, obs, plan, memo,
        ));
    }
    match scenario.law {
        Law::Smc => {
            let smc = Smc {
                plant,
                ctrl: scenario.controller(),
                law,
            };
            let mut sys = ClosedLoop::new(smc, scenario);
            if let Solver::Rodas5p {
                rtol,
                atol,
                max_dt_s,
            } = solver
            {
                let settings = Adaptive {
                    rtol,
                    atol,
                    max_dt: max_dt_s.unwrap_or(f64::INFINITY),
                    bound: scenario.stability_bound(Method::Rk4, memo),
                };
                return Ok(run_rodas5p(scenario, &mut sys, obs, settings));
            }
            run_continuous(scenario, solver, &mut sys, obs, memo, || {
                scenario.stability_bound(Method::Dopri5, memo)
            })
        }
        Law::Pid(gains) => {
            let pid = PidLaw {
                plant,
                pid: scenario.pid(gains),
            };
            let mut sys = Driven::new(pid, scenario);
            run_continuous(scenario, solver, &mut sys, obs, memo, || {
                scenario.closed_loop_bound(Method::Dopri5, gains, memo).0
            })
        }
    }
}

/// A continuous run of `sys` with `solver` (the scenario's chosen one); `dopri5_bound` gives the
/// explicit-step bound the adaptive solver starts from.
fn run_continuous<const N: usize, L: Loop<N>>(
    scenario: &Scenario,
    solver: Solver,
    sys: &mut L,
    obs: &mut dyn Observer,
    memo: &Memo,
    dopri5_bound: impl FnOnce() -> StabilityBound,
) -> Result<Outcome, EngineError> {
    match solver {
        Solver::Rk4 { .. } => {
            let (dt, bound) = scenario.rk4_step(memo)?;
            Ok(run_rk4(scenario, sys, obs, dt, bound))
        }
        Solver::Dopri5 {
            rtol,
            atol,
            max_dt_s,
        } => {
            let settings = Adaptive {
                rtol,
                atol,
                max_dt: max_dt_s.unwrap_or(1.0 / scenario.telemetry_hz),
                bound: dopri5_bound(),
            };
            Ok(run_dopri5(scenario, sys, obs, settings))
        }
        Solver::Rodas5p { .. } => Err(rodas5p_refusal(scenario)),
        Solver::Auto { .. } => unreachable!("simulate runs the chosen solver, never auto"),
    }
}

/// The error for a Rodas5P run of a loop it does not run (`simulate` checks first; this is what
/// a path that did not would say).
fn rodas5p_refusal(scenario: &Scenario) -> EngineError {
    scenario.rodas5p_supported().err().unwrap_or_else(|| {
        EngineError::new(
            Refusal::SolverNotApplicable,
            "rodas5p runs the continuous sliding-mode law on the reduced plant only",
        )
    })
}

/// The digital controller of a sampled run, and the weight of `e1` in the `s` its telemetry shows.
fn digital(scenario: &Scenario, law: SwitchingLaw) -> (Digital, f64) {
    match scenario.law {
        Law::Smc => (
            Digital::Smc {
                ctrl: scenario.controller(),
                law,
            },
            scenario.gains.c,
        ),
        Law::Pid(gains) => (
            Digital::Pid {
                pid: scenario.pid(gains),
                integral: 0.0,
            },
            0.0,
        ),
    }
}

/// How a sampled run integrates its plant between samples, with `solver` (the scenario's chosen
/// one).
fn sampled_plan(
    scenario: &Scenario,
    solver: Solver,
    sampling: &Sampling,
    memo: &Memo,
) -> Result<Between, EngineError> {
    Ok(match solver {
        Solver::Rk4 { .. } => {
            let (dt, bound) = scenario.sampled_step(sampling, memo)?;
            Between::Rk4 { dt, bound }
        }
        Solver::Dopri5 {
            rtol,
            atol,
            max_dt_s,
        } => {
            scenario.sampled_intervals(sampling)?;
            Between::Dopri5 {
                rtol,
                atol,
                max_dt: max_dt_s
                    .unwrap_or(1.0 / scenario.telemetry_hz)
                    .min(sampling.period_s),
                bound: scenario.plant_bound(Method::Dopri5, memo).0,
            }
        }
        Solver::Rodas5p { .. } => return Err(rodas5p_refusal(scenario)),
        Solver::Auto { .. } => unreachable!("simulate runs the chosen solver, never auto"),
    })
}

/// A run on the electromechanical plant: the sliding-mode law continuous, or either law sampled.
fn simulate_electromechanical(
    scenario: &Scenario,
    solver: Solver,
    plant: Electromechanical,
    obs: &mut dyn Observer,
    memo: &Memo,
) -> Result<Outcome, EngineError> {
    let drive = Drive::new(plant.motor, Geometry::new(scenario.nominal));
    let law = std::hint::black_box(scenario.switching.law());
    if let Some(sampling) = &scenario.sampling {
        let (digital, c) = digital(scenario, law);
        let held = HeldEm {
            plant,
            drive,
            c,
            held: ControlOutput::default(),
            v_held: 0.0,
        };
        let mut sys = Driven::new(held, scenario);
        let plan = sampled_plan(scenario, solver, sampling, memo)?;
        return Ok(run_sampled(
            scenario, sampling, &mut sys, digital, obs, plan, memo,
        ));
    }
    if let Law::Pid(_) = scenario.law {
        return Err(pid_on_motor_error());
    }
    let smc = SmcEm {
        plant,
        drive,
        ctrl: scenario.controller(),
        law,
    };
    let mut sys = Driven::new(smc, scenario);
    run_continuous(scenario, solver, &mut sys, obs, memo, || {
        let mut bound = scenario.stability_bound(Method::Dopri5, memo);
        if let Some((dt_max, _)) = scenario.electrical_mode(Method::Dopri5) {
            bound.dt_max_s = bound.dt_max_s.min(dt_max);
        }
        bound
    })
}

/// The continuous PID on the electromechanical plant is not simulated: its error integral and the
/// motor's states would make a sixth state the run loops do not have.
fn pid_on_motor_error() -> EngineError {
    EngineError::new(
        Refusal::ControllerNotApplicable,
        "the PID runs on the electromechanical plant as a digital controller only: give \
         `sampling`",
    )
}
