//! The explicit-step stability bound (docs/model.md section 3).
//!
//! With the nominal model equal to the plant and no disturbance, the closed loop in the error
//! coordinates `z = (e1, s, u_x - Delta, u_1 - dDelta)` is *exactly*
//!
//! ```text
//! de1 = -c e1 + s
//! ds  = -rho sw(s) + g (u_x - Delta)
//! d(u_x - Delta)  = -lambda g s - k1 (u_x - Delta) + (u_1 - dDelta)
//! d(u_1 - dDelta) = -(u_x - Delta) - k2 (u_1 - dDelta)
//! ```
//!
//! (the backstepping cancels everything else), with `g = g(phi(t))` varying slowly. Linearising
//! `sw` (slope 0 for `sign`, `1/eps` for the boundary layers) gives a 4x4 matrix whose eigenvalues
//! include the lightly damped pair near `+-i sqrt(lambda) |g|`. An explicit method with stability
//! polynomial `R` is stable for step `h` when `|R(h mu)| <= 1` for every eigenvalue `mu`; the bound
//! is the largest such `h` at the largest `|g|` the run is expected to see. For RK4 on the imaginary
//! axis that is `2 sqrt(2) / (sqrt(lambda) max|g|)`, about 9.7e-6 s for the paper's scenario.

use crate::controller::Controller;
use crate::memo::Memo;
use nalgebra::{Complex, Matrix4};

/// An explicit method's stability polynomial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Classic RK4: `1 + z + z^2/2 + z^3/6 + z^4/24`.
    Rk4,
    /// Dormand-Prince 5: the 5th-order Taylor polynomial plus `z^6 / 600`.
    Dopri5,
}

impl Method {
    fn amplification(self, z: Complex<f64>) -> f64 {
        // Horner on the Taylor part.
        let taylor = |deg: u32| {
            let mut acc = Complex::new(1.0, 0.0);
            for k in (1..=deg).rev() {
                acc = acc * z / f64::from(k) + 1.0;
            }
            acc
        };
        match self {
            Method::Rk4 => taylor(4).norm(),
            Method::Dopri5 => (taylor(5) + z.powu(6) / 600.0).norm(),
        }
    }
}

/// The stability bound of one scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StabilityBound {
    /// Largest stable step (s).
    pub dt_max_s: f64,
    /// The largest `|g(phi)|` of the nominal model over the angle range (rad/s^2 per m).
    pub g_max: f64,
    /// Angle range searched for `g_max` (rad).
    pub phi_range_rad: (f64, f64),
}

/// Angle margin added on both sides of the expected range when searching for `max |g|` (rad).
pub const PHI_MARGIN_RAD: f64 = 0.1;

/// The linearised error dynamics at control effectiveness `g`.
pub fn error_dynamics(ctrl: &Controller, g: f64) -> Matrix4<f64> {
    let gs = ctrl.gains;
    let sw = gs.rho * ctrl.switching.slope_at_zero();
    Matrix4::new(
        -gs.c,
        1.0,
        0.0,
        0.0, //
        0.0,
        -sw,
        g,
        0.0, //
        0.0,
        -gs.lambda * g,
        -gs.k1,
        1.0, //
        0.0,
        0.0,
        -1.0,
        -gs.k2,
    )
}

/// Largest `h` such that `|R(h' mu)| <= max(1, |exp(h' mu)|)` for every eigenvalue `mu` of `a` and
/// every `0 < h' <= h`: absolute stability for decaying modes, no spurious growth beyond the true one
/// for growing modes (and tolerance for eigenvalues that are imaginary up to rounding).
pub fn max_stable_step(method: Method, a: &Matrix4<f64>) -> f64 {
    // A nominal model extreme enough to overflow gives a matrix of infinities, and the Schur
    // iteration behind `complex_eigenvalues` is unbounded: it would never return. Such a matrix,
    // or one whose iteration does not converge, has no stable step.
    if !a.iter().all(|x| x.is_finite()) {
        return 0.0;
    }
    let Some(schur) = nalgebra::Schur::try_new(*a, f64::EPSILON, SCHUR_MAX_ITERATIONS) else {
        return 0.0;
    };
    let mut h_best = f64::INFINITY;
    let eigenvalues = schur.complex_eigenvalues();
    for (i, mu) in eigenvalues.iter().enumerate() {
        // `R` has real coefficients, so `|R(conj z)| = |R(z)|` bit for bit (negating an imaginary
        // part is exact and every operation is symmetric in it): the conjugate of an eigenvalue
        // already done gives the same step.
        if mu.im != 0.0 && eigenvalues.iter().take(i).any(|m| *m == mu.conj()) {
            continue;
        }
        if let Some(h) = ray_step(method, *mu, true) {
            h_best = h_best.min(h);
        }
    }
    h_best
}

/// The largest stable step along the ray of one eigenvalue `mu`: the last stable `h` before the
/// first unstable one (see [`max_stable_step`]), `None` when the ray is stable out to `|z| = 4`
/// or `mu` is 0. A scan finds the first crossing and 80 bisections refine it; with
/// `stop_when_adjacent` they end as soon as they can no longer move it, with the same result.
fn ray_step(method: Method, mu: Complex<f64>, stop_when_adjacent: bool) -> Option<f64> {
    let r = mu.norm();
    if r == 0.0 {
        return None;
    }
    let unstable = |h: f64| {
        let z = mu * h;
        method.amplification(z) > z.re.exp().max(1.0) * (1.0 + 1e-10)
    };
    // Scan out to |z| = 4 (both methods' regions lie inside), then bisect the first crossing.
    let n = 800;
    let h_top = 4.0 / r;
    let mut lo = 0.0;
    let mut found = None;
    for i in 1..=n {
        let h = h_top * f64::from(i) / f64::from(n);
        if unstable(h) {
            found = Some(h);
            break;
        }
        lo = h;
    }
    let mut hi = found?;
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        // `lo` and `hi` are adjacent floats: no later iteration can move either.
        if stop_when_adjacent && (mid <= lo || mid >= hi) {
            break;
        }
        if unstable(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(lo)
}

/// The largest `|mu|` over the eigenvalues of `a` (1/s); `+inf` when `a` is not finite or its
/// Schur iteration does not converge (the unbounded one behind `complex_eigenvalues` would never
/// return on such a matrix).
pub fn spectral_radius(a: &Matrix4<f64>) -> f64 {
    if !a.iter().all(|x| x.is_finite()) {
        return f64::INFINITY;
    }
    match nalgebra::Schur::try_new(*a, f64::EPSILON, SCHUR_MAX_ITERATIONS) {
        Some(schur) => schur
            .complex_eigenvalues()
            .iter()
            .map(|m| m.norm())
            .fold(0.0, f64::max),
        None => f64::INFINITY,
    }
}

/// Iterations the Schur decomposition of a 4x4 matrix may take (it converges in a few dozen).
pub(crate) const SCHUR_MAX_ITERATIONS: usize = 10_000;

/// `max |g(phi)|` of the nominal model on 2001 evenly spaced angles of `[lo, hi]` (rad).
fn g_max_over(ctrl: &Controller, lo: f64, hi: f64) -> f64 {
    let n = 2000;
    (0..=n)
        .map(|i| {
            ctrl.nominal
                .g_of(lo + (hi - lo) * f64::from(i) / f64::from(n))
                .abs()
        })
        .fold(0.0, f64::max)
}

/// The stability bound for `ctrl` over joint angles in `[phi_lo, phi_hi]` (rad), widened by
/// [`PHI_MARGIN_RAD`] on both sides. Computing it takes two thousand `g(phi)` evaluations and a
/// scan of each eigenvalue's stability ray, so both parts are kept in `memo` by their exact inputs.
pub fn stability_bound(
    method: Method,
    ctrl: &Controller,
    phi_lo: f64,
    phi_hi: f64,
    memo: &Memo,
) -> StabilityBound {
    let (lo, hi) = (phi_lo - PHI_MARGIN_RAD, phi_hi + PHI_MARGIN_RAD);
    let p = &ctrl.nominal.params;
    // `g` depends on the nominal parameters alone (the geometry is derived from them).
    let g_key = [
        p.m, p.b, p.k, p.m_s, p.d1, p.d2, p.d3, p.d4, p.d5, p.g, lo, hi,
    ]
    .map(f64::to_bits);
    let g_max = memo
        .g_max
        .get_or_compute(g_key, || g_max_over(ctrl, lo, hi));
    // What `error_dynamics` reads, and the method.
    let gs = ctrl.gains;
    let sw = gs.rho * ctrl.switching.slope_at_zero();
    let method_tag = match method {
        Method::Rk4 => 0.0,
        Method::Dopri5 => 1.0,
    };
    let step_key = [method_tag, gs.c, sw, gs.lambda, gs.k1, gs.k2, g_max].map(f64::to_bits);
    let dt_max_s = memo.step.get_or_compute(step_key, || {
        max_stable_step(method, &error_dynamics(ctrl, -g_max))
    });
    StabilityBound {
        dt_max_s,
        g_max,
        phi_range_rad: (lo, hi),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{Gains, Switching};
    use crate::params::{Geometry, PlantParams};

    fn paper() -> Controller {
        Controller {
            nominal: Geometry::new(PlantParams::default()),
            gains: Gains::default(),
            switching: Switching::Sign,
        }
    }

    #[test]
    fn rk4_polynomial_limits() {
        // Real axis: 2.785; imaginary axis: 2 sqrt 2.
        let real = Matrix4::from_diagonal(&nalgebra::Vector4::new(-1.0, -1.0, -1.0, -1.0));
        let h = max_stable_step(Method::Rk4, &real);
        assert!((h - 2.785293563).abs() < 1e-6, "{h}");
        let mut rot = Matrix4::zeros();
        rot[(0, 1)] = 1.0;
        rot[(1, 0)] = -1.0;
        let h = max_stable_step(Method::Rk4, &rot);
        assert!((h - 8f64.sqrt()).abs() < 1e-6, "{h}");
    }

    /// A matrix of infinities (an overflowing nominal model) has no stable step, and saying so
    /// takes no time: the unbounded Schur iteration would never return.
    #[test]
    fn an_overflowing_matrix_has_no_stable_step() {
        let mut a = Matrix4::<f64>::zeros();
        a[(0, 1)] = f64::INFINITY;
        a[(1, 0)] = f64::NEG_INFINITY;
        assert_eq!(max_stable_step(Method::Rk4, &a), 0.0);
        a[(0, 1)] = f64::NAN;
        assert_eq!(max_stable_step(Method::Dopri5, &a), 0.0);
    }

    /// `max_stable_step` as first written: every eigenvalue of the unbounded Schur iteration,
    /// conjugates included, and all 80 bisections.
    fn max_stable_step_plain(method: Method, a: &Matrix4<f64>) -> f64 {
        a.complex_eigenvalues()
            .iter()
            .filter_map(|mu| ray_step(method, *mu, false))
            .fold(f64::INFINITY, f64::min)
    }

    /// Controllers over a spread of gains, switching functions and effectiveness values.
    fn spread() -> Vec<(Controller, f64)> {
        let mut out = Vec::new();
        for (i, c) in [0.5, 5.0, 50.0, 400.0].into_iter().enumerate() {
            for (j, lambda) in [0.01, 1.0, 9.0].into_iter().enumerate() {
                for k1 in [1.0, 200.0, 5e4] {
                    let mut ctrl = paper();
                    ctrl.gains.c = c;
                    ctrl.gains.lambda = lambda;
                    ctrl.gains.k1 = k1;
                    ctrl.gains.k2 = 0.7 * k1 + c;
                    ctrl.gains.rho = 3.0 * c;
                    ctrl.switching = match (i + j) % 3 {
                        0 => Switching::Sign,
                        1 => Switching::Sat { eps: 0.05 },
                        _ => Switching::Tanh { eps: 1e-3 },
                    };
                    for g in [-2.9e5, -1.0, 40.0] {
                        out.push((ctrl, g));
                    }
                }
            }
        }
        out
    }

    #[test]
    fn the_shortcuts_give_the_plain_scan_bit_for_bit() {
        for (ctrl, g) in spread() {
            for method in [Method::Rk4, Method::Dopri5] {
                let a = error_dynamics(&ctrl, g);
                let (fast, plain) = (
                    max_stable_step(method, &a),
                    max_stable_step_plain(method, &a),
                );
                assert_eq!(
                    fast.to_bits(),
                    plain.to_bits(),
                    "{method:?} {:?} g {g}",
                    ctrl.gains
                );
            }
        }
    }

    #[test]
    fn memoised_bounds_equal_computed_ones_bit_for_bit() {
        let mut plants = vec![paper()];
        let mut heavier = paper();
        heavier.nominal = Geometry::new(PlantParams {
            m: 3.0,
            k: 35_000.0,
            ..PlantParams::default()
        });
        plants.push(heavier);
        // More distinct keys than a memo holds, twice over: every lookup after the first pass of a
        // key may be a hit or (evicted) a miss, and both must give the computed value.
        let memo = Memo::new();
        for round in 0..2 {
            for (n, (mut ctrl, _)) in spread().into_iter().enumerate() {
                ctrl.nominal = plants[n % 2].nominal;
                let (lo, hi) = (-0.19 - 0.001 * (n % 5) as f64, 0.44);
                for method in [Method::Rk4, Method::Dopri5] {
                    let b = stability_bound(method, &ctrl, lo, hi, &memo);
                    let g_max = g_max_over(&ctrl, lo - PHI_MARGIN_RAD, hi + PHI_MARGIN_RAD);
                    let dt = max_stable_step(method, &error_dynamics(&ctrl, -g_max));
                    assert_eq!(
                        b.g_max.to_bits(),
                        g_max.to_bits(),
                        "round {round} point {n}"
                    );
                    assert_eq!(
                        b.dt_max_s.to_bits(),
                        dt.to_bits(),
                        "round {round} point {n}"
                    );
                }
            }
        }
    }

    #[test]
    fn paper_bound_is_about_two_root_two_over_g() {
        let b = stability_bound(Method::Rk4, &paper(), -0.19, 0.44, &Memo::new());
        let approx = 8f64.sqrt() / b.g_max;
        assert!((b.dt_max_s - approx).abs() < 0.01 * approx, "{b:?}");
        assert!(b.dt_max_s > 5e-6 && b.dt_max_s < 1e-5, "{b:?}");
        // lambda scales the bound by 1 / sqrt(lambda).
        let mut c = paper();
        c.gains.lambda = 4.0;
        let b4 = stability_bound(Method::Rk4, &c, -0.19, 0.44, &Memo::new());
        assert!((b4.dt_max_s * 2.0 - b.dt_max_s).abs() < 0.01 * b.dt_max_s);
    }
}
