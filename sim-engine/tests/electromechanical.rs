//! The electromechanical plant (docs/model.md section 5): the motor's energy balance closes, the
//! response converges as the inductance goes to zero and then tracks as the reduced plant does,
//! and the voltage law and the supply limit act as documented.

mod common;

use common::{error_after_transient, max_phi_difference, noise, record as run, sampled};
use sim_engine::plant::MotorParams;
use sim_engine::*;

fn digital_on_motor(motor: MotorParams) -> Scenario {
    Scenario {
        gains: Gains::digital(),
        motor: Some(motor),
        ..Scenario::default()
    }
}

/// `V I = R I^2 + d(L I^2 / 2)/dt + B_M w^2 + d(J_eq w^2 / 2)/dt + T_L w` (with `K_T = K_EMF`,
/// `eta = 1`, `w = N v_0`, `T_L = -k Delta / N`), integrated over the run by the trapezoidal rule on
/// the telemetry: electrical energy in equals copper loss, friction, the change of magnetic and
/// kinetic energy and the work on the spring, to within the quadrature's error: 1.5e-4 of the
/// energy in at 20 kHz, under 1e-5 at 100 kHz (the transient's current spikes dominate it).
#[test]
fn the_motors_energy_balance_closes() {
    let m = MotorParams::default();
    let mut sc = digital_on_motor(m);
    sc.duration_s = 1.5;
    sc.telemetry_hz = 100_000.0;
    let (out, samples) = run(&sc);
    assert_eq!(out.status, Status::Succeeded);
    let g = Geometry::new(sc.plant);
    let k = sc.plant.k;
    // Per sample: (P_in, copper + friction + spring power, magnetic + kinetic energy).
    let terms: Vec<(f64, f64, f64)> = samples
        .iter()
        .map(|s| {
            let motor = s.motor.expect("the motor's telemetry");
            let (v, i) = (motor.v_in, motor.current_a);
            let v0 = g.arm(s.phi) * s.dphi - s.ddelta;
            let w = m.n_rad_m * v0;
            let t_l = -k * s.delta / m.n_rad_m;
            let losses = m.r_ohm * i * i + m.b_m * w * w + t_l * w;
            let stored = 0.5 * m.l_h * i * i + 0.5 * m.j_eq * w * w;
            (v * i, losses, stored)
        })
        .collect();
    let trapezoid = |f: &dyn Fn(&(f64, f64, f64)) -> f64| {
        terms
            .windows(2)
            .zip(samples.windows(2))
            .map(|(p, s)| 0.5 * (s[1].t - s[0].t) * (f(&p[0]) + f(&p[1])))
            .sum::<f64>()
    };
    let e_in = trapezoid(&|t| t.0);
    let e_out = trapezoid(&|t| t.1);
    let stored = terms.last().expect("samples").2 - terms[0].2;
    let e_abs = trapezoid(&|t| t.0.abs());
    assert!(e_abs > 1.0, "the motor does work: {e_abs} J");
    let residual = e_in - e_out - stored;
    assert!(
        residual.abs() < 1e-5 * e_abs,
        "in {e_in} J, out {e_out} J, stored {stored} J: residual {residual:e} J"
    );
}

/// As the inductance goes to zero the response converges (each tenfold smaller `L_m` moves
/// `phi(t)` about ten times less, a first-order singular perturbation), and the limit tracks the
/// reference as the reduced plant does: after the transient the two angles are within 3 mrad of
/// each other (each within 1.5 mrad of the reference). They are not the same model: eq. 25 treats
/// the output point C as a mass `m_s` on the spring, docs/model.md's electromechanical plant ties C to
/// the link, so during the first second they differ by up to 0.09 rad.
#[test]
fn a_vanishing_inductance_converges_and_tracks_as_the_reduced_plant() {
    let mut reduced = Scenario {
        gains: Gains::digital(),
        duration_s: 2.0,
        ..Scenario::default()
    };
    let (_, reduced_samples) = run(&reduced);
    let mut previous: Option<Vec<Sample>> = None;
    let mut moves = Vec::new();
    for l_h in [4.6e-3, 4.6e-4, 4.6e-5] {
        reduced.motor = Some(MotorParams {
            l_h,
            ..MotorParams::default()
        });
        let (out, samples) = run(&reduced);
        assert_eq!(out.status, Status::Succeeded);
        if let Some(prev) = &previous {
            moves.push(max_phi_difference(prev, &samples));
        }
        let after = samples
            .iter()
            .zip(&reduced_samples)
            .filter(|(s, _)| s.t >= 1.0)
            .map(|(a, b)| (a.phi - b.phi).abs())
            .fold(0.0, f64::max);
        assert!(after < 3e-3, "L {l_h}: {after}");
        previous = Some(samples);
    }
    assert!(moves[1] < 0.2 * moves[0], "{moves:?}");
}

/// The paper's law, continuous, on the electromechanical plant: the armature's lag (L / R = 0.8
/// ms) against the loop's internal mode near 2.9e5 rad/s diverges within a millisecond, where the
/// digital gain set tracks, continuous and at 1 kHz with noise.
#[test]
fn the_papers_law_needs_the_reduced_plant_and_the_digital_set_does_not() {
    let paper = Scenario {
        motor: Some(MotorParams::default()),
        duration_s: 0.5,
        ..Scenario::default()
    };
    let (out, _) = run(&paper);
    assert!(
        matches!(out.status, Status::Diverged { at_s, .. } if at_s < 1e-3),
        "{:?}",
        out.status
    );
    let mut digital = digital_on_motor(MotorParams::default());
    let (out, _) = run(&digital);
    assert_eq!(out.status, Status::Succeeded);
    assert!(error_after_transient(&out) < 5e-3);
    digital.telemetry_hz = 5000.0;
    let digital = sampled(digital, 1e-3, noise(), 1);
    let (out, samples) = run(&digital);
    assert_eq!(out.status, Status::Succeeded);
    assert!(error_after_transient(&out) < 5e-3);
    let motor = out.metrics.motor.expect("motor metrics");
    let (rms_v, rms_i) = (
        motor.rms_v_in_v.expect("a window"),
        motor.rms_current_a.expect("a window"),
    );
    assert!(rms_v > 0.0 && motor.peak_abs_current_a >= rms_i);
    // The voltage is held between samples.
    assert!(
        samples[1..5]
            .iter()
            .all(|s| s.motor.map(|m| m.v_in) == samples[1].motor.map(|m| m.v_in))
    );
}

/// A supply limit clips the voltage: no sample exceeds it, and with a low one the run tracks
/// worse than without.
#[test]
fn the_supply_limit_clips_the_voltage() {
    let free = digital_on_motor(MotorParams::default());
    let (free_out, _) = run(&free);
    let limited = digital_on_motor(MotorParams {
        v_max: Some(24.0),
        ..MotorParams::default()
    });
    let (out, samples) = run(&limited);
    let peak = samples
        .iter()
        .map(|s| s.motor.expect("motor").v_in.abs())
        .fold(0.0, f64::max);
    assert!(peak <= 24.0, "{peak}");
    assert!(free_out.metrics.motor.expect("motor").peak_abs_v_in_v > 24.0);
    assert!(out.metrics.motor.expect("motor").peak_abs_v_in_v <= 24.0);
    assert!(
        out.metrics.max_abs_error_rad >= free_out.metrics.max_abs_error_rad,
        "{} vs {}",
        out.metrics.max_abs_error_rad,
        free_out.metrics.max_abs_error_rad
    );
}

/// The voltage law's coefficients are docs/model.md's (about 47.6 and 5.68), and the reduced plant's
/// runs carry no motor telemetry.
#[test]
fn the_drive_coefficients_and_the_reduced_plant() {
    let drive = sim_engine::plant::Drive::new(
        MotorParams::default(),
        Geometry::new(PlantParams::default()),
    );
    let (a, b) = drive.coefficients();
    assert!((a - 47.6).abs() < 0.1, "{a}");
    assert!((b - 5.68).abs() < 0.02, "{b}");
    let (out, samples) = run(&Scenario {
        duration_s: 0.1,
        ..Scenario::default()
    });
    assert!(out.metrics.motor.is_none());
    assert!(samples.iter().all(|s| s.motor.is_none()));
}

/// The continuous PID is refused on the electromechanical plant, naming the field.
#[test]
fn the_continuous_pid_on_the_motor_is_refused() {
    let sc = Scenario {
        law: Law::Pid(PidGains::default()),
        motor: Some(MotorParams::default()),
        ..Scenario::default()
    };
    let err = simulate(&sc, &mut ()).expect_err("refused");
    assert_eq!(err.refusal, sim_engine::Refusal::ControllerNotApplicable);
    assert!(err.to_string().contains("sampling"), "{err}");
    assert!(sc.check(&Memo::new()).is_err());
}
