//! Helpers shared by the engine's integration tests.

#![allow(dead_code)] // Each test file uses its own subset.

use sim_engine::sampling::{Sampling, SensorNoise};
use sim_engine::{
    Disturbance, Outcome, PulseShape, Recorder, Sample, Scenario, Solver, Status, simulate,
};

/// Run `sc`, keeping every telemetry sample.
pub fn record(sc: &Scenario) -> (Outcome, Vec<Sample>) {
    let mut rec = Recorder::default();
    let out = simulate(sc, &mut rec).expect("runs");
    (out, rec.samples)
}

/// The largest `|e|` after the transient, which the run's window must measure.
pub fn error_after_transient(out: &Outcome) -> f64 {
    out.metrics
        .max_abs_error_after_transient_rad
        .expect("a window")
}

/// The largest `|phi|` difference between two runs' samples, taken in pairs.
pub fn max_phi_difference(a: &[Sample], b: &[Sample]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x.phi - y.phi).abs())
        .fold(0.0, f64::max)
}

/// The largest `|phi|` difference between `sc` run with its own solver and with Dormand-Prince at
/// `rtol` 1e-9 and `atol` 1e-12; the Dormand-Prince run must succeed.
pub fn max_phi_difference_from_dopri5(sc: &Scenario) -> f64 {
    let (_, own) = record(sc);
    let dopri5 = Scenario {
        solver: Solver::Dopri5 {
            rtol: 1e-9,
            atol: 1e-12,
            max_dt_s: None,
        },
        ..sc.clone()
    };
    let (out, dp5) = record(&dopri5);
    assert_eq!(out.status, Status::Succeeded);
    max_phi_difference(&own, &dp5)
}

/// The sensor noise of the before-hardware runs: a 14-bit joint encoder, the deflection read to a
/// micrometre.
pub fn noise() -> SensorNoise {
    SensorNoise {
        phi_rad: 1e-4,
        dphi_rad_s: 0.05,
        delta_m: 1e-6,
        ddelta_m_s: 1e-3,
    }
}

/// `sc` as a digital controller of `period_s` with `noise` drawn from `seed`.
pub fn sampled(mut sc: Scenario, period_s: f64, noise: SensorNoise, seed: u64) -> Scenario {
    sc.sampling = Some(Sampling {
        period_s,
        sensor_noise: noise,
        seed,
    });
    sc
}

/// The largest `|e|` of the samples in `[from, to)` (s).
pub fn max_abs_error(samples: &[Sample], from: f64, to: f64) -> f64 {
    samples
        .iter()
        .filter(|s| s.t >= from && s.t < to)
        .map(|s| s.e.abs())
        .fold(0.0, f64::max)
}

/// Heel strikes (half-sine pulses of -0.5 N m, 50 ms, once per 1.2 s gait cycle from 0.3 s) over a
/// 0.2 N m, 2 Hz sinusoid: smooth enough for the paper's loop, with breakpoints at every pulse's
/// ends.
pub fn heel_strikes_over_a_sinusoid() -> Vec<Disturbance> {
    vec![
        Disturbance::Sinusoid {
            amplitude_nm: 0.2,
            frequency_hz: 2.0,
            phase_rad: 0.0,
        },
        Disturbance::Periodic {
            shape: PulseShape::HalfSine,
            torque_nm: -0.5,
            period_s: 1.2,
            start_s: 0.3,
            width_s: 0.05,
        },
    ]
}
