//! A scenario in, an outcome out: the closed loop of plant and controller, driven by an integrator,
//! with telemetry going to an [`Observer`] the caller supplies.
//!
//! The run loop allocates nothing: the state lives on the stack, metrics accumulate in place and
//! telemetry samples are handed to the observer by reference.

use crate::controller::{ControlOutput, Controller, Gains, Switching, SwitchingLaw};
use crate::disturbance::Profile;
use crate::error::EngineError;
use crate::integrator::{
    State, System, dopri5_dense, dopri5_step, error_norm, hermite, next_step_size, rk4_step,
};
use crate::metrics::{Metrics, MetricsAccumulator, MetricsConfig, Node};
use crate::params::{Geometry, PlantParams};
use crate::reference::Reference;
use crate::stability::{Method, StabilityBound, stability_bound};

/// The closed-loop state `x = (phi, dphi, Delta, dDelta)` (rad, rad/s, m, m/s).
pub type X = State<4>;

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
    pub fn rk4_step(&self) -> Result<(f64, StabilityBound), EngineError> {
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
}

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
}

/// What the right-hand side computed at its last evaluation besides the derivative.
#[derive(Debug, Clone, Copy, Default)]
struct Aux {
    phi_d: f64,
    tau_d: f64,
    u: ControlOutput,
}

/// The closed loop: the true reduced plant (eqs 7 and 25) under the controller.
struct ClosedLoop<'a> {
    plant: Geometry,
    /// `1 / J` and `1 / m_s` of the plant.
    inv_j: f64,
    inv_ms: f64,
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
        let (phi, dphi, delta, ddelta) = (x[0], x[1], x[2], x[3]);
        let (sin_phi, cos_phi) = phi.sin_cos();
        let r = self.reference.eval(t);
        let tau_d = self.disturbance.eval(t);
        let u = self
            .ctrl
            .control_with(self.law, [phi, dphi, delta, ddelta], sin_phi, cos_phi, &r);
        let p = &self.plant;
        let arm = p.arm_sc(sin_phi, cos_phi);
        let gravity = p.mgd3 * sin_phi;
        // eq. 7 with tau_SEA = -k Delta arm(phi) (eq. 26).
        let ddphi = (-gravity - p.params.b * dphi + tau_d - p.params.k * delta * arm) * self.inv_j;
        // eq. 25 with F_R = m g d3 sin(phi) / arm(phi) (eq. 5).
        let dddelta = -p.omega2 * delta + u.u_eq - gravity / arm * self.inv_ms;
        self.last = Aux {
            phi_d: r[0],
            tau_d,
            u,
        };
        X::new(dphi, ddphi, ddelta, dddelta)
    }
}

impl ClosedLoop<'_> {
    fn sample(&self, t: f64, x: &X) -> Sample {
        Sample {
            t,
            phi_d: self.last.phi_d,
            phi: x[0],
            e: self.last.u.e1,
            dphi: x[1],
            delta: x[2],
            ddelta: x[3],
            u_eq: self.last.u.u_eq,
            s: self.last.u.s,
            tau_d: self.last.tau_d,
        }
    }

    fn node(&self, t: f64, x: &X) -> Node {
        Node {
            t,
            e: self.last.u.e1,
            phi_d: self.last.phi_d,
            delta: x[2],
            u_eq: self.last.u.u_eq,
        }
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
        sys: &mut ClosedLoop<'_>,
        obs: &mut dyn Observer,
        t0: f64,
        h: f64,
        mut interp: impl FnMut(f64) -> X,
    ) -> u64 {
        let mut evals = 0;
        let t1 = t0 + h;
        let slack = 1e-9 * h;
        while self.next <= self.last && self.t_next() <= t1 + slack {
            let ts = self.t_next();
            let theta = if h > 0.0 {
                ((ts - t0) / h).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let x = interp(theta);
            let saved = sys.evals;
            sys.rhs(ts, &x);
            sys.evals = saved;
            evals += 1;
            obs.sample(&sys.sample(ts, &x));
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
    let plant = Geometry::new(scenario.plant);
    let mut sys = ClosedLoop {
        plant,
        inv_j: 1.0 / plant.j,
        inv_ms: 1.0 / plant.params.m_s,
        ctrl: scenario.controller(),
        // Through `black_box`, so that the loop computes with the law's own `eps`, never with
        // the bytes of `scenario.switching` it was made from (see `SwitchingLaw`).
        law: std::hint::black_box(scenario.switching.law()),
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
        sys: &ClosedLoop<'_>,
        obs: &mut dyn Observer,
        t1: f64,
        x1: &X,
        h: f64,
    ) -> Option<Status> {
        self.steps += 1;
        self.min_dt = self.min_dt.min(h);
        self.max_dt = self.max_dt.max(h);
        if let Some(reason) = divergence(x1, sys.last.u.u_eq, &self.sc.divergence) {
            return Some(Status::Diverged { at_s: t1, reason });
        }
        self.metrics.push(sys.node(t1, x1));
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
        }
    }
}

fn start(sc: &Scenario, sys: &mut ClosedLoop<'_>) -> (X, X) {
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
    if let Some(reason) = divergence(&x, sys.last.u.u_eq, &sc.divergence) {
        status = Status::Diverged { at_s: 0.0, reason };
    } else {
        run.metrics.push(sys.node(0.0, &x));
        run.telemetry_evals += run.telemetry.emit(sys, obs, 0.0, 0.0, |_| x);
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
            if let Some(s) = run.accept(sys, obs, t1, &x1, h) {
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
    run.finish(status, t, dt, 0, evals)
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
    if let Some(reason) = divergence(&x, sys.last.u.u_eq, &sc.divergence) {
        status = Status::Diverged { at_s: 0.0, reason };
    } else {
        run.metrics.push(sys.node(0.0, &x));
        run.telemetry_evals += run.telemetry.emit(sys, obs, 0.0, 0.0, |_| x);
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
            if let Some(s) = run.accept(sys, obs, t1, &st.x1, h_try) {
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
    run.finish(status, t, h, rejected, evals)
}
