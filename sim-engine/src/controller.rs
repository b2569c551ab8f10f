//! The backstepping sliding-mode controller (eqs 28-46, as MODEL.md section 3 resolves them).
//!
//! The controller only knows its *nominal* model ([`Geometry`] of the nominal parameters) and assumes
//! zero disturbance. Its virtual controls' time derivatives `du_x` and `du_1` are exact: one pass of
//! second-order [`Jet`]s along the nominal flow
//! `(t, phi, dphi, Delta) -> (1, dphi, g(phi) Delta + f(phi, dphi), dDelta)`.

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
    /// `sw(s)` as a jet (value and its two time derivatives through `s(t)`).
    #[inline(always)]
    fn jet(self, s: Jet) -> Jet {
        match self {
            Switching::Sign => {
                let v = if s.v > 0.0 {
                    1.0
                } else if s.v < 0.0 {
                    -1.0
                } else {
                    0.0
                };
                Jet::constant(v)
            }
            Switching::Sat { eps } => {
                let x = s.v / eps;
                if x.abs() < 1.0 {
                    s * (1.0 / eps)
                } else {
                    Jet::constant(x.signum())
                }
            }
            Switching::Tanh { eps } => {
                let inv = 1.0 / eps;
                let y = (s.v * inv).tanh();
                let dy = (1.0 - y * y) * inv;
                let ddy = -2.0 * y * dy * inv;
                s.compose(y, dy, ddy)
            }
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

/// Everything the controller computes at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput {
    /// Control input `U_eq` (m/s^2), eq. 46.
    pub u_eq: f64,
    /// Sliding variable `s = e2 + c e1` (rad/s), eq. 30.
    pub s: f64,
    /// Tracking error `e1 = phi_d - phi` (rad).
    pub e1: f64,
    /// Virtual control `u_x` (m), eq. 34.
    pub u_x: f64,
    /// Its exact time derivative along the nominal flow (m/s).
    pub du_x: f64,
    /// Virtual control `u_1` (m/s), eq. 41.
    pub u_1: f64,
    /// Its exact time derivative along the nominal flow (m/s^2).
    pub du_1: f64,
    /// Control effectiveness `g(phi)` of the nominal model (rad/s^2 per m).
    pub g: f64,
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
        let g0 = -p.k * arm0 * inv_j;
        let f0 = -(p.b * dphi + nom.mgd3 * sin_phi) * inv_j;
        let acc = g0 * delta + f0;

        // Jets of sin(phi), cos(phi) along phi(t) = (phi, dphi, acc).
        let dphi2 = dphi * dphi;
        let sin_j = Jet::new(sin_phi, cos_phi * dphi, -sin_phi * dphi2 + cos_phi * acc);
        let cos_j = Jet::new(cos_phi, -sin_phi * dphi, -cos_phi * dphi2 - sin_phi * acc);
        let arm = nom.arm_jet(sin_j, cos_j);
        let g = arm * (-p.k * inv_j);
        // f = -(B dphi + m g d3 sin phi) / J; its derivative brings in jerk = d(acc)/dt.
        let df = -(p.b * acc + nom.mgd3 * sin_j.d) * inv_j;
        let jerk = g.d * delta + g.v * ddelta + df;
        let ddf = -(p.b * jerk + nom.mgd3 * sin_j.dd) * inv_j;
        let f = Jet::new(f0, df, ddf);

        // Errors (eqs 29-30) as jets.
        let e1 = Jet::new(r[0] - phi, r[1] - dphi, r[2] - acc);
        let e2 = Jet::new(r[1] - dphi, r[2] - acc, r[3] - jerk);
        let s = e2 + c * e1;
        let ddphi_d = Jet::new(r[2], r[3], r[4]);

        // eq. 34: u_x = (rho sw(s) + ddphi_d - f + c e2) / g, with du_x and d2u_x.
        let u_x = (rho * self.switching.jet(s) + ddphi_d - f + c * e2) / g;

        // eq. 41 (lambda-weighted): u_1 = k1 (u_x - Delta) + du_x + lambda s g,
        // and its derivative du_1 = k1 (du_x - dDelta) + d2u_x + lambda (ds g + s dg).
        let u_1 = k1 * (u_x.v - delta) + u_x.d + lambda * s.v * g.v;
        let du_1 = k1 * (u_x.d - ddelta) + u_x.dd + lambda * (s.d * g.v + s.v * g.d);

        // eq. 46 with g2 = 1: U_eq = omega^2 Delta + F_R / m_s + k2 (u_1 - dDelta) + du_1 + (u_x - Delta).
        let f_r = nom.mgd3 * sin_phi / arm.v;
        let u_eq = nom.omega2 * delta + f_r / p.m_s + k2 * (u_1 - ddelta) + du_1 + (u_x.v - delta);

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
