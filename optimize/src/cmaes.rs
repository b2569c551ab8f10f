//! CMA-ES as Hansen's tutorial "The CMA Evolution Strategy: A Tutorial" (arXiv 1604.00772)
//! summarises it: sampling (eqs 38-40), selection and recombination (eqs 41-42), cumulative
//! step-size adaptation (eqs 43-44) and the rank-one plus rank-μ covariance update (eqs 45-47),
//! with the default strategy parameters of its Table 1 (eqs 48-58). That default is active CMA:
//! each of the λ candidates has a weight (eq 53), positive for the best μ, which move the mean and
//! enter the covariance update, and negative for the other λ - μ (the first of them zero when λ is
//! odd), which enter the covariance update only, shrinking the variance in directions that did
//! badly. A negative weight's direction is rescaled to the Mahalanobis length `√n` (eq 46) and the
//! negative weights' sum is capped by `α_posdef⁻` (eq 52), which together keep `C` positive
//! definite.
//!
//! ## Where pycma's defaults differ
//!
//! pycma (the `cma` package, 4.5.0), the reference the tests compare with, computes its negative
//! weights by the same eqs 50-53 (`RecombinationWeights.finalize_negative_weights`) and rescales
//! them as eq 46 does, but departs from Table 1 in some constants. This module follows the tutorial
//! in each, the published definition; `tests/pycma.rs` says what the differences cost:
//!
//! - `c_μ`: pycma adds 1/4 to the numerator's `μ_eff - 2 + 1/μ_eff` (its `rankmu_offset`, which its
//!   source says barely changes performance). In 5-D that makes `c_μ` 0.048 instead of 0.038, and
//!   with it the negative weights' sum `α_μ⁻ = 1 + c_1/c_μ` 1.99 instead of 2.24.
//! - `c_σ`: pycma's is `(μ_eff + 2) / (n + μ_eff + 3)`, at most 1/2; the tutorial's
//!   `(μ_eff + 2) / (n + μ_eff + 5)` (0.43 against 0.37 in 5-D). `d_σ` comes to `1 + c_σ` in both
//!   for the default λ and `n ≥ 2`.
//! - `h_σ`: pycma tests the squared length,
//!   `‖p_σ‖² / (1 - (1 - c_σ)^(2(g+1))) / n < 2 + 4/(n + 1)`; the tutorial the length,
//!   `‖p_σ‖ / √(1 - (1 - c_σ)^(2(g+1))) < (1.4 + 2/(n + 1)) E‖N(0, I)‖`.
//! - `n = 1`: pycma scales `c_1` by `λ/6` and samples mirrored pairs.
//! - `E‖N(0, I)‖`: pycma tabulates it for small `n`; the tutorial's approximation is used here.
//! - pycma starts from `C = diag(exp(10⁻⁴ i / n))` rather than `I` (to avoid equal eigenvalues)
//!   and updates `C` before `σ`, which changes nothing: both updates use the generation's `σ`.
//!
//! The search runs in an unbounded space; with bounds, each candidate handed out is the
//! [`BoundTransform`] of the sampled point, and the update uses the sampled points.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::{
    AskTell, BoundTransform, Bounds, Error, StopReason, check_start, ranking, update_best,
};

/// A CMA-ES run: the strategy parameters, the state of the search distribution, and the
/// generation asked and not yet told.
#[derive(Debug, Clone, PartialEq)]
#[allow(non_snake_case, reason = "C, B and D are the tutorial's names")]
pub struct CmaEs {
    /// The search space dimension `n`.
    n: usize,
    /// The population size `λ`.
    lambda: usize,
    /// The number of parents `μ = ⌊λ/2⌋`.
    mu: usize,
    /// The recombination weights `w_1 ≥ … ≥ w_μ > 0`, summing to one (eq 53 for `i ≤ μ`).
    weights: Vec<f64>,
    /// The weights of the worse `λ - μ` candidates, `0 ≥ w_{μ+1} ≥ … ≥ w_λ` (eq 53 for `i > μ`;
    /// `w_{μ+1}` is zero when `λ` is odd), used only in the rank-μ update.
    negative_weights: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    /// `E‖N(0, I)‖`.
    chi_n: f64,
    /// The distribution mean `m`, in the unbounded space.
    mean: DVector<f64>,
    sigma: f64,
    sigma0: f64,
    p_sigma: DVector<f64>,
    p_c: DVector<f64>,
    /// The covariance matrix, `C = B D² Bᵀ`.
    C: DMatrix<f64>,
    /// The orthonormal eigenvectors of `C`, as columns.
    B: DMatrix<f64>,
    /// The square roots of the eigenvalues of `C`.
    D: DVector<f64>,
    /// The generation counter `g`: the number of generations told.
    generation: u64,
    evaluations: u64,
    transform: Option<BoundTransform>,
    rng: ChaCha8Rng,
    pending: Option<Generation>,
    best: Option<(Vec<f64>, f64)>,
}

/// One asked generation.
#[derive(Debug, Clone, PartialEq)]
struct Generation {
    /// `y_k ~ N(0, C)`, one per candidate.
    y: Vec<DVector<f64>>,
    /// The candidates handed out: `m + σ y_k`, through the bound transform if there are bounds.
    candidates: Vec<Vec<f64>>,
}

impl CmaEs {
    /// The stop test's `TolX`: a coordinate step below this times `sigma0` counts as tiny.
    pub const TOL_X_FACTOR: f64 = 1e-12;
    /// The stop test's bound on the condition number of `C`.
    pub const MAX_CONDITION: f64 = 1e14;

    /// A run from the start point `x0` with the initial step size `sigma0` (in the coordinates'
    /// units), optional box bounds that `x0` must lie in, the population size `λ` (default
    /// `4 + ⌊3 ln n⌋`, eq 48; at least 2), and the seed of the normal samples.
    pub fn new(
        x0: &[f64],
        sigma0: f64,
        bounds: Option<Bounds>,
        lambda: Option<usize>,
        seed: u64,
    ) -> Result<Self, Error> {
        check_start(x0, bounds.as_ref())?;
        if !(sigma0.is_finite() && sigma0 > 0.0) {
            return Err(Error::StepSizeNotPositive(sigma0));
        }
        let n = x0.len();
        let nf = n as f64;
        let lambda = lambda.unwrap_or(4 + (3.0 * nf.ln()).floor() as usize); // eq 48
        if lambda < 2 {
            return Err(Error::PopulationTooSmall {
                min: 2,
                got: lambda,
            });
        }
        let mu = lambda / 2;
        // eq 49: w'_i = ln((λ + 1) / 2) - ln i for i = 1, …, λ, positive for i ≤ μ, zero for
        // i = (λ + 1) / 2 when λ is odd, negative beyond.
        let raw: Vec<f64> = (1..=lambda)
            .map(|i| f64::midpoint(lambda as f64, 1.0).ln() - (i as f64).ln())
            .collect();
        let (raw_positive, raw_negative) = raw.split_at(mu);
        // Table 1: μ_eff = (Σ_{i ≤ μ} w'_i)² / Σ_{i ≤ μ} w'_i², and μ_eff⁻ the same over i > μ.
        let mass = |w: &[f64]| w.iter().sum::<f64>().powi(2) / w.iter().map(|v| v * v).sum::<f64>();
        let mu_eff = mass(raw_positive);
        let mu_eff_minus = mass(raw_negative);
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0); // eq 55
        // eq 55
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf); // eq 56
        let alpha_cov = 2.0;
        let c_1 = alpha_cov / ((nf + 1.3).powi(2) + mu_eff); // eq 57
        // eq 58; pycma adds 1/4 to the numerator's μ_eff - 2 + 1/μ_eff (see the module's notes)
        let c_mu = (1.0 - c_1).min(
            alpha_cov * (mu_eff - 2.0 + 1.0 / mu_eff)
                / ((nf + 2.0).powi(2) + alpha_cov * mu_eff / 2.0),
        );
        // The negative weights' sum: α_μ⁻ = 1 + c_1/c_μ (eq 50) makes the decay of C in eq 47
        // vanish, α_μeff⁻ = 1 + 2 μ_eff⁻ / (μ_eff + 2) (eq 51) bounds it by the negative weights'
        // own selection mass, α_posdef⁻ = (1 - c_1 - c_μ) / (n c_μ) (eq 52) keeps C positive
        // definite. With c_μ = 0 (μ_eff = 1) the first and the last are +∞ and the second decides.
        let alpha_minus = (1.0 + c_1 / c_mu)
            .min(1.0 + 2.0 * mu_eff_minus / (mu_eff + 2.0))
            .min((1.0 - c_1 - c_mu) / (nf * c_mu));
        // eq 53: the positive weights sum to one, the negative ones to -α_min⁻.
        let positive_sum: f64 = raw_positive.iter().sum();
        let negative_sum: f64 = raw_negative.iter().map(|w| w.abs()).sum();
        let weights: Vec<f64> = raw_positive.iter().map(|w| w / positive_sum).collect();
        let negative_weights: Vec<f64> = raw_negative
            .iter()
            .map(|w| alpha_minus * w / negative_sum)
            .collect();
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let transform = bounds.map(BoundTransform::new);
        let mean = match &transform {
            Some(t) => DVector::from_vec(t.inverse(x0)),
            None => DVector::from_column_slice(x0),
        };
        Ok(Self {
            n,
            lambda,
            mu,
            weights,
            negative_weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            mean,
            sigma: sigma0,
            sigma0,
            p_sigma: DVector::zeros(n),
            p_c: DVector::zeros(n),
            C: DMatrix::identity(n, n),
            B: DMatrix::identity(n, n),
            D: DVector::from_element(n, 1.0),
            generation: 0,
            evaluations: 0,
            transform,
            rng: ChaCha8Rng::seed_from_u64(seed),
            pending: None,
            best: None,
        })
    }

    /// One generation of `λ` candidates (eqs 38-40). Asking again before telling returns the same
    /// generation.
    #[allow(non_snake_case, reason = "the tutorial's names")]
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        if let Some(pending) = &self.pending {
            return pending.candidates.clone();
        }
        let mut y = Vec::with_capacity(self.lambda);
        let mut candidates = Vec::with_capacity(self.lambda);
        for _ in 0..self.lambda {
            let z = DVector::from_fn(self.n, |_, _| StandardNormal.sample(&mut self.rng)); // eq 38
            let y_k = &self.B * z.component_mul(&self.D); // eq 39: y_k = B D z_k ~ N(0, C)
            let x_k = &self.mean + self.sigma * &y_k; // eq 40
            candidates.push(match &self.transform {
                Some(t) => t.transform(x_k.as_slice()),
                None => x_k.as_slice().to_vec(),
            });
            y.push(y_k);
        }
        let pending = Generation { y, candidates };
        let out = pending.candidates.clone();
        self.pending = Some(pending);
        out
    }

    /// The values of the asked generation, in candidate order; updates the mean, the step size,
    /// the evolution paths and the covariance matrix (eqs 41-47).
    #[allow(non_snake_case, reason = "the tutorial's names")]
    pub fn tell(&mut self, values: &[f64]) -> Result<(), Error> {
        let Some(generation) = self.pending.take() else {
            return Err(Error::NothingAsked);
        };
        if values.len() != self.lambda {
            self.pending = Some(generation); // still asked: a correct tell can follow
            return Err(Error::ValueCount {
                expected: self.lambda,
                got: values.len(),
            });
        }
        let Generation { y, candidates } = generation;
        for (x, &f) in candidates.iter().zip(values) {
            update_best(&mut self.best, x, f);
        }
        self.evaluations += self.lambda as u64;
        let order = ranking(values);
        let n = self.n as f64;

        // Selection and recombination.
        let y_w = order
            .iter()
            .zip(&self.weights)
            .fold(DVector::zeros(self.n), |acc, (&k, &w)| acc + w * &y[k]); // eq 41
        self.mean += self.sigma * &y_w; // eq 42, c_m = 1

        // Step-size control.
        let d_inv = self.D.map(|d| 1.0 / d);
        // C^(-1/2) ⟨y⟩_w = B D⁻¹ Bᵀ ⟨y⟩_w
        let c_inv_sqrt_y_w = &self.B * (self.B.tr_mul(&y_w)).component_mul(&d_inv);
        self.p_sigma = (1.0 - self.c_sigma) * &self.p_sigma
            + (self.c_sigma * (2.0 - self.c_sigma) * self.mu_eff).sqrt() * c_inv_sqrt_y_w; // eq 43
        let p_sigma_norm = self.p_sigma.norm();
        // eq 44
        self.sigma *= ((self.c_sigma / self.d_sigma) * (p_sigma_norm / self.chi_n - 1.0)).exp();

        // Covariance matrix adaptation. h_σ stalls the update of p_c while ‖p_σ‖ is large.
        let g1 = (self.generation + 1) as f64;
        let h_sigma = p_sigma_norm / (1.0 - (1.0 - self.c_sigma).powf(2.0 * g1)).sqrt()
            < (1.4 + 2.0 / (n + 1.0)) * self.chi_n;
        let h_sigma = if h_sigma { 1.0 } else { 0.0 };
        self.p_c = (1.0 - self.c_c) * &self.p_c
            + h_sigma * (self.c_c * (2.0 - self.c_c) * self.mu_eff).sqrt() * &y_w; // eq 45
        let delta_h_sigma = (1.0 - h_sigma) * self.c_c * (2.0 - self.c_c);
        // Σ w_j over all λ weights: 1 - α_min⁻, so c_1 + c_μ Σ w_j = 0 when α_min⁻ = α_μ⁻.
        let sum_w = self
            .weights
            .iter()
            .chain(&self.negative_weights)
            .sum::<f64>();
        let mut rank_mu = DMatrix::zeros(self.n, self.n);
        for (&k, &w) in order.iter().zip(&self.weights) {
            rank_mu.ger(w, &y[k], &y[k], 1.0); // w_i° = w_i for positive weights (eq 46)
        }
        for (&k, &w) in order[self.mu..].iter().zip(&self.negative_weights) {
            // eq 46: w_i° = w_i n / ‖C^(-1/2) y_i‖², with ‖C^(-1/2) y‖ = ‖D⁻¹ Bᵀ y‖ under the C
            // that sampled y. A zero y (its outer product is zero anyway) keeps weight zero.
            let mahalanobis2 = self.B.tr_mul(&y[k]).component_mul(&d_inv).norm_squared();
            let w_o = if mahalanobis2 > 0.0 {
                w * n / mahalanobis2
            } else {
                0.0
            };
            rank_mu.ger(w_o, &y[k], &y[k], 1.0);
        }
        self.C = (1.0 + self.c_1 * delta_h_sigma - self.c_1 - self.c_mu * sum_w) * &self.C
            + self.c_1 * &self.p_c * self.p_c.transpose()
            + self.c_mu * rank_mu; // eq 47
        self.C = (&self.C + self.C.transpose()) * 0.5; // symmetric to the last bit
        self.decompose();
        self.generation += 1;
        Ok(())
    }

    /// `C = B D² Bᵀ`: eigenvectors into `B`, square roots of the eigenvalues into `D`. Rounding can
    /// leave an eigenvalue of a nearly singular `C` at or below zero; it is floored at a tiny
    /// positive value relative to the largest so that `D⁻¹` stays finite.
    #[allow(non_snake_case, reason = "the tutorial's names")]
    fn decompose(&mut self) {
        let eigen = SymmetricEigen::new(self.C.clone());
        let largest = eigen.eigenvalues.max().max(f64::MIN_POSITIVE);
        self.D = eigen.eigenvalues.map(|e| e.max(largest * 1e-300).sqrt());
        self.B = eigen.eigenvectors;
    }

    /// The best candidate told so far with a finite value, and that value.
    pub fn best(&self) -> Option<(&[f64], f64)> {
        self.best.as_ref().map(|(x, f)| (x.as_slice(), *f))
    }

    /// The number of values told so far.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// The stop test: `TolX` (every coordinate's step `σ·sqrt(C_ii)` and `σ·|p_c,i|` below
    /// [`Self::TOL_X_FACTOR`]` · sigma0`) or `ConditionCov` (the condition number of `C` above
    /// [`Self::MAX_CONDITION`]).
    pub fn stop(&self) -> Option<StopReason> {
        let step = (0..self.n)
            .map(|i| self.C[(i, i)].sqrt().max(self.p_c[i].abs()))
            .fold(0.0, f64::max)
            * self.sigma;
        if step < Self::TOL_X_FACTOR * self.sigma0 {
            return Some(StopReason::TolX { step });
        }
        let condition = self.condition_number();
        if condition > Self::MAX_CONDITION {
            return Some(StopReason::ConditionCov { condition });
        }
        None
    }

    /// The condition number of `C`, `(max D / min D)²`.
    pub fn condition_number(&self) -> f64 {
        (self.D.max() / self.D.min()).powi(2)
    }

    /// The step size `σ`.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// The distribution mean, through the bound transform if there are bounds.
    pub fn mean(&self) -> Vec<f64> {
        match &self.transform {
            Some(t) => t.transform(self.mean.as_slice()),
            None => self.mean.as_slice().to_vec(),
        }
    }

    /// The population size `λ`.
    pub fn lambda(&self) -> usize {
        self.lambda
    }

    /// The number of parents `μ`.
    pub fn mu(&self) -> usize {
        self.mu
    }

    /// The variance effective selection mass `μ_eff = (Σ w_i)² / Σ w_i²`.
    pub fn mu_eff(&self) -> f64 {
        self.mu_eff
    }

    /// The number of generations told.
    pub fn generation(&self) -> u64 {
        self.generation
    }
}

impl AskTell for CmaEs {
    fn ask(&mut self) -> Vec<Vec<f64>> {
        CmaEs::ask(self)
    }
    fn tell(&mut self, values: &[f64]) -> Result<(), Error> {
        CmaEs::tell(self, values)
    }
    fn best(&self) -> Option<(&[f64], f64)> {
        CmaEs::best(self)
    }
    fn evaluations(&self) -> u64 {
        CmaEs::evaluations(self)
    }
    fn stop(&self) -> Option<StopReason> {
        CmaEs::stop(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_strategy_parameters_follow_table_1() {
        // n = 10: λ = 4 + ⌊3 ln 10⌋ = 10, μ = 5.
        let es = CmaEs::new(&[0.0; 10], 1.0, None, None, 1).unwrap();
        assert_eq!((es.lambda, es.mu), (10, 5));
        let w: f64 = es.weights.iter().sum();
        assert!((w - 1.0).abs() < 1e-15);
        assert!(es.weights.windows(2).all(|p| p[0] > p[1] && p[1] > 0.0));
        // μ_eff of these weights is about 3.17 (for λ = 10; 1 ≤ μ_eff ≤ μ in general).
        assert!(es.mu_eff > 3.1 && es.mu_eff < 3.2, "{}", es.mu_eff);
        assert!(es.c_1 + es.c_mu <= 1.0);
        assert!(es.c_sigma < 1.0 && es.c_c < 1.0 && es.d_sigma >= 1.0);
        // n = 2: λ = 4 + ⌊3 ln 2⌋ = 6.
        assert_eq!(CmaEs::new(&[0.0; 2], 1.0, None, None, 1).unwrap().lambda, 6);
    }

    /// The weights of eqs 49-53 against pycma 4.5.0's `RecombinationWeights(λ)` after
    /// `finalize_negative_weights(n, c_1, c_μ)` with this module's (the tutorial's) `c_1` and
    /// `c_μ`: in 5-D `α_μ⁻` is the smallest bound (`c_1 + c_μ Σ w_j = 0`); in 3-D with λ = 7
    /// `α_μeff⁻` is (so `C` decays), and `w_4` is zero.
    #[test]
    fn weights_follow_eq_53_with_negative_weights() {
        let cases: [(usize, &[f64]); 2] = [
            (
                5,
                &[
                    0.5299301844787792,
                    0.2857142857142857,
                    0.14285714285714282,
                    0.041498386949792215,
                    -0.16727950680988085,
                    -0.4567490477558585,
                    -0.701492057363521,
                    -0.913498095511717,
                ],
            ),
            (
                3,
                &[
                    0.5856451065097651,
                    0.29282255325488254,
                    0.12153234023535246,
                    0.0,
                    -0.4241269418431742,
                    -0.7706638857059224,
                    -1.0636566969842556,
                ],
            ),
        ];
        for (n, expected) in cases {
            let es = CmaEs::new(&vec![0.0; n], 1.0, None, None, 1).unwrap();
            let all: Vec<f64> = es
                .weights
                .iter()
                .chain(&es.negative_weights)
                .copied()
                .collect();
            assert_eq!(all.len(), expected.len());
            for (w, e) in all.iter().zip(expected) {
                assert!((w - e).abs() <= 1e-14, "n = {n}: {all:?}");
            }
            let sum: f64 = all.iter().sum();
            let decay = es.c_1 + es.c_mu * sum;
            assert!(es.negative_weights.windows(2).all(|p| p[0] > p[1]));
            if n == 5 {
                assert!(decay.abs() < 1e-15, "{decay}");
            } else {
                assert!(decay > 0.03, "{decay}");
            }
        }
    }

    #[test]
    fn covariance_stays_symmetric_positive_definite() {
        let mut es = CmaEs::new(&[1.0; 4], 0.5, None, None, 3).unwrap();
        for _ in 0..200 {
            let xs = es.ask();
            let f: Vec<f64> = xs
                .iter()
                .map(|x| {
                    x.iter()
                        .enumerate()
                        .map(|(i, v)| (i as f64 + 1.0) * v * v)
                        .sum()
                })
                .collect();
            es.tell(&f).unwrap();
            assert_eq!(es.C, es.C.transpose());
            assert!(es.D.iter().all(|d| *d > 0.0));
        }
    }
}
