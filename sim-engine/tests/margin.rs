//! The robustness margin search: it brackets its answer, and runs inside and outside the bracket
//! confirm it.

use sim_engine::margin::{MarginCriterion, margin, with_scaled};
use sim_engine::sampling::{Sampling, SensorNoise};
use sim_engine::*;

/// The digital gain set at 1 kHz under heel strikes of 1 N m.
fn heel_strikes() -> Scenario {
    let mut sc = Scenario {
        gains: Gains::digital(),
        duration_s: 3.0,
        sampling: Some(Sampling {
            period_s: 1e-3,
            sensor_noise: SensorNoise::default(),
            seed: 0,
        }),
        ..Scenario::default()
    };
    sc.disturbance.parts.push(Disturbance::Periodic {
        shape: PulseShape::HalfSine,
        torque_nm: 1.0,
        period_s: 1.2,
        start_s: 0.3,
        width_s: 0.03,
    });
    sc
}

fn criterion(tolerance_rad: f64) -> MarginCriterion {
    MarginCriterion {
        disturbance: 0,
        tolerance_rad,
        rel_tol: 0.01,
        max_scale: 1e3,
    }
}

fn passes(sc: &Scenario, c: &MarginCriterion, scale: f64) -> bool {
    let run = with_scaled(sc, c.disturbance, scale).expect("index");
    c.passed(&simulate(&run, &mut ()).expect("runs"))
}

#[test]
fn the_margin_is_bracketed_and_runs_on_both_sides_confirm_it() {
    let sc = heel_strikes();
    let c = criterion(0.02);
    let m = margin(&sc, c, |_| Box::new(())).expect("searches");
    let (lo, hi) = m.bracket;
    let hi = hi.expect("a failing scale under 1000");
    assert_eq!(m.margin, lo);
    assert!(lo > 0.0 && hi > lo && hi <= lo * 1.01, "{m:?}");
    // Independent runs at the bracket's ends, and a little beyond each.
    assert!(passes(&sc, &c, lo));
    assert!(!passes(&sc, &c, hi));
    assert!(passes(&sc, &c, 0.9 * lo));
    assert!(!passes(&sc, &c, 1.1 * hi));
    // The log holds every run: scale 0 first, then the doubling, each verdict as recorded.
    assert_eq!(m.runs[0].scale, 0.0);
    assert_eq!(m.runs[1].scale, 1.0);
    for r in &m.runs {
        assert_eq!(r.passed, passes(&sc, &c, r.scale), "{r:?}");
    }
}

#[test]
fn a_scenario_that_fails_without_the_disturbance_has_margin_zero() {
    let sc = heel_strikes();
    let c = criterion(1e-7);
    let m = margin(&sc, c, |_| Box::new(())).expect("searches");
    assert_eq!(m.margin, 0.0);
    assert_eq!(m.bracket, (0.0, Some(0.0)));
    assert_eq!(m.runs.len(), 1);
}

#[test]
fn a_margin_beyond_the_largest_scale_has_no_upper_end() {
    let sc = heel_strikes();
    let c = MarginCriterion {
        max_scale: 4.0,
        ..criterion(10.0)
    };
    let m = margin(&sc, c, |_| Box::new(())).expect("searches");
    assert_eq!(m.bracket, (4.0, None));
    let scales: Vec<f64> = m.runs.iter().map(|r| r.scale).collect();
    assert_eq!(scales, [0.0, 1.0, 2.0, 4.0]);
}

#[test]
fn a_disturbance_that_is_not_there_is_refused() {
    let err = margin(
        &heel_strikes(),
        MarginCriterion {
            disturbance: 1,
            ..criterion(0.02)
        },
        |_| Box::new(()),
    )
    .expect_err("refused");
    assert_eq!(err.refusal, sim_engine::Refusal::NoSuchDisturbance);
    assert!(err.to_string().contains("no number 1"), "{err}");
}

#[test]
fn every_kind_of_disturbance_scales_its_amplitude() {
    let kinds = [
        Disturbance::Constant { torque_nm: 0.5 },
        Disturbance::Step {
            torque_nm: 0.5,
            start_s: 0.0,
        },
        Disturbance::Pulse {
            shape: PulseShape::Rect,
            torque_nm: 0.5,
            start_s: 0.0,
            width_s: 1.0,
        },
        Disturbance::Periodic {
            shape: PulseShape::Rect,
            torque_nm: 0.5,
            period_s: 2.0,
            start_s: 0.0,
            width_s: 1.0,
        },
        Disturbance::Sinusoid {
            amplitude_nm: 0.5,
            frequency_hz: 1.0,
            phase_rad: 1.0,
        },
        Disturbance::Noise(Noise::new(0.5, 10.0, 8, 3)),
    ];
    for d in kinds {
        let s = d.scaled(3.0);
        for t in [0.1, 0.37, 0.8] {
            assert!((s.eval(t) - 3.0 * d.eval(t)).abs() < 1e-12, "{d:?} at {t}");
        }
    }
}
