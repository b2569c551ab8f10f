//! The cascaded PID baseline: it tracks, its integral removes a constant disturbance within its
//! anti-windup limit, and it runs as a digital controller.

mod common;

use common::{
    error_after_transient, max_abs_error, max_phi_difference_from_dopri5, noise, record as run,
    sampled,
};
use sim_engine::*;

fn pid(sc: Scenario) -> Scenario {
    Scenario {
        law: Law::Pid(PidGains::default()),
        ..sc
    }
}

fn slow_sine() -> Scenario {
    pid(Scenario {
        reference: Reference::sinusoid(0.1, 0.2, 0.2, 0.0),
        duration_s: 10.0,
        ..Scenario::default()
    })
}

fn digital(sc: Scenario, period_s: f64) -> Scenario {
    sampled(sc, period_s, noise(), 1)
}

/// A 0.2 Hz, 0.2 rad sine: after the first second the PID's error stays under 20 mrad (10 % of
/// the amplitude), continuous and as a 1 kHz digital controller with sensor noise.
#[test]
fn the_pid_tracks_a_slow_sine() {
    for sc in [slow_sine(), digital(slow_sine(), 1e-3)] {
        let (out, samples) = run(&sc);
        assert_eq!(out.status, Status::Succeeded);
        let e = error_after_transient(&out);
        assert!(e < 0.02, "{e}");
        // It does track: the angle follows the sine's swing.
        let swing = samples.iter().map(|s| s.phi).fold(f64::MIN, f64::max)
            - samples.iter().map(|s| s.phi).fold(f64::MAX, f64::min);
        assert!((swing - 0.4).abs() < 0.04, "swing {swing}");
    }
}

/// The integral removes a constant disturbance torque that its limit covers; with a limit of 0
/// the error settles where the proportional term balances the torque, `tau / kp`.
#[test]
fn the_integral_removes_a_constant_disturbance_within_its_limit() {
    let step = Disturbance::Step {
        torque_nm: 0.3,
        start_s: 1.0,
    };
    let hold = pid(Scenario {
        reference: Reference::sinusoid(0.2, 0.0, 0.1, 0.0),
        duration_s: 6.0,
        disturbance: Profile { parts: vec![step] },
        ..Scenario::default()
    });
    let (_, samples) = run(&hold);
    let last = samples.last().expect("samples").e;
    assert!(last.abs() < 1e-6, "{last:e}");
    let mut no_integral = hold.clone();
    no_integral.law = Law::Pid(PidGains {
        integral_limit_nm: 0.0,
        ..PidGains::default()
    });
    let (_, samples) = run(&no_integral);
    let last = samples.last().expect("samples").e;
    let want = -0.3 / PidGains::default().kp;
    assert!((last - want).abs() < 0.01 * want.abs(), "{last} vs {want}");
}

/// The period range of the digital PID agrees with runs 20 % inside (the error does not grow)
/// and 10 % outside (diverges).
#[test]
fn the_pid_period_range_agrees_with_runs() {
    let base = pid(Scenario::default());
    let edge = digital(base.clone(), 1e-3)
        .linearised(&Memo::new())
        .range()
        .max_stable_s
        .expect("finite");
    let (out, samples) = run(&digital(base.clone(), 0.8 * edge));
    assert_eq!(out.status, Status::Succeeded);
    assert!(max_abs_error(&samples, 4.0, 6.0) <= 1.5 * max_abs_error(&samples, 2.0, 4.0));
    let (out, _) = run(&digital(base, 1.1 * edge));
    assert!(
        matches!(out.status, Status::Diverged { .. }),
        "{:?}",
        out.status
    );
}

/// Dormand-Prince gives the RK4 run to its tolerance, the error integral included.
#[test]
fn dopri5_agrees_with_rk4_for_the_pid() {
    let mut sc = slow_sine();
    sc.duration_s = 3.0;
    let diff = max_phi_difference_from_dopri5(&sc);
    assert!(diff < 1e-7, "{diff:e}");
}
