//! The sampled (digital) controller: zero-order hold, sensor noise, and the period's stability
//! range against runs.

mod common;

use common::{
    error_after_transient, max_abs_error, max_phi_difference_from_dopri5, noise, record, sampled,
};
use sim_engine::sampling::SensorNoise;
use sim_engine::*;

/// A gain set whose sampled loop has a stability range of about 20 ms (lambda small enough that
/// the internal mode sits near 100 rad/s, faster backstepping gains to make up for it).
fn digital() -> Scenario {
    Scenario {
        gains: Gains {
            c: 30.0,
            rho: 3.0,
            k1: 30.0,
            k2: 100.0,
            lambda: 1e-7,
        },
        ..Scenario::default()
    }
}

/// As the period shrinks the sampled run approaches the continuous one, linearly: the hold is a
/// first-order approximation of the continuous output, so `max |phi_T - phi|` over the run is
/// `C T` with one `C` for periods over two and a half decades (about 4.3 rad/s here).
#[test]
fn the_sampled_controller_approaches_the_continuous_one() {
    let mut continuous = digital();
    continuous.duration_s = 2.0;
    continuous.solver = Solver::Rk4 { dt_s: Some(1e-5) };
    let (out, reference) = record(&continuous);
    assert_eq!(out.status, Status::Succeeded);
    let mut per_period = Vec::new();
    for period in [4e-3, 1e-3, 2.5e-4, 6.25e-5, 1.5625e-5] {
        let mut sc = sampled(continuous.clone(), period, SensorNoise::default(), 0);
        sc.solver = Solver::Rk4 { dt_s: None };
        let (out, samples) = record(&sc);
        assert_eq!(out.status, Status::Succeeded, "T {period}");
        assert_eq!(samples.len(), reference.len());
        let diff = samples
            .iter()
            .zip(&reference)
            .map(|(a, b)| {
                assert_eq!(a.t, b.t);
                (a.phi - b.phi).abs()
            })
            .fold(0.0, f64::max);
        per_period.push((period, diff / period));
    }
    let c = per_period.last().expect("runs").1;
    for (period, ratio) in &per_period {
        assert!(
            (ratio - c).abs() < 0.1 * c,
            "T {period:e}: {ratio} rad/s vs {c} rad/s"
        );
    }
}

/// On both sides of the range's edge, runs do what the range says: 20 % inside it the error does
/// not grow (its largest value over the last two seconds is within 1.5 times that of the two
/// before), 10 % outside they diverge. (Further out the loop can be stable again in bands, which
/// the verdict at the run's own period reports.)
#[test]
fn the_period_range_agrees_with_runs_on_both_sides_of_its_edge() {
    let mut sets = vec![digital()];
    let mut fast = digital();
    fast.gains.k1 = 300.0;
    fast.gains.k2 = 300.0;
    sets.push(fast);
    let mut slow = Scenario::default();
    slow.gains.lambda = 1e-8;
    sets.push(slow);
    for base in sets {
        let mut base = base;
        base.duration_s = 6.0;
        let edge = sampled(base.clone(), 1e-3, noise(), 3)
            .linearised(&Memo::new())
            .range()
            .max_stable_s
            .expect("a finite range");
        let inside = sampled(base.clone(), 0.8 * edge, noise(), 3);
        let (out, samples) = record(&inside);
        assert_eq!(
            out.status,
            Status::Succeeded,
            "{:?} at {:e} s",
            base.gains,
            0.8 * edge
        );
        let max_e = |from: f64, to: f64| max_abs_error(&samples, from, to);
        assert!(
            max_e(4.0, 6.0) <= 1.5 * max_e(2.0, 4.0),
            "{:?}: {} then {}",
            base.gains,
            max_e(2.0, 4.0),
            max_e(4.0, 6.0)
        );
        let report = out.sampling.expect("a sampled run reports");
        assert!(report.range.admits(0.8 * edge) && report.stable_at_period);
        let outside = sampled(base.clone(), 1.1 * edge, noise(), 3);
        let (out, _) = record(&outside);
        assert!(
            matches!(out.status, Status::Diverged { .. }),
            "{:?} at {:e} s: {:?}",
            base.gains,
            1.1 * edge,
            out.status
        );
        let report = out.sampling.expect("reported");
        assert!(!report.range.admits(1.1 * edge) && !report.stable_at_period);
    }
}

/// The paper's law has its range near 1e-11 s: at a period of a microsecond it is already far
/// outside, and diverges within milliseconds.
#[test]
fn the_papers_law_does_not_survive_sampling() {
    let mut sc = sampled(Scenario::default(), 1e-6, SensorNoise::default(), 0);
    sc.duration_s = 0.1;
    let range = sc.linearised(&Memo::new()).range();
    let edge = range.max_stable_s.expect("finite");
    assert!(edge > 1e-12 && edge < 1e-10, "{edge:e}");
    let (out, _) = record(&sc);
    match out.status {
        Status::Diverged { at_s, .. } => assert!(at_s < 0.01, "{at_s}"),
        other => panic!("{other:?}"),
    }
}

/// The hold: `U_eq` is constant between samples and changes at sample instants, where the
/// telemetry shows the new value.
#[test]
fn the_output_is_held_between_samples() {
    let mut sc = sampled(digital(), 5e-3, SensorNoise::default(), 0);
    sc.duration_s = 0.2;
    let (out, samples) = record(&sc);
    assert_eq!(out.status, Status::Succeeded);
    let report = out.sampling.expect("reported");
    assert_eq!(report.updates, 40);
    // 1 kHz telemetry, 5 samples per period: within a period U_eq is one value.
    for period in samples.chunks(5).take(39) {
        assert!(
            period.iter().all(|s| s.u_eq == period[0].u_eq),
            "{period:?}"
        );
    }
    let starts: Vec<f64> = samples.iter().step_by(5).take(40).map(|s| s.u_eq).collect();
    assert!(starts.windows(2).all(|w| w[0] != w[1]));
    // The error and sliding variable are the true ones, not the held ones.
    let s = samples[3];
    assert_eq!(s.e, s.phi_d - s.phi);
}

/// The same seed gives the same run bit for bit; another seed another run; noise-free runs do
/// not depend on the seed at all.
#[test]
fn noisy_runs_are_bit_identical_per_seed() {
    let mut base = digital();
    base.duration_s = 0.5;
    let (a_out, a) = record(&sampled(base.clone(), 1e-3, noise(), 11));
    let (b_out, b) = record(&sampled(base.clone(), 1e-3, noise(), 11));
    let (_, c) = record(&sampled(base.clone(), 1e-3, noise(), 12));
    assert_eq!(a_out, b_out);
    assert!(
        a.iter()
            .zip(&b)
            .all(|(x, y)| x.fields().map(f64::to_bits) == y.fields().map(f64::to_bits))
    );
    assert_ne!(a, c);
    let (_, d) = record(&sampled(base.clone(), 1e-3, SensorNoise::default(), 11));
    let (_, e) = record(&sampled(base, 1e-3, SensorNoise::default(), 12));
    assert_eq!(d, e);
}

/// Dormand-Prince between samples gives the RK4 result to its tolerance.
#[test]
fn dopri5_between_samples_agrees_with_rk4() {
    let mut base = sampled(digital(), 1e-3, noise(), 5);
    base.duration_s = 1.0;
    let diff = max_phi_difference_from_dopri5(&base);
    assert!(diff < 1e-7, "{diff:e}");
}

/// A fixed step above the plant's own bound is refused, naming the field.
#[test]
fn a_step_above_the_plants_bound_is_refused() {
    let mut sc = sampled(digital(), 1e-3, SensorNoise::default(), 0);
    sc.solver = Solver::Rk4 { dt_s: Some(0.5) };
    let err = simulate(&sc, &mut ()).expect_err("refused");
    assert_eq!(err.refusal, sim_engine::Refusal::StepAboveBound);
    assert!(err.to_string().contains("stability bound"), "{err}");
}

/// The digital gain set at 1 kHz with sensor noise: inside its period range, and tracking to
/// under a milliradian nominal, under 2.5 mrad with plant `B` and `m` 20 % off, and under 15 mrad
/// through 1 N m heel strikes, where the paper's law at the same period diverges.
#[test]
fn the_digital_gain_set_works_at_one_kilohertz() {
    let heel = Disturbance::Periodic {
        shape: PulseShape::HalfSine,
        torque_nm: 1.0,
        period_s: 1.2,
        start_s: 0.3,
        width_s: 0.03,
    };
    let base = Scenario {
        gains: Gains::digital(),
        ..sampled(Scenario::default(), 1e-3, noise(), 1)
    };
    let mut mismatch = base.clone();
    mismatch.plant.b *= 1.2;
    mismatch.plant.m *= 1.2;
    let mut heels = base.clone();
    heels.disturbance.parts.push(heel);
    for (sc, bound) in [(&base, 1e-3), (&mismatch, 2.5e-3), (&heels, 1.5e-2)] {
        let (out, _) = record(sc);
        assert_eq!(out.status, Status::Succeeded);
        let report = out.sampling.expect("reported");
        assert!(report.stable_at_period);
        assert!(
            report.range.max_stable_s.expect("finite") > 5e-3,
            "{report:?}"
        );
        let e = error_after_transient(&out);
        assert!(e < bound, "{e:e} over {bound:e}");
    }
    let paper = sampled(Scenario::default(), 1e-3, noise(), 1);
    let (out, _) = record(&paper);
    assert!(
        matches!(out.status, Status::Diverged { .. }),
        "{:?}",
        out.status
    );
    assert!(!out.sampling.expect("reported").stable_at_period);
}
