//! Closed-loop properties of the engine: exact derivatives, the Lyapunov function, the stability
//! bound, tracking, determinism, divergence, cancellation and telemetry.

use sim_engine::integrator::{State, System, rk4_step};
use sim_engine::{
    Controller, Disturbance, Geometry, Noise, Observer, PlantParams, Profile, Progress, PulseShape,
    Recorder, Reference, Scenario, Solver, Status, Switching, simulate,
};

/// The controller's nominal flow `(phi, dphi, Delta, dDelta)' = (dphi, g Delta + f, dDelta, a)` with
/// a constant `a`: `u_x` and `u_1` depend on `(t, phi, dphi, Delta)` only, so their derivatives along
/// any such flow are what the controller must report.
#[derive(Clone, Copy)]
struct NominalFlow {
    geom: Geometry,
    a: f64,
}

impl System<4> for NominalFlow {
    fn rhs(&mut self, _t: f64, x: &State<4>) -> State<4> {
        let p = self.geom.params;
        let g = self.geom.g_of(x[0]);
        let f = -(p.b * x[1] + self.geom.mgd3 * x[0].sin()) / self.geom.j;
        State::<4>::new(x[1], g * x[2] + f, x[3], self.a)
    }
}

/// Integrate the nominal flow from `(t0, x0)` to `t0 + span` (negative spans go backwards).
fn flow(sys: &mut NominalFlow, t0: f64, x0: State<4>, span: f64) -> State<4> {
    let n = 200;
    let h = span / f64::from(n);
    let mut x = x0;
    for i in 0..n {
        let t = t0 + f64::from(i) * h;
        let k1 = sys.rhs(t, &x);
        x = rk4_step(sys, t, &x, &k1, h);
    }
    x
}

fn check_derivatives(base: &Controller, switching: Switching, t0: f64, x0: [f64; 4]) {
    let ctrl = Controller { switching, ..*base };
    let reference = Reference::default_gait();
    let sys = NominalFlow {
        geom: ctrl.nominal,
        a: 3.0e-3,
    };
    let x0 = State::<4>::from(x0);
    let eval = |t: f64, x: &State<4>| {
        let (s, c) = x[0].sin_cos();
        ctrl.control([x[0], x[1], x[2], x[3]], s, c, &reference.eval(t))
    };
    // Central differences with one Richardson extrapolation: truncation O(h^4).
    let central = |h: f64| {
        let xp = flow(&mut NominalFlow { ..sys }, t0, x0, h);
        let xm = flow(&mut NominalFlow { ..sys }, t0, x0, -h);
        let (up, um) = (eval(t0 + h, &xp), eval(t0 - h, &xm));
        ((up.u_x - um.u_x) / (2.0 * h), (up.u_1 - um.u_1) / (2.0 * h))
    };
    let (a1, b1) = central(2e-5);
    let (a2, b2) = central(1e-5);
    let dux_fd = (4.0 * a2 - a1) / 3.0;
    let du1_fd = (4.0 * b2 - b1) / 3.0;
    let u0 = eval(t0, &x0);
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-12);
    assert!(
        rel(u0.du_x, dux_fd) < 1e-8,
        "{switching:?} du_x {} vs central difference {dux_fd}",
        u0.du_x
    );
    assert!(
        rel(u0.du_1, du1_fd) < 1e-8,
        "{switching:?} du_1 {} vs central difference {du1_fd}",
        u0.du_1
    );
}

#[test]
fn du_x_and_du_1_match_central_differences_along_the_flow() {
    // States off the trajectory on purpose: the derivatives must hold everywhere, not just near
    // perfect tracking. Delta near the gravity-balancing value keeps the motion moderate.
    let states = [
        (0.3, [0.2, 0.5, 1.0e-4, 2.0e-3]),
        (1.1, [-0.1, -1.2, -2.0e-4, -1.0e-3]),
        (2.05, [0.35, 0.1, 3.0e-4, 0.0]),
    ];
    // The paper's controller, and one where the small terms of du_1 (friction, d2u_x) weigh more:
    // a light lambda and a heavily damped nominal joint.
    let paper = Scenario::default().controller();
    let mut stressed = paper;
    stressed.gains.lambda = 1e-4;
    stressed.nominal = Geometry::new(PlantParams {
        b: 5.0,
        ..PlantParams::default()
    });
    for ctrl in [paper, stressed] {
        for (t, x) in states {
            check_derivatives(&ctrl, Switching::Tanh { eps: 0.5 }, t, x);
            check_derivatives(&ctrl, Switching::Sat { eps: 50.0 }, t, x);
            // sign: away from s = 0 its derivative is really 0.
            check_derivatives(&ctrl, Switching::Sign, t, x);
        }
    }
}

/// `V = s^2/2 + (u_x - Delta)^2/(2 lambda) + (u_1 - dDelta)^2/(2 lambda)` from a telemetry sample.
fn lyapunov(ctrl: &Controller, reference: &Reference, smp: &sim_engine::Sample) -> f64 {
    let (s, c) = smp.phi.sin_cos();
    let u = ctrl.control(
        [smp.phi, smp.dphi, smp.delta, smp.ddelta],
        s,
        c,
        &reference.eval(smp.t),
    );
    let l = ctrl.gains.lambda;
    0.5 * u.s * u.s
        + (u.u_x - smp.delta).powi(2) / (2.0 * l)
        + (u.u_1 - smp.ddelta).powi(2) / (2.0 * l)
}

#[test]
fn lyapunov_function_never_increases_with_sat_switching() {
    for lambda in [1.0, 1e-4] {
        // RK4: at lambda 1 most of V is the internal mode's ringing in `u_1 - dDelta` (V starts
        // near 6e11), which RK4 resolves and Rodas5P, the default here, damps (README, Numerics).
        let mut sc = Scenario {
            solver: Solver::Rk4 { dt_s: None },
            switching: Switching::Sat { eps: 0.05 },
            duration_s: 3.0,
            telemetry_hz: 2000.0,
            ..Scenario::default()
        };
        sc.gains.lambda = lambda;
        let mut rec = Recorder::default();
        let out = simulate(&sc, &mut rec).expect("runs");
        assert_eq!(out.status, Status::Succeeded);
        let ctrl = sc.controller();
        let v: Vec<f64> = rec
            .samples
            .iter()
            .map(|s| lyapunov(&ctrl, &sc.reference, s))
            .collect();
        assert!(v[0] > 1.0, "starts far from the surface: V(0) = {}", v[0]);
        let mut worst = 0.0f64;
        for w in v.windows(2) {
            // Integration error allowance: relative 1e-9 of the current level plus a floor.
            let rise = w[1] - w[0];
            worst = worst.max(rise / (w[0] + 1e-12));
            assert!(
                rise <= 1e-9 * w[0] + 1e-14,
                "lambda {lambda}: V rose from {} to {}",
                w[0],
                w[1]
            );
        }
        assert!(
            v[v.len() - 1] < 1e-6 * v[0],
            "V decays: {} -> {}",
            v[0],
            v[v.len() - 1]
        );
        eprintln!("lambda {lambda}: largest relative rise {worst:e}");
    }
}

#[test]
fn stability_bound_refuses_1e5_and_accepts_5e6() {
    let mut sc = Scenario {
        solver: Solver::Rk4 { dt_s: Some(1e-5) },
        ..Scenario::default()
    };
    let err = simulate(&sc, &mut ()).unwrap_err();
    assert_eq!(err.refusal, sim_engine::Refusal::StepAboveBound);
    let msg = err.to_string();
    let bound = sc
        .stability_bound(sim_engine::Method::Rk4, &sim_engine::Memo::new())
        .dt_max_s;
    assert!(
        msg.contains(&format!("{bound:.4e}")),
        "names the bound: {msg}"
    );
    sc.solver = Solver::Rk4 { dt_s: Some(5e-6) };
    sc.duration_s = 1.0;
    let out = simulate(&sc, &mut ()).expect("5e-6 s is accepted");
    assert_eq!(out.status, Status::Succeeded);
    assert_eq!(out.stats.steps, 200_000);
}

#[test]
fn paper_scenario_tracks_under_a_milliradian_after_two_seconds() {
    let mut sc = Scenario {
        solver: Solver::Rk4 { dt_s: None },
        ..Scenario::default()
    };
    sc.metrics.transient_s = 2.0;
    let out = simulate(&sc, &mut ()).expect("runs");
    assert_eq!(out.status, Status::Succeeded);
    let m = out.metrics;
    let e = m.max_abs_error_after_transient_rad.expect("a window");
    assert!(e < 1e-3, "max |e| after 2 s = {e}");
    // The initial error is the reference's starting value, 0.15 + 0.30 - 0.04.
    assert!(
        (m.max_abs_error_rad - 0.41).abs() < 0.01,
        "{}",
        m.max_abs_error_rad
    );
    assert!(m.settling_time_s.expect("settles") < 1.0);
    // Auto step: under the bound and dividing the 1 ms telemetry period.
    let per = 1e-3 / out.stats.dt_s;
    assert!((per - per.round()).abs() < 1e-9 && out.stats.dt_s < out.stats.stability_bound_s);
    assert_eq!(out.stats.rhs_evals, 4 * out.stats.steps + 1);
}

fn disturbed() -> Scenario {
    Scenario {
        duration_s: 2.0,
        disturbance: Profile {
            parts: vec![
                Disturbance::Noise(Noise::new(0.05, 30.0, 32, 42)),
                Disturbance::Periodic {
                    shape: PulseShape::HalfSine,
                    torque_nm: 0.5,
                    period_s: 1.2,
                    start_s: 0.3,
                    width_s: 0.03,
                },
            ],
        },
        ..Scenario::default()
    }
}

#[test]
fn same_scenario_gives_bit_identical_results() {
    for solver in [
        Solver::Rk4 { dt_s: None },
        Solver::Dopri5 {
            rtol: 1e-6,
            atol: 1e-9,
            max_dt_s: None,
        },
    ] {
        let mut sc = disturbed();
        sc.solver = solver;
        sc.switching = Switching::Tanh { eps: 0.05 };
        let (mut a, mut b) = (Recorder::default(), Recorder::default());
        let oa = simulate(&sc, &mut a).expect("runs");
        let ob = simulate(&sc, &mut b).expect("runs");
        assert_eq!(oa, ob);
        let bits = |r: &Recorder| {
            r.samples
                .iter()
                .flat_map(|s| s.fields().map(f64::to_bits))
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a.samples.len(), 2001);
    }
}

#[test]
fn disturbances_reach_the_plant_and_degrade_tracking() {
    let clean = simulate(&Scenario::default(), &mut ())
        .expect("runs")
        .metrics;
    let mut rec = Recorder::default();
    let sc = Scenario {
        duration_s: 6.0,
        ..disturbed()
    };
    let dirty = simulate(&sc, &mut rec).expect("runs").metrics;
    assert!(dirty.rms_error_rad.expect("a window") > clean.rms_error_rad.expect("a window"));
    let tau: Vec<f64> = rec.samples.iter().map(|s| s.tau_d).collect();
    assert!(
        tau.iter().any(|t| t.abs() > 0.1),
        "tau_d is in the telemetry"
    );
}

#[test]
fn dopri5_and_rk4_agree_on_a_smooth_run() {
    let base = Scenario {
        duration_s: 2.0,
        switching: Switching::Tanh { eps: 0.05 },
        ..Scenario::default()
    };
    let mut r1 = Recorder::default();
    simulate(&base, &mut r1).expect("rk4");
    let dp = Scenario {
        solver: Solver::Dopri5 {
            rtol: 1e-8,
            atol: 1e-11,
            max_dt_s: None,
        },
        ..base.clone()
    };
    let mut r2 = Recorder::default();
    let out = simulate(&dp, &mut r2).expect("dopri5");
    assert_eq!(out.status, Status::Succeeded);
    assert!(out.stats.rejected_steps > 0 || out.stats.steps > 0);
    assert_eq!(r1.samples.len(), r2.samples.len());
    let worst = r1
        .samples
        .iter()
        .zip(&r2.samples)
        .map(|(a, b)| {
            assert_eq!(a.t, b.t);
            (a.phi - b.phi).abs()
        })
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "largest phi difference {worst}");
}

#[test]
fn a_plant_stiffer_than_the_controller_believes_diverges_with_a_time() {
    // The controller picks its step for k = 20000 N/m; the true spring is 3x stiffer.
    let sc = Scenario {
        plant: PlantParams {
            k: 60_000.0,
            ..PlantParams::default()
        },
        ..Scenario::default()
    };
    let out = simulate(&sc, &mut ()).expect("runs");
    match out.status {
        Status::Diverged { at_s, ref reason } => {
            assert!(at_s > 0.0 && at_s < 6.0 && at_s == out.end_time_s, "{at_s}");
            assert!(!reason.is_empty());
        }
        s => panic!("expected divergence, got {s:?}"),
    }
    assert!(out.metrics.max_abs_error_rad.is_finite());
}

struct CancelAfter {
    calls: u32,
    last: Option<Progress>,
}

impl Observer for CancelAfter {
    fn progress(&mut self, p: &Progress) {
        self.last = Some(*p);
    }
    fn cancelled(&mut self) -> bool {
        self.calls += 1;
        self.calls >= 3
    }
}

/// RK4's steps are short: it asks every `CHECK_EVERY_STEPS` steps, long before a hundredth of the
/// duration (8 820 steps on the paper's run).
#[test]
fn cancellation_stops_within_a_few_thousand_steps() {
    let mut obs = CancelAfter {
        calls: 0,
        last: None,
    };
    let sc = Scenario {
        solver: Solver::Rk4 { dt_s: None },
        ..Scenario::default()
    };
    let out = simulate(&sc, &mut obs).expect("runs");
    let at = match out.status {
        Status::Cancelled { at_s } => at_s,
        s => panic!("expected cancellation, got {s:?}"),
    };
    assert_eq!(out.stats.steps, 3 * sim_engine::CHECK_EVERY_STEPS);
    let p = obs.last.expect("progress reported");
    assert_eq!(p.t_s, at);
    assert!((p.fraction - at / 6.0).abs() < 1e-15);
}

/// The default solver takes the paper's 6 s in a few hundred steps: it asks at the first step end
/// past each hundredth of the duration, so the third question comes at 3 % of the run.
#[test]
fn cancellation_stops_within_a_few_hundredths_of_the_duration() {
    let mut obs = CancelAfter {
        calls: 0,
        last: None,
    };
    let out = simulate(&Scenario::default(), &mut obs).expect("runs");
    let at = match out.status {
        Status::Cancelled { at_s } => at_s,
        s => panic!("expected cancellation, got {s:?}"),
    };
    assert_eq!(out.stats.method, sim_engine::SolverKind::Rodas5p);
    let part = sim_engine::CHECK_EVERY_FRACTION * 6.0;
    // The step that crosses 3 % ends within one step (at most 32 ms here) past it.
    assert!(
        at >= 3.0 * part && at < 3.0 * part + 0.04,
        "cancelled at {at} s"
    );
    assert!(out.stats.steps < sim_engine::CHECK_EVERY_STEPS);
    let p = obs.last.expect("progress reported");
    assert_eq!(p.t_s, at);
}

#[test]
fn telemetry_is_at_the_fixed_rate_whatever_the_step() {
    // A step that does not divide the telemetry period: samples come from interpolation.
    let sc = Scenario {
        duration_s: 0.5,
        telemetry_hz: 300.0,
        solver: Solver::Rk4 { dt_s: Some(7.3e-6) },
        ..Scenario::default()
    };
    let mut rec = Recorder::default();
    simulate(&sc, &mut rec).expect("runs");
    assert_eq!(rec.samples.len(), 151);
    for (k, s) in rec.samples.iter().enumerate() {
        assert_eq!(s.t, k as f64 / 300.0);
        assert!((s.e - (s.phi_d - s.phi)).abs() < 1e-15);
    }
    // The interpolated samples agree with a run whose step lands on them.
    let aligned = Scenario {
        solver: Solver::Rk4 { dt_s: None },
        ..sc.clone()
    };
    let mut rec2 = Recorder::default();
    simulate(&aligned, &mut rec2).expect("runs");
    let worst = rec
        .samples
        .iter()
        .zip(&rec2.samples)
        .skip(1)
        .map(|(a, b)| (a.phi - b.phi).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-7, "{worst}");
}
