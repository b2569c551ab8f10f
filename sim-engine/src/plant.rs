//! The reduced plant (MODEL.md section 2): the link of eq. 7 driven through the SEA spring, and the
//! spring's deflection of eq. 25 driven by the control input `U_eq`.
//!
//! One definition serves every run loop: the continuous closed loop evaluates the controller at each
//! stage and hands its `U_eq` here, the sampled one hands the value its zero-order hold keeps.

use crate::integrator::State;
use crate::params::Geometry;
use nalgebra::Matrix4;

/// The reduced plant's state `x = (phi, dphi, Delta, dDelta)` (rad, rad/s, m, m/s).
pub type X = State<4>;

/// The true reduced plant, with the reciprocals its right-hand side divides by computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    /// Geometry and parameters.
    pub geometry: Geometry,
    /// `1 / J` (1/(kg m^2)).
    inv_j: f64,
    /// `1 / m_s` (1/kg).
    inv_ms: f64,
}

impl Plant {
    /// The plant of `geometry`.
    pub fn new(geometry: Geometry) -> Self {
        Self {
            geometry,
            inv_j: 1.0 / geometry.j,
            inv_ms: 1.0 / geometry.params.m_s,
        }
    }

    /// `dx/dt` at state `x` under input `u_eq` (m/s^2) and disturbance torque `tau_d` (N m), where
    /// `(sin_phi, cos_phi) = x[0].sin_cos()` is shared with the caller.
    #[inline(always)]
    pub fn derivative(&self, x: &X, sin_phi: f64, cos_phi: f64, tau_d: f64, u_eq: f64) -> X {
        let (dphi, delta, ddelta) = (x[1], x[2], x[3]);
        let p = &self.geometry;
        let arm = p.arm_sc(sin_phi, cos_phi);
        let gravity = p.mgd3 * sin_phi;
        // eq. 7 with tau_SEA = -k Delta arm(phi) (eq. 26).
        let ddphi = (-gravity - p.params.b * dphi + tau_d - p.params.k * delta * arm) * self.inv_j;
        // eq. 25 with F_R = m g d3 sin(phi) / arm(phi) (eq. 5).
        let dddelta = -p.omega2 * delta + u_eq - gravity / arm * self.inv_ms;
        X::new(dphi, ddphi, ddelta, dddelta)
    }

    /// The deflection that holds the link still at `phi` against gravity: `-F_R(phi) / k` (m).
    pub fn static_deflection(&self, phi: f64) -> f64 {
        -self.geometry.f_r(phi) / self.geometry.params.k
    }

    /// `d(dx/dt)/dx` at `x` with the input held (it enters additively, so the Jacobian does not
    /// depend on it), by central differences: the right-hand side is smooth in the state.
    pub fn jacobian(&self, x: &X) -> Matrix4<f64> {
        let mut a = Matrix4::zeros();
        for j in 0..4 {
            let h = STATE_STEPS[j];
            let f = |sign: f64| {
                let mut y = *x;
                y[j] += sign * h;
                let (s, c) = y[0].sin_cos();
                self.derivative(&y, s, c, 0.0, 0.0)
            };
            let col = (f(1.0) - f(-1.0)) / (2.0 * h);
            a.set_column(j, &col);
        }
        a
    }
}

/// Central-difference steps per state component, small against the scale each one moves on
/// (rad, rad/s, m, m/s).
pub(crate) const STATE_STEPS: [f64; 4] = [1e-6, 1e-5, 1e-9, 1e-7];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PlantParams;

    /// The Jacobian's entries that have closed forms: `dphi' / dphi = 1`,
    /// `dphi'' / dphi = -B / J`, `dphi'' / dDelta = -k arm / J`, `dDelta'' / dDelta = -omega^2`.
    #[test]
    fn jacobian_has_the_closed_form_entries() {
        let plant = Plant::new(Geometry::new(PlantParams::default()));
        let g = plant.geometry;
        let phi = 0.3;
        let x = X::new(phi, 0.2, plant.static_deflection(phi), 0.0);
        let a = plant.jacobian(&x);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
        assert!(close(a[(0, 1)], 1.0));
        assert!(close(a[(1, 1)], -g.params.b / g.j));
        assert!(close(a[(1, 2)], -g.params.k * g.arm(phi) / g.j));
        assert!(close(a[(3, 3)], 0.0));
        assert!(close(a[(3, 2)], -g.omega2));
        // At the static deflection the link is balanced: no acceleration.
        let (s, c) = phi.sin_cos();
        let f = plant.derivative(&X::new(phi, 0.0, x[2], 0.0), s, c, 0.0, 0.0);
        assert!(f[1].abs() < 1e-9, "{f}");
    }
}
