//! The controller as a digital controller (docs/model.md section 6): it reads the state at the sample
//! instants `t_k = k T`, through sensors with seeded white noise, and holds its output `U_eq` over
//! `[t_k, t_k + T)` (zero-order hold) while the plant moves on.
//!
//! # The period's stability range
//!
//! Frozen at a point `x*` where the link rests at `phi*` against gravity (`dphi = 0`, `Delta` the
//! static deflection, the reference still at `phi*`), the plant with its input held is
//! `dx = A x + b u` (`A` its Jacobian, `b = e_4`: `U_eq` drives `dDelta`) and the controller is
//! `u = K x` (`K` the gradient of `U_eq`; `sign` switching has slope 0 and drops out, `sat` and
//! `tanh` have slope `rho / eps`). Exact discretisation over one period with the input held gives
//!
//! ```text
//! x_{k+1} = M x_k,   M = exp(A T) + Psi(T) b K,   Psi(T) = int_0^T exp(A tau) dtau,
//! ```
//!
//! and since `exp(A T) = I + A Psi(T)` and `A` commutes with `Psi`,
//!
//! ```text
//! M = I + T N,   N = phi_1(A T) A_cl,   phi_1(A T) = Psi(T) / T,   A_cl = A + b K,
//! ```
//!
//! where `A_cl` is the continuous closed loop's matrix. The sampled loop is stable when every
//! eigenvalue `nu` of `N` has `|1 + T nu| < 1`, that is `2 Re(nu) + T |nu|^2 < 0`. Written this way
//! the test keeps its precision at periods far below the plant's time scales, where every
//! eigenvalue of `M` is within `1e-10` of 1. As `T -> 0`, `N -> A_cl`: a loop whose continuous
//! linearisation is stable is stable at small enough periods, and the range is `(0, T_max)` with
//! `T_max` the first period where some point of the reference's angle range loses stability. For
//! a lightly damped mode `nu = -zeta w +- i w` the edge is near `T = 2 zeta / w`: the paper's loop has
//! its internal mode at `w = sqrt(lambda) |g| ~ 2.9e5 rad/s` damped by `zeta w = k1 / 2`, so its
//! range ends near `k1 / (lambda g^2) ~ 1e-11 s`, far below any controller board's period.

use crate::controller::{Controller, Switching};
use crate::pid::Pid;
use crate::plant::{Plant, STATE_STEPS, X};
use crate::reference::RefDerivs;
use crate::stability::{Method, max_stable_step, spectral_radius};
use nalgebra::{Complex, Matrix4, SMatrix, Vector4};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// A sampled (digital) controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// Controller period `T` (s), > 0.
    pub period_s: f64,
    /// White noise on each measured state.
    pub sensor_noise: SensorNoise,
    /// Seed of the noise: the same seed gives the same readings bit for bit.
    pub seed: u64,
}

/// RMS of the white noise added to each measured state at every sample; zero: a perfect sensor.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorNoise {
    /// On `phi` (rad).
    pub phi_rad: f64,
    /// On `dphi` (rad/s).
    pub dphi_rad_s: f64,
    /// On `Delta` (m).
    pub delta_m: f64,
    /// On `dDelta` (m/s).
    pub ddelta_m_s: f64,
}

impl SensorNoise {
    /// The RMS values in state order.
    pub fn rms(&self) -> [f64; 4] {
        [self.phi_rad, self.dphi_rad_s, self.delta_m, self.ddelta_m_s]
    }
}

/// The sensors of a run: the true state in, the reading out.
#[derive(Debug)]
pub(crate) struct Sensor {
    /// `None` for perfect sensors: no draws at all.
    rng: Option<ChaCha8Rng>,
    rms: [f64; 4],
}

/// The ChaCha stream of the sensor noise, apart from the one the disturbance noise draws from.
const SENSOR_STREAM: u64 = 1;

impl Sensor {
    pub(crate) fn new(sampling: &Sampling) -> Self {
        let rms = sampling.sensor_noise.rms();
        let rng = rms.iter().any(|&r| r != 0.0).then(|| {
            let mut rng = ChaCha8Rng::seed_from_u64(sampling.seed);
            rng.set_stream(SENSOR_STREAM);
            rng
        });
        Self { rng, rms }
    }

    /// The reading of `x`: each component plus `rms_i n_i` with `n_i` standard normal, drawn in
    /// state order.
    pub(crate) fn read(&mut self, x: &X) -> [f64; 4] {
        let mut y = [x[0], x[1], x[2], x[3]];
        if let Some(rng) = &mut self.rng {
            for (yi, rms) in y.iter_mut().zip(self.rms) {
                let n: f64 = StandardNormal.sample(rng);
                *yi += rms * n;
            }
        }
        y
    }
}

/// The first interval of periods where the sampled loop is stable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodRange {
    /// The linearised sampled loop is stable at every period in `(0, max_stable_s)` (and unstable
    /// just above it); `Some(0.0)`:
    /// not even the continuous loop is (linearised), `None`: stable at every period up to
    /// [`PERIOD_SCAN_MAX_S`].
    pub max_stable_s: Option<f64>,
    /// The angles the loop was frozen at span this range (rad).
    pub phi_range_rad: (f64, f64),
}

impl PeriodRange {
    /// Whether `period_s` is inside the range.
    pub fn admits(&self, period_s: f64) -> bool {
        self.max_stable_s.is_none_or(|max| period_s < max)
    }
}

/// The longest period the range is searched to (s).
pub const PERIOD_SCAN_MAX_S: f64 = 1.0;
/// The shortest period the range is searched from (s).
pub const PERIOD_SCAN_MIN_S: f64 = 1e-14;
/// Angles across the reference's range the loop is frozen at.
const FROZEN_POINTS: usize = 9;
/// Grid points per decade of the period scan before bisection.
const SCAN_PER_DECADE: usize = 8;

/// The controller a loop is linearised with.
#[derive(Debug, Clone, Copy)]
pub enum Feedback<'a> {
    /// The sliding-mode law.
    Smc(&'a Controller),
    /// The cascaded PID, its error integral at zero (its mode is slow next to the loops').
    Pid(&'a Pid),
}

impl Feedback<'_> {
    /// `U_eq` at the reading `y` and reference `r`, in the form that has a linear part:
    /// `sign` switching has slope 0 away from `s = 0`, so its term is left out.
    fn u_eq(&self, y: &X, r: &RefDerivs) -> f64 {
        let y4 = [y[0], y[1], y[2], y[3]];
        match self {
            Feedback::Smc(ctrl) => {
                let mut lin = **ctrl;
                if lin.switching == Switching::Sign {
                    lin.gains.rho = 0.0;
                }
                let (s, c) = y[0].sin_cos();
                lin.control(y4, s, c, r).u_eq
            }
            Feedback::Pid(pid) => pid.output(y4, r, 0.0).u_eq,
        }
    }
}

/// The linearised loop at one frozen point.
#[derive(Debug)]
struct Frozen {
    a: Matrix4<f64>,
    a_cl: Matrix4<f64>,
}

impl Frozen {
    fn new(plant: &Plant, feedback: &Feedback<'_>, phi: f64) -> Self {
        let x = X::new(phi, 0.0, plant.static_deflection(phi), 0.0);
        let a = plant.jacobian(&x);
        let r = [phi, 0.0, 0.0, 0.0, 0.0];
        let u = |y: &X| feedback.u_eq(y, &r);
        let mut k = Vector4::zeros();
        for j in 0..4 {
            let h = STATE_STEPS[j];
            let (mut hi, mut lo) = (x, x);
            hi[j] += h;
            lo[j] -= h;
            k[j] = (u(&hi) - u(&lo)) / (2.0 * h);
        }
        let mut a_cl = a;
        for j in 0..4 {
            a_cl[(3, j)] += k[j];
        }
        Self { a, a_cl }
    }

    /// `max_i (2 Re(nu_i) + T |nu_i|^2) / |nu_i|` over the eigenvalues `nu_i` of `N(T)`: negative
    /// when the sampled loop is stable at period `T`. `+inf` when the eigenvalues cannot be
    /// computed.
    fn growth(&self, t: f64) -> f64 {
        // A matrix of infinities (an overflowing model) would send the exponential's scaling
        // and squaring into an endless loop: such a loop is unstable.
        if !(self.a.iter().chain(self.a_cl.iter()).all(|v| v.is_finite())) {
            return f64::INFINITY;
        }
        let n = phi_1(&self.a, t) * self.a_cl;
        if !n.iter().all(|v| v.is_finite()) {
            return f64::INFINITY;
        }
        let Some(schur) = nalgebra::Schur::try_new(n, f64::EPSILON, 10_000) else {
            return f64::INFINITY;
        };
        schur
            .complex_eigenvalues()
            .iter()
            .map(|nu: &Complex<f64>| {
                let r = nu.norm();
                if r == 0.0 {
                    0.0
                } else {
                    (2.0 * nu.re + t * r * r) / r
                }
            })
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// `phi_1(A T) = (1/T) int_0^T exp(A tau) dtau`. For `||A T||_1 <= 1/2` from its series
/// `sum_k (A T)^k / (k + 1)!` to 14 terms (the remainder is under 1e-17 of the sum); above, from the
/// exponential of `[[A, I], [0, 0]] T`, whose upper right block is the integral. The series is
/// several times cheaper than the 8x8 exponential, and the period scan spends most of its periods
/// below the plant's time scales.
fn phi_1(a: &Matrix4<f64>, t: f64) -> Matrix4<f64> {
    let at = a * t;
    // The 1-norm (largest column sum); NaN compares false and takes the exponential's path.
    let norm = at.column_iter().map(|c| c.lp_norm(1)).fold(0.0, f64::max);
    if norm <= 0.5 {
        let mut term = Matrix4::identity();
        let mut sum = term;
        for k in 1..14 {
            term = term * at / f64::from(k + 1);
            sum += term;
        }
        return sum;
    }
    let mut big = SMatrix::<f64, 8, 8>::zeros();
    big.fixed_view_mut::<4, 4>(0, 0).copy_from(&at);
    for i in 0..4 {
        big[(i, 4 + i)] = t;
    }
    let e = big.exp();
    e.fixed_view::<4, 4>(0, 4).into_owned() / t
}

/// The sampled loop linearised at angles evenly spread over the reference's range.
#[derive(Debug)]
pub struct Linearised {
    points: Vec<Frozen>,
    phi_range_rad: (f64, f64),
}

impl Linearised {
    /// `plant` under `feedback`, frozen at angles over `[phi_lo, phi_hi]` (rad).
    pub fn new(plant: &Plant, feedback: &Feedback<'_>, phi_lo: f64, phi_hi: f64) -> Self {
        let points = (0..FROZEN_POINTS)
            .map(|i| {
                let phi = phi_lo + (phi_hi - phi_lo) * i as f64 / (FROZEN_POINTS - 1) as f64;
                Frozen::new(plant, feedback, phi)
            })
            .collect();
        Self {
            points,
            phi_range_rad: (phi_lo, phi_hi),
        }
    }

    /// Whether the sampled loop is stable at period `t` (s) at every frozen point. Above the
    /// range's edge the answer can be yes again: the plant's own oscillatory modes give bands of
    /// periods where the discrete loop is stable once more.
    pub fn stable_at(&self, t: f64) -> bool {
        self.points.iter().all(|p| p.growth(t) < 0.0)
    }

    /// The continuous closed loop's explicit-step bound for `method` (the smallest over the
    /// frozen points, s) and its fastest mode `max |mu|` (rad/s).
    pub fn closed_loop_step(&self, method: Method) -> (f64, f64) {
        self.points
            .iter()
            .fold((f64::INFINITY, 0.0), |(dt, mu), p| {
                let m = spectral_radius(&p.a_cl);
                (dt.min(max_stable_step(method, &p.a_cl)), mu.max(m))
            })
    }

    /// The first interval of stable periods: see the module's documentation.
    pub fn range(&self) -> PeriodRange {
        let unstable = |t: f64| !self.stable_at(t);
        let phi_range_rad = self.phi_range_rad;
        let decades = (PERIOD_SCAN_MAX_S / PERIOD_SCAN_MIN_S).log10().round() as usize;
        let n = decades * SCAN_PER_DECADE;
        let period = |i: usize| PERIOD_SCAN_MIN_S * 10f64.powf(i as f64 / SCAN_PER_DECADE as f64);
        if unstable(PERIOD_SCAN_MIN_S) {
            return PeriodRange {
                max_stable_s: Some(0.0),
                phi_range_rad,
            };
        }
        let mut lo = PERIOD_SCAN_MIN_S;
        for i in 1..=n {
            let hi = period(i);
            if unstable(hi) {
                return PeriodRange {
                    max_stable_s: Some(bisect(lo, hi, unstable)),
                    phi_range_rad,
                };
            }
            lo = hi;
        }
        PeriodRange {
            max_stable_s: None,
            phi_range_rad,
        }
    }
}

/// The edge between a stable `lo` and an unstable `hi`, to a relative `1e-9`, geometric midpoints.
fn bisect(mut lo: f64, mut hi: f64, unstable: impl Fn(f64) -> bool) -> f64 {
    while hi > lo * (1.0 + 1e-9) {
        let mid = (lo * hi).sqrt();
        if unstable(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Gains;
    use crate::params::{Geometry, PlantParams};
    use crate::stability::error_dynamics;

    fn paper() -> (Plant, Controller) {
        let geometry = Geometry::new(PlantParams::default());
        (
            Plant::new(geometry),
            Controller {
                nominal: geometry,
                gains: Gains::default(),
                switching: Switching::Sign,
            },
        )
    }

    fn sorted_eigenvalues(m: &Matrix4<f64>) -> Vec<Complex<f64>> {
        let mut v: Vec<_> = m.complex_eigenvalues().iter().copied().collect();
        v.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        v
    }

    /// At a static point with the nominal model equal to the plant, the physical closed loop
    /// `A_cl` is the error dynamics of [`crate::stability`] in other coordinates: the same
    /// eigenvalues, to the precision a matrix with entries of 1e11 allows.
    #[test]
    fn the_closed_loop_matrix_has_the_error_dynamics_eigenvalues() {
        let (plant, mut ctrl) = paper();
        for switching in [Switching::Sat { eps: 0.5 }, Switching::Tanh { eps: 2.0 }] {
            ctrl.switching = switching;
            for phi in [-0.2, 0.1, 0.45] {
                let frozen = Frozen::new(&plant, &Feedback::Smc(&ctrl), phi);
                let g = ctrl.nominal.g_of(phi);
                let want = sorted_eigenvalues(&error_dynamics(&ctrl, g));
                let got = sorted_eigenvalues(&frozen.a_cl);
                for (w, o) in want.iter().zip(&got) {
                    assert!(
                        (w - o).norm() < 1e-6 * w.norm().max(1.0),
                        "{switching:?} phi {phi}: {want:?} vs {got:?}"
                    );
                }
            }
        }
    }

    /// `phi_1` satisfies the identity the derivation rests on, `exp(A T) = I + T A phi_1(A T)`,
    /// from periods far below the plant's time scales to far above them.
    #[test]
    fn phi_1_is_the_averaged_exponential() {
        let (plant, _) = paper();
        let a = plant.jacobian(&X::new(0.2, 0.0, plant.static_deflection(0.2), 0.0));
        // Both sides of the switch from the series to the exponential (||A|| is about 3e5 here).
        for t in [1e-12, 1e-9, 1e-6, 1.6e-6, 1.8e-6, 1e-3, 0.1] {
            let lhs = (a * t).exp();
            let rhs = Matrix4::identity() + a * phi_1(&a, t) * t;
            assert!(
                (lhs - rhs).norm() <= 1e-9 * lhs.norm(),
                "T {t}: {lhs} vs {rhs}"
            );
        }
    }

    /// Each reading's noise has its RMS, zero mean, and comes from the seed alone; perfect sensors
    /// read the state exactly.
    #[test]
    fn sensors_add_seeded_white_noise_of_their_rms() {
        let noise = SensorNoise {
            phi_rad: 1e-4,
            dphi_rad_s: 0.05,
            delta_m: 0.0,
            ddelta_m_s: 2e-3,
        };
        let sampling = |seed| Sampling {
            period_s: 1e-3,
            sensor_noise: noise,
            seed,
        };
        let x = X::new(0.3, -0.1, 5e-4, 0.0);
        let (mut a, mut b, mut c) = (
            Sensor::new(&sampling(4)),
            Sensor::new(&sampling(4)),
            Sensor::new(&sampling(5)),
        );
        let n = 100_000;
        let mut sum = [0.0; 4];
        let mut sq = [0.0; 4];
        let mut lag = 0.0;
        let mut prev = 0.0;
        for _ in 0..n {
            let y = a.read(&x);
            assert_eq!(y, b.read(&x));
            assert_ne!(y, c.read(&x));
            for i in 0..4 {
                let d = y[i] - x[i];
                sum[i] += d;
                sq[i] += d * d;
            }
            lag += (y[1] - x[1]) * prev;
            prev = y[1] - x[1];
        }
        for (i, rms) in noise.rms().iter().enumerate() {
            let got = (sq[i] / f64::from(n)).sqrt();
            assert!(
                (got - rms).abs() <= 0.01 * rms,
                "component {i}: {got} vs {rms}"
            );
            assert!(
                (sum[i] / f64::from(n)).abs() <= 0.02 * rms,
                "component {i} mean"
            );
        }
        // White: successive readings uncorrelated.
        assert!((lag / f64::from(n)).abs() < 0.02 * 0.05 * 0.05);
        let mut perfect = Sensor::new(&Sampling {
            sensor_noise: SensorNoise::default(),
            ..sampling(4)
        });
        assert_eq!(perfect.read(&x), [x[0], x[1], x[2], x[3]]);
    }

    /// The paper's loop: stable under sampling only below about `k1 / (lambda g^2)`.
    #[test]
    fn the_papers_loop_has_a_range_near_k1_over_lambda_g_squared() {
        let (plant, ctrl) = paper();
        let range = Linearised::new(&plant, &Feedback::Smc(&ctrl), -0.19, 0.44).range();
        let max = range.max_stable_s.expect("a finite range");
        let g_max = ctrl
            .nominal
            .g_of(0.44)
            .abs()
            .max(ctrl.nominal.g_of(-0.19).abs());
        let estimate = ctrl.gains.k1 / (ctrl.gains.lambda * g_max * g_max);
        assert!(
            max > 0.3 * estimate && max < 3.0 * estimate,
            "{max:e} vs {estimate:e}"
        );
    }
}
