//! A linearly implicit solver for the stiff closed loop: Rodas5P (Steinebach 2023), an
//! L-stable, stiffly accurate Rosenbrock method of order 5 with an embedded order-4 error estimate
//! and a dense output of order 4.
//!
//! Why: the paper's closed loop has an internal mode near `sqrt(lambda) |g| ~ 3e5 rad/s`
//! (docs/model.md section 3) that pins an explicit method's step under about 9e-6 s, while the gait,
//! the error and the metrics move on milliseconds. A Rosenbrock method solves one linear system
//! with `W = I / (h gamma) - J` per stage instead of iterating Newton's method: with the exact
//! Jacobian `J = df/dx` and time derivative `df/dt` (the same controller code evaluated over
//! [`Dual`](crate::dual::Dual)s, see [`Linearised`]), its order holds at any step, and its
//! stability function vanishes at infinity, so the fast mode is damped instead of resolved. The
//! step is then set by the error estimate alone.
//!
//! The formulation is Hairer and Wanner's (Solving ODEs II, IV.7, with the `C_ij / h` form that
//! avoids matrix-vector products): stage `i` solves
//! `W k_i = f(t + c_i h, x + sum_j a_ij k_j) + d_i h df/dt + sum_j (C_ij / h) k_j`.
//! The last three stages are evaluated at `t + h` and each adds its `k` to the previous point;
//! the solution is `x + ... + k_8` and `k_8` itself is the error estimate.

use crate::integrator::{State, System};
use crate::stability::SCHUR_MAX_ITERATIONS;
use nalgebra::{Complex, Matrix4, SMatrix, Vector4};

/// A right-hand side whose derivatives are known exactly.
pub trait Linearised<const N: usize>: System<N> {
    /// `(f(t, x), df/dx, df/dt)` at `(t, x)`.
    fn linearise(&mut self, t: f64, x: &State<N>) -> (State<N>, SMatrix<f64, N, N>, State<N>);
}

// Rodas5P coefficients (Steinebach, "Construction of Rosenbrock-Wanner method Rodas5P and
// numerical benchmarks within the Julia Differential Equations package", BIT 63, 2023), as they
// are tabulated with the method's published implementation.
const GAMMA: f64 = 0.21193756319429014;
const A: [[f64; 5]; 5] = [
    [3.0, 0.0, 0.0, 0.0, 0.0],
    [2.849394379747939, 0.45842242204463923, 0.0, 0.0, 0.0],
    [
        -6.954028509809101,
        2.489845061869568,
        -10.358996098473584,
        0.0,
        0.0,
    ],
    [
        2.8029986275628964,
        0.5072464736228206,
        -0.3988312541770524,
        -0.04721187230404641,
        0.0,
    ],
    [
        -7.502846399306121,
        2.561846144803919,
        -11.627539656261098,
        -0.18268767659942256,
        0.030198172008377946,
    ],
];
const C: [[f64; 7]; 7] = [
    [-14.155112264123755, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [
        -17.97296035885952,
        -2.859693295451294,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        147.12150275711716,
        -1.41221402718213,
        71.68940251302358,
        0.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        165.43517024871676,
        -0.4592823456491126,
        42.90938336958603,
        -5.961986721573306,
        0.0,
        0.0,
        0.0,
    ],
    [
        24.854864614690072,
        -3.0009227002832186,
        47.4931110020768,
        5.5814197821558125,
        -0.6610691825249471,
        0.0,
        0.0,
    ],
    [
        30.91273214028599,
        -3.1208243349937974,
        77.79954646070892,
        34.28646028294783,
        -19.097331116725623,
        -28.087943162872662,
        0.0,
    ],
    [
        37.80277123390563,
        -3.2571969029072276,
        112.26918849496327,
        66.9347231244047,
        -40.06618937091002,
        -54.66780262877968,
        -9.48861652309627,
    ],
];
/// Stage times `c_2 .. c_5`; stages 6 to 8 are at `t + h`, stage 1 at `t`.
const CT: [f64; 4] = [
    0.6358126895828704,
    0.4095798393397535,
    0.9769306725060716,
    0.4288403609558664,
];
/// `d_1 .. d_5`, the weights of `h df/dt`; zero for stages 6 to 8.
const D: [f64; 5] = [
    0.21193756319429014,
    -0.42387512638858027,
    -0.3384627126235924,
    1.8046452872882734,
    2.325825639765069,
];
/// Dense output: three combinations of the eight stages.
const H: [[f64; 8]; 3] = [
    [
        25.948786856663858,
        -2.5579724845846235,
        10.433815404888879,
        -2.3679251022685204,
        0.524948541321073,
        1.1241088310450404,
        0.4272876194431874,
        -0.17202221070155493,
    ],
    [
        -9.91568850695171,
        -0.9689944594115154,
        3.0438037242978453,
        -24.495224566215796,
        20.176138334709044,
        15.98066361424651,
        -6.789040303419874,
        -6.710236069923372,
    ],
    [
        11.419903575922262,
        2.8879645146136994,
        72.92137995996029,
        80.12511834622643,
        -52.072871366152654,
        -59.78993625266729,
        -0.15582684282751913,
        4.883087185713722,
    ],
];

/// The result of one attempted Rodas5P step.
#[derive(Debug, Clone, Copy)]
pub struct RodasStep<const N: usize> {
    /// Order-5 solution at `t + h`.
    pub x1: State<N>,
    /// Local error estimate (the last stage, `x5 - x4`).
    pub err: State<N>,
    /// Dense-output coefficients, for [`rodas_dense`].
    pub dense: [State<N>; 3],
}

/// One Rodas5P step of size `h` from `(t, x)`, given `f0 = f(t, x)`, `jac = df/dx` and
/// `f_t = df/dt` there: seven more evaluations of `f` and one LU factorisation of `W`. The last
/// three stages are evaluated at `t_last`, which is `t + h` except for a step ending on a
/// breakpoint, where the caller passes the time just before it. `None` when `W` is singular at
/// this step (the caller shortens it).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn rodas5p_step<S: System<N>, const N: usize>(
    sys: &mut S,
    t: f64,
    x: &State<N>,
    f0: &State<N>,
    jac: &SMatrix<f64, N, N>,
    f_t: &State<N>,
    h: f64,
    t_last: f64,
) -> Option<RodasStep<N>> {
    let lu = Lu::factor(SMatrix::<f64, N, N>::identity() * (1.0 / (h * GAMMA)) - jac)?;
    let inv_h = 1.0 / h;
    let mut k = [State::<N>::zeros(); 8];
    // Stage 1, at (t, x).
    k[0] = lu.solve(f0 + f_t * (h * D[0]));
    // Stages 2 to 5, at t + c_i h.
    for i in 1..5 {
        let mut xi = *x;
        for (j, kj) in k.iter().enumerate().take(i) {
            xi += kj * A[i - 1][j];
        }
        let mut rhs = sys.rhs(t + CT[i - 1] * h, &xi) + f_t * (h * D[i]);
        for (j, kj) in k.iter().enumerate().take(i) {
            rhs += kj * (C[i - 1][j] * inv_h);
        }
        k[i] = lu.solve(rhs);
    }
    // Stage 6 at the point of row 6 of A; stages 7 and 8 each add the previous k (stiffly
    // accurate: the stage-8 point plus k_8 is the solution).
    let mut xi = *x;
    for (j, kj) in k.iter().enumerate().take(5) {
        xi += kj * A[4][j];
    }
    for i in 5..8 {
        if i > 5 {
            xi += k[i - 1];
        }
        let mut rhs = sys.rhs(t_last, &xi);
        for (j, kj) in k.iter().enumerate().take(i) {
            rhs += kj * (C[i - 1][j] * inv_h);
        }
        k[i] = lu.solve(rhs);
    }
    let x1 = xi + k[7];
    let dense = H.map(|row| {
        let mut acc = State::<N>::zeros();
        for (kj, hj) in k.iter().zip(row) {
            acc += kj * hj;
        }
        acc
    });
    Some(RodasStep {
        x1,
        err: k[7],
        dense,
    })
}

/// An LU factorisation with partial pivoting of a small matrix, on the stack.
#[derive(Debug, Clone, Copy)]
struct Lu<const N: usize> {
    /// `L` (unit lower, below the diagonal) and `U` (on and above it), rows permuted.
    lu: SMatrix<f64, N, N>,
    /// Row `i` of the factors is row `perm[i]` of the matrix.
    perm: [usize; N],
}

impl<const N: usize> Lu<N> {
    /// Factor `a`; `None` when a pivot is zero or not finite (singular, or overflowed).
    #[inline(always)]
    fn factor(mut a: SMatrix<f64, N, N>) -> Option<Self> {
        let mut perm: [usize; N] = std::array::from_fn(|i| i);
        for k in 0..N {
            let p = (k..N).max_by(|&i, &j| a[(i, k)].abs().total_cmp(&a[(j, k)].abs()))?;
            let pivot = a[(p, k)];
            if pivot == 0.0 || !pivot.is_finite() {
                return None;
            }
            if p != k {
                a.swap_rows(p, k);
                perm.swap(p, k);
            }
            for i in k + 1..N {
                let m = a[(i, k)] / pivot;
                a[(i, k)] = m;
                for j in k + 1..N {
                    a[(i, j)] -= m * a[(k, j)];
                }
            }
        }
        Some(Self { lu: a, perm })
    }

    /// `x` with `A x = b`.
    #[inline(always)]
    fn solve(&self, b: State<N>) -> State<N> {
        let mut y = State::<N>::from_fn(|i, _| b[self.perm[i]]);
        for i in 0..N {
            for j in 0..i {
                y[i] -= self.lu[(i, j)] * y[j];
            }
        }
        for i in (0..N).rev() {
            for j in i + 1..N {
                y[i] -= self.lu[(i, j)] * y[j];
            }
            y[i] /= self.lu[(i, i)];
        }
        y
    }
}

/// The dense output at `theta in [0, 1]` of a step from `x0` to `x1` (order 4):
/// `(1 - theta) x0 + theta (x1 + (1 - theta) (q1 + theta (q2 + theta q3)))`.
#[inline]
pub fn rodas_dense<const N: usize>(
    x0: &State<N>,
    x1: &State<N>,
    dense: &[State<N>; 3],
    theta: f64,
) -> State<N> {
    let th1 = 1.0 - theta;
    x0 * th1 + (x1 + (dense[0] + (dense[1] + dense[2] * theta) * theta) * th1) * theta
}

/// The modes of the linearised loop far faster than a run's telemetry can show, and what the
/// solver does about them.
///
/// Rodas5P damps a mode once its step is long against it (its stability function vanishes at
/// infinity) instead of following it, and the error estimate's component along it measures a
/// ringing the method removes by design, not an inaccuracy in what it resolves: the run loop
/// leaves it out of the error norm (except in `phi`, whose whole error is always controlled).
/// Whether the loop is stable still depends on that ringing: the paper's internal mode grows
/// and decays with the gait, and on a mismatched plant it grows until the loop diverges. The run
/// carries the ringing's amplitude beside its state ([`Ringing`]) and checks the divergence limits
/// with it.
///
/// A frozen Jacobian's real part is close to the mode's rate (the eigenvectors turn slowly: a
/// few tenths of 1/s on the paper's loop), but it is a rate at one instant: on the paper's loop at
/// `c = 23` it is above 2 /s at `t = 0` and the ringing still only grows by 40 % before the gait
/// makes it decay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FastModes {
    /// The spectral projector onto the fast modes, `sum v w^T` over their eigenvalues; `None` when
    /// there are none, when the eigenproblem is ill-conditioned (then nothing is projected out),
    /// or when it was not asked for.
    pub projector: Option<Matrix4<f64>>,
    /// Whether a fast mode's frozen real part is above [`GROWING_RAD_S`].
    pub growing: bool,
    /// The largest `|mu|` of the fast modes (rad/s); 0 when there are none.
    pub fastest_rad_s: f64,
    /// The fast eigenvalues (of each conjugate pair, the one with `Im mu >= 0`) with their
    /// eigenvectors, when the projector was asked for.
    modes: [Option<FastMode>; 4],
}

/// A complex vector of the loop's four states.
type ComplexVector = Vector4<Complex<f64>>;

/// One fast eigenvalue of a frozen Jacobian with its unit right eigenvector `v` and its left
/// eigenvector `w`, scaled so that `w^T v = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FastMode {
    mu: Complex<f64>,
    v: Vector4<Complex<f64>>,
    w: Vector4<Complex<f64>>,
}

/// The frozen real part (1/s) above which a fast mode counts as growing where its eigenvectors
/// are not known (an ill-conditioned eigenproblem), so that its ringing cannot be carried: then
/// the run follows the fast modes (no projection, the step held to `1 / |mu|`).
pub const GROWING_RAD_S: f64 = 2.0;

impl FastModes {
    /// The modes of `jac` with `|mu| >= fast_rad_s`; without the projector and the eigenvectors
    /// when `project` is false (a run that follows the fast modes needs only how fast they are).
    pub fn of(jac: &Matrix4<f64>, fast_rad_s: f64, project: bool) -> Self {
        let mut out = Self {
            projector: None,
            growing: false,
            fastest_rad_s: 0.0,
            modes: [None; 4],
        };
        if !jac.iter().all(|x| x.is_finite()) {
            return out;
        }
        let Some(schur) = nalgebra::Schur::try_new(*jac, f64::EPSILON, SCHUR_MAX_ITERATIONS) else {
            return out;
        };
        let mut p = Matrix4::<f64>::zeros();
        let mut ill = false;
        let mut count = 0;
        let jc: Matrix4<Complex<f64>> = jac.map(|x| Complex::new(x, 0.0));
        for mu in schur.complex_eigenvalues().iter() {
            if mu.norm() < fast_rad_s {
                continue;
            }
            out.fastest_rad_s = out.fastest_rad_s.max(mu.norm());
            out.growing |= mu.re > GROWING_RAD_S;
            // One of each conjugate pair, counted twice through the real part below.
            if !project || mu.im < 0.0 || ill {
                continue;
            }
            match Self::eigenvectors(&jc, *mu) {
                Some((v, w)) => {
                    let weight = if mu.im > 0.0 { 2.0 } else { 1.0 };
                    p += (v * w.transpose()).map(|z| z.re * weight);
                    out.modes[count] = Some(FastMode { mu: *mu, v, w });
                    count += 1;
                }
                None => ill = true,
            }
        }
        let ok = count > 0 && !ill && p.iter().all(|x| x.is_finite());
        out.projector = ok.then_some(p);
        if ill {
            out.modes = [None; 4];
        }
        out
    }

    /// The unit right eigenvector `v` of `jc` for its eigenvalue `mu` and the left one `w` with
    /// `w^T v = 1`, by inverse iteration; `None` if ill-conditioned.
    fn eigenvectors(
        jc: &Matrix4<Complex<f64>>,
        mu: Complex<f64>,
    ) -> Option<(ComplexVector, ComplexVector)> {
        let shift = mu * (1.0 + 1e-10) + Complex::new(1e-300, 0.0);
        let a = jc - Matrix4::<Complex<f64>>::identity() * shift;
        let start =
            Vector4::<Complex<f64>>::from_fn(|i, _| Complex::new(1.0 + 0.37 * i as f64, 0.0));
        let v = a.lu().solve(&start)?.normalize();
        let w = a.transpose().lu().solve(&start)?.normalize();
        let wv = (w.transpose() * v)[0];
        if wv.norm().is_nan() || wv.norm() <= 1e-8 {
            return None;
        }
        Some((v, w / wv))
    }

    /// The error the step controller sees: `err` without its components along the decaying
    /// fast modes, but for `phi`'s (component 0), which is kept whole.
    pub fn controlled(&self, err: &State<4>) -> State<4> {
        match &self.projector {
            Some(p) => {
                let mut e = err - p * err;
                e[0] = err[0];
                e
            }
            None => *err,
        }
    }
}

/// The free ringing of the fast modes, which a run that damps them removes from its state,
/// carried by its amplitude instead (see [`FastModes`]): what the run would see of a growing mode
/// without following it.
///
/// Each fast mode's coordinate `a = w^T x` under `x' = J x + b` relaxes to its quasi-static value
/// `-w^T b / mu` at the mode's own rate, so its free part at a point where the rate is `f` is
/// `w^T f / mu`: the initial state excites `w^T f(0) / mu`, and a jump `df` of the rate at a
/// breakpoint (a pulse's edge) adds `w^T df / mu`, in phase with what rings already. Here `v` is the unit right eigenvector and `w` the left one scaled to
/// `w^T v = 1`. The loop varies slowly against the mode (it turns thousands of times while its
/// eigenvector moves), so the amplitude obeys `a' = (mu - w^T v') a` (the adiabatic limit; the
/// couplings to the other modes oscillate at the mode's own frequency and average out): between
/// two Jacobians `h` apart it is multiplied by `exp(h mean(mu)) w1^T v0` (the eigenvectors' phases
/// come from the same inverse iteration at both ends, so they move continuously). In the state's
/// component `i` the ringing's peak is `2 |a| |v_i|` (a conjugate pair). The run loop carries it
/// over pieces of each step as short as the changing rates need (`run.rs`, `Carrier`). On the
/// paper's loop this puts the divergence of a mismatched plant, or of gains up to `c = 100`,
/// within 0.2 ms of RK4's at 1.25e-7 s, which resolves the mode (`tests/accuracy.rs`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ringing {
    /// The free part `a` of each of the fast modes, in the order of their [`FastModes`].
    amplitude: [Complex<f64>; 4],
}

impl Ringing {
    /// The free ringing at a point whose rate is `f` and whose fast modes are `modes`; `None`
    /// when their eigenvectors are not known (there are fast modes, but no projector).
    pub fn excited(modes: &FastModes, f: &State<4>, f_t: &State<4>) -> Option<Self> {
        if modes.fastest_rad_s > 0.0 && modes.modes[0].is_none() {
            return None;
        }
        let mut r = Self {
            amplitude: [Complex::new(0.0, 0.0); 4],
        };
        r.kick(modes, f, f_t);
        Some(r)
    }

    /// Add the ringing that a jump `df` of the rate and `df_t` of its time derivative excite.
    pub fn kick(&mut self, modes: &FastModes, df: &State<4>, df_t: &State<4>) {
        for (a, m) in self.amplitude.iter_mut().zip(&modes.modes) {
            if let Some(m) = m {
                let c = |v: &State<4>| (m.w.transpose() * v.map(|x| Complex::new(x, 0.0)))[0];
                *a += c(df) / m.mu + c(df_t) / (m.mu * m.mu);
            }
        }
    }

    /// The ringing carried over the `h` seconds from the Jacobian of `before` to that of `now`;
    /// `None` when `now` has fast modes without eigenvectors.
    pub fn advance(&self, before: &FastModes, now: &FastModes, h: f64) -> Option<Self> {
        let mut next = Self::excited(now, &State::<4>::zeros(), &State::<4>::zeros())?;
        for (a1, m1) in next.amplitude.iter_mut().zip(&now.modes) {
            let Some(m1) = m1 else { continue };
            // The nearest mode of `before` carries its amplitude over; a mode that just became
            // fast starts without ringing.
            let nearest = before
                .modes
                .iter()
                .zip(self.amplitude)
                .filter_map(|(m, a)| m.map(|m| (m, a)))
                .min_by(|(a, _), (b, _)| (a.mu - m1.mu).norm().total_cmp(&(b.mu - m1.mu).norm()));
            if let Some((m0, a0)) = nearest {
                let turn = (m1.w.transpose() * m0.v)[0];
                *a1 = a0 * ((m0.mu + m1.mu) * (0.5 * h)).exp() * turn;
            }
        }
        Some(next)
    }

    /// Whether no mode rings.
    pub fn is_silent(&self) -> bool {
        self.amplitude.iter().all(|a| a.norm() == 0.0)
    }

    /// Whether `self` and `other`, the same ringing carried two ways to the same modes, agree:
    /// each amplitude's size to `rel` of it (or of `floor` where it is under `floor`), and its
    /// phase to `phase_rad` where it is above `floor`. The size decides whether the loop
    /// diverges; the phase only how a later kick adds to what rings, and a phase carried over
    /// thousands of turns is not known more closely than the rate it integrates.
    pub fn agrees(&self, other: &Self, rel: f64, floor: f64, phase_rad: f64) -> bool {
        self.amplitude.iter().zip(&other.amplitude).all(|(a, b)| {
            let size = (a.norm() - b.norm()).abs() <= rel * a.norm().max(floor);
            let phase = a.norm() <= floor || b.norm() == 0.0 || (a / b).arg().abs() <= phase_rad;
            size && phase
        })
    }

    /// The peak in each of the state's components of a ringing of unit amplitude in every mode.
    pub fn unit_peak(modes: &FastModes) -> State<4> {
        let unit = Self {
            amplitude: [Complex::new(1.0, 0.0); 4],
        };
        unit.peak(modes)
    }

    /// The ringing's value in the state now (`2 Re(a v)` over each conjugate pair).
    pub fn value(&self, modes: &FastModes) -> State<4> {
        let mut x = State::<4>::zeros();
        for (a, m) in self.amplitude.iter().zip(&modes.modes) {
            if let Some(m) = m {
                let weight = if m.mu.im > 0.0 { 2.0 } else { 1.0 };
                x += m.v.map(|z| weight * (a * z).re);
            }
        }
        x
    }

    /// The ringing's peak in each of the state's components.
    pub fn peak(&self, modes: &FastModes) -> State<4> {
        let mut p = State::<4>::zeros();
        for (a, m) in self.amplitude.iter().zip(&modes.modes) {
            if let Some(m) = m {
                let weight = if m.mu.im > 0.0 { 2.0 } else { 1.0 };
                p += m.v.map(|z| weight * a.norm() * z.norm());
            }
        }
        p
    }
}

/// A mode counts as unresolved from `|mu| >= UNRESOLVED * telemetry_hz` (rad/s), and never
/// below [`UNRESOLVED_FLOOR_RAD_S`]: for the default 1 kHz telemetry, from 2e4 rad/s (3.2 kHz,
/// six times the telemetry's Nyquist rate).
pub const UNRESOLVED: f64 = 20.0;

/// The slowest mode that counts as unresolved whatever the telemetry rate (rad/s): a run
/// sampled at a few hertz still resolves the loop's own dynamics (hundreds of rad/s with the
/// digital gain set), and only the internal mode (about 3e5 rad/s at `lambda = 1`, 1e4 at
/// `lambda = 1e-3`) lies above it.
pub const UNRESOLVED_FLOOR_RAD_S: f64 = 2e4;

#[cfg(test)]
mod tests {
    use super::*;

    /// Prothero-Robinson: `x' = -L (x - p(t)) + p'(t)` with `p(t) = sin t`, solution `x = sin t`
    /// from `x(0) = 0`, for any stiffness `L`; the second component `y' = y cos t` is the
    /// non-stiff `exp(sin t)`.
    struct Prothero {
        l: f64,
    }
    impl System<2> for Prothero {
        fn rhs(&mut self, t: f64, x: &State<2>) -> State<2> {
            State::<2>::new(-self.l * (x[0] - t.sin()) + t.cos(), x[1] * t.cos())
        }
    }
    impl Linearised<2> for Prothero {
        fn linearise(&mut self, t: f64, x: &State<2>) -> (State<2>, SMatrix<f64, 2, 2>, State<2>) {
            let f = self.rhs(t, x);
            let j = SMatrix::<f64, 2, 2>::new(-self.l, 0.0, 0.0, t.cos());
            let ft = State::<2>::new(self.l * t.cos() - t.sin(), -x[1] * t.sin());
            (f, j, ft)
        }
    }

    fn solve(l: f64, n: usize) -> State<2> {
        let t_end = 2.0;
        let h = t_end / n as f64;
        let mut sys = Prothero { l };
        let mut x = State::<2>::new(0.0, 1.0);
        for i in 0..n {
            let t = i as f64 * h;
            let (f0, j, ft) = sys.linearise(t, &x);
            x = rodas5p_step(&mut sys, t, &x, &f0, &j, &ft, h, t + h)
                .expect("W is regular")
                .x1;
        }
        x - State::<2>::new(t_end.sin(), t_end.sin().exp())
    }

    #[test]
    fn rodas5p_has_order_five_on_a_smooth_problem() {
        // The non-stiff component: the classical order.
        let (e1, e2) = (solve(1.0, 20)[1].abs(), solve(1.0, 40)[1].abs());
        let p = (e1 / e2).log2();
        assert!(
            (p - 5.0).abs() < 0.35,
            "observed order {p} ({e1:e}, {e2:e})"
        );
    }

    #[test]
    fn rodas5p_is_accurate_and_stable_far_beyond_the_stiff_modes_explicit_bound() {
        // L = 1e8: an explicit method needs h < 3e-8; here h = 0.05 (L h = 5e6).
        for n in [40, 80] {
            let e = solve(1e8, n);
            assert!(e[0].abs() < 1e-12, "stiff component off by {:e}", e[0]);
            assert!(e[1].abs() < 1e-7, "non-stiff component off by {:e}", e[1]);
        }
    }

    #[test]
    fn the_dense_output_is_exact_at_both_ends_and_accurate_inside() {
        let mut sys = Prothero { l: 1.0 };
        let x0 = State::<2>::new(0.0, 1.0);
        let (f0, j, ft) = sys.linearise(0.0, &x0);
        let h = 0.1;
        let st = rodas5p_step(&mut sys, 0.0, &x0, &f0, &j, &ft, h, h).expect("regular");
        assert_eq!(rodas_dense(&x0, &st.x1, &st.dense, 0.0), x0);
        assert_eq!(rodas_dense(&x0, &st.x1, &st.dense, 1.0), st.x1);
        for i in 1..10 {
            let th = f64::from(i) / 10.0;
            let y = rodas_dense(&x0, &st.x1, &st.dense, th);
            let t = th * h;
            assert!(
                (y[0] - t.sin()).abs() < 1e-8,
                "theta {th}: {:e}",
                y[0] - t.sin()
            );
            assert!((y[1] - t.sin().exp()).abs() < 1e-8);
        }
    }
}
