//! The accuracy suite of Rodas5P: a grid of scenarios (reference x switching x lambda x
//! disturbance x plant/nominal mismatch), each run by Rodas5P at its default tolerances and by
//! RK4 at 1e-6 s; the largest difference in `phi` over every telemetry sample must stay within
//! 1e-6 rad, and every metric is compared. Where either run diverges, RK4 at 1.25e-7 s is the
//! reference, and a run that diverges must do so under both within 1 ms.
//! The default solver is also checked where it runs Dormand-Prince (a sampled controller, the
//! PID, the electromechanical plant).
//!
//! `cargo test --release -p sim-engine --test accuracy -- --nocapture` prints the README's tables.

mod common;

use sim_engine::{
    Gains, Metrics, PlantParams, Reference, Sample, Scenario, SmoothStep, Solver, Status, Switching,
};

/// The grid's run length (s): the transient and half a second of the window.
const DURATION_S: f64 = 1.5;

struct Case {
    name: String,
    scenario: Scenario,
}

/// The grid's scenarios for the references whose names `only` lists.
fn grid(only: &str) -> Vec<Case> {
    let references = [
        ("gait", Reference::default_gait()),
        ("sinusoid", Reference::sinusoid(0.1, 0.25, 1.5, 0.4)),
        (
            "smooth step",
            Reference::SmoothStep(SmoothStep {
                initial_rad: 0.0,
                final_rad: 0.3,
                start_s: 0.2,
                rise_s: 0.5,
            }),
        ),
    ];
    let switchings = [
        ("sign", Switching::Sign),
        ("sat 0.05", Switching::Sat { eps: 0.05 }),
        ("tanh 0.05", Switching::Tanh { eps: 0.05 }),
    ];
    let lambdas = [1.0, 0.1];
    let disturbances = [
        ("none", vec![]),
        (
            "sine + heel strikes",
            common::heel_strikes_over_a_sinusoid(),
        ),
    ];
    let mismatched = PlantParams {
        m: 2.2,
        k: 19_000.0,
        b: 0.6,
        ..PlantParams::default()
    };
    let plants = [
        ("nominal", PlantParams::default()),
        ("mismatch", mismatched),
    ];
    let mut cases = Vec::new();
    for (rn, reference) in references.iter().filter(|(rn, _)| *rn == only) {
        for (sn, switching) in switchings {
            for lambda in lambdas {
                for (dn, parts) in &disturbances {
                    for (pn, plant) in plants {
                        let mut scenario = Scenario {
                            duration_s: DURATION_S,
                            reference: reference.clone(),
                            switching,
                            gains: Gains {
                                lambda,
                                ..Gains::default()
                            },
                            plant,
                            ..Scenario::default()
                        };
                        scenario.disturbance.parts.clone_from(parts);
                        cases.push(Case {
                            name: format!("{rn} | {sn} | {lambda} | {dn} | {pn}"),
                            scenario,
                        });
                    }
                }
            }
        }
    }
    cases
}

fn run(sc: &Scenario, solver: Solver) -> (sim_engine::Outcome, Vec<Sample>) {
    common::record(&Scenario {
        solver,
        ..sc.clone()
    })
}

/// The metrics compared, by name.
fn metrics(m: &Metrics) -> Vec<(&'static str, f64)> {
    vec![
        ("max_abs_error_rad", m.max_abs_error_rad),
        (
            "max_abs_error_after_transient_rad",
            m.max_abs_error_after_transient_rad.unwrap_or(f64::NAN),
        ),
        ("rms_error_rad", m.rms_error_rad.unwrap_or(f64::NAN)),
        ("iae_rad_s", m.iae_rad_s.unwrap_or(f64::NAN)),
        ("ise_rad2_s", m.ise_rad2_s.unwrap_or(f64::NAN)),
        ("itae_rad_s2", m.itae_rad_s2.unwrap_or(f64::NAN)),
        ("settling_time_s", m.settling_time_s.unwrap_or(f64::NAN)),
        (
            "max_rel_error_after_transient",
            m.max_rel_error_after_transient.unwrap_or(f64::NAN),
        ),
        ("peak_abs_delta_m", m.peak_abs_delta_m),
        ("peak_abs_u_eq_m_s2", m.peak_abs_u_eq_m_s2),
        ("rms_u_eq_m_s2", m.rms_u_eq_m_s2.unwrap_or(f64::NAN)),
        (
            "total_variation_u_eq_m_s2",
            m.total_variation_u_eq_m_s2.unwrap_or(f64::NAN),
        ),
    ]
}

/// `|a - b| / max(|a|, |b|)`, 0 where both are under `1e-9` (an error of a run that starts on
/// its reference, say) or equal.
fn relative(a: f64, b: f64) -> f64 {
    let m = a.abs().max(b.abs());
    if a == b || m < 1e-9 {
        0.0
    } else {
        (a - b).abs() / m
    }
}

#[test]
fn rodas5p_matches_rk4_on_the_gait() {
    check_grid("gait");
}

#[test]
fn rodas5p_matches_rk4_on_a_sinusoid() {
    check_grid("sinusoid");
}

#[test]
fn rodas5p_matches_rk4_on_a_smooth_step() {
    check_grid("smooth step");
}

/// Run the grid's scenarios of one reference, print their rows of the README's tables, and
/// fail on any `phi` difference over 1e-6 rad or any disagreement on diverging.
fn check_grid(reference_name: &str) {
    let rodas = Solver::Rodas5p {
        rtol: 1e-6,
        atol: 1e-9,
        max_dt_s: None,
    };
    let reference = Solver::Rk4 { dt_s: Some(1e-6) };
    let cases = grid(reference_name);
    assert_eq!(cases.len(), 24);
    // Per metric: the largest relative difference and where, the largest absolute difference.
    let mut worst_metric: Vec<(&'static str, f64, String, f64)> = Vec::new();
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for case in &cases {
        let (r, rs) = run(&case.scenario, reference);
        let (o, os) = run(&case.scenario, rodas);
        let diverged = |st: &Status| match st {
            Status::Diverged { at_s, .. } => Some(*at_s),
            _ => None,
        };
        // RK4 damps a fast mode by about (|mu| h)^6 / 144 per step: at 3e5 rad/s, 4 /s at
        // 1e-6 s, which can hide a growing mode, and still 4e-3 /s at 2.5e-7 s, which delays a
        // divergence growing at 5 /s by about 0.9 ms over a second. Where either run diverges,
        // RK4 at 1.25e-7 s (1.3e-4 /s) is the reference: halving its step again moves the
        // divergence times by under 0.03 ms.
        let (r, rs, by) = if diverged(&r.status).is_some() || diverged(&o.status).is_some() {
            let (f, fs) = run(
                &case.scenario,
                Solver::Rk4 {
                    dt_s: Some(1.25e-7),
                },
            );
            (f, fs, "RK4 at 1.25e-7 s")
        } else {
            (r, rs, "RK4 at 1e-6 s")
        };
        let (at_ref, at) = (diverged(&r.status), diverged(&o.status));
        if at_ref.is_some() || at.is_some() {
            let agree = match (at_ref, at) {
                (Some(a), Some(b)) => (a - b).abs() < 1e-3,
                _ => false,
            };
            if !agree {
                failures.push(format!(
                    "{}: {by} diverged at {at_ref:?} s, Rodas5P at {at:?} s",
                    case.name
                ));
            }
            rows.push((
                format!(
                    "{} (diverges: at {:.4} s, {by} at {:.4} s)",
                    case.name,
                    at.unwrap_or(f64::NAN),
                    at_ref.unwrap_or(f64::NAN)
                ),
                f64::NAN,
                o.stats.steps,
                o.stats.rejected_steps,
            ));
            continue;
        }
        if by != "RK4 at 1e-6 s" {
            rows.push((format!("{} (reference: {by})", case.name), f64::NAN, 0, 0));
        }
        assert_eq!(o.status, Status::Succeeded, "{}: Rodas5P", case.name);
        assert_eq!(rs.len(), os.len(), "{}", case.name);
        let d = rs
            .iter()
            .zip(&os)
            .map(|(a, b)| (a.phi - b.phi).abs())
            .fold(0.0, f64::max);
        if d > 1e-6 {
            failures.push(format!("{}: max |phi - phi_rk4| = {d:e} rad", case.name));
        }
        for (i, ((name, a), (_, b))) in metrics(&o.metrics)
            .into_iter()
            .zip(metrics(&r.metrics))
            .enumerate()
        {
            let rel = relative(a, b);
            let abs = if a == b { 0.0 } else { (a - b).abs() };
            if worst_metric.len() <= i {
                worst_metric.push((name, rel, case.name.clone(), abs));
            } else {
                if rel > worst_metric[i].1 {
                    worst_metric[i].1 = rel;
                    worst_metric[i].2.clone_from(&case.name);
                }
                worst_metric[i].3 = worst_metric[i].3.max(abs);
            }
        }
        rows.push((case.name.clone(), d, o.stats.steps, o.stats.rejected_steps));
    }
    println!(
        "| reference | switching | lambda | disturbance | plant | max abs phi diff (rad) | Rodas5P steps (rejected) |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (name, d, steps, rejected) in &rows {
        println!("| {name} | {d:.1e} | {steps} ({rejected}) |");
    }
    println!();
    println!("| metric | largest relative difference | where | largest absolute difference |");
    println!("|---|---|---|---|");
    for (name, rel, at, abs) in &worst_metric {
        println!("| `{name}` | {rel:.1e} | {at} | {abs:.1e} |");
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The default solver on the scenarios Rodas5P does not run (Dormand-Prince at the default
/// tolerances there): `phi` within 1e-6 rad of RK4 at 1e-6 s at every telemetry sample.
#[test]
fn the_default_solver_matches_rk4_where_it_runs_dopri5() {
    let sampled = Some(sim_engine::sampling::Sampling {
        period_s: 1e-3,
        sensor_noise: sim_engine::sampling::SensorNoise::default(),
        seed: 0,
    });
    let base = Scenario {
        duration_s: DURATION_S,
        gains: Gains::digital(),
        ..Scenario::default()
    };
    let motor = Some(sim_engine::plant::MotorParams::default());
    let cases = [
        (
            "sampled at 1 kHz",
            Scenario {
                sampling: sampled,
                ..base.clone()
            },
        ),
        (
            "PID, continuous",
            Scenario {
                law: sim_engine::Law::Pid(sim_engine::PidGains::default()),
                gains: Gains::default(),
                ..base.clone()
            },
        ),
        (
            "electromechanical, continuous",
            Scenario {
                motor,
                ..base.clone()
            },
        ),
        (
            "electromechanical, sampled at 1 kHz",
            Scenario {
                motor,
                sampling: sampled,
                ..base.clone()
            },
        ),
    ];
    for (name, sc) in cases {
        let (o, os) = run(&sc, Solver::default());
        let (r, rs) = run(&sc, Solver::Rk4 { dt_s: Some(1e-6) });
        assert_eq!(o.stats.method, sim_engine::SolverKind::Dopri5, "{name}");
        assert_eq!(o.status, Status::Succeeded, "{name}");
        assert_eq!(r.status, Status::Succeeded, "{name}");
        let d = os
            .iter()
            .zip(&rs)
            .map(|(a, b)| (a.phi - b.phi).abs())
            .fold(0.0, f64::max);
        println!(
            "{name}: max |phi - phi_rk4| = {d:.2e} rad; {} steps ({} rejected) against {}",
            o.stats.steps, o.stats.rejected_steps, r.stats.steps
        );
        assert!(d < 1e-6, "{name}: max |phi - phi_rk4| = {d:e} rad");
    }
}

/// The default solver over a grid of gains, 3 s of the gait each: `c` from 1 to 100 at three
/// `k2`, and `rho` and `lambda` either side of the paper's at `c = 23`. Its verdict is the one
/// RK4 at 2.5e-7 s gives, which resolves the internal mode; where either diverges, both do so
/// within 1 ms of RK4 at 1.25e-7 s. Prints the wall time and steps of each run beside RK4's at
/// its automatic step (`cargo bench -p sim-engine --bench gains` compares the times).
#[test]
fn the_default_solver_gives_a_resolving_rk4s_verdict_over_the_gains() {
    let mut grid = Vec::new();
    for c in [1.0, 10.0, 23.0, 30.0, 50.0, 75.0, 100.0] {
        for k2 in [2.0, 5.0, 20.0] {
            grid.push(Gains {
                c,
                k2,
                ..Gains::default()
            });
        }
    }
    for (rho, lambda) in [(0.1, 1.0), (10.0, 1.0), (3.0, 0.1), (3.0, 10.0)] {
        grid.push(Gains {
            c: 23.0,
            rho,
            lambda,
            ..Gains::default()
        });
    }
    let diverged = |st: &Status| match st {
        Status::Diverged { at_s, .. } => Some(*at_s),
        _ => None,
    };
    let judge = |gains: &Gains| {
        let sc = Scenario {
            duration_s: 3.0,
            gains: *gains,
            ..Scenario::default()
        };
        let timed = |solver: Solver| {
            let start = std::time::Instant::now();
            let o = sim_engine::simulate(
                &Scenario {
                    solver,
                    ..sc.clone()
                },
                &mut (),
            )
            .expect("runs");
            (o, start.elapsed().as_secs_f64())
        };
        let (o, wall) = timed(Solver::default());
        let (auto, auto_wall) = timed(Solver::Rk4 { dt_s: None });
        let (fine, _) = timed(Solver::Rk4 { dt_s: Some(2.5e-7) });
        let mut failure = None;
        let (at, at_fine) = (diverged(&o.status), diverged(&fine.status));
        let verdict = if let (None, None) = (at, at_fine) {
            "succeeded".to_string()
        } else {
            let (finer, _) = timed(Solver::Rk4 {
                dt_s: Some(1.25e-7),
            });
            let at_ref = diverged(&finer.status);
            if at.zip(at_ref).is_none_or(|(a, b)| (a - b).abs() >= 1e-3) || at_fine.is_none() {
                failure = Some(format!(
                    "c {} k2 {} rho {} lambda {}: default {at:?}, RK4 2.5e-7 s {at_fine:?}, \
                     1.25e-7 s {at_ref:?}",
                    gains.c, gains.k2, gains.rho, gains.lambda
                ));
            }
            format!(
                "diverged at {:.4} s (RK4 1.25e-7 s: {:.4} s)",
                at.unwrap_or(f64::NAN),
                at_ref.unwrap_or(f64::NAN)
            )
        };
        if o.status == Status::Succeeded && fine.status != Status::Succeeded {
            failure = Some(format!(
                "{gains:?}: {:?} against {:?}",
                o.status, fine.status
            ));
        }
        let row = format!(
            "| {} | {} | {} | {} | {verdict} | {wall:.4} | {} | {auto_wall:.4} | {} |",
            gains.c, gains.k2, gains.rho, gains.lambda, o.stats.steps, auto.stats.steps
        );
        (row, failure)
    };
    // Two threads: the resolving RK4 runs are 12 million steps each.
    let half = grid.len().div_ceil(2);
    let results: Vec<(String, Option<String>)> = std::thread::scope(|scope| {
        let parts: Vec<_> = grid
            .chunks(half)
            .map(|part| scope.spawn(move || part.iter().map(judge).collect::<Vec<_>>()))
            .collect();
        parts
            .into_iter()
            .flat_map(|p| p.join().expect("a part runs"))
            .collect()
    });
    println!("| c | k2 | rho | lambda | verdict | default (s) | steps | RK4 auto (s) | steps |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (row, _) in &results {
        println!("{row}");
    }
    let failures: Vec<&String> = results.iter().filter_map(|(_, f)| f.as_ref()).collect();
    assert!(
        failures.is_empty(),
        "{}",
        failures
            .iter()
            .map(|f| f.as_str())
            .collect::<Vec<_>>()
            .join("\n")
    );
}
