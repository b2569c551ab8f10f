//! Second-order Taylor jets along a trajectory.
//!
//! A [`Jet`] carries a quantity and its first two total time derivatives, `(x, dx/dt, d2x/dt2)`.
//! Arithmetic on jets is the chain rule written once: seeding `phi = (phi, dphi, ddphi)` and pushing it
//! through the controller's formulas yields `(u_x, du_x, d2u_x)` in a single pass. This is how the
//! engine gets the *exact* virtual-control derivatives that docs/model.md section 3 demands, at roughly a
//! quarter of the cost of nested dual numbers (which re-evaluate `u_x` for every derivative order).

use crate::dual::Real;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A value with its first and second time derivatives, over a [`Real`] scalar: `f64` in the run
/// loops, a [`Dual`](crate::dual::Dual) where the state's Jacobian is wanted as well.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Jet<T = f64> {
    /// The value.
    pub v: T,
    /// First time derivative.
    pub d: T,
    /// Second time derivative.
    pub dd: T,
}

impl<T: Real> Jet<T> {
    /// A jet from its three coefficients.
    #[inline(always)]
    pub const fn new(v: T, d: T, dd: T) -> Self {
        Self { v, d, dd }
    }

    /// A constant: both derivatives zero.
    #[inline(always)]
    pub fn constant(v: f64) -> Self {
        Self {
            v: T::cst(v),
            d: T::cst(0.0),
            dd: T::cst(0.0),
        }
    }

    /// `h(x)` given `h(x.v)`, `h'(x.v)` and `h''(x.v)` (Faa di Bruno to second order).
    #[inline(always)]
    pub fn compose(self, h: T, dh: T, ddh: T) -> Self {
        Self {
            v: h,
            d: dh * self.d,
            dd: ddh * self.d * self.d + dh * self.dd,
        }
    }

    /// Square root; the caller guarantees `self.v > 0`.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        let d = self.d / (r * 2.0);
        // (r^2)'' = 2 r r'' + 2 r'^2
        Self {
            v: r,
            d,
            dd: (self.dd - d * 2.0 * d) / (r * 2.0),
        }
    }

    /// `sin` and `cos` of the jet, sharing one `sin_cos` call.
    #[inline(always)]
    pub fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.compose(s, c, -s), self.compose(c, -s, -c))
    }
}

impl<T: Real> Add for Jet<T> {
    type Output = Jet<T>;
    #[inline(always)]
    fn add(self, o: Jet<T>) -> Jet<T> {
        Jet::new(self.v + o.v, self.d + o.d, self.dd + o.dd)
    }
}

impl<T: Real> Sub for Jet<T> {
    type Output = Jet<T>;
    #[inline(always)]
    fn sub(self, o: Jet<T>) -> Jet<T> {
        Jet::new(self.v - o.v, self.d - o.d, self.dd - o.dd)
    }
}

impl<T: Real> Neg for Jet<T> {
    type Output = Jet<T>;
    #[inline(always)]
    fn neg(self) -> Jet<T> {
        Jet::new(-self.v, -self.d, -self.dd)
    }
}

impl<T: Real> Mul for Jet<T> {
    type Output = Jet<T>;
    /// Leibniz: `(ab)'' = a''b + 2a'b' + ab''`.
    #[inline(always)]
    fn mul(self, o: Jet<T>) -> Jet<T> {
        Jet::new(
            self.v * o.v,
            self.d * o.v + self.v * o.d,
            self.dd * o.v + self.d * 2.0 * o.d + self.v * o.dd,
        )
    }
}

impl<T: Real> Mul<f64> for Jet<T> {
    type Output = Jet<T>;
    #[inline(always)]
    fn mul(self, k: f64) -> Jet<T> {
        Jet::new(self.v * k, self.d * k, self.dd * k)
    }
}

impl<T: Real> Mul<Jet<T>> for f64 {
    type Output = Jet<T>;
    #[inline(always)]
    fn mul(self, j: Jet<T>) -> Jet<T> {
        j * self
    }
}

impl<T: Real> Div for Jet<T> {
    type Output = Jet<T>;
    /// `q = a / b` from `a = q b`: `q' = (a' - q b') / b`, `q'' = (a'' - 2 q' b' - q b'') / b`.
    #[inline(always)]
    fn div(self, b: Jet<T>) -> Jet<T> {
        let inv = b.v.recip();
        let q = self.v * inv;
        let dq = (self.d - q * b.d) * inv;
        let ddq = (self.dd - dq * 2.0 * b.d - q * b.dd) * inv;
        Jet::new(q, dq, ddq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Jets of x(t) = t^2 + 1 at t = 0.7 pushed through a composite function, checked against the
    /// hand-derived derivatives.
    #[test]
    fn chain_rule_matches_closed_form() {
        let t: f64 = 0.7;
        let x: Jet = Jet::new(t * t + 1.0, 2.0 * t, 2.0);
        // y = sin(x) * sqrt(x) / x = sin(x) / sqrt(x)
        let (s, _) = x.sin_cos();
        let y = s * x.sqrt() / x;
        let f = |t: f64| {
            let x = t * t + 1.0;
            x.sin() / x.sqrt()
        };
        let h = 1e-4;
        let d_fd = (f(t + h) - f(t - h)) / (2.0 * h);
        let dd_fd = (f(t + h) - 2.0 * f(t) + f(t - h)) / (h * h);
        assert!((y.v - f(t)).abs() < 1e-15);
        assert!((y.d - d_fd).abs() < 1e-7, "{} vs {}", y.d, d_fd);
        assert!((y.dd - dd_fd).abs() < 1e-5, "{} vs {}", y.dd, dd_fd);
    }
}
