//! The backstepping sliding-mode controller (eqs 28-46, as docs/model.md section 3 resolves them).
//!
//! The controller only knows its *nominal* model ([`Geometry`] of the nominal parameters) and assumes
//! zero disturbance. Its virtual controls' time derivatives `du_x` and `du_1` are exact: one pass of
//! second-order [`Jet`]s along the nominal flow
//! `(t, phi, dphi, Delta) -> (1, dphi, g(phi) Delta + f(phi, dphi), dDelta)`.

use crate::dual::Real;
use crate::jet::Jet;
use crate::params::Geometry;
use crate::reference::RefDerivs;

/// Controller gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Sliding-surface slope `c` in `s = e2 + c e1` (1/s), > 0.
    pub c: f64,
    /// Switching gain `rho` (rad/s^2), >= 0.
    pub rho: f64,
    /// First backstepping gain `k1` (1/s), > 0.
    pub k1: f64,
    /// Second backstepping gain `k2` (1/s), > 0.
    pub k2: f64,
    /// Lyapunov weight `lambda` (1 = the paper), > 0.
    pub lambda: f64,
}

impl Default for Gains {
    /// The paper's Fig. 2 gains.
    fn default() -> Self {
        Self {
            c: 10.0,
            rho: 3.0,
            k1: 1.0,
            k2: 5.0,
            lambda: 1.0,
        }
    }
}

impl Gains {
    /// A gain set that works as a digital controller at 1 kHz with sensor noise (the `digital`
    /// gain set of a scenario): `c = 100`, `rho = 10`, `k1 = 30`, `k2 = 300`, `lambda = 3e-7`.
    ///
    /// The paper's loop owes its tracking to the term `lambda s g` of eq. 41, which couples the
    /// sliding variable to the deflection error through the internal mode at
    /// `sqrt(lambda) |g| ~ 2.9e5 rad/s`; a sampled controller keeps it stable only below a period
    /// of about `k1 / (lambda g^2) ~ 2e-11 s` (see [`crate::sampling`]). `lambda = 3e-7` moves
    /// that mode to about 160 rad/s, well under a 1 kHz controller's Nyquist rate of 3142 rad/s,
    /// and the faster backstepping gains `k1`, `k2` restore the stiffness the smaller coupling
    /// gives up: the deflection follows `u_x` within 1/30 s and its rate `u_1` within 1/300 s. A
    /// steeper surface `c = 100` (errors on it decay in 10 ms) and a larger `rho = 10` keep the
    /// error small against parameter mismatch and heel strikes. With Table I its sampled loop is
    /// stable below a period of about 5.9 ms.
    pub fn digital() -> Self {
        Self {
            c: 100.0,
            rho: 10.0,
            k1: 30.0,
            k2: 300.0,
            lambda: 3e-7,
        }
    }
}

/// The switching function `sw(s)` of eq. 34.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Switching {
    /// `sign(s)` (the paper); `sign(0) = 0`, derivative taken as 0.
    Sign,
    /// `sat(s / eps)`, boundary layer of half-width `eps` (rad/s).
    Sat {
        /// Boundary-layer half-width (rad/s), > 0.
        eps: f64,
    },
    /// `tanh(s / eps)` (rad/s).
    Tanh {
        /// Boundary-layer width (rad/s), > 0.
        eps: f64,
    },
}

impl Switching {
    /// The same function in the form the run loop evaluates (see [`SwitchingLaw`]).
    pub fn law(self) -> SwitchingLaw {
        match self {
            Switching::Sign => SwitchingLaw {
                kind: SwitchingKind::Sign,
                eps: 1.0,
            },
            Switching::Sat { eps } => SwitchingLaw {
                kind: SwitchingKind::Sat,
                eps,
            },
            Switching::Tanh { eps } => SwitchingLaw {
                kind: SwitchingKind::Tanh,
                eps,
            },
        }
    }

    /// Slope of `sw` at the origin (1/(rad/s)): 0 for `sign`, `1/eps` otherwise.
    pub fn slope_at_zero(self) -> f64 {
        match self {
            Switching::Sign => 0.0,
            Switching::Sat { eps } | Switching::Tanh { eps } => 1.0 / eps,
        }
    }
}

/// Which switching function a [`SwitchingLaw`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SwitchingKind {
    Sign,
    Sat,
    Tanh,
}

/// A [`Switching`] with its width stored as a number in every case (1 for `sign`, which has none).
///
/// Why not the enum itself: `Switching::Sign` has no payload, so where `Sat` and `Tanh` keep `eps`
/// a `Sign` value holds whatever bytes were there when it was built, and the compiler is free to
/// compute with `eps` ahead of the `match` (both other arms divide by it). With the enum in the
/// loop, identical `sign` scenarios (equal field for field, equal outcomes) ran 15-17 % slower or
/// not depending on where they had been built, and taking only `switching` from a fast one made a
/// slow one fast; with this law in the loop they run alike. That is how the job server came to
/// simulate about 18 % slower than the engine alone (`cargo bench -p seasim-server --bench load`).
/// The likely cost is arithmetic on a leftover bit pattern that is a subnormal `f64`; it was not
/// measured directly (no hardware counters here). A run converts once, before its loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwitchingLaw {
    kind: SwitchingKind,
    eps: f64,
}

impl SwitchingLaw {
    /// `sw(s)` as a jet (value and its two time derivatives through `s(t)`).
    #[inline(always)]
    fn jet<T: Real>(self, s: Jet<T>) -> Jet<T> {
        let eps = self.eps;
        match self.kind {
            SwitchingKind::Sign => {
                let v = if s.v.value() > 0.0 {
                    1.0
                } else if s.v.value() < 0.0 {
                    -1.0
                } else {
                    0.0
                };
                Jet::constant(v)
            }
            SwitchingKind::Sat => {
                let x = s.v.value() / eps;
                if x.abs() < 1.0 {
                    s * (1.0 / eps)
                } else {
                    Jet::constant(x.signum())
                }
            }
            SwitchingKind::Tanh => {
                let inv = 1.0 / eps;
                let y = (s.v * inv).tanh();
                let dy = (T::cst(1.0) - y * y) * inv;
                let ddy = y * -2.0 * dy * inv;
                s.compose(y, dy, ddy)
            }
        }
    }
}

/// Everything the controller computes at one instant (over `f64`, or over a [`Real`] that
/// carries derivatives with respect to the state).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput<T = f64> {
    /// Control input `U_eq` (m/s^2), eq. 46.
    pub u_eq: T,
    /// Sliding variable `s = e2 + c e1` (rad/s), eq. 30.
    pub s: T,
    /// Tracking error `e1 = phi_d - phi` (rad).
    pub e1: T,
    /// Virtual control `u_x` (m), eq. 34.
    pub u_x: T,
    /// Its exact time derivative along the nominal flow (m/s).
    pub du_x: T,
    /// Virtual control `u_1` (m/s), eq. 41.
    pub u_1: T,
    /// Its exact time derivative along the nominal flow (m/s^2).
    pub du_1: T,
    /// Control effectiveness `g(phi)` of the nominal model (rad/s^2 per m).
    pub g: T,
}

/// The controller: gains, switching function and the nominal model it believes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    /// Nominal geometry and parameters.
    pub nominal: Geometry,
    /// Gains.
    pub gains: Gains,
    /// Switching function.
    pub switching: Switching,
}

impl Controller {
    /// Compute `U_eq` for state `(phi, dphi, delta, ddelta)` and reference derivatives `r`, where
    /// `(sin_phi, cos_phi) = phi.sin_cos()` is shared with the plant.
    #[inline(always)]
    pub fn control(&self, x: [f64; 4], sin_phi: f64, cos_phi: f64, r: &RefDerivs) -> ControlOutput {
        self.control_with(self.switching.law(), x, sin_phi, cos_phi, r)
    }

    /// [`Controller::control`] with the switching function given as `law`, which must be
    /// `self.switching.law()`: a run loop converts once and passes its copy.
    ///
    /// Generic over the scalar: with `f64` it is the controller; with a [`Dual`](crate::dual::Dual)
    /// state (and a reference whose values carry their time derivatives) the same arithmetic gives
    /// `U_eq`'s exact gradient. `sign`'s derivative is 0 there as everywhere (docs/model.md section 3).
    #[inline(always)]
    pub fn control_with<T: Real>(
        &self,
        law: SwitchingLaw,
        x: [T; 4],
        sin_phi: T,
        cos_phi: T,
        r: &[T; 5],
    ) -> ControlOutput<T> {
        let [phi, dphi, delta, ddelta] = x;
        let nom = &self.nominal;
        let p = &nom.params;
        let Gains {
            c,
            rho,
            k1,
            k2,
            lambda,
        } = self.gains;
        let inv_j = 1.0 / nom.j;

        // Values first: the nominal acceleration acc = g Delta + f seeds the jets (eq. 28).
        let arm0 = nom.arm_sc(sin_phi, cos_phi);
        let g0 = arm0 * -p.k * inv_j;
        let f0 = -(dphi * p.b + sin_phi * nom.mgd3) * inv_j;
        let acc = g0 * delta + f0;

        // Jets of sin(phi), cos(phi) along phi(t) = (phi, dphi, acc).
        let dphi2 = dphi * dphi;
        let sin_j = Jet::new(sin_phi, cos_phi * dphi, -sin_phi * dphi2 + cos_phi * acc);
        let cos_j = Jet::new(cos_phi, -sin_phi * dphi, -cos_phi * dphi2 - sin_phi * acc);
        let arm = nom.arm_jet(sin_j, cos_j);
        let g = arm * (-p.k * inv_j);
        // f = -(B dphi + m g d3 sin phi) / J; its derivative brings in jerk = d(acc)/dt.
        let df = -(acc * p.b + sin_j.d * nom.mgd3) * inv_j;
        let jerk = g.d * delta + g.v * ddelta + df;
        let ddf = -(jerk * p.b + sin_j.dd * nom.mgd3) * inv_j;
        let f = Jet::new(f0, df, ddf);

        // Errors (eqs 29-30) as jets.
        let e1 = Jet::new(r[0] - phi, r[1] - dphi, r[2] - acc);
        let e2 = Jet::new(r[1] - dphi, r[2] - acc, r[3] - jerk);
        let s = e2 + c * e1;
        let ddphi_d = Jet::new(r[2], r[3], r[4]);

        // eq. 34: u_x = (rho sw(s) + ddphi_d - f + c e2) / g, with du_x and d2u_x.
        let u_x = (rho * law.jet(s) + ddphi_d - f + c * e2) / g;

        // eq. 41 (lambda-weighted): u_1 = k1 (u_x - Delta) + du_x + lambda s g,
        // and its derivative du_1 = k1 (du_x - dDelta) + d2u_x + lambda (ds g + s dg).
        let u_1 = (u_x.v - delta) * k1 + u_x.d + s.v * lambda * g.v;
        let du_1 = (u_x.d - ddelta) * k1 + u_x.dd + (s.d * g.v + s.v * g.d) * lambda;

        // eq. 46 with g2 = 1: U_eq = omega^2 Delta + F_R / m_s + k2 (u_1 - dDelta) + du_1 + (u_x - Delta).
        let f_r = sin_phi * nom.mgd3 / arm.v;
        let u_eq = delta * nom.omega2 + f_r / p.m_s + (u_1 - ddelta) * k2 + du_1 + (u_x.v - delta);

        ControlOutput {
            u_eq,
            s: s.v,
            e1: e1.v,
            u_x: u_x.v,
            du_x: u_x.d,
            u_1,
            du_1,
            g: g.v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PlantParams;

    #[test]
    fn the_law_is_the_switching_function_bit_for_bit() {
        let r = [0.2, -0.3, 1.5, -4.0, 9.0];
        for switching in [
            Switching::Sign,
            Switching::Sat { eps: 0.05 },
            Switching::Tanh { eps: 1e-3 },
        ] {
            let ctrl = Controller {
                nominal: Geometry::new(PlantParams::default()),
                gains: Gains::default(),
                switching,
            };
            // States on both sides of s = 0 and inside the boundary layers.
            for (i, x) in [
                [0.1_f64, 0.2, 1e-4, 0.0],
                [0.25, -0.3, -2e-4, 0.01],
                [0.2, -0.3, 0.0, 0.0],
            ]
            .into_iter()
            .enumerate()
            {
                let (s, c) = x[0].sin_cos();
                let a = ctrl.control(x, s, c, &r);
                let b = ctrl.control_with(switching.law(), x, s, c, &r);
                assert_eq!(a, b, "{switching:?}, state {i}");
                assert!(a.u_eq.is_finite());
            }
        }
        assert_eq!(Switching::Sign.law().eps, 1.0);
        assert_eq!(Switching::Sat { eps: 0.05 }.law().kind, SwitchingKind::Sat);
        assert_eq!(Switching::Tanh { eps: 2.0 }.law().eps, 2.0);
    }
}
