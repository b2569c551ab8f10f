//! Rodas5P on the closed loop against fixed-step RK4 at 1e-6 s, the reference solution.

mod common;

use common::record;
use sim_engine::{
    Gains, Law, Memo, PidGains, Sample, Scenario, Solver, SolverKind, Status, Switching, simulate,
};

fn rodas() -> Solver {
    Solver::Rodas5p {
        rtol: 1e-6,
        atol: 1e-9,
        max_dt_s: None,
    }
}

fn max_phi_difference(a: &[Sample], b: &[Sample]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            assert_eq!(x.t, y.t);
            (x.phi - y.phi).abs()
        })
        .fold(0.0, f64::max)
}

/// The paper's 6 s scenario: phi within 1e-6 rad of RK4 at 1e-6 s at every telemetry sample,
/// in a small fraction of RK4's steps and with a few Jacobians a step, and the tracking metrics
/// alike.
#[test]
fn the_papers_scenario_matches_rk4_at_a_microsecond() {
    let reference = Scenario {
        solver: Solver::Rk4 { dt_s: Some(1e-6) },
        ..Scenario::default()
    };
    let (r, rs) = record(&reference);
    let sc = Scenario {
        solver: rodas(),
        ..Scenario::default()
    };
    let (o, os) = record(&sc);
    assert_eq!(o.status, Status::Succeeded);
    assert_eq!(o.stats.method, SolverKind::Rodas5p);
    let d = max_phi_difference(&rs, &os);
    println!(
        "paper's 6 s: max |phi - phi_rk4| = {d:.2e} rad; {} steps ({} rejected) against {}",
        o.stats.steps, o.stats.rejected_steps, r.stats.steps
    );
    assert!(d < 1e-6, "max |phi - phi_rk4| = {d:e} rad");
    assert!(
        o.stats.steps * 100 < r.stats.steps,
        "{} steps against RK4's {}",
        o.stats.steps,
        r.stats.steps
    );
    // One Jacobian at each step's end, and the points inside the steps at which the internal
    // mode's ringing is carried: a few per step where the gait is smooth.
    assert!(
        o.stats.jacobians > o.stats.steps && o.stats.jacobians < 8 * (o.stats.steps + 1),
        "{} Jacobians in {} steps",
        o.stats.jacobians,
        o.stats.steps
    );
    let (m, mr) = (o.metrics, r.metrics);
    let close = |a: f64, b: f64, rel: f64, what: &str| {
        assert!(
            (a - b).abs() <= rel * b.abs(),
            "{what}: {a:e} against RK4's {b:e}"
        );
    };
    close(m.max_abs_error_rad, mr.max_abs_error_rad, 1e-5, "max |e|");
    let w = |x: Option<f64>| x.expect("a window");
    close(
        w(m.max_abs_error_after_transient_rad),
        w(mr.max_abs_error_after_transient_rad),
        1e-5,
        "max |e| after the transient",
    );
    close(w(m.rms_error_rad), w(mr.rms_error_rad), 1e-4, "RMS e");
    close(w(m.iae_rad_s), w(mr.iae_rad_s), 1e-4, "IAE");
    close(
        m.peak_abs_delta_m,
        mr.peak_abs_delta_m,
        1e-4,
        "peak |Delta|",
    );
    close(
        m.peak_abs_u_eq_m_s2,
        mr.peak_abs_u_eq_m_s2,
        1e-12,
        "peak |U_eq|",
    );
    let settle = m.settling_time_s.expect("settles");
    let settle_rk4 = mr.settling_time_s.expect("settles");
    assert!(
        (settle - settle_rk4).abs() <= 1e-3,
        "{settle} against {settle_rk4}"
    );
}

/// A pulse's ends are breakpoints: a heel-strike train of half-sine pulses over a sinusoid, with
/// `sign` and with a boundary layer, stays within 1e-6 rad of RK4.
#[test]
fn disturbances_and_switching_functions_match_rk4() {
    let parts = common::heel_strikes_over_a_sinusoid();
    for switching in [Switching::Sign, Switching::Tanh { eps: 0.05 }] {
        let mut sc = Scenario {
            duration_s: 2.5,
            switching,
            ..Scenario::default()
        };
        sc.disturbance.parts = parts.clone();
        let reference = Scenario {
            solver: Solver::Rk4 { dt_s: Some(1e-6) },
            ..sc.clone()
        };
        let (ro, rs) = record(&reference);
        assert_eq!(ro.status, Status::Succeeded, "{switching:?}: RK4");
        let (o, os) = record(&Scenario {
            solver: rodas(),
            ..sc
        });
        assert_eq!(o.status, Status::Succeeded);
        let d = max_phi_difference(&rs, &os);
        assert!(d < 1e-6, "{switching:?}: max |phi - phi_rk4| = {d:e} rad");
    }
}

/// The same scenario twice gives the same bits.
#[test]
fn two_runs_are_bit_identical() {
    let sc = Scenario {
        duration_s: 2.0,
        solver: rodas(),
        ..Scenario::default()
    };
    let (a, sa) = record(&sc);
    let (b, sb) = record(&sc);
    assert_eq!(a, b);
    assert_eq!(sa, sb);
}

/// What Rodas5P does not run yet is refused, naming the field.
#[test]
fn unsupported_scenarios_are_refused_clearly() {
    let pid = Scenario {
        law: Law::Pid(PidGains::default()),
        solver: rodas(),
        ..Scenario::default()
    };
    let motor = Scenario {
        motor: Some(sim_engine::plant::MotorParams::default()),
        solver: rodas(),
        ..Scenario::default()
    };
    for sc in [pid, motor] {
        let err = simulate(&sc, &mut ()).expect_err("refused");
        let text = err.to_string();
        assert_eq!(err.refusal, sim_engine::Refusal::SolverNotApplicable);
        assert!(text.contains("rodas5p"), "{text}");
        assert!(sc.check(&Memo::new()).is_err());
    }
}

/// A plant/nominal mismatch, and the nominal plant at `c = 100`, make the internal mode grow
/// until the loop diverges: Rodas5P steps over the mode and carries its ringing, and diverges
/// within a millisecond of RK4 at 1.25e-7 s, which resolves it (RK4 at its automatic step damps
/// the mode and hides it). At `c = 23` the frozen Jacobian's real part is above 2 /s at `t = 0`
/// but the ringing decays with the gait: a few hundred steps, and no divergence under either.
#[test]
fn the_internal_modes_ringing_decides_divergence_as_a_resolving_rk4_does() {
    let nominal = Scenario {
        duration_s: 1.0,
        solver: rodas(),
        ..Scenario::default()
    };
    let (o, _) = record(&nominal);
    assert_eq!(o.stats.fast_modes_followed_from_s, None);
    let mismatch = Scenario {
        plant: sim_engine::PlantParams {
            m: 2.2,
            k: 19_000.0,
            b: 0.6,
            ..sim_engine::PlantParams::default()
        },
        ..nominal.clone()
    };
    let stiff = Scenario {
        gains: Gains {
            c: 100.0,
            ..Gains::default()
        },
        ..nominal.clone()
    };
    for sc in [mismatch, stiff] {
        let (o, _) = record(&sc);
        assert_eq!(o.stats.fast_modes_followed_from_s, None);
        assert!(o.stats.steps < 1_000, "{} steps", o.stats.steps);
        let Status::Diverged { at_s, .. } = o.status else {
            panic!("{:?}", o.status);
        };
        let (fine, _) = record(&Scenario {
            solver: Solver::Rk4 {
                dt_s: Some(1.25e-7),
            },
            ..sc.clone()
        });
        let Status::Diverged { at_s: at_fine, .. } = fine.status else {
            panic!("{:?}", fine.status);
        };
        assert!((at_s - at_fine).abs() < 1e-3, "{at_s} against {at_fine}");
        let (auto, _) = record(&Scenario {
            solver: Solver::Rk4 { dt_s: None },
            ..sc
        });
        assert_eq!(
            auto.status,
            Status::Succeeded,
            "RK4's automatic step hides it"
        );
    }
    let c23 = Scenario {
        gains: Gains {
            c: 23.0,
            ..Gains::default()
        },
        ..nominal
    };
    let (o, _) = record(&c23);
    assert_eq!(o.status, Status::Succeeded);
    assert!(o.stats.steps < 1_000, "{} steps", o.stats.steps);
    let (fine, _) = record(&Scenario {
        solver: Solver::Rk4 { dt_s: Some(2.5e-7) },
        ..c23
    });
    assert_eq!(fine.status, Status::Succeeded);
}

/// The default solver, `auto`, runs Rodas5P at the default tolerances wherever Rodas5P runs (the
/// same outcome to the bit as naming it), and Dormand-Prince at the same tolerances where it
/// does not.
#[test]
fn auto_runs_rodas5p_where_it_can_and_dopri5_elsewhere() {
    assert_eq!(
        Solver::default(),
        Solver::Auto {
            rtol: 1e-6,
            atol: 1e-9
        }
    );
    let short = Scenario {
        duration_s: 0.5,
        ..Scenario::default()
    };
    let (auto, auto_samples) = record(&short);
    let named = Scenario {
        solver: rodas(),
        ..short.clone()
    };
    assert_eq!(short.chosen_solver(), rodas());
    let (rodas5p, rodas5p_samples) = record(&named);
    assert_eq!(auto.stats.method, SolverKind::Rodas5p);
    assert_eq!(auto, rodas5p);
    assert_eq!(auto_samples, rodas5p_samples);

    let dopri5 = Solver::Dopri5 {
        rtol: 1e-6,
        atol: 1e-9,
        max_dt_s: None,
    };
    let pid = Scenario {
        law: Law::Pid(PidGains::default()),
        ..short.clone()
    };
    let motor = Scenario {
        motor: Some(sim_engine::plant::MotorParams::default()),
        gains: sim_engine::Gains::digital(),
        ..short.clone()
    };
    let sampled = Scenario {
        sampling: Some(sim_engine::sampling::Sampling {
            period_s: 1e-3,
            sensor_noise: sim_engine::sampling::SensorNoise::default(),
            seed: 1,
        }),
        gains: sim_engine::Gains::digital(),
        ..short.clone()
    };
    for sc in [pid, motor, sampled] {
        assert_eq!(sc.chosen_solver(), dopri5);
        sc.check(&Memo::new()).expect("auto accepts it");
        let (o, _) = record(&sc);
        assert_eq!(o.stats.method, SolverKind::Dopri5);
        assert_eq!(o.status, Status::Succeeded);
        let (named, _) = record(&Scenario {
            solver: dopri5,
            ..sc.clone()
        });
        assert_eq!(o, named);
    }
}
