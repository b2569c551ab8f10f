//! The baseline controller: a cascaded PID, the design a team would build without the paper.
//!
//! Outer loop, joint angle: a PID on `e1 = phi_d - phi` plus the nominal gravity torque gives the
//! joint torque wanted,
//!
//! ```text
//! tau = kp e1 + kd e2 + clamp(ki I, +-integral_limit_nm) + m g d3 sin(phi),   dI/dt = e1,
//! ```
//!
//! the SEA force that makes it through the moment arm, `F = tau / arm(phi)`, and the deflection
//! that gives that force, `Delta_d = -F / k` (eq. 26). Inner loop, deflection: a PD on
//! `Delta_d - Delta` with the spring's own dynamics of eq. 25 fed forward,
//!
//! ```text
//! U_eq = omega^2 Delta_d + F_R(phi) / m_s + kp_delta (Delta_d - Delta) - kd_delta dDelta,
//! ```
//!
//! so that with the nominal model right the deflection obeys
//! `ddDelta = -(omega^2 + kp_delta) (Delta - Delta_d) - kd_delta dDelta`: a second-order loop at
//! `sqrt(omega^2 + kp_delta)`, which must be well above the outer loop's bandwidth. All model terms
//! are the nominal ones, as the sliding-mode law's are.
//!
//! Anti-windup is conditional integration: the integral stops growing while its term is at
//! `+-integral_limit_nm` and the error would push it further, and its term is clamped there.

use crate::controller::ControlOutput;
use crate::params::Geometry;
use crate::reference::RefDerivs;

/// Gains of the cascaded PID.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// Proportional gain on the angle error (N m/rad), >= 0.
    pub kp: f64,
    /// Integral gain (N m/(rad s)), >= 0.
    pub ki: f64,
    /// Derivative gain on the rate error (N m s/rad), >= 0.
    pub kd: f64,
    /// Inner-loop stiffness on the deflection error (1/s^2), >= 0.
    pub kp_delta: f64,
    /// Inner-loop damping on the deflection rate (1/s), >= 0.
    pub kd_delta: f64,
    /// Largest torque the integral term may contribute (N m), >= 0: the anti-windup limit.
    pub integral_limit_nm: f64,
}

impl Default for PidGains {
    /// An outer loop near 30 rad/s on the link's inertia `J = 0.0055 kg m^2` (`kp = J 30^2`,
    /// `kd = 2 J 30`, `ki = kp 3 /s`) and an inner loop near 300 rad/s
    /// (`omega^2 + kp_delta = 300^2`, damping ratio 0.7).
    fn default() -> Self {
        Self {
            kp: 5.0,
            ki: 15.0,
            kd: 0.33,
            kp_delta: 80_000.0,
            kd_delta: 420.0,
            integral_limit_nm: 1.0,
        }
    }
}

/// The cascaded PID with the nominal model it compensates with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    /// Nominal geometry and parameters.
    pub nominal: Geometry,
    /// Gains.
    pub gains: PidGains,
}

impl Pid {
    /// `U_eq` (and what led to it) for the measured state `x = (phi, dphi, Delta, dDelta)`,
    /// reference derivatives `r` and the error integral `integral` (rad s). In the output `u_x` is
    /// the deflection wanted `Delta_d` (m), `s` the rate error `e2` (rad/s), `u_1` the integral
    /// term (N m).
    #[inline]
    pub fn output(&self, x: [f64; 4], r: &RefDerivs, integral: f64) -> ControlOutput {
        let [phi, dphi, delta, ddelta] = x;
        let nom = &self.nominal;
        let p = &nom.params;
        let gs = &self.gains;
        let (sin_phi, cos_phi) = phi.sin_cos();
        let e1 = r[0] - phi;
        let e2 = r[1] - dphi;
        let i_term = self.integral_term(integral);
        let gravity = nom.mgd3 * sin_phi;
        let tau = gs.kp * e1 + gs.kd * e2 + i_term + gravity;
        let arm = nom.arm_sc(sin_phi, cos_phi);
        // eq. 26: tau_SEA = F_SEA arm, F_SEA = -k Delta.
        let delta_d = -tau / (arm * p.k);
        let f_r = gravity / arm;
        let u_eq = nom.omega2 * delta_d + f_r / p.m_s + gs.kp_delta * (delta_d - delta)
            - gs.kd_delta * ddelta;
        ControlOutput {
            u_eq,
            s: e2,
            e1,
            u_x: delta_d,
            du_x: 0.0,
            u_1: i_term,
            du_1: 0.0,
            g: -p.k * arm / nom.j,
        }
    }

    /// The integral's term, `ki I` clamped to the anti-windup limit (N m).
    #[inline]
    pub fn integral_term(&self, integral: f64) -> f64 {
        let lim = self.gains.integral_limit_nm;
        (self.gains.ki * integral).clamp(-lim, lim)
    }

    /// `dI/dt`: the error `e1`, except that it is 0 while the integral term is at its limit and
    /// `e1` would push it further (conditional integration).
    #[inline]
    pub fn integral_rate(&self, integral: f64, e1: f64) -> f64 {
        let term = self.gains.ki * integral;
        let lim = self.gains.integral_limit_nm;
        if (term >= lim && e1 > 0.0) || (term <= -lim && e1 < 0.0) {
            0.0
        } else {
            e1
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::PlantParams;

    fn pid() -> Pid {
        Pid {
            nominal: Geometry::new(PlantParams::default()),
            gains: PidGains::default(),
        }
    }

    /// At rest on the reference the PID asks for exactly the deflection that holds the link
    /// against gravity, and the input that keeps the spring there.
    #[test]
    fn on_the_reference_it_holds_the_static_deflection() {
        let c = pid();
        let phi = 0.3;
        let delta = -c.nominal.f_r(phi) / c.nominal.params.k;
        let out = c.output([phi, 0.0, delta, 0.0], &[phi, 0.0, 0.0, 0.0, 0.0], 0.0);
        assert!((out.u_x - delta).abs() < 1e-15, "{out:?}");
        // The reduced plant's dDelta'' = -omega^2 Delta + U - F_R / m_s is then 0.
        let dd = -c.nominal.omega2 * delta + out.u_eq - c.nominal.f_r(phi) / c.nominal.params.m_s;
        assert!(dd.abs() < 1e-9, "{dd}");
    }

    #[test]
    fn the_integral_is_clamped_and_stops_winding_up() {
        let c = pid();
        let lim = c.gains.integral_limit_nm;
        let at_limit = lim / c.gains.ki;
        assert_eq!(c.integral_term(10.0 * at_limit), lim);
        assert_eq!(c.integral_term(-10.0 * at_limit), -lim);
        assert_eq!(c.integral_rate(at_limit, 0.1), 0.0);
        assert_eq!(c.integral_rate(at_limit, -0.1), -0.1);
        assert_eq!(c.integral_rate(-at_limit, -0.1), 0.0);
        assert_eq!(c.integral_rate(0.0, 0.1), 0.1);
    }
}
