//! Robustness margin to one disturbance: the largest scale of its amplitude for which a run
//! neither diverges nor lets `max |e|` after the transient exceed a tolerance.
//!
//! The search is a pure state machine, [`MarginSearch`]: it says which scale to run next and is
//! told whether that run passed, so that a caller can run each step locally ([`margin`]) or as a
//! job on a server. It first runs scale 0 (the scenario without that disturbance: if that fails
//! the margin is 0), then doubles from 1 until a run fails (or [`MarginSearch`]'s largest scale
//! passes), then bisects geometrically between the largest passing and the smallest failing scale
//! until they are within the relative tolerance. The margin is the largest passing scale; it
//! assumes that a larger disturbance is never easier to take, which the bracket's two runs show at
//! its ends but nothing shows in between.

use crate::disturbance::Disturbance;
use crate::error::{EngineError, Refusal};
use crate::memo::Memo;
use crate::sim::{Observer, Outcome, Scenario, Status, simulate_in};

/// What decides a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarginCriterion {
    /// Which disturbance of the scenario is scaled (its index).
    pub disturbance: usize,
    /// Largest `max |e|` after the transient a passing run may have (rad).
    pub tolerance_rad: f64,
    /// The search stops when the bracket's ends are within this ratio minus 1 (e.g. 0.01).
    pub rel_tol: f64,
    /// Largest scale tried: a search that passes there reports that scale with no upper end.
    pub max_scale: f64,
}

impl MarginCriterion {
    /// Whether a run passed: it ran to the end and its error after the transient is within the
    /// tolerance.
    pub fn passed(&self, out: &Outcome) -> bool {
        self.passes(
            out.status.as_str(),
            out.metrics.max_abs_error_after_transient_rad,
        )
    }

    /// [`MarginCriterion::passed`] from a run's status word and its error after the transient
    /// (`None`: not measured, an empty window, which passes nothing).
    pub fn passes(&self, status: &str, max_abs_error_after_transient_rad: Option<f64>) -> bool {
        status == Status::Succeeded.as_str()
            && max_abs_error_after_transient_rad.is_some_and(|e| e <= self.tolerance_rad)
    }
}

/// One run of the search.
#[derive(Debug, Clone, PartialEq)]
pub struct MarginRun {
    /// The disturbance's scale.
    pub scale: f64,
    /// Whether it passed.
    pub passed: bool,
    /// How it ended (`succeeded`, `diverged`, ...).
    pub status: &'static str,
    /// Its largest error after the transient (rad); `None` where its window was empty.
    pub max_abs_error_after_transient_rad: Option<f64>,
}

/// The answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Margin {
    /// The largest scale that passed (0 when the scenario fails without the disturbance).
    pub margin: f64,
    /// `[largest passing, smallest failing]` scale; the upper end is `None` when even the
    /// largest scale tried passed.
    pub bracket: (f64, Option<f64>),
    /// Every run, in order.
    pub runs: Vec<MarginRun>,
}

/// The search's state.
#[derive(Debug, Clone)]
pub struct MarginSearch {
    criterion: MarginCriterion,
    lo: Option<f64>,
    hi: Option<f64>,
    runs: Vec<MarginRun>,
}

/// The search gives up refining below this scale when even small disturbances fail.
pub const MIN_SCALE: f64 = 1e-6;
/// Most runs a search makes.
pub const MAX_RUNS: usize = 64;

impl MarginSearch {
    /// A search for `criterion`.
    pub fn new(criterion: MarginCriterion) -> Self {
        Self {
            criterion,
            lo: None,
            hi: None,
            runs: Vec::new(),
        }
    }

    /// The scale to run next, or `None` when the search is done.
    pub fn next(&self) -> Option<f64> {
        if self.runs.len() >= MAX_RUNS {
            return None;
        }
        let c = &self.criterion;
        match (self.lo, self.hi) {
            (None, None) => Some(0.0),
            // Fails without the disturbance: margin 0.
            (None, Some(_)) => None,
            (Some(lo), None) => {
                if lo >= c.max_scale {
                    None
                } else if lo == 0.0 {
                    Some(1f64.min(c.max_scale))
                } else {
                    Some((2.0 * lo).min(c.max_scale))
                }
            }
            (Some(lo), Some(hi)) => {
                if lo == 0.0 {
                    // Only scale 0 passed: halve down from the failing scale.
                    (hi > MIN_SCALE).then_some(0.5 * hi)
                } else if hi <= lo * (1.0 + c.rel_tol) {
                    None
                } else {
                    Some((lo * hi).sqrt())
                }
            }
        }
    }

    /// Record the run at `scale`.
    pub fn record(&mut self, scale: f64, out: &Outcome) {
        self.record_end(
            scale,
            out.status.as_str(),
            out.metrics.max_abs_error_after_transient_rad,
        );
    }

    /// Record the run at `scale` from how it ended (`status`, as [`Status::as_str`] words it)
    /// and its largest error after the transient: for a caller that has the run's report, not
    /// its [`Outcome`] (a server reading back a job's result).
    pub fn record_end(
        &mut self,
        scale: f64,
        status: &'static str,
        max_abs_error_after_transient_rad: Option<f64>,
    ) {
        let passed = self
            .criterion
            .passes(status, max_abs_error_after_transient_rad);
        if passed {
            self.lo = Some(self.lo.map_or(scale, |lo| lo.max(scale)));
        } else {
            self.hi = Some(self.hi.map_or(scale, |hi| hi.min(scale)));
        }
        self.runs.push(MarginRun {
            scale,
            passed,
            status,
            max_abs_error_after_transient_rad,
        });
    }

    /// The answer so far.
    pub fn result(&self) -> Margin {
        let lo = self.lo.unwrap_or(0.0);
        Margin {
            margin: lo,
            bracket: (lo, self.hi),
            runs: self.runs.clone(),
        }
    }
}

impl Disturbance {
    /// The same disturbance with its amplitude (torque, or RMS for noise) times `k`.
    pub fn scaled(&self, k: f64) -> Disturbance {
        let mut d = self.clone();
        match &mut d {
            Disturbance::Constant { torque_nm }
            | Disturbance::Step { torque_nm, .. }
            | Disturbance::Pulse { torque_nm, .. }
            | Disturbance::Periodic { torque_nm, .. } => *torque_nm *= k,
            Disturbance::Sinusoid { amplitude_nm, .. } => *amplitude_nm *= k,
            Disturbance::Noise(n) => n.scale(k),
        }
        d
    }
}

/// `scenario` with its disturbance number `index` scaled by `k`; an error names `disturbance`
/// when there is no such disturbance.
pub fn with_scaled(scenario: &Scenario, index: usize, k: f64) -> Result<Scenario, EngineError> {
    let n = scenario.disturbance.parts.len();
    let d = scenario.disturbance.parts.get(index).ok_or_else(|| {
        EngineError::new(
            Refusal::NoSuchDisturbance,
            format!(
                "the scenario has {n} disturbances (numbered from 0), so there is no number {index}"
            ),
        )
    })?;
    let mut sc = scenario.clone();
    sc.disturbance.parts[index] = d.scaled(k);
    Ok(sc)
}

/// Run the whole search locally; `obs` makes an observer for each run (for progress).
pub fn margin(
    scenario: &Scenario,
    criterion: MarginCriterion,
    mut obs: impl FnMut(f64) -> Box<dyn Observer>,
) -> Result<Margin, EngineError> {
    // Refuse a bad index before running anything.
    with_scaled(scenario, criterion.disturbance, 1.0)?;
    let mut search = MarginSearch::new(criterion);
    // The runs differ in a disturbance only: their bounds and ranges are one computation.
    let memo = Memo::new();
    while let Some(scale) = search.next() {
        let sc = with_scaled(scenario, criterion.disturbance, scale)?;
        let out = simulate_in(&sc, obs(scale).as_mut(), &memo)?;
        search.record(scale, &out);
    }
    Ok(search.result())
}
