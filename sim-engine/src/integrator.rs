//! Explicit integrators: classic fixed-step RK4 and adaptive Dormand-Prince 5(4) with dense output.
//!
//! Both are written as single steps over a [`System`]; the run loops (the private `run` module)
//! drive them. The state is a stack-allocated nalgebra vector, so a step allocates nothing.

use nalgebra::SVector;

/// A state vector of dimension `N`.
pub type State<const N: usize> = SVector<f64, N>;

/// An ODE right-hand side `dx/dt = f(t, x)`.
pub trait System<const N: usize> {
    /// Evaluate `f(t, x)`.
    fn rhs(&mut self, t: f64, x: &State<N>) -> State<N>;
}

/// One classic RK4 step of size `h` from `(t, x)` with `k1 = f(t, x)` already known (it is the
/// previous step's end-point derivative). Costs three evaluations; the caller evaluates `f` at the new
/// point, which doubles as the next step's `k1` and as the end slope for [`hermite`].
#[inline(always)]
pub fn rk4_step<S: System<N>, const N: usize>(
    sys: &mut S,
    t: f64,
    x: &State<N>,
    k1: &State<N>,
    h: f64,
) -> State<N> {
    let h2 = 0.5 * h;
    let k2 = sys.rhs(t + h2, &(x + k1 * h2));
    let k3 = sys.rhs(t + h2, &(x + k2 * h2));
    let k4 = sys.rhs(t + h, &(x + k3 * h));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

/// Cubic Hermite interpolation between `(x0, f0)` and `(x1, f1)` over a step of `h`, at
/// `theta in [0, 1]`; third-order accurate, exact at both ends.
#[inline]
pub fn hermite<const N: usize>(
    x0: &State<N>,
    f0: &State<N>,
    x1: &State<N>,
    f1: &State<N>,
    h: f64,
    theta: f64,
) -> State<N> {
    let t2 = theta * theta;
    let t3 = t2 * theta;
    let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
    let h10 = t3 - 2.0 * t2 + theta;
    let h01 = -2.0 * t3 + 3.0 * t2;
    let h11 = t3 - t2;
    x0 * h00 + f0 * (h10 * h) + x1 * h01 + f1 * (h11 * h)
}

// Dormand-Prince 5(4) tableau (Dormand & Prince 1980; Hairer, Norsett & Wanner, Solving ODEs I,
// II.5): the nodes `c_i` and, row by row, the weights of the stages that enter each combination.
// The rows leave out the stages whose weight is zero (`k2` in the solution, the error and the
// dense output).
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
/// `a_21`.
const A21: f64 = 1.0 / 5.0;
/// `a_3j` for `k1, k2`.
const A3: [f64; 2] = [3.0 / 40.0, 9.0 / 40.0];
/// `a_4j` for `k1 .. k3`.
const A4: [f64; 3] = [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0];
/// `a_5j` for `k1 .. k4`.
const A5: [f64; 4] = [
    19372.0 / 6561.0,
    -25360.0 / 2187.0,
    64448.0 / 6561.0,
    -212.0 / 729.0,
];
/// `a_6j` for `k1 .. k5`.
const A6: [f64; 5] = [
    9017.0 / 3168.0,
    -355.0 / 33.0,
    46732.0 / 5247.0,
    49.0 / 176.0,
    -5103.0 / 18656.0,
];
/// The 5th-order weights `b_j = a_7j` for `k1, k3 .. k6` (the 7th stage is at the solution: FSAL).
const B: [f64; 5] = [
    35.0 / 384.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
];
/// Error estimate: the 5th-order minus the embedded 4th-order weights, for `k1, k3 .. k7`.
const E: [f64; 6] = [
    71.0 / 57600.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];
/// Dense output (Hairer's DOPRI5 `contd5`), for `k1, k3 .. k7`.
const D: [f64; 6] = [
    -12715105075.0 / 11282082432.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

/// `k_1 w_1 + k_2 w_2 + ...`, summed left to right: one row of the tableau applied to its stages.
#[inline(always)]
fn weighted<const N: usize, const M: usize>(k: [&State<N>; M], w: [f64; M]) -> State<N> {
    let mut acc = k[0] * w[0];
    for (kj, wj) in k.into_iter().zip(w).skip(1) {
        acc += kj * wj;
    }
    acc
}

/// The result of one attempted Dormand-Prince step.
#[derive(Debug, Clone, Copy)]
pub struct Dopri5Step<const N: usize> {
    /// 5th-order solution at `t + h`.
    pub x1: State<N>,
    /// `f(t + h, x1)`: the next step's first stage (FSAL).
    pub k7: State<N>,
    /// Local error estimate, `x5 - x4`.
    pub err: State<N>,
    /// Coefficients of the dense-output polynomial, for [`dopri5_dense`].
    pub cont: [State<N>; 5],
}

/// One Dormand-Prince 5(4) step of size `h` from `(t, x)` with `k1 = f(t, x)` known: six evaluations.
#[inline(always)]
pub fn dopri5_step<S: System<N>, const N: usize>(
    sys: &mut S,
    t: f64,
    x: &State<N>,
    k1: &State<N>,
    h: f64,
) -> Dopri5Step<N> {
    let k2 = sys.rhs(t + C2 * h, &(x + k1 * (h * A21)));
    let k3 = sys.rhs(t + C3 * h, &(x + weighted([k1, &k2], A3) * h));
    let k4 = sys.rhs(t + C4 * h, &(x + weighted([k1, &k2, &k3], A4) * h));
    let k5 = sys.rhs(t + C5 * h, &(x + weighted([k1, &k2, &k3, &k4], A5) * h));
    let k6 = sys.rhs(t + h, &(x + weighted([k1, &k2, &k3, &k4, &k5], A6) * h));
    let x1 = x + weighted([k1, &k3, &k4, &k5, &k6], B) * h;
    let k7 = sys.rhs(t + h, &x1);
    let err = weighted([k1, &k3, &k4, &k5, &k6, &k7], E) * h;
    let ydiff = x1 - x;
    let bspl = k1 * h - ydiff;
    let cont = [
        *x,
        ydiff,
        bspl,
        ydiff - k7 * h - bspl,
        weighted([k1, &k3, &k4, &k5, &k6, &k7], D) * h,
    ];
    Dopri5Step { x1, k7, err, cont }
}

/// Evaluate the Dormand-Prince dense output at `theta in [0, 1]` of the step (4th order).
#[inline]
pub fn dopri5_dense<const N: usize>(cont: &[State<N>; 5], theta: f64) -> State<N> {
    let th1 = 1.0 - theta;
    cont[0] + (cont[1] + (cont[2] + (cont[3] + cont[4] * th1) * theta) * th1) * theta
}

/// Scaled RMS norm of the local error, `sqrt(mean((err_i / (atol + rtol max(|x0_i|, |x1_i|)))^2))`:
/// a step is accepted when this is at most 1.
#[inline]
pub fn error_norm<const N: usize>(
    err: &State<N>,
    x0: &State<N>,
    x1: &State<N>,
    rtol: f64,
    atol: f64,
) -> f64 {
    let mut acc = 0.0;
    for i in 0..N {
        let sc = atol + rtol * x0[i].abs().max(x1[i].abs());
        let r = err[i] / sc;
        acc += r * r;
    }
    (acc / N as f64).sqrt()
}

/// The next step size after a step with error norm `err` (Hairer's controller: safety 0.9, growth
/// limited to 5x, shrink to 0.2x at most; no growth right after a rejection).
#[inline]
pub fn next_step_size(h: f64, err: f64, just_rejected: bool) -> f64 {
    let fac = if err == 0.0 {
        5.0
    } else {
        (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
    };
    let fac = if just_rejected { fac.min(1.0) } else { fac };
    h * fac
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `x'' = -x` written as a first-order system, with `x(t) = (cos t, -sin t)`.
    struct Oscillator;
    impl System<2> for Oscillator {
        fn rhs(&mut self, _t: f64, x: &State<2>) -> State<2> {
            State::<2>::new(x[1], -x[0])
        }
    }

    /// `x' = x cos(t)`: non-autonomous, `x(t) = exp(sin t)`.
    struct ExpSin;
    impl System<1> for ExpSin {
        fn rhs(&mut self, t: f64, x: &State<1>) -> State<1> {
            State::<1>::new(x[0] * t.cos())
        }
    }

    /// The error at `t = 2` of `x' = x cos(t)` from `x(0) = 1` in `n` steps, each of them
    /// `step(sys, t, x, k1, h)`, which gives the new state and its derivative.
    fn error_at_end(
        n: usize,
        step: impl Fn(&mut ExpSin, f64, &State<1>, &State<1>, f64) -> (State<1>, State<1>),
    ) -> f64 {
        let t_end = 2.0;
        let h = t_end / n as f64;
        let mut sys = ExpSin;
        let mut x = State::<1>::new(1.0);
        let mut k1 = sys.rhs(0.0, &x);
        for i in 0..n {
            (x, k1) = step(&mut sys, i as f64 * h, &x, &k1, h);
        }
        (x[0] - t_end.sin().exp()).abs()
    }

    fn rk4_error(n: usize) -> f64 {
        error_at_end(n, |sys, t, x, k1, h| {
            let x1 = rk4_step(sys, t, x, k1, h);
            (x1, sys.rhs(t + h, &x1))
        })
    }

    fn dopri_error(n: usize) -> f64 {
        error_at_end(n, |sys, t, x, k1, h| {
            let st = dopri5_step(sys, t, x, k1, h);
            (st.x1, st.k7)
        })
    }

    fn observed_order(err: impl Fn(usize) -> f64, n: usize) -> f64 {
        (err(n) / err(2 * n)).log2()
    }

    #[test]
    fn rk4_has_order_four() {
        let p = observed_order(rk4_error, 40);
        assert!((p - 4.0).abs() < 0.15, "observed order {p}");
    }

    #[test]
    fn dopri5_has_order_five() {
        let p = observed_order(dopri_error, 20);
        assert!((p - 5.0).abs() < 0.25, "observed order {p}");
    }

    #[test]
    fn dopri5_error_estimate_is_fourth_order_and_dense_output_is_accurate() {
        let mut sys = Oscillator;
        let x0 = State::<2>::new(1.0, 0.0);
        let k1 = sys.rhs(0.0, &x0);
        let est = |h: f64| {
            let mut s = Oscillator;
            dopri5_step(&mut s, 0.0, &x0, &k1, h).err.norm()
        };
        // Local error of the embedded 4th-order pair scales as h^5.
        let p = (est(0.1) / est(0.05)).log2();
        assert!((p - 5.0).abs() < 0.3, "error estimate order {p}");
        let h = 0.1;
        let st = dopri5_step(&mut sys, 0.0, &x0, &k1, h);
        for i in 0..=10 {
            let th = f64::from(i) / 10.0;
            let y = dopri5_dense(&st.cont, th);
            let t = th * h;
            assert!(
                (y[0] - t.cos()).abs() < 1e-8,
                "theta {th}: {}",
                y[0] - t.cos()
            );
            assert!((y[1] + t.sin()).abs() < 1e-8);
        }
        assert_eq!(dopri5_dense(&st.cont, 1.0), st.x1);
        assert_eq!(dopri5_dense(&st.cont, 0.0), x0);
    }

    #[test]
    fn hermite_is_exact_on_cubics_and_at_the_ends() {
        // x(t) = t^3 - t on [0.5, 1.5].
        let x = |t: f64| State::<1>::new(t * t * t - t);
        let f = |t: f64| State::<1>::new(3.0 * t * t - 1.0);
        let (t0, h) = (0.5, 1.0);
        for i in 0..=8 {
            let th = f64::from(i) / 8.0;
            let y = hermite(&x(t0), &f(t0), &x(t0 + h), &f(t0 + h), h, th);
            assert!((y[0] - x(t0 + th * h)[0]).abs() < 1e-14);
        }
    }

    #[test]
    fn step_size_controller_bounds() {
        assert_eq!(next_step_size(1.0, 0.0, false), 5.0);
        assert_eq!(next_step_size(1.0, 1e9, false), 0.2);
        assert!(next_step_size(1.0, 1e-9, true) <= 1.0);
        let h = next_step_size(1.0, 1.0, false);
        assert!((h - 0.9).abs() < 1e-15);
    }
}
