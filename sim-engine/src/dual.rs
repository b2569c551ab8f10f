//! Forward-mode automatic differentiation: the scalar the closed loop is written over.
//!
//! The controller, the plant and their [`Jet`](crate::jet::Jet)s are generic over [`Real`]. With
//! `f64` they are the code the run loops have always run (the same operations in the same order,
//! so the same bits). With [`Dual`] seeded by the state's unit vectors, one evaluation of the same
//! code gives the right-hand side and its exact Jacobian: what a linearly implicit solver needs
//! (see [`crate::rosenbrock`]). No second formula of the controller exists to drift from the first.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The arithmetic the closed loop needs: a field with `sin_cos`, `sqrt` and `tanh`, and products
/// with plain numbers.
pub trait Real:
    Copy
    + Default
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Mul<f64, Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// A constant (its derivatives are zero).
    fn cst(v: f64) -> Self;
    /// The value, without derivatives.
    fn value(self) -> f64;
    /// `(sin x, cos x)`.
    fn sin_cos(self) -> (Self, Self);
    /// `sqrt x`.
    fn sqrt(self) -> Self;
    /// `tanh x`.
    fn tanh(self) -> Self;
    /// `1 / x`.
    fn recip(self) -> Self;
}

impl Real for f64 {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        f64::tanh(self)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        1.0 / self
    }
}

/// A value with its gradient in `N` directions: `v + sum_i g_i eps_i` with `eps_i eps_j = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<const N: usize> {
    /// The value.
    pub v: f64,
    /// Its partial derivatives.
    pub g: [f64; N],
}

impl<const N: usize> Default for Dual<N> {
    fn default() -> Self {
        Self::cst(0.0)
    }
}

impl<const N: usize> Dual<N> {
    /// The `i`-th independent variable at value `v`: gradient `e_i`.
    pub fn var(v: f64, i: usize) -> Self {
        let mut g = [0.0; N];
        g[i] = 1.0;
        Self { v, g }
    }

    /// `h(x)` given `h(x.v)` and `h'(x.v)`: the chain rule.
    #[inline(always)]
    fn chain(self, h: f64, dh: f64) -> Self {
        Self {
            v: h,
            g: self.g.map(|x| dh * x),
        }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        let mut g = self.g;
        for (a, b) in g.iter_mut().zip(o.g) {
            *a += b;
        }
        Self { v: self.v + o.v, g }
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        let mut g = self.g;
        for (a, b) in g.iter_mut().zip(o.g) {
            *a -= b;
        }
        Self { v: self.v - o.v, g }
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self {
            v: -self.v,
            g: self.g.map(|x| -x),
        }
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut g = [0.0; N];
        for (i, gi) in g.iter_mut().enumerate() {
            *gi = self.g[i] * o.v + self.v * o.g[i];
        }
        Self { v: self.v * o.v, g }
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        // The value as `f64` divides it, bit for bit.
        let q = self.v / o.v;
        let mut g = [0.0; N];
        for (i, gi) in g.iter_mut().enumerate() {
            *gi = (self.g[i] - q * o.g[i]) / o.v;
        }
        Self { v: q, g }
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, k: f64) -> Self {
        Self {
            v: self.v * k,
            g: self.g.map(|x| x * k),
        }
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, k: f64) -> Self {
        Self {
            v: self.v + k,
            g: self.g,
        }
    }
}

impl<const N: usize> Sub<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, k: f64) -> Self {
        Self {
            v: self.v - k,
            g: self.g,
        }
    }
}

impl<const N: usize> Div<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, k: f64) -> Self {
        Self {
            v: self.v / k,
            g: self.g.map(|x| x / k),
        }
    }
}

impl<const N: usize> Real for Dual<N> {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        Self { v, g: [0.0; N] }
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self.v
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, 0.5 / r)
    }
    #[inline(always)]
    fn tanh(self) -> Self {
        let y = self.v.tanh();
        self.chain(y, 1.0 - y * y)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        let r = 1.0 / self.v;
        self.chain(r, -r * r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gradient of a composite function against central differences.
    #[test]
    fn gradient_matches_central_differences() {
        fn f<T: Real>(x: T, y: T) -> T {
            let (s, c) = (x * y).sin_cos();
            (s + c * x).sqrt() / (y * 3.0 + 1.0) - (x - 0.5).tanh() * y.recip()
        }
        let (x, y) = (0.7, 0.4);
        let d = f(Dual::<2>::var(x, 0), Dual::<2>::var(y, 1));
        assert_eq!(d.v, f(x, y));
        let h = 1e-6;
        let dx = (f(x + h, y) - f(x - h, y)) / (2.0 * h);
        let dy = (f(x, y + h) - f(x, y - h)) / (2.0 * h);
        assert!((d.g[0] - dx).abs() < 1e-8, "{} vs {dx}", d.g[0]);
        assert!((d.g[1] - dy).abs() < 1e-8, "{} vs {dy}", d.g[1]);
    }
}
