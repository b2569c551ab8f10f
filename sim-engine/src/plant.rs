//! The reduced plant (docs/model.md section 2): the link of eq. 7 driven through the SEA spring, and the
//! spring's deflection of eq. 25 driven by the control input `U_eq`.
//!
//! One definition serves every run loop: the continuous closed loop evaluates the controller at each
//! stage and hands its `U_eq` here, the sampled one hands the value its zero-order hold keeps.

use crate::dual::Real;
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
        X::from(self.rate([x[0], x[1], x[2], x[3]], sin_phi, cos_phi, tau_d, u_eq))
    }

    /// [`Plant::derivative`] over any [`Real`]: with [`Dual`](crate::dual::Dual)s it carries the
    /// derivatives of the rates with respect to whatever the inputs were seeded with.
    #[inline(always)]
    pub fn rate<T: Real>(&self, x: [T; 4], sin_phi: T, cos_phi: T, tau_d: T, u_eq: T) -> [T; 4] {
        let [_, dphi, delta, ddelta] = x;
        let p = &self.geometry;
        let arm = p.arm_sc(sin_phi, cos_phi);
        let gravity = sin_phi * p.mgd3;
        let ddphi = self.link_acceleration(dphi, delta, arm, gravity, tau_d);
        // eq. 25 with F_R = m g d3 sin(phi) / arm(phi) (eq. 5).
        let dddelta = delta * -p.omega2 + u_eq - gravity / arm * self.inv_ms;
        [dphi, ddphi, ddelta, dddelta]
    }

    /// The link's `ddphi` (eq. 7 with `tau_SEA = -k Delta arm(phi)`, eq. 26) at rate `dphi`,
    /// deflection `delta`, moment arm `arm`, gravity torque `gravity = m g d3 sin(phi)` and
    /// disturbance `tau_d`.
    #[inline(always)]
    pub fn link_acceleration<T: Real>(&self, dphi: T, delta: T, arm: T, gravity: T, tau_d: T) -> T {
        let p = &self.geometry.params;
        (-gravity - dphi * p.b + tau_d - delta * p.k * arm) * self.inv_j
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

/// The SEA's motor and drive (docs/model.md section 5; defaults: the paper's identification). The
/// controller's voltage law uses the same values. With the `serde` feature a scenario's
/// `plant.motor` reads into it, fields left out taking their defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(deny_unknown_fields, default)
)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct MotorParams {
    /// Armature resistance `R` (ohm), default 5.56.
    pub r_ohm: f64,
    /// Armature inductance `L_m` (H), default 4.6e-3.
    pub l_h: f64,
    /// Torque constant `K_T` (N m/A), default 0.202.
    pub k_t: f64,
    /// Back-EMF constant `K_EMF` (V s/rad), default 0.202.
    pub k_emf: f64,
    /// Motor viscous friction `B_M` (N m s/rad), default 16.5e-5.
    pub b_m: f64,
    /// Equivalent inertia at the motor `J_eq` (kg m^2), default 1.574e-4.
    pub j_eq: f64,
    /// Drive ratio `N = 2 pi n / l` (motor rad per m of nut travel), default 1308.
    pub n_rad_m: f64,
    /// Gear and screw efficiency `eta` (the product), in (0, 1], default 1.
    pub eta: f64,
    /// Supply limit: `V_in` is clipped to `+-v_max` (V); `None` (left out): no limit.
    #[cfg_attr(feature = "serde", serde(skip_serializing_if = "Option::is_none"))]
    pub v_max: Option<f64>,
}

impl Default for MotorParams {
    fn default() -> Self {
        Self {
            r_ohm: 5.56,
            l_h: 4.6e-3,
            k_t: 0.202,
            k_emf: 0.202,
            b_m: 16.5e-5,
            j_eq: 1.574e-4,
            n_rad_m: 1308.0,
            eta: 1.0,
            v_max: None,
        }
    }
}

/// The electromechanical plant's state `(phi, dphi, X_0, v_0, I)` (rad, rad/s, m, m/s, A).
pub type Xe = State<5>;

/// The electromechanical plant (docs/model.md section 5): the link of eq. 7, the spring between the
/// output point C and the ball screw's nut, the nut driven through the screw by the DC motor
/// (eqs 9, 13, 14). `X_C = L(phi) - L(0)` is C's travel along the actuator from the hanging pose,
/// `Delta = X_C - X_0`, `F_SEA = -k Delta`, the load torque on the motor `T_L = F_SEA / (N eta)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Electromechanical {
    /// The link and spring.
    pub link: Plant,
    /// Motor and drive.
    pub motor: MotorParams,
    /// `L(0)`, the actuator's length hanging (m).
    length_zero: f64,
}

impl Electromechanical {
    /// The plant of `link` driven by `motor`.
    pub fn new(link: Plant, motor: MotorParams) -> Self {
        Self {
            link,
            motor,
            length_zero: link.geometry.sea_length(0.0),
        }
    }

    /// The reduced plant's view of the state, `(phi, dphi, Delta, dDelta)`: `dX_C/dt` is
    /// `arm(phi) dphi` (the arm is `dL/dphi`).
    #[inline(always)]
    pub fn joint(&self, x: &Xe) -> X {
        let g = &self.link.geometry;
        let (s, c) = x[0].sin_cos();
        let x_c = g.length_sq(s, c).sqrt() - self.length_zero;
        X::new(x[0], x[1], x_c - x[2], g.arm_sc(s, c) * x[1] - x[3])
    }

    /// The state that has the reduced view `x` with the nut at rest relative to its load: the
    /// current that balances the load torque and friction (`dv_0 = 0`).
    pub fn initial(&self, x: &X) -> Xe {
        let g = &self.link.geometry;
        let m = &self.motor;
        let phi = x[0];
        let x_c = g.sea_length(phi) - self.length_zero;
        let v0 = g.arm(phi) * x[1] - x[3];
        let t_l = -g.params.k * x[2] / (m.n_rad_m * m.eta);
        let current = (t_l + m.b_m * m.n_rad_m * v0) / m.k_t;
        Xe::new(phi, x[1], x_c - x[2], v0, current)
    }

    /// `dx/dt` under the input voltage `v_in` (V) and disturbance torque `tau_d` (N m).
    #[inline(always)]
    pub fn derivative(&self, x: &Xe, tau_d: f64, v_in: f64) -> Xe {
        let g = &self.link.geometry;
        let m = &self.motor;
        let (dphi, v0, current) = (x[1], x[3], x[4]);
        let (s, c) = x[0].sin_cos();
        let delta = g.length_sq(s, c).sqrt() - self.length_zero - x[2];
        let arm = g.arm_sc(s, c);
        let ddphi = self
            .link
            .link_acceleration(dphi, delta, arm, g.mgd3 * s, tau_d);
        // eq. 13: the spring's force on the nut, as a torque at the motor.
        let t_l = -g.params.k * delta / (m.n_rad_m * m.eta);
        let omega_m = m.n_rad_m * v0;
        // eq. 14 and eq. 9.
        let dv0 = (m.k_t * current - t_l - m.b_m * omega_m) / (m.j_eq * m.n_rad_m);
        let di = (v_in - m.r_ohm * current - m.k_emf * omega_m) / m.l_h;
        Xe::new(dphi, ddphi, v0, dv0, di)
    }
}

/// The controller's voltage law (docs/model.md section 5, eqs 17 and 23): `U_eq` from the reduced
/// model becomes `U_v = a v_0 - U_eq` and `V_in = b U_v + (R T_L + L_m dT_L) / K_T`, with
/// `a = (B_M R + K_EMF K_T) / (R J_eq + L_m B_M)`, `b = N (R J_eq + L_m B_M) / K_T`. `v_0`, `T_L` and
/// `dT_L` come from the reading of `(phi, dphi, Delta, dDelta)` and the nominal spring and arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Motor and drive.
    pub motor: MotorParams,
    /// The nominal geometry (arm and spring).
    pub nominal: crate::params::Geometry,
    a: f64,
    b: f64,
}

impl Drive {
    /// The voltage law of `motor` with the `nominal` model.
    pub fn new(motor: MotorParams, nominal: crate::params::Geometry) -> Self {
        let m = &motor;
        let den = m.r_ohm * m.j_eq + m.l_h * m.b_m;
        Self {
            motor,
            nominal,
            a: (m.b_m * m.r_ohm + m.k_emf * m.k_t) / den,
            b: m.n_rad_m * den / m.k_t,
        }
    }

    /// `(a, b)` of eq. 23 (1/s, V s^2/m).
    pub fn coefficients(&self) -> (f64, f64) {
        (self.a, self.b)
    }

    /// `V_in` (V) for the reading `y` and the reduced model's input `u_eq`, clipped to the supply.
    #[inline(always)]
    pub fn voltage(&self, y: [f64; 4], u_eq: f64) -> f64 {
        let m = &self.motor;
        let [phi, dphi, delta, ddelta] = y;
        let k = self.nominal.params.k;
        let v0 = self.nominal.arm(phi) * dphi - ddelta;
        let t_l = -k * delta / (m.n_rad_m * m.eta);
        let dt_l = -k * ddelta / (m.n_rad_m * m.eta);
        let u_v = self.a * v0 - u_eq;
        let v = self.b * u_v + (m.r_ohm * t_l + m.l_h * dt_l) / m.k_t;
        match m.v_max {
            Some(v_max) => v.clamp(-v_max, v_max),
            None => v,
        }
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
