//! Test functions and a driver loop shared by the integration tests.

#![allow(dead_code, reason = "each test binary uses a part")]

use seasim_optimize::AskTell;

/// The sphere `Σ x_i²`, minimum 0 at the origin.
pub fn sphere(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}

/// Rosenbrock `Σ 100 (x_{i+1} - x_i²)² + (1 - x_i)²`, minimum 0 at all ones.
pub fn rosenbrock(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

/// The shifted ellipsoid `Σ 10^(6 i / (n - 1)) (x_i - (i + 1))²` (i from 0, so the minimum 0 is at
/// `(1, 2, …, n)`), condition number 10⁶.
pub fn ellipsoid(x: &[f64]) -> f64 {
    let n = x.len();
    x.iter()
        .enumerate()
        .map(|(i, v)| {
            let scale = if n > 1 {
                10f64.powf(6.0 * i as f64 / (n - 1) as f64)
            } else {
                1.0
            };
            scale * (v - (i as f64 + 1.0)).powi(2)
        })
        .sum()
}

/// How a driven run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// The evaluations up to the end of the ask in which the best value first fell below the
    /// target, if it did.
    pub evaluations_to_target: Option<u64>,
    /// The best value told.
    pub best: f64,
    /// All evaluations told.
    pub evaluations: u64,
}

/// Asks and tells `f` until the best value falls below `target`, the optimizer's stop test fires,
/// or `max_evaluations` are spent.
pub fn drive(
    optimizer: &mut dyn AskTell,
    f: &dyn Fn(&[f64]) -> f64,
    target: f64,
    max_evaluations: u64,
) -> Run {
    let mut evaluations_to_target = None;
    while optimizer.evaluations() < max_evaluations && optimizer.stop().is_none() {
        let xs = optimizer.ask();
        let values: Vec<f64> = xs.iter().map(|x| f(x)).collect();
        optimizer.tell(&values).expect("tell the asked count");
        if optimizer.best().is_some_and(|(_, b)| b < target) {
            evaluations_to_target = Some(optimizer.evaluations());
            break;
        }
    }
    Run {
        evaluations_to_target,
        best: optimizer.best().map_or(f64::INFINITY, |(_, b)| b),
        evaluations: optimizer.evaluations(),
    }
}

/// The median of `values` (the mean of the middle two for an even count).
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len().is_multiple_of(2) {
        f64::midpoint(v[m - 1], v[m])
    } else {
        v[m]
    }
}
