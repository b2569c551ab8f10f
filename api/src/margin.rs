//! A robustness-margin search as a client asks for it and gets it back (see
//! `sim_engine::margin`).

use crate::FieldError;
use crate::bounds::Bound;
use serde::{Deserialize, Serialize};
use sim_engine::margin::{Margin, MarginCriterion, MarginRun};
use utoipa::ToSchema;

/// Which disturbance to scale and what a run must achieve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MarginSpec {
    /// The disturbance of the scenario whose amplitude is scaled (its index in `disturbances`).
    pub disturbance: usize,
    /// Largest `max |e|` after the transient a run may have and pass (rad), in `(0, 10]`.
    pub tolerance_rad: f64,
    /// The bisection stops when its bracket's ends are within this ratio minus 1, in
    /// `[1e-6, 1]`; default 0.01.
    #[serde(default = "default_rel_tol")]
    pub rel_tol: f64,
    /// Largest scale tried, in `[1, 1e6]`; default 1000.
    #[serde(default = "default_max_scale")]
    pub max_scale: f64,
}

fn default_rel_tol() -> f64 {
    0.01
}
fn default_max_scale() -> f64 {
    1e3
}

const TOLERANCE: Bound = Bound::open(0.0, 10.0);
const REL_TOL: Bound = Bound::closed(1e-6, 1.0);
const MAX_SCALE: Bound = Bound::closed(1.0, 1e6);

impl MarginSpec {
    /// The engine's criterion, each number checked; `name` gives a field's name in errors (the
    /// CLI names its options, the server its JSON fields). The disturbance's index is checked
    /// against the scenario by the search itself.
    pub fn criterion(&self, name: impl Fn(&str) -> String) -> Result<MarginCriterion, FieldError> {
        let check = |field: &str, v: f64, b: Bound| {
            let below = if b.open_lo { v <= b.lo } else { v < b.lo };
            if !v.is_finite() || below || v > b.hi {
                let l = if b.open_lo { "(" } else { "[" };
                Err(FieldError::new(
                    name(field),
                    format!("must be a number in {l}{}, {}], got {v}", b.lo, b.hi),
                ))
            } else {
                Ok(v)
            }
        };
        Ok(MarginCriterion {
            disturbance: self.disturbance,
            tolerance_rad: check("tolerance_rad", self.tolerance_rad, TOLERANCE)?,
            rel_tol: check("rel_tol", self.rel_tol, REL_TOL)?,
            max_scale: check("max_scale", self.max_scale, MAX_SCALE)?,
        })
    }
}

/// One run of the search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarginRunReport {
    /// The disturbance's scale.
    pub scale: f64,
    /// Whether the run passed (ran to the end within the tolerance).
    pub passed: bool,
    /// How it ended.
    pub status: String,
    /// Its largest error after the transient (rad).
    pub max_abs_error_after_transient_rad: f64,
}

/// The answer of a search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarginReport {
    /// The largest scale of the disturbance's amplitude that passed (0: the scenario fails
    /// without it).
    pub margin: f64,
    /// `[largest passing, smallest failing]` scale: the first is always a number, the second is
    /// `null` when even `max_scale` passed.
    pub bracket: [Option<f64>; 2],
    /// Every run, in the order the search made them.
    pub runs: Vec<MarginRunReport>,
}

impl From<&Margin> for MarginReport {
    fn from(m: &Margin) -> Self {
        let run = |r: &MarginRun| MarginRunReport {
            scale: r.scale,
            passed: r.passed,
            status: r.status.to_string(),
            max_abs_error_after_transient_rad: r.max_abs_error_after_transient_rad,
        };
        Self {
            margin: m.margin,
            bracket: [Some(m.bracket.0), m.bracket.1],
            runs: m.runs.iter().map(run).collect(),
        }
    }
}
