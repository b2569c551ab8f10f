//! The explicit-step stability bound (MODEL.md section 3).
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
                acc = acc * z / k as f64 + 1.0;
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
    let mut h_best = f64::INFINITY;
    for mu in a.complex_eigenvalues().iter() {
        let r = mu.norm();
        if r == 0.0 {
            continue;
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
            let h = h_top * i as f64 / n as f64;
            if unstable(h) {
                found = Some(h);
                break;
            }
            lo = h;
        }
        if let Some(mut hi) = found {
            for _ in 0..80 {
                let mid = 0.5 * (lo + hi);
                if unstable(mid) {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            h_best = h_best.min(lo);
        }
    }
    h_best
}

/// The stability bound for `ctrl` over joint angles in `[phi_lo, phi_hi]` (rad), widened by
/// [`PHI_MARGIN_RAD`] on both sides.
pub fn stability_bound(
    method: Method,
    ctrl: &Controller,
    phi_lo: f64,
    phi_hi: f64,
) -> StabilityBound {
    let (lo, hi) = (phi_lo - PHI_MARGIN_RAD, phi_hi + PHI_MARGIN_RAD);
    let n = 2000;
    let g_max = (0..=n)
        .map(|i| {
            ctrl.nominal
                .g_of(lo + (hi - lo) * i as f64 / n as f64)
                .abs()
        })
        .fold(0.0, f64::max);
    let dt_max_s = max_stable_step(method, &error_dynamics(ctrl, -g_max));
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

    #[test]
    fn paper_bound_is_about_two_root_two_over_g() {
        let b = stability_bound(Method::Rk4, &paper(), -0.19, 0.44);
        let approx = 8f64.sqrt() / b.g_max;
        assert!((b.dt_max_s - approx).abs() < 0.01 * approx, "{b:?}");
        assert!(b.dt_max_s > 5e-6 && b.dt_max_s < 1e-5, "{b:?}");
        // lambda scales the bound by 1 / sqrt(lambda).
        let mut c = paper();
        c.gains.lambda = 4.0;
        let b4 = stability_bound(Method::Rk4, &c, -0.19, 0.44);
        assert!((b4.dt_max_s * 2.0 - b.dt_max_s).abs() < 0.01 * b.dt_max_s);
    }
}
