//! Physical and geometric parameters (docs/model.md section 1, Table I) and the geometry derived from them.
//!
//! The plant and the controller each hold their own [`PlantParams`]: the controller's copy is the
//! *nominal* model, so that parameter uncertainty is studied by making the two differ.

use crate::dual::Real;
use crate::jet::Jet;

/// Physical and geometric parameters of the hip joint and its SEA. Defaults are Table I.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantParams {
    /// Link mass, lumped at F (kg).
    pub m: f64,
    /// Joint viscous friction `B` (N m s/rad).
    pub b: f64,
    /// SEA spring stiffness (N/m).
    pub k: f64,
    /// SEA output mass `m_s` in eq. 25 (kg); the paper reuses `m`.
    pub m_s: f64,
    /// |CD| (m).
    pub d1: f64,
    /// |DF| (m).
    pub d2: f64,
    /// |FE| (m).
    pub d3: f64,
    /// |EA| (m).
    pub d4: f64,
    /// |AB| (m).
    pub d5: f64,
    /// Gravitational acceleration (m/s^2).
    pub g: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            m: 2.0,
            b: 0.5,
            k: 20_000.0,
            m_s: 2.0,
            d1: 0.0280,
            d2: 0.0525,
            d3: 0.0525,
            d4: 0.0350,
            d5: 0.1180,
            g: 9.81,
        }
    }
}

/// Everything derived from [`PlantParams`] that the right-hand side needs, computed once.
///
/// With `theta = phi - alpha` and the pelvis point `B = (-d5, d4)`, the SEA length of eq. 3 expands
/// (angle addition) into a form linear in `sin phi` and `cos phi`:
///
/// `L^2 = l0 + p sin(phi) + q cos(phi)`, with `l0 = d4^2 + d5^2 + d6^2`,
/// `p = 2 d6 (d5 cos(alpha) + d4 sin(alpha))`, `q = 2 d6 (d4 cos(alpha) - d5 sin(alpha))`,
///
/// and the moment-arm numerator `d6 d7 cos(theta + sigma_g) = d6 (d5 cos(theta) - d4 sin(theta))`
/// becomes `(p cos(phi) - q sin(phi)) / 2`, which is `d(L^2)/dphi / 2`: the moment arm is `dL/dphi`,
/// as virtual work requires. One `sin_cos(phi)` then serves the whole right-hand side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// The parameters this was derived from.
    pub params: PlantParams,
    /// |EC| (m).
    pub d6: f64,
    /// |EB| (m).
    pub d7: f64,
    /// Angle between ED and EC (rad).
    pub alpha: f64,
    /// The paper's geometric `sigma` of eqs 4 and 26 (rad).
    pub sigma_g: f64,
    /// Link inertia about E, `J = m d3^2` (kg m^2).
    pub j: f64,
    /// Gravity torque amplitude `m g d3` (N m).
    pub mgd3: f64,
    /// SEA natural frequency squared, `omega^2 = k / m_s` (1/s^2).
    pub omega2: f64,
    l0: f64,
    p: f64,
    q: f64,
}

impl Geometry {
    /// Derive the geometry (docs/model.md section 1).
    pub fn new(params: PlantParams) -> Self {
        let PlantParams {
            m,
            k,
            m_s,
            d1,
            d2,
            d3,
            d4,
            d5,
            g,
            ..
        } = params;
        let d6 = d1.hypot(d2 + d3);
        let d7 = d4.hypot(d5);
        let alpha = (d1 / (d2 + d3)).atan();
        let sigma_g = (d4 / d5).atan();
        let (sa, ca) = alpha.sin_cos();
        Self {
            params,
            d6,
            d7,
            alpha,
            sigma_g,
            j: m * d3 * d3,
            mgd3: m * g * d3,
            omega2: k / m_s,
            l0: d4 * d4 + d5 * d5 + d6 * d6,
            p: 2.0 * d6 * (d5 * ca + d4 * sa),
            q: 2.0 * d6 * (d4 * ca - d5 * sa),
        }
    }

    /// SEA length `L(theta)` at joint angle `phi` (eq. 3), m.
    pub fn sea_length(&self, phi: f64) -> f64 {
        let (s, c) = phi.sin_cos();
        self.length_sq(s, c).sqrt()
    }

    /// `L^2` from `sin phi`, `cos phi` (m^2).
    #[inline(always)]
    pub fn length_sq<T: Real>(&self, sin_phi: T, cos_phi: T) -> T {
        sin_phi * self.p + self.l0 + cos_phi * self.q
    }

    /// Moment-arm numerator `d6 d7 cos(theta + sigma_g)` from `sin phi`, `cos phi` (m^2).
    #[inline(always)]
    pub fn arm_numerator<T: Real>(&self, sin_phi: T, cos_phi: T) -> T {
        (cos_phi * self.p - sin_phi * self.q) * 0.5
    }

    /// Moment arm `arm(phi) = d6 d7 cos(theta + sigma_g) / L(theta)` from `sin phi`, `cos phi` (m).
    #[inline(always)]
    pub fn arm_sc<T: Real>(&self, sin_phi: T, cos_phi: T) -> T {
        self.arm_numerator(sin_phi, cos_phi) / self.length_sq(sin_phi, cos_phi).sqrt()
    }

    /// Moment arm at `phi` (m).
    pub fn arm(&self, phi: f64) -> f64 {
        let (s, c) = phi.sin_cos();
        self.arm_sc(s, c)
    }

    /// The arm as a time jet, from jets of `sin phi` and `cos phi`.
    #[inline(always)]
    pub fn arm_jet<T: Real>(&self, sin_phi: Jet<T>, cos_phi: Jet<T>) -> Jet<T> {
        let l2 = Jet::constant(self.l0) + self.p * sin_phi + self.q * cos_phi;
        let num = 0.5 * (self.p * cos_phi - self.q * sin_phi);
        num / l2.sqrt()
    }

    /// Control effectiveness `g(phi) = -k arm(phi) / J` (rad/s^2 per m of Delta), docs/model.md section 3.
    pub fn g_of(&self, phi: f64) -> f64 {
        -self.params.k * self.arm(phi) / self.j
    }

    /// Gravity-balancing SEA force `F_R(phi) = m g d3 sin(phi) / arm(phi)` (eq. 5), N.
    pub fn f_r(&self, phi: f64) -> f64 {
        let (s, c) = phi.sin_cos();
        self.mgd3 * s / self.arm_sc(s, c)
    }

    /// Planar positions of the linkage points at joint angle `phi`, m (x forward, y up, E at origin).
    pub fn linkage(&self, phi: f64) -> Linkage {
        let p = &self.params;
        let theta = phi - self.alpha;
        let (sp, cp) = phi.sin_cos();
        // ED runs along the leg direction (sin phi, -cos phi); D is at |ED| = d2 + d3.
        let ed = p.d2 + p.d3;
        Linkage {
            a: [0.0, p.d4],
            b: [-p.d5, p.d4],
            e: [0.0, 0.0],
            f: [p.d3 * sp, -p.d3 * cp],
            d: [ed * sp, -ed * cp],
            c: [self.d6 * theta.sin(), -self.d6 * theta.cos()],
        }
    }
}

/// Positions of the linkage points (m), for drawing the leg.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linkage {
    /// Pelvis point A.
    pub a: [f64; 2],
    /// Pelvis point B, where the SEA is anchored.
    pub b: [f64; 2],
    /// Hip joint E.
    pub e: [f64; 2],
    /// Lumped mass F.
    pub f: [f64; 2],
    /// Corner D of the L-shaped link.
    pub d: [f64; 2],
    /// SEA attachment C.
    pub c: [f64; 2],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    /// The derived values docs/model.md lists for Table I.
    #[test]
    fn table_one_derived_values() {
        let g = Geometry::new(PlantParams::default());
        assert!(close(g.d6, 0.108669, 1e-6), "d6 {}", g.d6);
        assert!(close(g.d7, 0.123081, 1e-6), "d7 {}", g.d7);
        assert!(close(g.alpha, 0.260602, 1e-6), "alpha {}", g.alpha);
        assert!(close(g.sigma_g, 0.288344, 1e-6), "sigma_g {}", g.sigma_g);
        assert!(close(g.j, 0.0055125, 1e-12));
        assert!(close(g.arm(0.0), 0.0803325, 1e-7), "arm(0) {}", g.arm(0.0));
        assert!(close(g.sea_length(0.0), 0.166433, 1e-6));
        assert!(close(g.omega2, 10_000.0, 1e-9));
    }

    /// The expanded forms agree with the paper's eq. 3 and eq. 26 written directly, and the SEA length
    /// is the distance B-C of the drawn linkage.
    #[test]
    fn expanded_forms_match_the_paper() {
        let g = Geometry::new(PlantParams::default());
        let p = g.params;
        for i in 0..50 {
            let phi = -1.0 + 0.04 * f64::from(i);
            let theta = phi - g.alpha;
            let l_eq3 = (p.d4 * p.d4
                + p.d5 * p.d5
                + g.d6 * g.d6
                + 2.0 * g.d6 * (p.d5 * theta.sin() + p.d4 * theta.cos()))
            .sqrt();
            assert!(close(g.sea_length(phi), l_eq3, 1e-14));
            let arm_eq26 =
                g.d6 * g.d7 * (phi + g.sigma_g + std::f64::consts::FRAC_PI_2 - g.alpha).sin()
                    / l_eq3;
            assert!(close(g.arm(phi), arm_eq26, 1e-14));
            let lk = g.linkage(phi);
            let bc = (lk.c[0] - lk.b[0]).hypot(lk.c[1] - lk.b[1]);
            assert!(close(bc, l_eq3, 1e-14));
            // The arm is dL/dphi (virtual work).
            let h = 1e-6;
            let dl = (g.sea_length(phi + h) - g.sea_length(phi - h)) / (2.0 * h);
            assert!(close(g.arm(phi), dl, 1e-9));
        }
    }
}
