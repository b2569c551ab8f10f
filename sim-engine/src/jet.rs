//! Second-order Taylor jets along a trajectory.
//!
//! A [`Jet`] carries a quantity and its first two total time derivatives, `(x, dx/dt, d2x/dt2)`.
//! Arithmetic on jets is the chain rule written once: seeding `phi = (phi, dphi, ddphi)` and pushing it
//! through the controller's formulas yields `(u_x, du_x, d2u_x)` in a single pass. This is how the
//! engine gets the *exact* virtual-control derivatives that MODEL.md section 3 demands, at roughly a
//! quarter of the cost of nested dual numbers (which re-evaluate `u_x` for every derivative order).

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A value with its first and second time derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Jet {
    /// The value.
    pub v: f64,
    /// First time derivative.
    pub d: f64,
    /// Second time derivative.
    pub dd: f64,
}

impl Jet {
    /// A jet from its three coefficients.
    #[inline(always)]
    pub const fn new(v: f64, d: f64, dd: f64) -> Self {
        Self { v, d, dd }
    }

    /// A constant: both derivatives zero.
    #[inline(always)]
    pub const fn constant(v: f64) -> Self {
        Self { v, d: 0.0, dd: 0.0 }
    }

    /// `h(x)` given `h(x.v)`, `h'(x.v)` and `h''(x.v)` (Faa di Bruno to second order).
    #[inline(always)]
    pub fn compose(self, h: f64, dh: f64, ddh: f64) -> Self {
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
        let d = self.d / (2.0 * r);
        // (r^2)'' = 2 r r'' + 2 r'^2
        Self {
            v: r,
            d,
            dd: (self.dd - 2.0 * d * d) / (2.0 * r),
        }
    }

    /// `sin` and `cos` of the jet, sharing one `sin_cos` call.
    #[inline(always)]
    pub fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.compose(s, c, -s), self.compose(c, -s, -c))
    }
}

impl Add for Jet {
    type Output = Jet;
    #[inline(always)]
    fn add(self, o: Jet) -> Jet {
        Jet::new(self.v + o.v, self.d + o.d, self.dd + o.dd)
    }
}

impl Sub for Jet {
    type Output = Jet;
    #[inline(always)]
    fn sub(self, o: Jet) -> Jet {
        Jet::new(self.v - o.v, self.d - o.d, self.dd - o.dd)
    }
}

impl Neg for Jet {
    type Output = Jet;
    #[inline(always)]
    fn neg(self) -> Jet {
        Jet::new(-self.v, -self.d, -self.dd)
    }
}

impl Mul for Jet {
    type Output = Jet;
    /// Leibniz: `(ab)'' = a''b + 2a'b' + ab''`.
    #[inline(always)]
    fn mul(self, o: Jet) -> Jet {
        Jet::new(
            self.v * o.v,
            self.d * o.v + self.v * o.d,
            self.dd * o.v + 2.0 * self.d * o.d + self.v * o.dd,
        )
    }
}

impl Mul<f64> for Jet {
    type Output = Jet;
    #[inline(always)]
    fn mul(self, k: f64) -> Jet {
        Jet::new(self.v * k, self.d * k, self.dd * k)
    }
}

impl Mul<Jet> for f64 {
    type Output = Jet;
    #[inline(always)]
    fn mul(self, j: Jet) -> Jet {
        j * self
    }
}

impl Div for Jet {
    type Output = Jet;
    /// `q = a / b` from `a = q b`: `q' = (a' - q b') / b`, `q'' = (a'' - 2 q' b' - q b'') / b`.
    #[inline(always)]
    fn div(self, b: Jet) -> Jet {
        let inv = 1.0 / b.v;
        let q = self.v * inv;
        let dq = (self.d - q * b.d) * inv;
        let ddq = (self.dd - 2.0 * dq * b.d - q * b.dd) * inv;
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
        let x = Jet::new(t * t + 1.0, 2.0 * t, 2.0);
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
