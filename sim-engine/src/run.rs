//! The run loops: a closed loop (the plant under a controller, continuous or sampled) driven by an
//! integrator, with telemetry and metrics at every accepted step.
//!
//! The loops allocate nothing: the state lives on the stack, metrics accumulate in place and
//! telemetry samples are handed to the observer by reference. They are generic over the state's
//! dimension: the paper's closed loop is the plant's four states, a continuous PID adds its
//! error integral as a fifth.

use crate::controller::{ControlOutput, Controller, SwitchingLaw};
use crate::disturbance::Profile;
use crate::dual::Dual;
use crate::integrator::{
    State, System, dopri5_dense, dopri5_step, error_norm, hermite, next_step_size, rk4_step,
};
use crate::memo::Memo;
use crate::metrics::{MetricsAccumulator, MotorSample, Node};
use crate::pid::Pid;
use crate::plant::{Drive, Electromechanical, Plant, X, Xe};
use crate::reference::Reference;
use crate::rosenbrock::{
    FastModes, Linearised, Ringing, UNRESOLVED, UNRESOLVED_FLOOR_RAD_S, rodas_dense, rodas5p_step,
};
use crate::sampling::{Sampling, Sensor};
use crate::sim::{
    CHECK_EVERY_FRACTION, CHECK_EVERY_STEPS, DivergenceLimits, Observer, Outcome, Progress, Sample,
    SampledReport, Scenario, SolverKind, SolverStats, Status,
};
use crate::stability::StabilityBound;
use nalgebra::Matrix4;

/// What the right-hand side computed at its last evaluation besides the derivative.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Aux {
    phi_d: f64,
    tau_d: f64,
    u: ControlOutput,
    motor: Option<MotorSample>,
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
            motor: self.motor,
        }
    }

    fn node(&self, t: f64, x: &X) -> Node {
        Node {
            t,
            e: self.u.e1,
            phi_d: self.phi_d,
            delta: x[2],
            u_eq: self.u.u_eq,
            motor: self.motor,
        }
    }
}

/// A right-hand side the run loops drive: a closed loop whose state has `N` components, which
/// [`Loop::view`] shows as the reduced plant's `(phi, dphi, Delta, dDelta)`.
pub(crate) trait Loop<const N: usize>: System<N> {
    /// What the last evaluation computed besides the derivative.
    fn aux(&self) -> &Aux;
    /// The count of right-hand-side evaluations by the integrator.
    fn evals_mut(&mut self) -> &mut u64;
    /// Evaluate at `(t, x)` for telemetry: `aux` is updated, the count is not.
    fn refresh(&mut self, t: f64, x: &State<N>) {
        let saved = *self.evals_mut();
        self.rhs(t, x);
        *self.evals_mut() = saved;
    }
    /// The initial state of a scenario.
    fn initial(&self, sc: &Scenario) -> State<N>;
    /// `(phi, dphi, Delta, dDelta)` of a state: what telemetry, metrics, divergence checks and
    /// the sensors see.
    fn view(&self, x: &State<N>) -> X {
        X::new(x[0], x[1], x[2], x[3])
    }
}

/// A sampled loop: the plant under an output held between samples.
pub(crate) trait Held<const N: usize>: Loop<N> {
    /// Hold the controller's output `out`, computed from the reading `y`.
    fn hold(&mut self, out: ControlOutput, y: [f64; 4]);
}

/// A closed loop driven by its scenario's reference and disturbance: the dynamics `D` evaluated at
/// `(t, x)` with the reference's values and the disturbance torque at `t`, counting the
/// evaluations and keeping what the last one computed besides the derivative.
pub(crate) struct Driven<'a, D> {
    pub(crate) dynamics: D,
    pub(crate) reference: &'a Reference,
    pub(crate) disturbance: &'a Profile,
    pub(crate) evals: u64,
    pub(crate) last: Aux,
}

impl<'a, D> Driven<'a, D> {
    /// `dynamics` driven by the scenario's reference and disturbance, not yet evaluated.
    pub(crate) fn new(dynamics: D, sc: &'a Scenario) -> Self {
        Self {
            dynamics,
            reference: &sc.reference,
            disturbance: &sc.disturbance,
            evals: 0,
            last: Aux::default(),
        }
    }
}

/// A closed loop's dynamics, given the reference and the disturbance at the instant.
pub(crate) trait Dynamics<const N: usize> {
    /// The derivative at `x` under the reference's values `r` (`phi_d` and its first four
    /// derivatives) and the disturbance torque `tau_d` (N m), with the controller's output and
    /// the motor's sample that telemetry shows.
    fn rate(
        &self,
        x: &State<N>,
        r: &[f64; 5],
        tau_d: f64,
    ) -> (State<N>, ControlOutput, Option<MotorSample>);
    /// The initial state of a scenario: its `(phi, dphi, Delta, dDelta)`, then 0 for each state
    /// beyond them (a PID's error integral).
    fn initial(&self, sc: &Scenario) -> State<N> {
        State::<N>::from_fn(|i, _| sc.initial_state.get(i).copied().unwrap_or(0.0))
    }
    /// `(phi, dphi, Delta, dDelta)` of a state (see [`Loop::view`]).
    fn view(&self, x: &State<N>) -> X {
        X::new(x[0], x[1], x[2], x[3])
    }
}

impl<const N: usize, D: Dynamics<N>> System<N> for Driven<'_, D> {
    #[inline(always)]
    fn rhs(&mut self, t: f64, x: &State<N>) -> State<N> {
        self.evals += 1;
        let r = self.reference.eval(t);
        let tau_d = self.disturbance.eval(t);
        let (f, u, motor) = self.dynamics.rate(x, &r, tau_d);
        self.last = Aux {
            phi_d: r[0],
            tau_d,
            u,
            motor,
        };
        f
    }
}

impl<const N: usize, D: Dynamics<N>> Loop<N> for Driven<'_, D> {
    fn aux(&self) -> &Aux {
        &self.last
    }
    fn evals_mut(&mut self) -> &mut u64 {
        &mut self.evals
    }
    fn initial(&self, sc: &Scenario) -> State<N> {
        self.dynamics.initial(sc)
    }
    fn view(&self, x: &State<N>) -> X {
        self.dynamics.view(x)
    }
}

/// The continuous closed loop of the paper: the true reduced plant (eqs 7 and 25) under the
/// sliding-mode controller, evaluated at every stage.
pub(crate) type ClosedLoop<'a> = Driven<'a, Smc>;

/// The sliding-mode law on the reduced plant, continuous.
pub(crate) struct Smc {
    pub(crate) plant: Plant,
    pub(crate) ctrl: Controller,
    /// `ctrl.switching.law()`, made once per run.
    pub(crate) law: SwitchingLaw,
}

impl Dynamics<4> for Smc {
    #[inline(always)]
    fn rate(&self, x: &X, r: &[f64; 5], tau_d: f64) -> (X, ControlOutput, Option<MotorSample>) {
        reduced_rate(&self.plant, x, tau_d, |sin_phi, cos_phi| {
            self.ctrl
                .control_with(self.law, [x[0], x[1], x[2], x[3]], sin_phi, cos_phi, r)
        })
    }
}

/// The reduced plant's rate at `x` (eqs 7 and 25) under the controller's output
/// `output(sin phi, cos phi)`, whose `U_eq` drives it: `phi`'s sine and cosine are taken once for
/// both.
#[inline(always)]
fn reduced_rate(
    plant: &Plant,
    x: &X,
    tau_d: f64,
    output: impl FnOnce(f64, f64) -> ControlOutput,
) -> (X, ControlOutput, Option<MotorSample>) {
    let (sin_phi, cos_phi) = x[0].sin_cos();
    let u = output(sin_phi, cos_phi);
    (
        plant.derivative(x, sin_phi, cos_phi, tau_d, u.u_eq),
        u,
        None,
    )
}

impl Linearised<4> for ClosedLoop<'_> {
    /// One evaluation of the same controller and plant over [`Dual`]s: the state's four
    /// components and time are the five directions (the reference's values carry their next
    /// derivative, the disturbance its rate). It leaves `aux` at `(t, x)`, as `rhs` does.
    fn linearise(&mut self, t: f64, x: &X) -> (X, Matrix4<f64>, X) {
        type D = Dual<5>;
        let r = self.reference.eval(t);
        let next = [r[1], r[2], r[3], r[4], self.reference.fifth_derivative(t)];
        let with_rate = |v: f64, rate: f64| {
            let mut g = [0.0; 5];
            g[4] = rate;
            D { v, g }
        };
        let rd: [D; 5] = std::array::from_fn(|i| with_rate(r[i], next[i]));
        let tau_d = self.disturbance.eval(t);
        let tau = with_rate(tau_d, self.disturbance.rate(t));
        let xd: [D; 4] = std::array::from_fn(|i| D::var(x[i], i));
        let (sin_phi, cos_phi) = crate::dual::Real::sin_cos(xd[0]);
        let Smc { plant, ctrl, law } = &self.dynamics;
        let u = ctrl.control_with(*law, xd, sin_phi, cos_phi, &rd);
        let f = plant.rate(xd, sin_phi, cos_phi, tau, u.u_eq);
        self.last = Aux {
            phi_d: r[0],
            tau_d,
            u: ControlOutput {
                u_eq: u.u_eq.v,
                s: u.s.v,
                e1: u.e1.v,
                u_x: u.u_x.v,
                du_x: u.du_x.v,
                u_1: u.u_1.v,
                du_1: u.du_1.v,
                g: u.g.v,
            },
            motor: None,
        };
        (
            X::from_fn(|i, _| f[i].v),
            Matrix4::from_fn(|i, j| f[i].g[j]),
            X::from_fn(|i, _| f[i].g[4]),
        )
    }
}

/// The continuous cascaded PID: the plant's four states and the error integral `I` (rad s).
pub(crate) struct PidLaw {
    pub(crate) plant: Plant,
    pub(crate) pid: Pid,
}

impl Dynamics<5> for PidLaw {
    #[inline(always)]
    fn rate(
        &self,
        x: &State<5>,
        r: &[f64; 5],
        tau_d: f64,
    ) -> (State<5>, ControlOutput, Option<MotorSample>) {
        let (f, u, motor) = reduced_rate(&self.plant, &self.view(x), tau_d, |_, _| {
            self.pid.output([x[0], x[1], x[2], x[3]], r, x[4])
        });
        let f = State::<5>::new(f[0], f[1], f[2], f[3], self.pid.integral_rate(x[4], u.e1));
        (f, u, motor)
    }
}

/// What telemetry shows of a held controller output at state `x`: the true error and `s` (the
/// sliding variable `e2 + c e1` for the sliding-mode law, the rate error `e2` for the PID, whose
/// `c` is 0) with the held `U_eq`.
fn held_telemetry(held: ControlOutput, c: f64, phi: f64, dphi: f64, r: &[f64; 5]) -> ControlOutput {
    let e1 = r[0] - phi;
    let s = r[1] - dphi + c * e1;
    ControlOutput { s, e1, ..held }
}

/// The sampled closed loop between two samples: the plant under the held controller output.
pub(crate) struct HeldOutput {
    pub(crate) plant: Plant,
    /// The weight of `e1` in the `s` telemetry shows: the sliding-mode law's `c`, or 0.
    pub(crate) c: f64,
    /// The controller's output at the last sample instant.
    pub(crate) held: ControlOutput,
}

impl Dynamics<4> for HeldOutput {
    #[inline(always)]
    fn rate(&self, x: &X, r: &[f64; 5], tau_d: f64) -> (X, ControlOutput, Option<MotorSample>) {
        // The telemetry's `U_eq` is the held one, which drives the plant.
        reduced_rate(&self.plant, x, tau_d, |_, _| {
            held_telemetry(self.held, self.c, x[0], x[1], r)
        })
    }
}

impl Held<4> for Driven<'_, HeldOutput> {
    fn hold(&mut self, out: ControlOutput, _y: [f64; 4]) {
        self.dynamics.held = out;
    }
}

/// The continuous sliding-mode law on the electromechanical plant: at every stage the
/// controller reads `(phi, dphi, Delta, dDelta)` and its `U_eq` becomes a voltage.
pub(crate) struct SmcEm {
    pub(crate) plant: Electromechanical,
    pub(crate) drive: Drive,
    pub(crate) ctrl: Controller,
    pub(crate) law: SwitchingLaw,
}

impl Dynamics<5> for SmcEm {
    #[inline(always)]
    fn rate(&self, x: &Xe, r: &[f64; 5], tau_d: f64) -> (Xe, ControlOutput, Option<MotorSample>) {
        let j = self.plant.joint(x);
        let y = [j[0], j[1], j[2], j[3]];
        let (sin_phi, cos_phi) = j[0].sin_cos();
        let u = self.ctrl.control_with(self.law, y, sin_phi, cos_phi, r);
        em_rate(&self.plant, x, tau_d, u, self.drive.voltage(y, u.u_eq))
    }
    fn initial(&self, sc: &Scenario) -> Xe {
        self.plant.initial(&X::from(sc.initial_state))
    }
    fn view(&self, x: &Xe) -> X {
        self.plant.joint(x)
    }
}

/// The electromechanical plant's rate at `x` with `v_in` at the motor's terminals, with the
/// controller's output `u` and the motor's sample that telemetry shows.
#[inline(always)]
fn em_rate(
    plant: &Electromechanical,
    x: &Xe,
    tau_d: f64,
    u: ControlOutput,
    v_in: f64,
) -> (Xe, ControlOutput, Option<MotorSample>) {
    let motor = MotorSample {
        v_in,
        current_a: x[4],
    };
    (plant.derivative(x, tau_d, v_in), u, Some(motor))
}

/// The sampled controller on the electromechanical plant: the voltage computed at each sample
/// from the reading is held (the drive's PWM holds it) until the next.
pub(crate) struct HeldEm {
    pub(crate) plant: Electromechanical,
    pub(crate) drive: Drive,
    /// As in [`HeldOutput`].
    pub(crate) c: f64,
    pub(crate) held: ControlOutput,
    pub(crate) v_held: f64,
}

impl Dynamics<5> for HeldEm {
    #[inline(always)]
    fn rate(&self, x: &Xe, r: &[f64; 5], tau_d: f64) -> (Xe, ControlOutput, Option<MotorSample>) {
        let u = held_telemetry(self.held, self.c, x[0], x[1], r);
        em_rate(&self.plant, x, tau_d, u, self.v_held)
    }
    fn initial(&self, sc: &Scenario) -> Xe {
        self.plant.initial(&X::from(sc.initial_state))
    }
    fn view(&self, x: &Xe) -> X {
        self.plant.joint(x)
    }
}

impl Held<5> for Driven<'_, HeldEm> {
    fn hold(&mut self, out: ControlOutput, y: [f64; 4]) {
        self.dynamics.held = out;
        self.dynamics.v_held = self.dynamics.drive.voltage(y, out.u_eq);
    }
}

/// The controller of a sampled run, as it runs on a board: its output from a reading, and its
/// own state updated once per period.
pub(crate) enum Digital {
    /// The sliding-mode law (it has no state of its own).
    Smc { ctrl: Controller, law: SwitchingLaw },
    /// The cascaded PID with its error integral, advanced by `T e1` each period (forward Euler,
    /// with the same conditional anti-windup as the continuous one).
    Pid { pid: Pid, integral: f64 },
}

impl Digital {
    fn update(&mut self, y: [f64; 4], r: &[f64; 5], period_s: f64) -> ControlOutput {
        match self {
            Digital::Smc { ctrl, law } => {
                let (sin_phi, cos_phi) = y[0].sin_cos();
                ctrl.control_with(*law, y, sin_phi, cos_phi, r)
            }
            Digital::Pid { pid, integral } => {
                let out = pid.output(y, r, *integral);
                *integral += period_s * pid.integral_rate(*integral, out.e1);
                out
            }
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
    fn emit<const N: usize>(
        &mut self,
        sys: &mut impl Loop<N>,
        obs: &mut dyn Observer,
        t0: f64,
        h: f64,
        interp: impl FnMut(f64) -> State<N>,
    ) -> u64 {
        self.emit_until(sys, obs, t0, h, t0 + h + 1e-9 * h, None, interp)
    }

    /// Emit every sample due up to `upto` in the step from `t0` of length `h`: a sampled run
    /// stops short of a sample instant, so that a telemetry sample there shows the new output.
    #[allow(clippy::too_many_arguments)]
    fn emit_until<const N: usize>(
        &mut self,
        sys: &mut impl Loop<N>,
        obs: &mut dyn Observer,
        t0: f64,
        h: f64,
        upto: f64,
        mut metrics: Option<&mut MetricsAccumulator>,
        mut interp: impl FnMut(f64) -> State<N>,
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
            let view = sys.view(&x);
            if let Some(m) = metrics.as_deref_mut() {
                m.push(sys.aux().node(ts, &view));
            }
            obs.sample(&sys.aux().sample(ts, &view));
            self.next += 1;
        }
        evals
    }
}

/// Shared bookkeeping of the run loops.
struct Run<'s> {
    sc: &'s Scenario,
    method: SolverKind,
    bound: StabilityBound,
    metrics: MetricsAccumulator,
    telemetry: Telemetry,
    steps: u64,
    telemetry_evals: u64,
    jacobians: u64,
    followed_from: Option<f64>,
    min_dt: f64,
    max_dt: f64,
    /// The next simulated time at which to report progress whatever the step count.
    next_check_s: f64,
}

impl<'s> Run<'s> {
    fn new(sc: &'s Scenario, method: SolverKind, bound: StabilityBound) -> Self {
        Self {
            sc,
            method,
            bound,
            metrics: MetricsAccumulator::new(sc.metrics),
            telemetry: Telemetry::new(sc.telemetry_hz, sc.duration_s),
            steps: 0,
            telemetry_evals: 0,
            jacobians: 0,
            followed_from: None,
            min_dt: f64::INFINITY,
            max_dt: 0.0,
            next_check_s: CHECK_EVERY_FRACTION * sc.duration_s,
        }
    }

    /// Record an accepted step of `sys` ending at `(t1, x1)`, with its `aux` holding
    /// `f(t1, x1)`'s extras. Returns the status if the run must end here.
    #[inline]
    fn accept<const N: usize>(
        &mut self,
        sys: &impl Loop<N>,
        obs: &mut dyn Observer,
        t1: f64,
        x1: &State<N>,
        h: f64,
    ) -> Option<Status> {
        let (aux, view) = (sys.aux(), sys.view(x1));
        let status = self.check(aux, obs, t1, view, h);
        if status.is_none() {
            self.metrics.push(aux.node(t1, &view));
        }
        status
    }

    /// [`Run::accept`] without the metrics node, on the state's view `x1`: for a loop that adds
    /// nodes between steps too.
    #[inline]
    fn check(
        &mut self,
        aux: &Aux,
        obs: &mut dyn Observer,
        t1: f64,
        x1: X,
        h: f64,
    ) -> Option<Status> {
        self.steps += 1;
        self.min_dt = self.min_dt.min(h);
        self.max_dt = self.max_dt.max(h);
        if let Some(reason) = divergence(&x1, aux.u.u_eq, &self.sc.divergence) {
            return Some(Status::Diverged { at_s: t1, reason });
        }
        if self.steps.is_multiple_of(CHECK_EVERY_STEPS) || t1 >= self.next_check_s {
            if t1 >= self.next_check_s {
                let part = CHECK_EVERY_FRACTION * self.sc.duration_s;
                self.next_check_s = ((t1 / part).floor() + 1.0) * part;
            }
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
                jacobians: self.jacobians,
                fast_modes_followed_from_s: self.followed_from,
            },
            end_time_s,
            sampling,
        }
    }

    /// The first telemetry sample and metrics node at `t = 0`, unless the initial state is
    /// already out of bounds.
    fn begin<const N: usize>(
        &mut self,
        sys: &mut impl Loop<N>,
        obs: &mut dyn Observer,
        x: &State<N>,
    ) -> Option<Status> {
        let j = sys.view(x);
        if let Some(reason) = divergence(&j, sys.aux().u.u_eq, &self.sc.divergence) {
            return Some(Status::Diverged { at_s: 0.0, reason });
        }
        self.metrics.push(sys.aux().node(0.0, &j));
        self.telemetry_evals += self.telemetry.emit(sys, obs, 0.0, 0.0, |_| *x);
        None
    }
}

fn start<const N: usize, L: Loop<N>>(sc: &Scenario, sys: &mut L) -> (State<N>, State<N>) {
    let x = sys.initial(sc);
    let k1 = sys.rhs(0.0, &x);
    (x, k1)
}

/// Fixed-step RK4 over the whole run.
pub(crate) fn run_rk4<const N: usize, L: Loop<N>>(
    sc: &Scenario,
    sys: &mut L,
    obs: &mut dyn Observer,
    dt: f64,
    bound: StabilityBound,
) -> Outcome {
    let mut run = Run::new(sc, SolverKind::Rk4, bound);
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
    let evals = *sys.evals_mut();
    run.finish(status, t, dt, 0, evals, None)
}

/// What an adaptive run takes besides its loop: its tolerances, its largest step (s) and the
/// explicit-step stability bound it reports (Dormand-Prince also starts from it).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Adaptive {
    /// Relative tolerance.
    pub(crate) rtol: f64,
    /// Absolute tolerance.
    pub(crate) atol: f64,
    /// Largest step (s).
    pub(crate) max_dt: f64,
    /// The stability bound.
    pub(crate) bound: StabilityBound,
}

/// Adaptive Dormand-Prince 5(4) over the whole run.
pub(crate) fn run_dopri5<const N: usize, L: Loop<N>>(
    sc: &Scenario,
    sys: &mut L,
    obs: &mut dyn Observer,
    settings: Adaptive,
) -> Outcome {
    let mut run = Run::new(sc, SolverKind::Dopri5, settings.bound);
    let (mut x, mut k1) = start(sc, sys);
    let begun = run.begin(sys, obs, &x);
    let h = (0.5 * settings.bound.dt_max_s)
        .min(settings.max_dt)
        .min(sc.duration_s);
    let end = adaptive(&mut run, begun, h, settings.max_dt, |run, t, h| {
        let last = t + *h >= sc.duration_s * (1.0 - 1e-15);
        let h_try = if last { sc.duration_s - t } else { *h };
        let st = dopri5_step(sys, t, &x, &k1, h_try);
        let err = error_norm(&st.err, &x, &st.x1, settings.rtol, settings.atol);
        if !err.is_finite() || err > 1.0 {
            return Attempt::Rejected { h_try, err };
        }
        let t1 = if last { sc.duration_s } else { t + h_try };
        if let Some(status) = run.accept(sys, obs, t1, &st.x1, h_try) {
            return Attempt::Ended { at_s: t1, status };
        }
        let cont = st.cont;
        run.telemetry_evals += run
            .telemetry
            .emit(sys, obs, t, h_try, |th| dopri5_dense(&cont, th));
        x = st.x1;
        k1 = st.k7;
        Attempt::Accepted { h_try, err, t1 }
    });
    let evals = *sys.evals_mut();
    run.finish(end.status, end.t, end.h, end.rejected, evals, None)
}

/// One attempted step of an adaptive run, as the method reports it to [`adaptive`].
enum Attempt {
    /// The step of `h_try` was rejected with error norm `err` (not finite when it could not be
    /// taken).
    Rejected { h_try: f64, err: f64 },
    /// The step of `h_try` was accepted with error norm `err`, ending at `t1`.
    Accepted { h_try: f64, err: f64, t1: f64 },
    /// The run ends at `at_s` with `status`.
    Ended { at_s: f64, status: Status },
}

/// Where an adaptive run ended: its status and time, its next step and its rejected steps.
struct AdaptiveEnd {
    status: Status,
    t: f64,
    h: f64,
    rejected: u64,
}

/// The step control of the adaptive methods. From `t = 0` with the step `h`, `attempt(run, t, h)`
/// tries a step from `t` (it may shorten `h` itself, as Rodas5P does where it follows the fast
/// modes); a rejected step is retried shorter ([`after_rejection`]), an accepted one sets the next
/// step by its error norm ([`next_step_size`], at most `max_dt`, not growing right after a
/// rejection). The run ends at its duration, where `attempt` ends it, at the scenario's
/// `max_steps` steps tried, or where the step falls too short; it takes no step when `begun` (the
/// status of [`Run::begin`]) ends it at the start.
fn adaptive(
    run: &mut Run<'_>,
    begun: Option<Status>,
    mut h: f64,
    max_dt: f64,
    mut attempt: impl FnMut(&mut Run<'_>, f64, &mut f64) -> Attempt,
) -> AdaptiveEnd {
    let sc = run.sc;
    let mut t = 0.0;
    let mut rejected = 0u64;
    let mut just_rejected = false;
    let mut status = Status::Succeeded;
    if let Some(s) = begun {
        status = s;
    } else {
        while t < sc.duration_s {
            if run.steps + rejected >= sc.max_steps {
                status = Status::StepLimit { at_s: t };
                break;
            }
            match attempt(run, t, &mut h) {
                Attempt::Rejected { h_try, err } => {
                    rejected += 1;
                    just_rejected = true;
                    match after_rejection(h_try, err, t, sc.duration_s) {
                        Ok(shorter) => h = shorter,
                        Err(s) => {
                            status = s;
                            break;
                        }
                    }
                }
                Attempt::Accepted { h_try, err, t1 } => {
                    t = t1;
                    h = next_step_size(h_try, err, just_rejected).min(max_dt);
                    just_rejected = false;
                }
                Attempt::Ended { at_s, status: s } => {
                    t = at_s;
                    status = s;
                    break;
                }
            }
        }
    }
    AdaptiveEnd {
        status,
        t,
        h,
        rejected,
    }
}

/// Adaptive Rodas5P over the whole run (see [`crate::rosenbrock`]). Steps end on every
/// breakpoint of the reference and the disturbance (a step's edge, a pulse's ends), whose last
/// stages see the torque on the breakpoint's left; the next step starts from its right. The
/// Jacobian is evaluated at each accepted step's end, which is the next step's start, and serves
/// a rejected retry too; the fast modes' ringing is carried over each accepted step through
/// Jacobians inside it (see [`Carrier`]). `bound` is the RK4 stability bound, reported for
/// comparison.
pub(crate) fn run_rodas5p(
    sc: &Scenario,
    sys: &mut ClosedLoop<'_>,
    obs: &mut dyn Observer,
    settings: Adaptive,
) -> Outcome {
    let mut run = Run::new(sc, SolverKind::Rodas5p, settings.bound);
    // The next breakpoint (or the end), found as the run reaches it: no list to build.
    let next_break = |t: f64| {
        [
            sc.reference.next_breakpoint(t),
            sc.disturbance.next_breakpoint(t),
        ]
        .into_iter()
        .flatten()
        .fold(sc.duration_s, f64::min)
    };
    let mut x = sys.initial(sc);
    let (mut f0, mut jac, mut f_t) = sys.linearise(0.0, &x);
    run.jacobians += 1;
    // The sliding variable at the step's start: a `sat` law's Jacobian jumps where `|s|` crosses
    // `eps`, and the ringing is carried across each such kink (see `Carrier`).
    let s_start = sys.aux().u.s;
    let kink = match sc.switching {
        crate::controller::Switching::Sat { eps } => Some(eps),
        _ => None,
    };
    let fast_rad_s = (UNRESOLVED * sc.telemetry_hz).max(UNRESOLVED_FLOOR_RAD_S);
    let mut fast = FastModes::of(&jac, fast_rad_s, true);
    // The fast modes' free ringing, which the steps damp, carried by its amplitude; `None` when
    // their eigenvectors are not known, and then a frozen real part above `GROWING_RAD_S` makes
    // the run follow the fast modes from there to its end (see `Ringing`).
    let mut ringing = Ringing::excited(&fast, &f0, &f_t);
    let mut start = Point::new(0.0, s_start, fast, &f0, &f_t);
    let mut resolving = false;
    let begun = run.begin(sys, obs, &x);
    // A first step well inside the slow dynamics; the controller takes it from there.
    let h = (1e-5_f64).min(settings.max_dt).min(sc.duration_s);
    let end = adaptive(&mut run, begun, h, settings.max_dt, |run, t, h| {
        let t_break = next_break(t);
        if ringing.is_none() && fast.growing && !resolving {
            resolving = true;
            run.followed_from = Some(t);
        }
        if resolving && fast.fastest_rad_s > 0.0 {
            *h = h.min(1.0 / fast.fastest_rad_s);
        }
        let to_break = t + *h >= t_break - 1e-12 * *h;
        let h_try = if to_break { t_break - t } else { *h };
        // The last stages of a step that ends on a breakpoint see its left side.
        let t_last = if to_break {
            t_break.next_down()
        } else {
            t + h_try
        };
        let step = rodas5p_step(sys, t, &x, &f0, &jac, &f_t, h_try, t_last);
        let err = step.as_ref().map_or(f64::INFINITY, |st| {
            let e = if resolving {
                st.err
            } else {
                fast.controlled(&st.err)
            };
            error_norm(&e, &x, &st.x1, settings.rtol, settings.atol)
        });
        let Some(st) = step.filter(|_| err <= 1.0) else {
            return Attempt::Rejected { h_try, err };
        };
        let t1 = if to_break { t_break } else { t + h_try };
        (f0, jac, f_t) = sys.linearise(t1, &st.x1);
        run.jacobians += 1;
        let next = FastModes::of(&jac, fast_rad_s, !resolving);
        let end = Point::new(1.0, sys.aux().u.s, next, &f0, &f_t);
        // The ringing is carried over the step, through as many points inside it as the
        // modes' changing rates need (see `Carrier`), and the limits are checked with it.
        let mut ring_status = None;
        let carried = match ringing {
            Some(r) => {
                let end_aux = sys.last;
                let dense_at = |th: f64| rodas_dense(&x, &st.x1, &st.dense, th);
                let mut carrier = Carrier {
                    sys: &mut *sys,
                    t,
                    h: h_try,
                    fast_rad_s,
                    kink,
                    lim: &sc.divergence,
                    phase_rad: if next_break(t1) < sc.duration_s {
                        RINGING_PHASE_RAD
                    } else {
                        f64::INFINITY
                    },
                    dense_at: &dense_at,
                    jacobians: 0,
                };
                let out = carrier.step(r, &start, &end);
                run.jacobians += carrier.jacobians;
                // The carrier's evaluations inside the step moved the loop's last one: back
                // to the step's end, which the metrics and checks below read.
                sys.last = end_aux;
                match out {
                    Ok(r) => r,
                    Err(s) => {
                        ring_status = Some(s);
                        None
                    }
                }
            }
            None => None,
        };
        start = Point { theta: 0.0, ..end };
        let view = sys.view(&st.x1);
        let slow_status = run.check(sys.aux(), obs, t1, view, h_try);
        if let Some(status) = ring_status.or(slow_status) {
            let at_s = match status {
                Status::Diverged { at_s, .. } => at_s,
                _ => t1,
            };
            return Attempt::Ended { at_s, status };
        }
        ringing = carried;
        fast = next;
        // Steps are long: the metrics also take the telemetry's samples inside them, from the
        // dense output, then the step's end.
        let end = sys.aux().node(t1, &view);
        let (x0, x1, dense) = (x, st.x1, st.dense);
        run.telemetry_evals += run.telemetry.emit_until(
            sys,
            obs,
            t,
            h_try,
            t1 + 1e-9 * h_try,
            Some(&mut run.metrics),
            |th| rodas_dense(&x0, &x1, &dense, th),
        );
        run.metrics.push(end);
        // A jump of the rate at the breakpoint (a pulse's edge) excites the fast modes.
        if to_break && let Some(r) = ringing.as_mut() {
            let (left, _, left_t) = sys.linearise(t_break.next_down(), &st.x1);
            run.jacobians += 1;
            r.kick(&fast, &(f0 - left), &(f_t - left_t));
        }
        x = st.x1;
        Attempt::Accepted { h_try, err, t1 }
    });
    let evals = *sys.evals_mut();
    run.finish(end.status, end.t, end.h, end.rejected, evals, None)
}

/// The growth of the carried ringing's error allowed per second of the run: a point is added
/// inside a piece of a step wherever carrying the ringing over its two halves moves the
/// amplitude by more than this times the piece's length (relative).
const RINGING_TOLERANCE_PER_S: f64 = 1e-2;

/// How far the two ways of carrying a piece may differ in the ringing's phase (rad) where a
/// breakpoint lies ahead: only a kick there adds to the ringing by its phase.
const RINGING_PHASE_RAD: f64 = 0.1;

/// The amplitude (as a fraction of the divergence limits) under which the carried ringing's
/// error does not matter: the tolerance is never tighter than this fraction of the limits.
const RINGING_FLOOR: f64 = 1e-6;

/// The shortest piece of a step that is split further (s).
const RINGING_SHORTEST_S: f64 = 1e-7;

/// The spacing (s) at which a `sat` law's sliding variable is scanned for the boundary layer's
/// edges inside a step.
const KINK_SCAN_S: f64 = 1e-4;

/// How many times a piece of a step is halved at most.
const RINGING_MAX_DEPTH: u32 = 30;

/// A point inside a Rodas5P step at which the fast modes are known: `theta` in `[0, 1]` over the
/// step, the sliding variable `s` there, the modes of the Jacobian there, and the ringing that
/// the step's own state still holds there (see [`Point::new`]).
#[derive(Clone, Copy)]
struct Point {
    theta: f64,
    s: f64,
    modes: FastModes,
    held: State<4>,
}

impl Point {
    /// The point at `theta` whose loop's rate is `f` (and its time derivative `f_t`) and whose
    /// Jacobian's fast modes are `modes`. A step that is short against a fast mode (the run's
    /// first, or one ending just after a breakpoint) damps its ringing only partly: the free
    /// part `w^T f / mu + w^T f_t / mu^2` of its state is that remainder, which the divergence
    /// check takes out of the state before it adds the carried ringing's peak.
    fn new(theta: f64, s: f64, modes: FastModes, f: &State<4>, f_t: &State<4>) -> Self {
        let held =
            Ringing::excited(&modes, f, f_t).map_or_else(State::<4>::zeros, |r| r.value(&modes));
        Self {
            theta,
            s,
            modes,
            held,
        }
    }
}

/// Carries the fast modes' ringing over one accepted Rodas5P step from its start to its end.
///
/// The ringing's rate `mu` and eigenvectors move with the state inside a step (a long step
/// enters and leaves the switching law's boundary layer), so the amplitude is carried over a
/// piece with the rates of its two ends only where that is accurate: each piece is compared with
/// its two halves through its midpoint's Jacobian, and split until they agree to
/// [`RINGING_TOLERANCE_PER_S`]; a smooth stretch of the gait costs one Jacobian per step. Where a
/// `sat` law's Jacobian jumps (`|s|` crossing `eps`) the kink is found by bisection and the
/// ringing carried up to it with the rates on its near side, then to the far side's
/// eigenvectors at once, then on.
struct Carrier<'a, 'b> {
    sys: &'a mut ClosedLoop<'b>,
    /// The step's start (s) and length (s).
    t: f64,
    h: f64,
    /// The slowest mode that counts as fast (rad/s).
    fast_rad_s: f64,
    /// A `sat` law's boundary-layer half-width, where the Jacobian jumps.
    kink: Option<f64>,
    lim: &'a DivergenceLimits,
    /// How far the ringing's phase may be off: [`RINGING_PHASE_RAD`] where a breakpoint lies
    /// ahead in the run, and unbounded where none does (the phase then decides nothing).
    phase_rad: f64,
    /// The step's dense output, `theta` in `[0, 1]`.
    dense_at: &'a dyn Fn(f64) -> X,
    /// The Jacobians evaluated.
    jacobians: u64,
}

impl Carrier<'_, '_> {
    /// The fast modes at `theta`.
    fn point(&mut self, theta: f64) -> Point {
        let (f, jac, f_t) = self
            .sys
            .linearise(self.t + theta * self.h, &(self.dense_at)(theta));
        self.jacobians += 1;
        let modes = FastModes::of(&jac, self.fast_rad_s, true);
        Point::new(theta, self.sys.aux().u.s, modes, &f, &f_t)
    }

    /// The ringing `r` at the step's start `a` carried to its end `b`: `Ok(None)` when it cannot
    /// be carried (fast modes without eigenvectors), `Err` with the status when the state with
    /// the ringing on it crosses a divergence limit on the way. Under a `sat` law the sliding
    /// variable is scanned every [`KINK_SCAN_S`] for the kinks, each found by bisection; the
    /// ringing is carried over the smooth stretches between them.
    fn step(&mut self, r: Ringing, a: &Point, b: &Point) -> Result<Option<Ringing>, Status> {
        let Some(eps) = self.kink else {
            return self.span(r, a, b, 0);
        };
        let outside = |s: f64| s.abs() > eps;
        let cells = (self.h / KINK_SCAN_S).ceil().max(1.0);
        let (mut r, mut from) = (r, *a);
        let mut prev = (a.theta, a.s);
        for j in 1..=cells as u64 {
            let theta = j as f64 / cells;
            let s = if j == cells as u64 {
                b.s
            } else {
                self.sys
                    .rhs(self.t + theta * self.h, &(self.dense_at)(theta));
                self.sys.aux().u.s
            };
            if outside(s) != outside(prev.1) {
                let (mut lo, mut hi) = (prev.0, theta);
                for _ in 0..50 {
                    let mid = 0.5 * (lo + hi);
                    self.sys.rhs(self.t + mid * self.h, &(self.dense_at)(mid));
                    if outside(self.sys.aux().u.s) == outside(prev.1) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let (near, far) = (self.point(lo), self.point(hi));
                let Some(carried) = self.span(r, &from, &near, 0)? else {
                    return Ok(None);
                };
                let Some(carried) = self.leaf(carried, &near, &far)? else {
                    return Ok(None);
                };
                (r, from) = (carried, far);
            }
            prev = (theta, s);
        }
        self.span(r, &from, b, 0)
    }

    /// The ringing `r` at `a` carried to `b` over a stretch with no kink, split where the
    /// modes' rates need it.
    fn span(
        &mut self,
        r: Ringing,
        a: &Point,
        b: &Point,
        depth: u32,
    ) -> Result<Option<Ringing>, Status> {
        let h = (b.theta - a.theta) * self.h;
        let deep = depth >= RINGING_MAX_DEPTH || h <= RINGING_SHORTEST_S;
        let nothing_fast = a.modes.fastest_rad_s == 0.0 && b.modes.fastest_rad_s == 0.0;
        if deep || r.is_silent() || nothing_fast {
            return self.leaf(r, a, b);
        }
        let Some(one) = r.advance(&a.modes, &b.modes, h) else {
            return Ok(None);
        };
        // The piece against its two halves, through the midpoint's Jacobian.
        let m = self.point(0.5 * (a.theta + b.theta));
        let Some(half) = r.advance(&a.modes, &m.modes, 0.5 * h) else {
            return Ok(None);
        };
        let Some(two) = half.advance(&m.modes, &b.modes, 0.5 * h) else {
            return Ok(None);
        };
        let floor = self.floor(&b.modes);
        if two.agrees(&one, RINGING_TOLERANCE_PER_S * h, floor, self.phase_rad) {
            self.check(&r, a, &half, &m)?;
            self.check(&half, &m, &two, b)?;
            return Ok(Some(two));
        }
        let Some(r) = self.span(r, a, &m, depth + 1)? else {
            return Ok(None);
        };
        self.span(r, &m, b, depth + 1)
    }

    /// The ringing `r` at `a` carried to `b` with the rates at the two ends, and the limits
    /// checked on the way.
    fn leaf(&mut self, r: Ringing, a: &Point, b: &Point) -> Result<Option<Ringing>, Status> {
        let Some(next) = r.advance(&a.modes, &b.modes, (b.theta - a.theta) * self.h) else {
            return Ok(None);
        };
        self.check(&r, a, &next, b)?;
        Ok(Some(next))
    }

    /// The amplitude under which an error in the ringing does not matter at the modes `m`: the
    /// [`RINGING_FLOOR`] of the tightest limit against the ringing's share of it.
    fn floor(&self, m: &FastModes) -> f64 {
        let lim = self.lim;
        let limits = [lim.phi_rad, lim.dphi_rad_s, lim.delta_m, lim.ddelta_m_s];
        let unit = Ringing::unit_peak(m);
        (0..4)
            .filter(|&i| unit[i] > 0.0)
            .map(|i| RINGING_FLOOR * limits[i] / unit[i])
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether the state with ringing `ra` at `a` and `rb` at `b` crosses a divergence limit
    /// between them.
    fn check(&self, ra: &Ringing, a: &Point, rb: &Ringing, b: &Point) -> Result<(), Status> {
        let (th0, th1) = (a.theta, b.theta);
        let at = |u: f64| (self.dense_at)(th0 + u * (th1 - th0)) - a.held.lerp(&b.held, u);
        let peaks = (ra.peak(&a.modes), rb.peak(&b.modes));
        match ringing_divergence(
            self.lim,
            self.t + th0 * self.h,
            (th1 - th0) * self.h,
            peaks,
            at,
        ) {
            Some(s) => Err(s),
            None => Ok(()),
        }
    }
}

/// Whether the state with the fast modes' ringing on it crosses a divergence limit during a step
/// from `t` of `h` whose ringing peaks are `peaks` at its two ends (growing geometrically in
/// between) and whose state is `at(theta)`; if so, the status, at the crossing (by bisection).
fn ringing_divergence(
    lim: &DivergenceLimits,
    t: f64,
    h: f64,
    peaks: (State<4>, State<4>),
    mut at: impl FnMut(f64) -> X,
) -> Option<Status> {
    let limits = [lim.phi_rad, lim.dphi_rad_s, lim.delta_m, lim.ddelta_m_s];
    let over = |x: &X, theta: f64| {
        (0..4).find(|&i| {
            let (p0, p1) = (peaks.0[i], peaks.1[i]);
            let peak = if p0 > 0.0 && p1 > 0.0 {
                p0 * (p1 / p0).powf(theta)
            } else {
                p0 + (p1 - p0) * theta
            };
            x[i].abs() + peak > limits[i]
        })
    };
    over(&at(1.0), 1.0)?;
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if over(&at(mid), mid).is_some() {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    let x = at(hi);
    let i = over(&x, hi)?;
    let names = [
        ("|phi|", "rad"),
        ("|dphi|", "rad/s"),
        ("|Delta|", "m"),
        ("|dDelta|", "m/s"),
    ];
    let (name, unit) = names[i];
    Some(Status::Diverged {
        at_s: t + hi * h,
        reason: format!(
            "{name} with the internal mode's ringing on it (which Rodas5P steps over and carries \
             by its amplitude) exceeded {:e} {unit}",
            limits[i]
        ),
    })
}

/// The step to retry with after a rejected one of `h_try` whose error norm was `err` (a fifth of
/// it when the norm is not finite), or the status that ends the run at `t` when it falls under
/// `1e-14` of the duration.
fn after_rejection(h_try: f64, err: f64, t: f64, duration_s: f64) -> Result<f64, Status> {
    let h = if err.is_finite() {
        next_step_size(h_try, err, true)
    } else {
        0.2 * h_try
    };
    if h < 1e-14 * duration_s {
        return Err(Status::Diverged {
            at_s: t,
            reason: format!("step size fell to {h:.3e} s: the solution is not smooth"),
        });
    }
    Ok(h)
}

/// How a sampled run integrates the plant between two samples.
pub(crate) enum Between {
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
pub(crate) fn run_sampled<const N: usize, L: Held<N>>(
    sc: &Scenario,
    sampling: &Sampling,
    sys: &mut L,
    mut digital: Digital,
    obs: &mut dyn Observer,
    plan: Between,
    memo: &Memo,
) -> Outcome {
    let (method, bound) = match &plan {
        Between::Rk4 { bound, .. } => (SolverKind::Rk4, *bound),
        Between::Dopri5 { bound, .. } => (SolverKind::Dopri5, *bound),
    };
    let mut sensor = Sensor::new(sampling);
    let mut run = Run::new(sc, method, bound);
    let period = sampling.period_s;
    // `simulate` checked the count.
    let intervals = (sc.duration_s / period * (1.0 - 1e-12)).ceil().max(1.0) as u64;
    let mut span = Span {
        x: sys.initial(sc),
        f0: State::<N>::zeros(),
        t: 0.0,
        h_adaptive: match plan {
            Between::Rk4 { dt, .. } => dt,
            Between::Dopri5 { max_dt, bound, .. } => (0.5 * bound.dt_max_s).min(max_dt),
        },
        rejected: 0,
    };
    let mut status = Status::Succeeded;
    let mut updates = 0u64;
    for k in 0..intervals {
        // The sample instant, from its index: no drift over a million periods.
        let t_k = k as f64 * period;
        let t_end = if k + 1 == intervals {
            sc.duration_s
        } else {
            (k + 1) as f64 * period
        };
        let y = sensor.read(&sys.view(&span.x));
        let out = digital.update(y, &sc.reference.eval(t_k), period);
        sys.hold(out, y);
        updates += 1;
        // The held output changed: the derivative at the interval's start is a new one.
        span.f0 = sys.rhs(span.t, &span.x);
        if k == 0
            && let Some(s) = run.begin(sys, obs, &span.x)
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
        let ended = match plan {
            Between::Rk4 { dt, .. } => {
                rk4_interval(sys, &mut run, obs, &mut span, dt, (t_k, t_end), upto)
            }
            Between::Dopri5 {
                rtol, atol, max_dt, ..
            } => {
                let adaptive = (rtol, atol, max_dt);
                dopri5_interval(
                    sc,
                    sys,
                    &mut run,
                    obs,
                    &mut span,
                    adaptive,
                    (period, t_end),
                    upto,
                )
            }
        };
        if let Some(s) = ended {
            status = s;
            break;
        }
    }
    let Span {
        t,
        h_adaptive,
        rejected,
        ..
    } = span;
    let evals = *sys.evals_mut();
    let linearised = sc.linearised(memo);
    let report = SampledReport {
        period_s: period,
        updates,
        range: linearised.range(),
        stable_at_period: linearised.stable_at(period),
    };
    run.finish(status, t, h_adaptive, rejected, evals, Some(report))
}

/// Where a sampled run's integration stands between two samples: the state at `t` and its
/// derivative under the held output, the adaptive solver's next step and its rejected steps.
struct Span<const N: usize> {
    x: State<N>,
    f0: State<N>,
    t: f64,
    h_adaptive: f64,
    rejected: u64,
}

/// RK4 over one controller interval `(t_k, t_end)` of a sampled run, in steps of `dt` (the last
/// one shorter to land on `t_end`), with telemetry up to `upto(t1, h)` after each step; the
/// status when the run ends inside it.
fn rk4_interval<const N: usize, L: Held<N>>(
    sys: &mut L,
    run: &mut Run<'_>,
    obs: &mut dyn Observer,
    span: &mut Span<N>,
    dt: f64,
    (t_k, t_end): (f64, f64),
    upto: impl Fn(f64, f64) -> f64,
) -> Option<Status> {
    let m = ((t_end - t_k) / dt * (1.0 - 1e-9)).ceil().max(1.0) as u64;
    for j in 0..m {
        let t1 = if j + 1 == m {
            t_end
        } else {
            t_k + (j + 1) as f64 * dt
        };
        let (t, x, f0) = (span.t, span.x, span.f0);
        let h = t1 - t;
        let x1 = rk4_step(sys, t, &x, &f0, h);
        let f1 = sys.rhs(t1, &x1);
        if let Some(s) = run.accept(sys, obs, t1, &x1, h) {
            span.t = t1;
            return Some(s);
        }
        run.telemetry_evals += run
            .telemetry
            .emit_until(sys, obs, t, h, upto(t1, h), None, |th| {
                hermite(&x, &f0, &x1, &f1, h, th)
            });
        span.x = x1;
        span.f0 = f1;
        span.t = t1;
    }
    None
}

/// Dormand-Prince over one controller interval of a sampled run (of `period`), up to `t_end`,
/// with the tolerances and largest step of `(rtol, atol, max_dt)` and telemetry up to
/// `upto(t1, h)` after each accepted step; the status when the run ends inside it.
#[allow(clippy::too_many_arguments)] // The interval's loop state, passed as the loop had it.
fn dopri5_interval<const N: usize, L: Held<N>>(
    sc: &Scenario,
    sys: &mut L,
    run: &mut Run<'_>,
    obs: &mut dyn Observer,
    span: &mut Span<N>,
    (rtol, atol, max_dt): (f64, f64, f64),
    (period, t_end): (f64, f64),
    upto: impl Fn(f64, f64) -> f64,
) -> Option<Status> {
    while span.t < t_end {
        let (t, x, f0) = (span.t, span.x, span.f0);
        if run.steps + span.rejected >= sc.max_steps {
            return Some(Status::StepLimit { at_s: t });
        }
        let last = t + span.h_adaptive >= t_end - 1e-12 * period;
        let h = if last { t_end - t } else { span.h_adaptive };
        let st = dopri5_step(sys, t, &x, &f0, h);
        let err = error_norm(&st.err, &x, &st.x1, rtol, atol);
        if !err.is_finite() || err > 1.0 {
            span.rejected += 1;
            match after_rejection(h, err, t, sc.duration_s) {
                Ok(shorter) => span.h_adaptive = shorter,
                Err(s) => return Some(s),
            }
            continue;
        }
        let t1 = if last { t_end } else { t + h };
        if let Some(s) = run.accept(sys, obs, t1, &st.x1, h) {
            span.t = t1;
            return Some(s);
        }
        let cont = st.cont;
        run.telemetry_evals += run
            .telemetry
            .emit_until(sys, obs, t, h, upto(t1, h), None, |th| {
                dopri5_dense(&cont, th)
            });
        span.x = st.x1;
        span.f0 = st.k7;
        span.t = t1;
        if !last {
            span.h_adaptive = next_step_size(h, err, false).min(max_dt);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Switching;
    use crate::disturbance::{Disturbance, PulseShape};
    use crate::params::Geometry;

    /// The Jacobian and time derivative from the dual evaluation against central differences of
    /// the plain right-hand side, on both sides of `s = 0` and inside the boundary layers.
    #[test]
    fn the_linearised_closed_loop_matches_central_differences() {
        let mut sc = Scenario::default();
        sc.disturbance.parts = vec![
            Disturbance::Pulse {
                shape: PulseShape::HalfSine,
                torque_nm: 3.0,
                start_s: 0.0,
                width_s: 1.0,
            },
            Disturbance::Sinusoid {
                amplitude_nm: 0.5,
                frequency_hz: 2.0,
                phase_rad: 0.3,
            },
        ];
        for switching in [
            Switching::Sign,
            Switching::Sat { eps: 1.0 },
            Switching::Tanh { eps: 0.5 },
        ] {
            let smc = Smc {
                plant: Plant::new(Geometry::new(sc.plant)),
                ctrl: Controller {
                    switching,
                    ..sc.controller()
                },
                law: switching.law(),
            };
            let mut sys = ClosedLoop::new(smc, &sc);
            for (t, x) in [
                (0.3, X::new(0.2, -0.1, 1e-4, 2e-3)),
                (0.71, X::new(0.05, 0.4, -2e-4, -1e-3)),
            ] {
                let (f, j, ft) = sys.linearise(t, &x);
                assert_eq!(f, sys.rhs(t, &x), "{switching:?}: f");
                let scale = [1e-5, 1e-4, 1e-7, 1e-5];
                for k in 0..4 {
                    let mut xp = x;
                    let mut xm = x;
                    xp[k] += scale[k];
                    xm[k] -= scale[k];
                    let col = (sys.rhs(t, &xp) - sys.rhs(t, &xm)) / (2.0 * scale[k]);
                    for i in 0..4 {
                        let tol = 1e-6 * (col[i].abs() + j[(i, k)].abs()) + 1e-9;
                        assert!(
                            (col[i] - j[(i, k)]).abs() < tol,
                            "{switching:?} t {t}: J[{i}][{k}] = {:e}, differences {:e}",
                            j[(i, k)],
                            col[i]
                        );
                    }
                }
                let dt = 1e-6;
                let col = (sys.rhs(t + dt, &x) - sys.rhs(t - dt, &x)) / (2.0 * dt);
                for i in 0..4 {
                    let tol = 1e-6 * (col[i].abs() + ft[i].abs()) + 1e-9;
                    assert!(
                        (col[i] - ft[i]).abs() < tol,
                        "{switching:?} t {t}: df/dt[{i}] = {:e}, differences {:e}",
                        ft[i],
                        col[i]
                    );
                }
            }
        }
    }
}
