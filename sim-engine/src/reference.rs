//! Joint-angle references `phi_d(t)` with their derivatives up to the 4th (docs/model.md section 4).
//!
//! `du_1` needs the reference's 4th derivative, so every reference here is at least C4: truncated
//! Fourier series (the default gait, sinusoids, fitted gait cycles) and a degree-9 smoothstep whose
//! first four derivatives vanish at both ends.

use crate::error::{EngineError, Refusal};
use crate::memo::Memo;
use nalgebra::{DMatrix, DVector};
use std::f64::consts::TAU;

/// `[phi_d, dphi_d, d2phi_d, d3phi_d, d4phi_d]` at one instant (rad, rad/s, ..., rad/s^4).
pub type RefDerivs = [f64; 5];

/// Highest number of harmonics a Fourier reference may carry.
pub const MAX_HARMONICS: usize = 64;

/// A reference trajectory, ready to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    /// `a0 + sum_k (a_k cos(k w t) + b_k sin(k w t))`.
    Fourier(FourierSeries),
    /// A C4 step from `initial_rad` to `final_rad`.
    SmoothStep(SmoothStep),
}

impl Reference {
    /// The paper's default gait (docs/model.md section 4): period 1.2 s,
    /// `0.15 + 0.30 cos(wt) + 0.05 sin(wt) - 0.04 cos(2wt) + 0.03 sin(2wt)`.
    pub fn default_gait() -> Self {
        Reference::Fourier(FourierSeries {
            period_s: 1.2,
            a0: 0.15,
            cos: vec![0.30, -0.04],
            sin: vec![0.05, 0.03],
        })
    }

    /// `offset + amplitude sin(2 pi f t + phase)`.
    pub fn sinusoid(
        offset_rad: f64,
        amplitude_rad: f64,
        frequency_hz: f64,
        phase_rad: f64,
    ) -> Self {
        let (sp, cp) = phase_rad.sin_cos();
        // A sin(wt + p) = A cos(p) sin(wt) + A sin(p) cos(wt)
        Reference::Fourier(FourierSeries {
            period_s: 1.0 / frequency_hz,
            a0: offset_rad,
            cos: vec![amplitude_rad * sp],
            sin: vec![amplitude_rad * cp],
        })
    }

    /// Evaluate the reference and its first four derivatives at `t_s`.
    #[inline]
    pub fn eval(&self, t_s: f64) -> RefDerivs {
        match self {
            Reference::Fourier(f) => f.eval(t_s),
            Reference::SmoothStep(s) => s.eval(t_s),
        }
    }

    /// The reference's 5th derivative at `t_s` (rad/s^5): the time derivative of what
    /// [`Reference::eval`] gives last, which a linearly implicit solver's `df/dt` needs. A smooth
    /// step's jumps at its two ends (it is C4, not C5) are breakpoints.
    pub fn fifth_derivative(&self, t_s: f64) -> f64 {
        match self {
            Reference::Fourier(f) => f.fifth_derivative(t_s),
            Reference::SmoothStep(s) => s.fifth_derivative(t_s),
        }
    }

    /// The first time after `t_s` where the reference's 5th derivative jumps (a smooth step's
    /// start and end); `None` if there is none.
    pub fn next_breakpoint(&self, t_s: f64) -> Option<f64> {
        match self {
            Reference::Fourier(_) => None,
            Reference::SmoothStep(s) => [s.start_s, s.start_s + s.rise_s]
                .into_iter()
                .find(|&b| b > t_s),
        }
    }

    /// The period for periodic references (s).
    pub fn period_s(&self) -> Option<f64> {
        match self {
            Reference::Fourier(f) => Some(f.period_s),
            Reference::SmoothStep(_) => None,
        }
    }

    /// Smallest and largest `phi_d` over `[0, duration_s]` (rad).
    ///
    /// A smooth step is monotone, so its range is its two levels. A Fourier series is sampled at
    /// 1025 points over one period (or the whole run, if shorter): the extremes it misses lie
    /// between samples, within `max |phi_d''| * (span / 2048)^2 / 2` (about 1e-5 rad for the default
    /// gait), far inside the 0.1 rad margin the stability bound adds on both sides. A Fourier
    /// series' range is kept in `memo` by its coefficients and span.
    pub fn range(&self, duration_s: f64, memo: &Memo) -> (f64, f64) {
        match self {
            Reference::SmoothStep(s) => (
                s.initial_rad.min(s.final_rad),
                s.initial_rad.max(s.final_rad),
            ),
            Reference::Fourier(f) => {
                let span = duration_s.min(f.period_s);
                // The length of `cos` makes the key split one way only, should the two lists
                // ever differ in length.
                let key: Vec<u64> = std::iter::once(f.cos.len() as u64)
                    .chain(
                        [span, f.period_s, f.a0]
                            .iter()
                            .chain(&f.cos)
                            .chain(&f.sin)
                            .map(|x| x.to_bits()),
                    )
                    .collect();
                memo.fourier_range
                    .get_or_compute(key, || f.range_over(span))
            }
        }
    }
}

/// A truncated Fourier series with period `period_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct FourierSeries {
    /// Period (s).
    pub period_s: f64,
    /// Mean value (rad).
    pub a0: f64,
    /// Cosine coefficients of harmonics 1, 2, ... (rad).
    pub cos: Vec<f64>,
    /// Sine coefficients of harmonics 1, 2, ... (rad); same length as `cos`.
    pub sin: Vec<f64>,
}

impl FourierSeries {
    /// Lowest and highest value on 1025 evenly spaced times of `[0, span_s]` (rad).
    fn range_over(&self, span_s: f64) -> (f64, f64) {
        let n = 1024;
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for i in 0..=n {
            let v = self.eval(span_s * f64::from(i) / f64::from(n))[0];
            lo = lo.min(v);
            hi = hi.max(v);
        }
        (lo, hi)
    }

    /// Evaluate with one `sin_cos` call; higher harmonics by angle addition.
    #[inline]
    pub fn eval(&self, t_s: f64) -> RefDerivs {
        let w = TAU / self.period_s;
        // Reduce the phase to one period first: keeps the argument small for long runs.
        let phase = (t_s / self.period_s).fract() * TAU;
        let (s1, c1) = phase.sin_cos();
        let (mut sk, mut ck) = (s1, c1);
        let mut r = [self.a0, 0.0, 0.0, 0.0, 0.0];
        for (k, (&a, &b)) in self.cos.iter().zip(&self.sin).enumerate() {
            let om = w * (k + 1) as f64;
            let om2 = om * om;
            // d/dt of (a cos + b sin) cycles through p, om q, -om^2 p, -om^3 q, om^4 p.
            let p = a * ck + b * sk;
            let q = b * ck - a * sk;
            r[0] += p;
            r[1] += om * q;
            r[2] -= om2 * p;
            r[3] -= om2 * om * q;
            r[4] += om2 * om2 * p;
            let (sn, cn) = (sk * c1 + ck * s1, ck * c1 - sk * s1);
            sk = sn;
            ck = cn;
        }
        r
    }

    /// The 5th derivative at `t_s`: `sum_k om_k^5 (b_k cos - a_k sin)` (rad/s^5).
    pub fn fifth_derivative(&self, t_s: f64) -> f64 {
        let w = TAU / self.period_s;
        let phase = (t_s / self.period_s).fract() * TAU;
        let (s1, c1) = phase.sin_cos();
        let (mut sk, mut ck) = (s1, c1);
        let mut r5 = 0.0;
        for (k, (&a, &b)) in self.cos.iter().zip(&self.sin).enumerate() {
            let om = w * (k + 1) as f64;
            let om2 = om * om;
            r5 += om2 * om2 * om * (b * ck - a * sk);
            let (sn, cn) = (sk * c1 + ck * s1, ck * c1 - sk * s1);
            sk = sn;
            ck = cn;
        }
        r5
    }
}

/// A C4-smooth step: `initial + (final - initial) p((t - start) / rise)` with the degree-9 smoothstep
/// `p(x) = 126x^5 - 420x^6 + 540x^7 - 315x^8 + 70x^9`, whose first four derivatives vanish at 0 and 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothStep {
    /// Value before the step (rad).
    pub initial_rad: f64,
    /// Value after the step (rad).
    pub final_rad: f64,
    /// When the step starts (s).
    pub start_s: f64,
    /// How long the rise takes (s), > 0.
    pub rise_s: f64,
}

impl SmoothStep {
    /// Evaluate with derivatives.
    pub fn eval(&self, t_s: f64) -> RefDerivs {
        let x = (t_s - self.start_s) / self.rise_s;
        let h = self.final_rad - self.initial_rad;
        if x <= 0.0 {
            return [self.initial_rad, 0.0, 0.0, 0.0, 0.0];
        }
        if x >= 1.0 {
            return [self.final_rad, 0.0, 0.0, 0.0, 0.0];
        }
        let x2 = x * x;
        let x3 = x2 * x;
        let x4 = x3 * x;
        // p and its derivatives, Horner in x on the remaining factor.
        let p = x4 * x * (126.0 + x * (-420.0 + x * (540.0 + x * (-315.0 + x * 70.0))));
        let p1 = x4 * (630.0 + x * (-2520.0 + x * (3780.0 + x * (-2520.0 + x * 630.0))));
        let p2 = x3 * (2520.0 + x * (-12600.0 + x * (22680.0 + x * (-17640.0 + x * 5040.0))));
        let p3 = x2 * (7560.0 + x * (-50400.0 + x * (113400.0 + x * (-105840.0 + x * 35280.0))));
        let p4 = x * (15120.0 + x * (-151200.0 + x * (453600.0 + x * (-529200.0 + x * 211680.0))));
        let r = 1.0 / self.rise_s;
        [
            self.initial_rad + h * p,
            h * p1 * r,
            h * p2 * r * r,
            h * p3 * r * r * r,
            h * p4 * r * r * r * r,
        ]
    }
}

impl SmoothStep {
    /// The 5th derivative at `t_s` (rad/s^5); zero outside the rise.
    pub fn fifth_derivative(&self, t_s: f64) -> f64 {
        let x = (t_s - self.start_s) / self.rise_s;
        if !(0.0..1.0).contains(&x) {
            return 0.0;
        }
        let p5 = 15120.0 + x * (-302400.0 + x * (1360800.0 + x * (-2116800.0 + x * 1058400.0)));
        (self.final_rad - self.initial_rad) * p5 / self.rise_s.powi(5)
    }
}

/// A Fourier series fitted to samples of one cycle, with the quality of the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FourierFit {
    /// The fitted series.
    pub series: FourierSeries,
    /// Root-mean-square residual of the fit over the samples (rad).
    pub residual_rms_rad: f64,
    /// Largest absolute residual over the samples (rad).
    pub residual_max_rad: f64,
}

/// Least-squares fit of a truncated Fourier series with `harmonics` harmonics to samples
/// `(t_i, y_i)` of one cycle of period `period_s`.
///
/// The design matrix `[1, cos(k w t_i), sin(k w t_i)]` is solved by SVD (nalgebra), which also tells
/// whether the samples determine the coefficients (rank `2 harmonics + 1`).
pub fn fit_fourier(
    period_s: f64,
    times_s: &[f64],
    values_rad: &[f64],
    harmonics: usize,
) -> Result<FourierFit, EngineError> {
    let n = values_rad.len();
    let cols = 2 * harmonics + 1;
    if harmonics == 0 || harmonics > MAX_HARMONICS {
        return Err(EngineError::new(
            Refusal::FitHarmonics,
            format!("must be between 1 and {MAX_HARMONICS}, got {harmonics}"),
        ));
    }
    if times_s.len() != n {
        return Err(EngineError::new(
            Refusal::FitTimes,
            format!("has {} entries but values_rad has {n}", times_s.len()),
        ));
    }
    if n < cols {
        return Err(EngineError::new(
            Refusal::FitValues,
            format!("{harmonics} harmonics need at least {cols} samples, got {n}"),
        ));
    }
    let w = TAU / period_s;
    let a = DMatrix::from_fn(n, cols, |i, j| {
        if j == 0 {
            1.0
        } else {
            let k = j.div_ceil(2) as f64;
            let x = k * w * times_s[i];
            if j % 2 == 1 { x.cos() } else { x.sin() }
        }
    });
    let y = DVector::from_column_slice(values_rad);
    let svd = a.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let rank = svd.rank(smax * 1e-10);
    if rank < cols {
        return Err(EngineError::new(
            Refusal::FitTimes,
            format!(
                "the samples do not determine {harmonics} harmonics (rank {rank} of {cols}): \
                 spread them over the whole cycle"
            ),
        ));
    }
    let coef = svd
        .solve(&y, smax * 1e-12)
        .map_err(|e| EngineError::new(Refusal::FitValues, e.to_string()))?;
    let resid = &a * &coef - &y;
    let residual_rms_rad = (resid.norm_squared() / n as f64).sqrt();
    let residual_max_rad = resid.amax();
    let cos = (0..harmonics).map(|k| coef[1 + 2 * k]).collect();
    let sin = (0..harmonics).map(|k| coef[2 + 2 * k]).collect();
    Ok(FourierFit {
        series: FourierSeries {
            period_s,
            a0: coef[0],
            cos,
            sin,
        },
        residual_rms_rad,
        residual_max_rad,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_check(r: &Reference, t: f64) {
        fd_check_h(r, t, 1e-4);
    }

    fn fd_check_h(r: &Reference, t: f64, h: f64) {
        let a = r.eval(t - h);
        let b = r.eval(t + h);
        let c = r.eval(t);
        for order in 0..4 {
            let fd = (b[order] - a[order]) / (2.0 * h);
            let scale = 1.0 + c[order + 1].abs();
            assert!(
                (fd - c[order + 1]).abs() < 1e-5 * scale,
                "order {} at t={t}: fd {fd} vs {}",
                order + 1,
                c[order + 1]
            );
        }
    }

    #[test]
    fn default_gait_matches_model_md() {
        let r = Reference::default_gait();
        let w = TAU / 1.2;
        for i in 0..100 {
            let t = 0.037 * f64::from(i);
            let want = 0.15 + 0.30 * (w * t).cos() + 0.05 * (w * t).sin()
                - 0.04 * (2.0 * w * t).cos()
                + 0.03 * (2.0 * w * t).sin();
            let got = r.eval(t)[0];
            assert!((got - want).abs() < 1e-13, "t={t}: {got} vs {want}");
            // Second derivative in closed form.
            let want2 = -w * w * (0.30 * (w * t).cos() + 0.05 * (w * t).sin())
                - 4.0 * w * w * (-0.04 * (2.0 * w * t).cos() + 0.03 * (2.0 * w * t).sin());
            assert!((r.eval(t)[2] - want2).abs() < 1e-11);
            fd_check(&r, t);
        }
        let (lo, hi) = r.range(6.0, &Memo::new());
        assert!(
            (lo + 0.19).abs() < 0.01 && (hi - 0.44).abs() < 0.01,
            "{lo} {hi}"
        );
    }

    #[test]
    fn range_is_within_its_documented_error_of_a_fine_sampling() {
        for r in [
            Reference::default_gait(),
            Reference::sinusoid(0.1, 0.2, 0.8, 0.3),
        ] {
            let (lo, hi) = r.range(6.0, &Memo::new());
            let period = r.period_s().unwrap_or(6.0).min(6.0);
            let n = 1 << 18;
            let (mut flo, mut fhi) = (f64::INFINITY, f64::NEG_INFINITY);
            for i in 0..=n {
                let v = r.eval(period * f64::from(i) / f64::from(n))[0];
                flo = flo.min(v);
                fhi = fhi.max(v);
            }
            // Sampled extremes never overshoot, and miss by at most 1e-5 rad.
            assert!(lo >= flo && hi <= fhi, "{lo} {hi} vs {flo} {fhi}");
            assert!(
                lo - flo < 1e-5 && fhi - hi < 1e-5,
                "{lo} {hi} vs {flo} {fhi}"
            );
        }
        let s = Reference::SmoothStep(SmoothStep {
            initial_rad: 0.3,
            final_rad: -0.2,
            start_s: 1.0,
            rise_s: 0.5,
        });
        assert_eq!(s.range(6.0, &Memo::new()), (-0.2, 0.3));
    }

    #[test]
    fn memoised_ranges_equal_computed_ones_bit_for_bit() {
        let mut refs = Vec::new();
        for i in 0..40 {
            let x = f64::from(i);
            refs.push(Reference::sinusoid(0.01 * x, 0.2, 0.5 + 0.1 * x, 0.3));
            let mut gait = Reference::default_gait();
            if let Reference::Fourier(f) = &mut gait {
                f.period_s = 0.8 + 0.01 * x;
            }
            refs.push(gait);
        }
        // More keys than the memo keeps, twice: hits and misses after eviction alike.
        let memo = Memo::new();
        for _ in 0..2 {
            for (i, r) in refs.iter().enumerate() {
                let Reference::Fourier(f) = r else {
                    unreachable!("only Fourier references above")
                };
                // The same coefficients over a shorter span than a period, then a whole one.
                for duration in [0.3, 6.0] {
                    let (lo, hi) = r.range(duration, &memo);
                    let (clo, chi) = f.range_over(duration.min(f.period_s));
                    assert_eq!(
                        (lo.to_bits(), hi.to_bits()),
                        (clo.to_bits(), chi.to_bits()),
                        "{i} over {duration} s"
                    );
                }
            }
        }
    }

    #[test]
    fn sinusoid_and_smooth_step_derivatives() {
        let s = Reference::sinusoid(0.1, 0.2, 0.8, 0.3);
        for i in 0..40 {
            let t = 0.05 * f64::from(i);
            let want = 0.1 + 0.2 * (TAU * 0.8 * t + 0.3).sin();
            assert!((s.eval(t)[0] - want).abs() < 1e-14);
            fd_check(&s, t);
        }
        let st = Reference::SmoothStep(SmoothStep {
            initial_rad: 0.0,
            final_rad: 0.5,
            start_s: 0.5,
            rise_s: 0.4,
        });
        assert_eq!(st.eval(0.2), [0.0; 5]);
        assert_eq!(st.eval(1.0), [0.5, 0.0, 0.0, 0.0, 0.0]);
        assert!(
            (st.eval(0.7)[0] - 0.25).abs() < 1e-15,
            "symmetric about the middle"
        );
        for i in 1..40 {
            // The step's 5th derivative is large: a finer difference keeps truncation small.
            fd_check_h(&st, 0.5 + 0.01 * f64::from(i), 1e-5);
        }
        // C4 at the ends: the derivatives go to zero continuously.
        let near = st.eval(0.5 + 1e-9);
        assert!(near[1..].iter().all(|d| d.abs() < 1e-3), "{near:?}");
    }

    #[test]
    fn fourier_fit_recovers_a_series_and_reports_residual() {
        let truth = Reference::default_gait();
        let n = 60;
        let times: Vec<f64> = (0..n).map(|i| 1.2 * f64::from(i) / f64::from(n)).collect();
        let values: Vec<f64> = times.iter().map(|&t| truth.eval(t)[0]).collect();
        let fit = fit_fourier(1.2, &times, &values, 4).expect("fit");
        assert!(fit.residual_rms_rad < 1e-14, "{}", fit.residual_rms_rad);
        assert!((fit.series.a0 - 0.15).abs() < 1e-13);
        assert!((fit.series.cos[0] - 0.30).abs() < 1e-13);
        assert!((fit.series.sin[1] - 0.03).abs() < 1e-13);
        assert!(fit.series.cos[3].abs() < 1e-13);
        // A square wave cannot be fitted exactly by 3 harmonics: the residual says so.
        let sq: Vec<f64> = times
            .iter()
            .map(|&t| if t < 0.6 { 0.2 } else { -0.2 })
            .collect();
        let fit = fit_fourier(1.2, &times, &sq, 3).expect("fit");
        assert!(fit.residual_rms_rad > 0.01, "{}", fit.residual_rms_rad);
    }

    #[test]
    fn fourier_fit_rejects_underdetermined_input() {
        let e = fit_fourier(1.0, &[0.0, 0.1, 0.2], &[0.0, 0.1, 0.2], 2).unwrap_err();
        assert_eq!(e.refusal, Refusal::FitValues, "{e}");
        // Enough samples, but all at the same phase.
        let t = vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let e = fit_fourier(1.0, &t, &[0.0; 7], 2).unwrap_err();
        assert_eq!(e.refusal, Refusal::FitTimes, "{e}");
        let e = fit_fourier(1.0, &[0.0], &[0.0], 0).unwrap_err();
        assert_eq!(e.refusal, Refusal::FitHarmonics, "{e}");
    }
}
