//! A scenario in, an outcome out: the closed loop of plant and controller, driven by an integrator,
//! with telemetry going to an [`Observer`] the caller supplies.
//!
//! The run loop allocates nothing: the state lives on the stack, metrics accumulate in place and
//! telemetry samples are handed to the observer by reference.

use crate::controller::{ControlOutput, Controller, Gains, Switching, SwitchingLaw};
use crate::disturbance::Profile;
use crate::error::EngineError;
use crate::integrator::{
    System, dopri5_dense, dopri5_step, error_norm, hermite, next_step_size, rk4_step,
};
use crate::metrics::{Metrics, MetricsAccumulator, MetricsConfig, Node};
use crate::params::{Geometry, PlantParams};
use crate::plant::Plant;
pub use crate::plant::X;
use crate::reference::Reference;
use crate::sampling::{Linearised, PeriodRange, Sampling, Sensor};
use crate::stability::{Method, PHI_MARGIN_RAD, StabilityBound, max_stable_step, stability_bound};

/// How to integrate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solver {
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
}

impl Default for Solver {
    fn default() -> Self {
        Solver::Rk4 { dt_s: None }
    }
}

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

/// Everything a run needs. `Scenario::default()` is the paper's Fig. 2 run.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Simulated time (s).
    pub duration_s: f64,
    /// The true plant.
    pub plant: PlantParams,
    /// The controller's nominal model.
    pub nominal: PlantParams,
    /// Controller gains.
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
            nominal: PlantParams::default(),
            gains: Gains::default(),
            switching: Switching::Sign,
            reference: Reference::default_gait(),
            disturbance: Profile::default(),
            initial_state: [0.0; 4],
            solver: Solver::default(),
            telemetry_hz: 1000.0,
            metrics: MetricsConfig::default(),
            max_steps: 200_000_000,
            divergence: DivergenceLimits::default(),
            sampling: None,
        }
    }
}

impl Scenario {
    /// The controller this scenario runs.
    pub fn controller(&self) -> Controller {
        Controller {
            nominal: Geometry::new(self.nominal),
            gains: self.gains,
            switching: self.switching,
        }
    }

    /// The explicit-step stability bound of this scenario for `method`, over the angles the reference
    /// and the initial state span.
    pub fn stability_bound(&self, method: Method) -> StabilityBound {
        let (lo, hi) = self.reference.range(self.duration_s);
        let phi0 = self.initial_state[0];
        stability_bound(method, &self.controller(), lo.min(phi0), hi.max(phi0))
    }

    /// The RK4 step this scenario runs with: the given one, checked against the stability bound, or
    /// one picked safely under it (80 % of the bound, rounded down to divide the telemetry period).
    ///
    /// A sampled run integrates the plant alone between samples (its input is held), so its step
    /// is bounded by the plant's own modes instead: see [`Scenario::sampled_step`].
    pub fn rk4_step(&self) -> Result<(f64, StabilityBound), EngineError> {
        if let Some(sampling) = &self.sampling {
            return self.sampled_step(sampling);
        }
        let bound = self.stability_bound(Method::Rk4);
        if !(bound.dt_max_s > 0.0 && bound.g_max.is_finite()) {
            return Err(EngineError::field(
                "nominal",
                format!(
                    "the nominal model gives the closed loop no stable RK4 step (max |g| = {:e} \
                     rad/s^2 per m); its parameters are too extreme to simulate",
                    bound.g_max
                ),
            ));
        }
        let dt = match self.solver {
            Solver::Rk4 { dt_s: Some(dt) } => {
                if dt > bound.dt_max_s {
                    return Err(EngineError::field(
                        "solver.dt_s",
                        format!(
                            "{dt:e} s is above the RK4 stability bound of {:.4e} s for this \
                             scenario (max |g| = {:.4e} rad/s^2 per m); use a step under the \
                             bound or leave dt_s out to let the engine choose",
                            bound.dt_max_s, bound.g_max
                        ),
                    ));
                }
                dt
            }
            _ => {
                let period = 1.0 / self.telemetry_hz;
                let per_sample = (period / (0.8 * bound.dt_max_s)).ceil().max(1.0);
                period / per_sample
            }
        };
        let steps = (self.duration_s / dt).ceil();
        if steps > self.max_steps as f64 {
            return Err(EngineError::field(
                "duration_s",
                format!(
                    "needs {steps:.0} RK4 steps of {dt:.4e} s, over the limit of {}",
                    self.max_steps
                ),
            ));
        }
        Ok((dt, bound))
    }

    /// Refuse what [`simulate`] would refuse, without running: an RK4 step above its stability
    /// bound, or more steps than `max_steps`.
    pub fn check(&self) -> Result<(), EngineError> {
        match (&self.solver, &self.sampling) {
            (Solver::Rk4 { .. }, _) => self.rk4_step().map(|_| ()),
            (Solver::Dopri5 { .. }, Some(sampling)) => self.sampled_intervals(sampling).map(|_| ()),
            (Solver::Dopri5 { .. }, None) => Ok(()),
        }
    }

    /// The number of controller periods a sampled run spans (the last one may be cut short by
    /// the duration). Each takes one integrator step at least, so it must be within `max_steps`.
    pub fn sampled_intervals(&self, sampling: &Sampling) -> Result<u64, EngineError> {
        let intervals = (self.duration_s / sampling.period_s * (1.0 - 1e-12))
            .ceil()
            .max(1.0);
        if intervals > self.max_steps as f64 {
            return Err(EngineError::field(
                "sampling.period_s",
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
    fn phi_span(&self) -> (f64, f64) {
        let (lo, hi) = self.reference.range(self.duration_s);
        let phi0 = self.initial_state[0];
        (lo.min(phi0), hi.max(phi0))
    }

    /// The plant's own explicit-step bound for `method` with its input held, over the angles the
    /// run spans (widened by [`PHI_MARGIN_RAD`]), and the fastest of its modes `max |mu|` (rad/s).
    pub fn plant_bound(&self, method: Method) -> (StabilityBound, f64) {
        let (lo, hi) = self.phi_span();
        let (lo, hi) = (lo - PHI_MARGIN_RAD, hi + PHI_MARGIN_RAD);
        let plant = Plant::new(Geometry::new(self.plant));
        let mut dt_max_s = f64::INFINITY;
        let mut mu_max = 0.0_f64;
        let n = 16;
        for i in 0..=n {
            let phi = lo + (hi - lo) * i as f64 / n as f64;
            let a = plant.jacobian(&X::new(phi, 0.0, plant.static_deflection(phi), 0.0));
            dt_max_s = dt_max_s.min(max_stable_step(method, &a));
            let mu = a
                .complex_eigenvalues()
                .iter()
                .map(|m| m.norm())
                .fold(0.0, f64::max);
            mu_max = mu_max.max(mu);
        }
        let g_max = self.stability_bound(method).g_max;
        (
            StabilityBound {
                dt_max_s,
                g_max,
                phi_range_rad: (lo, hi),
            },
            mu_max,
        )
    }

    /// The RK4 step of a sampled run: the given one or [`SAMPLED_STEP_ACCURACY`] over the plant's
    /// fastest mode, shortened so that a whole number of steps spans the controller period, and
    /// checked against the plant's own stability bound.
    pub fn sampled_step(&self, sampling: &Sampling) -> Result<(f64, StabilityBound), EngineError> {
        let (bound, mu_max) = self.plant_bound(Method::Rk4);
        let wanted = match self.solver {
            Solver::Rk4 { dt_s: Some(dt) } => {
                if dt > bound.dt_max_s {
                    return Err(EngineError::field(
                        "solver.dt_s",
                        format!(
                            "{dt:e} s is above the RK4 stability bound of the plant alone, \
                             {:.4e} s, which a sampled run integrates between samples; use a \
                             step under it or leave dt_s out",
                            bound.dt_max_s
                        ),
                    ));
                }
                dt
            }
            _ => (SAMPLED_STEP_ACCURACY / mu_max).min(0.8 * bound.dt_max_s),
        };
        if !(wanted > 0.0 && wanted.is_finite()) {
            return Err(EngineError::field(
                "plant",
                "the plant's parameters give it no stable RK4 step; they are too extreme to \
                 simulate",
            ));
        }
        let intervals = self.sampled_intervals(sampling)?;
        let period = sampling.period_s.min(self.duration_s);
        let dt = period / (period / wanted).ceil().max(1.0);
        let steps = intervals as f64 * (period / dt).round();
        if steps > self.max_steps as f64 {
            return Err(EngineError::field(
                "duration_s",
                format!(
                    "needs {steps:.0} RK4 steps of {dt:.4e} s (sampling.period_s {:e} s), over \
                     the limit of {}",
                    sampling.period_s, self.max_steps
                ),
            ));
        }
        Ok((dt, bound))
    }

    /// The sampled loop of this scenario, linearised over the angles it spans: see
    /// [`crate::sampling`].
    pub fn linearised(&self) -> Linearised {
        let (lo, hi) = self.phi_span();
        Linearised::new(
            &Plant::new(Geometry::new(self.plant)),
            &self.controller(),
            lo,
            hi,
        )
    }
}

/// The fastest plant mode's phase advance per step, `|mu| h`, a sampled run's RK4 step aims at:
/// RK4's local error is then about `(|mu| h)^5 / 120 ~ 3e-9` of the state.
pub const SAMPLED_STEP_ACCURACY: f64 = 0.05;

/// One telemetry sample: the CSV columns `t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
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
}

impl Sample {
    /// The CSV header matching [`Sample::csv_row`].
    pub const CSV_HEADER: &'static str = "t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d";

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

/// Where a run stands, reported every [`CHECK_EVERY_STEPS`] steps.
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
/// wall time at the paper's step.
pub const CHECK_EVERY_STEPS: u64 = 1024;

/// The caller's side of a run: telemetry, progress, cancellation. Every method has a do-nothing
/// default, and `()` observes nothing.
pub trait Observer {
    /// A telemetry sample, at the scenario's fixed rate.
    fn sample(&mut self, _sample: &Sample) {}
    /// Progress, every [`CHECK_EVERY_STEPS`] steps.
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
    pub method: Method,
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

/// What the right-hand side computed at its last evaluation besides the derivative.
#[derive(Debug, Clone, Copy, Default)]
struct Aux {
    phi_d: f64,
    tau_d: f64,
    u: ControlOutput,
}

impl Aux {
    fn sample(&self, t: f64, x: &X) -> Sample {
        Sample {
            t,
            phi_d: self.phi_d,
            phi: x[0],
            e: self.u.e1,
            dphi: x[1],
            delta: x[2],
            ddelta: x[3],
            u_eq: self.u.u_eq,
            s: self.u.s,
            tau_d: self.tau_d,
        }
    }

    fn node(&self, t: f64, x: &X) -> Node {
        Node {
            t,
            e: self.u.e1,
            phi_d: self.phi_d,
            delta: x[2],
            u_eq: self.u.u_eq,
        }
    }
}

/// A right-hand side the run loops drive: the closed loop, continuous or sampled.
trait Loop: System<4> {
    /// What the last evaluation computed besides the derivative.
    fn aux(&self) -> &Aux;
    /// The count of right-hand-side evaluations by the integrator.
    fn evals_mut(&mut self) -> &mut u64;
    /// Evaluate at `(t, x)` for telemetry: `aux` is updated, the count is not.
    fn refresh(&mut self, t: f64, x: &X) {
        let saved = *self.evals_mut();
        self.rhs(t, x);
        *self.evals_mut() = saved;
    }
}

/// The continuous closed loop: the true reduced plant (eqs 7 and 25) under the controller,
/// evaluated at every stage.
struct ClosedLoop<'a> {
    plant: Plant,
    ctrl: Controller,
    /// `ctrl.switching.law()`, made once per run.
    law: SwitchingLaw,
    reference: &'a Reference,
    disturbance: &'a Profile,
    evals: u64,
    last: Aux,
}

impl System<4> for ClosedLoop<'_> {
    #[inline(always)]
    fn rhs(&mut self, t: f64, x: &X) -> X {
        self.evals += 1;
        let (sin_phi, cos_phi) = x[0].sin_cos();
        let r = self.reference.eval(t);
        let tau_d = self.disturbance.eval(t);
        let u = self
            .ctrl
            .control_with(self.law, [x[0], x[1], x[2], x[3]], sin_phi, cos_phi, &r);
        self.last = Aux {
            phi_d: r[0],
            tau_d,
            u,
        };
        self.plant.derivative(x, sin_phi, cos_phi, tau_d, u.u_eq)
    }
}

impl Loop for ClosedLoop<'_> {
    fn aux(&self) -> &Aux {
        &self.last
    }
    fn evals_mut(&mut self) -> &mut u64 {
        &mut self.evals
    }
}

/// The sampled closed loop between two samples: the plant under the held controller output.
/// Telemetry and metrics see the true error and sliding variable, and the held `U_eq`.
struct HeldLoop<'a> {
    plant: Plant,
    /// The controller's sliding-surface slope, for the true `s`.
    c: f64,
    reference: &'a Reference,
    disturbance: &'a Profile,
    /// The controller's output at the last sample instant.
    held: ControlOutput,
    evals: u64,
    last: Aux,
}

impl System<4> for HeldLoop<'_> {
    #[inline(always)]
    fn rhs(&mut self, t: f64, x: &X) -> X {
        self.evals += 1;
        let (sin_phi, cos_phi) = x[0].sin_cos();
        let r = self.reference.eval(t);
        let tau_d = self.disturbance.eval(t);
        let e1 = r[0] - x[0];
        let s = r[1] - x[1] + self.c * e1;
        self.last = Aux {
            phi_d: r[0],
            tau_d,
            u: ControlOutput { e1, s, ..self.held },
        };
        self.plant
            .derivative(x, sin_phi, cos_phi, tau_d, self.held.u_eq)
    }
}

impl Loop for HeldLoop<'_> {
    fn aux(&self) -> &Aux {
        &self.last
    }
    fn evals_mut(&mut self) -> &mut u64 {
        &mut self.evals
    }
}

fn divergence(x: &X, u_eq: f64, lim: &DivergenceLimits) -> Option<String> {
    if !(x.iter().all(|v| v.is_finite()) && u_eq.is_finite()) {
        return Some("the state or the control input is no longer finite".into());
    }
    let checks = [
        (x[0], lim.phi_rad, "|phi|", "rad"),
        (x[1], lim.dphi_rad_s, "|dphi|", "rad/s"),
        (x[2], lim.delta_m, "|Delta|", "m"),
        (x[3], lim.ddelta_m_s, "|dDelta|", "m/s"),
    ];
    checks
        .iter()
        .find(|(v, l, ..)| v.abs() > *l)
        .map(|(v, l, name, unit)| format!("{name} = {:.4e} {unit} exceeded {l:e} {unit}", v.abs()))
}

/// Telemetry at the fixed rate: sample `k` is at `k / hz`.
struct Telemetry {
    hz: f64,
    next: u64,
    last: u64,
}

impl Telemetry {
    fn new(hz: f64, duration_s: f64) -> Self {
        Self {
            hz,
            next: 0,
            last: (duration_s * hz * (1.0 + 1e-12)).floor() as u64,
        }
    }

    fn t_next(&self) -> f64 {
        self.next as f64 / self.hz
    }

    /// Emit every sample due in `(t0, t1]` (and at `t0` for the very first), interpolating with
    /// `interp(theta)`.
    fn emit(
        &mut self,
        sys: &mut impl Loop,
        obs: &mut dyn Observer,
        t0: f64,
        h: f64,
        interp: impl FnMut(f64) -> X,
    ) -> u64 {
        self.emit_until(sys, obs, t0, h, t0 + h + 1e-9 * h, interp)
    }

    /// Emit every sample due up to `upto` in the step from `t0` of length `h`: a sampled run
    /// stops short of a sample instant, so that a telemetry sample there shows the new output.
    fn emit_until(
        &mut self,
        sys: &mut impl Loop,
        obs: &mut dyn Observer,
        t0: f64,
        h: f64,
        upto: f64,
        mut interp: impl FnMut(f64) -> X,
    ) -> u64 {
        let mut evals = 0;
        while self.next <= self.last && self.t_next() <= upto {
            let ts = self.t_next();
            let theta = if h > 0.0 {
                ((ts - t0) / h).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let x = interp(theta);
            sys.refresh(ts, &x);
            evals += 1;
            obs.sample(&sys.aux().sample(ts, &x));
            self.next += 1;
        }
        evals
    }
}

/// Run `scenario`, reporting telemetry, progress and asking about cancellation through `obs`.
///
/// Errors only for scenarios that cannot be run as given (a fixed step above the stability bound, a
/// step count over the limit); everything that happens during a run, divergence included, is in the
/// returned [`Outcome`].
pub fn simulate(scenario: &Scenario, obs: &mut dyn Observer) -> Result<Outcome, EngineError> {
    let plant = Plant::new(Geometry::new(scenario.plant));
    // Through `black_box`, so that the loop computes with the law's own `eps`, never with the
    // bytes of `scenario.switching` it was made from (see `SwitchingLaw`).
    let law = std::hint::black_box(scenario.switching.law());
    if let Some(sampling) = &scenario.sampling {
        let mut sys = HeldLoop {
            plant,
            c: scenario.gains.c,
            reference: &scenario.reference,
            disturbance: &scenario.disturbance,
            held: ControlOutput::default(),
            evals: 0,
            last: Aux::default(),
        };
        let plan = match scenario.solver {
            Solver::Rk4 { .. } => {
                let (dt, bound) = scenario.sampled_step(sampling)?;
                Between::Rk4 { dt, bound }
            }
            Solver::Dopri5 {
                rtol,
                atol,
                max_dt_s,
            } => Between::Dopri5 {
                rtol,
                atol,
                max_dt: max_dt_s
                    .unwrap_or(1.0 / scenario.telemetry_hz)
                    .min(sampling.period_s),
                bound: scenario.plant_bound(Method::Dopri5).0,
            },
        };
        scenario.sampled_intervals(sampling)?;
        return Ok(run_sampled(scenario, sampling, &mut sys, law, obs, plan));
    }
    let mut sys = ClosedLoop {
        plant,
        ctrl: scenario.controller(),
        law,
        reference: &scenario.reference,
        disturbance: &scenario.disturbance,
        evals: 0,
        last: Aux::default(),
    };
    match scenario.solver {
        Solver::Rk4 { .. } => {
            let (dt, bound) = scenario.rk4_step()?;
            Ok(run_rk4(scenario, &mut sys, obs, dt, bound))
        }
        Solver::Dopri5 {
            rtol,
            atol,
            max_dt_s,
        } => {
            let bound = scenario.stability_bound(Method::Dopri5);
            let max_dt = max_dt_s.unwrap_or(1.0 / scenario.telemetry_hz);
            Ok(run_dopri5(
                scenario, &mut sys, obs, rtol, atol, max_dt, bound,
            ))
        }
    }
}

/// Shared bookkeeping of both run loops.
struct Run<'s> {
    sc: &'s Scenario,
    method: Method,
    bound: StabilityBound,
    metrics: MetricsAccumulator,
    telemetry: Telemetry,
    steps: u64,
    telemetry_evals: u64,
    min_dt: f64,
    max_dt: f64,
}

impl<'s> Run<'s> {
    fn new(sc: &'s Scenario, method: Method, bound: StabilityBound) -> Self {
        Self {
            sc,
            method,
            bound,
            metrics: MetricsAccumulator::new(sc.metrics),
            telemetry: Telemetry::new(sc.telemetry_hz, sc.duration_s),
            steps: 0,
            telemetry_evals: 0,
            min_dt: f64::INFINITY,
            max_dt: 0.0,
        }
    }

    /// Record an accepted step ending at `(t1, x1)`, with `sys.last` holding `f(t1, x1)`'s extras.
    /// Returns the status if the run must end here.
    #[inline]
    fn accept(
        &mut self,
        aux: &Aux,
        obs: &mut dyn Observer,
        t1: f64,
        x1: &X,
        h: f64,
    ) -> Option<Status> {
        self.steps += 1;
        self.min_dt = self.min_dt.min(h);
        self.max_dt = self.max_dt.max(h);
        if let Some(reason) = divergence(x1, aux.u.u_eq, &self.sc.divergence) {
            return Some(Status::Diverged { at_s: t1, reason });
        }
        self.metrics.push(aux.node(t1, x1));
        if self.steps.is_multiple_of(CHECK_EVERY_STEPS) {
            obs.progress(&Progress {
                t_s: t1,
                fraction: t1 / self.sc.duration_s,
                steps: self.steps,
            });
            if obs.cancelled() {
                return Some(Status::Cancelled { at_s: t1 });
            }
        }
        None
    }

    fn finish(
        self,
        status: Status,
        end_time_s: f64,
        dt_s: f64,
        rejected_steps: u64,
        rhs_evals: u64,
        sampling: Option<SampledReport>,
    ) -> Outcome {
        Outcome {
            status,
            metrics: self.metrics.finish(),
            stats: SolverStats {
                method: self.method,
                dt_s,
                min_dt_s: if self.steps > 0 { self.min_dt } else { 0.0 },
                max_dt_s: self.max_dt,
                stability_bound_s: self.bound.dt_max_s,
                steps: self.steps,
                rejected_steps,
                rhs_evals,
                telemetry_evals: self.telemetry_evals,
            },
            end_time_s,
            sampling,
        }
    }

    /// The first telemetry sample and metrics node at `t = 0`, unless the initial state is
    /// already out of bounds.
    fn begin(&mut self, sys: &mut impl Loop, obs: &mut dyn Observer, x: &X) -> Option<Status> {
        if let Some(reason) = divergence(x, sys.aux().u.u_eq, &self.sc.divergence) {
            return Some(Status::Diverged { at_s: 0.0, reason });
        }
        self.metrics.push(sys.aux().node(0.0, x));
        self.telemetry_evals += self.telemetry.emit(sys, obs, 0.0, 0.0, |_| *x);
        None
    }
}

fn start(sc: &Scenario, sys: &mut impl Loop) -> (X, X) {
    let x = X::from(sc.initial_state);
    let k1 = sys.rhs(0.0, &x);
    (x, k1)
}

fn run_rk4(
    sc: &Scenario,
    sys: &mut ClosedLoop<'_>,
    obs: &mut dyn Observer,
    dt: f64,
    bound: StabilityBound,
) -> Outcome {
    let mut run = Run::new(sc, Method::Rk4, bound);
    let (mut x, mut k1) = start(sc, sys);
    let n = (sc.duration_s / dt).ceil().max(1.0) as u64;
    let mut status = Status::Succeeded;
    let mut t = 0.0;
    if let Some(s) = run.begin(sys, obs, &x) {
        status = s;
    } else {
        for i in 0..n {
            // Times from the step index, not by accumulation: no drift over a million steps.
            let t1 = if i + 1 == n {
                sc.duration_s
            } else {
                (i + 1) as f64 * dt
            };
            let h = t1 - t;
            let x1 = rk4_step(sys, t, &x, &k1, h);
            let k1_next = sys.rhs(t1, &x1);
            if let Some(s) = run.accept(&sys.last, obs, t1, &x1, h) {
                status = s;
                t = t1;
                break;
            }
            let (x0, f0) = (x, k1);
            run.telemetry_evals += run
                .telemetry
                .emit(sys, obs, t, h, |th| hermite(&x0, &f0, &x1, &k1_next, h, th));
            x = x1;
            k1 = k1_next;
            t = t1;
        }
    }
    let evals = sys.evals;
    run.finish(status, t, dt, 0, evals, None)
}

fn run_dopri5(
    sc: &Scenario,
    sys: &mut ClosedLoop<'_>,
    obs: &mut dyn Observer,
    rtol: f64,
    atol: f64,
    max_dt: f64,
    bound: StabilityBound,
) -> Outcome {
    let mut run = Run::new(sc, Method::Dopri5, bound);
    let (mut x, mut k1) = start(sc, sys);
    let mut t = 0.0;
    let mut h = (0.5 * bound.dt_max_s).min(max_dt).min(sc.duration_s);
    let mut rejected = 0u64;
    let mut just_rejected = false;
    let mut status = Status::Succeeded;
    if let Some(s) = run.begin(sys, obs, &x) {
        status = s;
    } else {
        while t < sc.duration_s {
            if run.steps + rejected >= sc.max_steps {
                status = Status::StepLimit { at_s: t };
                break;
            }
            let last = t + h >= sc.duration_s * (1.0 - 1e-15);
            let h_try = if last { sc.duration_s - t } else { h };
            let st = dopri5_step(sys, t, &x, &k1, h_try);
            let err = error_norm(&st.err, &x, &st.x1, rtol, atol);
            if !err.is_finite() || err > 1.0 {
                rejected += 1;
                just_rejected = true;
                h = if err.is_finite() {
                    next_step_size(h_try, err, true)
                } else {
                    0.2 * h_try
                };
                if h < 1e-14 * sc.duration_s {
                    status = Status::Diverged {
                        at_s: t,
                        reason: format!("step size fell to {h:.3e} s: the solution is not smooth"),
                    };
                    break;
                }
                continue;
            }
            let t1 = if last { sc.duration_s } else { t + h_try };
            if let Some(s) = run.accept(&sys.last, obs, t1, &st.x1, h_try) {
                status = s;
                t = t1;
                break;
            }
            let cont = st.cont;
            run.telemetry_evals += run
                .telemetry
                .emit(sys, obs, t, h_try, |th| dopri5_dense(&cont, th));
            x = st.x1;
            k1 = st.k7;
            t = t1;
            h = next_step_size(h_try, err, just_rejected).min(max_dt);
            just_rejected = false;
        }
    }
    let evals = sys.evals;
    run.finish(status, t, h, rejected, evals, None)
}

/// How a sampled run integrates the plant between two samples.
enum Between {
    /// Fixed RK4 steps of `dt`, a whole number of them per period.
    Rk4 { dt: f64, bound: StabilityBound },
    /// Adaptive Dormand-Prince steps, the last one of each period shortened to end on the sample
    /// instant.
    Dopri5 {
        rtol: f64,
        atol: f64,
        max_dt: f64,
        bound: StabilityBound,
    },
}

/// The sampled run: at each `t_k = k T` the controller reads the sensors and its output is held
/// until `t_{k+1}`; the plant is integrated in between with steps that end on `t_{k+1}`.
fn run_sampled(
    sc: &Scenario,
    sampling: &Sampling,
    sys: &mut HeldLoop<'_>,
    law: SwitchingLaw,
    obs: &mut dyn Observer,
    plan: Between,
) -> Outcome {
    let (method, bound) = match &plan {
        Between::Rk4 { bound, .. } => (Method::Rk4, *bound),
        Between::Dopri5 { bound, .. } => (Method::Dopri5, *bound),
    };
    let ctrl = sc.controller();
    let mut sensor = Sensor::new(sampling);
    let mut run = Run::new(sc, method, bound);
    let period = sampling.period_s;
    // `simulate` checked the count.
    let intervals = (sc.duration_s / period * (1.0 - 1e-12)).ceil().max(1.0) as u64;
    let mut x = X::from(sc.initial_state);
    let mut t = 0.0;
    let mut status = Status::Succeeded;
    let mut rejected = 0u64;
    let mut updates = 0u64;
    let mut h_adaptive = match plan {
        Between::Rk4 { dt, .. } => dt,
        Between::Dopri5 { max_dt, bound, .. } => (0.5 * bound.dt_max_s).min(max_dt),
    };
    'run: for k in 0..intervals {
        // The sample instant, from its index: no drift over a million periods.
        let t_k = k as f64 * period;
        let t_end = if k + 1 == intervals {
            sc.duration_s
        } else {
            (k + 1) as f64 * period
        };
        let y = sensor.read(&x);
        let (sin_phi, cos_phi) = y[0].sin_cos();
        sys.held = ctrl.control_with(law, y, sin_phi, cos_phi, &sc.reference.eval(t_k));
        updates += 1;
        // The held output changed: the derivative at the interval's start is a new one.
        let mut f0 = sys.rhs(t, &x);
        if k == 0
            && let Some(s) = run.begin(sys, obs, &x)
        {
            status = s;
            break;
        }
        // A telemetry sample at `t_end` itself belongs to the next interval (the new output),
        // except at the end of the run.
        let upto = |t1: f64, h: f64| {
            if t1 == t_end && k + 1 < intervals {
                t1 - 1e-9 * h
            } else {
                t1 + 1e-9 * h
            }
        };
        match plan {
            Between::Rk4 { dt, .. } => {
                let m = ((t_end - t_k) / dt * (1.0 - 1e-9)).ceil().max(1.0) as u64;
                for j in 0..m {
                    let t1 = if j + 1 == m {
                        t_end
                    } else {
                        t_k + (j + 1) as f64 * dt
                    };
                    let h = t1 - t;
                    let x1 = rk4_step(sys, t, &x, &f0, h);
                    let f1 = sys.rhs(t1, &x1);
                    if let Some(s) = run.accept(&sys.last, obs, t1, &x1, h) {
                        status = s;
                        t = t1;
                        break 'run;
                    }
                    let (x0, g0) = (x, f0);
                    run.telemetry_evals +=
                        run.telemetry.emit_until(sys, obs, t, h, upto(t1, h), |th| {
                            hermite(&x0, &g0, &x1, &f1, h, th)
                        });
                    x = x1;
                    f0 = f1;
                    t = t1;
                }
            }
            Between::Dopri5 {
                rtol, atol, max_dt, ..
            } => {
                while t < t_end {
                    if run.steps + rejected >= sc.max_steps {
                        status = Status::StepLimit { at_s: t };
                        break 'run;
                    }
                    let last = t + h_adaptive >= t_end - 1e-12 * period;
                    let h = if last { t_end - t } else { h_adaptive };
                    let st = dopri5_step(sys, t, &x, &f0, h);
                    let err = error_norm(&st.err, &x, &st.x1, rtol, atol);
                    if !err.is_finite() || err > 1.0 {
                        rejected += 1;
                        h_adaptive = if err.is_finite() {
                            next_step_size(h, err, true)
                        } else {
                            0.2 * h
                        };
                        if h_adaptive < 1e-14 * sc.duration_s {
                            status = Status::Diverged {
                                at_s: t,
                                reason: format!(
                                    "step size fell to {h_adaptive:.3e} s: the solution is not smooth"
                                ),
                            };
                            break 'run;
                        }
                        continue;
                    }
                    let t1 = if last { t_end } else { t + h };
                    if let Some(s) = run.accept(&sys.last, obs, t1, &st.x1, h) {
                        status = s;
                        t = t1;
                        break 'run;
                    }
                    let cont = st.cont;
                    run.telemetry_evals +=
                        run.telemetry
                            .emit_until(sys, obs, t, h, upto(t1, h), |th| dopri5_dense(&cont, th));
                    x = st.x1;
                    f0 = st.k7;
                    t = t1;
                    if !last {
                        h_adaptive = next_step_size(h, err, false).min(max_dt);
                    }
                }
            }
        }
    }
    let evals = sys.evals;
    let linearised = sc.linearised();
    let report = SampledReport {
        period_s: period,
        updates,
        range: linearised.range(),
        stable_at_period: linearised.stable_at(period),
    };
    run.finish(status, t, h_adaptive, rejected, evals, Some(report))
}
