//! Design searches: which values of a scenario's numbers hold up in every case, found by one of
//! the `seasim-optimize` optimizers. A [`DesignSpec`] (the JSON body) is validated once into a
//! [`Design`]; [`run_design`] drives the search with any way of running scenarios and returns a
//! [`DesignReport`].
//!
//! ## The body
//!
//! ```json
//! {
//!   "name": "hip gains",
//!   "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}},
//!   "parameters": [
//!     {"path": "gains.c", "range": [1, 100], "log": true},
//!     {"path": "gains.k2", "range": [1, 50], "start": 5}
//!   ],
//!   "cases": [
//!     {"name": "nominal"},
//!     {"name": "heavy", "overlay": {"plant": {"m": 4.5}}}
//!   ],
//!   "uncertainty": {"parameters": {"plant.k": {"kind": "normal", "mean": 30000, "sd": 1000},
//!                                  "plant.B": {"kind": "uniform", "lo": 0.5, "hi": 1.5}},
//!                   "samples": 8, "seed": 1},
//!   "objective": {"metric": "max_abs_error_after_transient_rad", "over": "max"},
//!   "constraints": ["peak_abs_u_eq_m_s2 <= 400", "settling_time_s <= 0.8"],
//!   "budget": {"evaluations": 200},
//!   "optimizer": {"kind": "cma-es", "seed": 0}
//! }
//! ```
//!
//! - `base`: a scenario, the same JSON as a job; default `{}`, the paper's.
//! - `parameters`: the numbers searched, each a JSON path into the scenario as a sweep's axes
//!   name them (`gains.c`, `controller.kp`, `sampling.period_s`, `plant.motor.v_max`, ...), with
//!   `range: [lo, hi]` (`lo < hi`, both `> 0` with `log: true`), `log` (default false: the
//!   search moves on a log scale when true) and `start` (default: the base scenario's effective
//!   value at the path, the default when the base leaves the field out). The range must contain
//!   the start, and both of its ends must be values the scenario accepts.
//! - `cases`: the conditions the design must hold in, each `{"name", "overlay"}`; a case's
//!   scenario is the base with the overlay merged in (objects merge key by key, recursively; any
//!   other value, arrays included, replaces the base's; `null` removes the key). Default: one case
//!   `nominal` with an empty overlay.
//! - `uncertainty` (optional): `parameters` maps scenario paths to a distribution,
//!   `{"kind": "normal", "mean", "sd"}` or `{"kind": "uniform", "lo", "hi"}`; `samples` Monte Carlo cases named
//!   `mc-0`, `mc-1`, ... are added after `cases`, each the base with one draw of every path.
//!   The draws come from a `ChaCha8Rng` seeded with `seed` (default 0), sample by sample, the
//!   paths of a sample in their sorted order: the same seed gives the same cases.
//! - `objective`: `{"metric": NAME, "over": "max" | "mean" | "pNN"}` minimises a run metric
//!   (one of [`crate::METRIC_KEYS`]) aggregated over the cases (default `max`; `pNN` is the
//!   nearest-rank NN-th percentile, NN from 1 to 99), or `{"parameter": PATH}` minimises one of
//!   the parameters itself, subject to the constraints. Default: the largest
//!   `max_abs_error_after_transient_rad` over the cases.
//! - `constraints`: strings `"METRIC <= NUMBER"` or `"METRIC >= NUMBER"`; each must hold in every
//!   case. A metric that a run leaves null (a run that never settled) violates its constraint.
//! - `budget`: `{"evaluations": N, "wall_time_s": T}`, `1 <= N <= MAX_DESIGN_EVALUATIONS`; an
//!   evaluation is one candidate run in every case, and the start point's evaluation is the
//!   first of them. `wall_time_s` (optional, up to [`MAX_DESIGN_WALL_TIME_S`]) ends the search
//!   at the first generation boundary after that many seconds (on a server, counted from the
//!   submission): the generation under way is evaluated to its end, no further one is asked, and
//!   the report says `stopped: "wall time"`. The candidates are the same as without the limit, so
//!   a search stopped by its wall time holds the first evaluations of the same search unlimited.
//! - `optimizer`: `{"kind": "cma-es" | "nelder-mead" | "random", "seed", "population"}`;
//!   default CMA-ES, seed 0, the optimizer's default population.
//!
//! ## The search
//!
//! The optimizer works in normalised coordinates: each parameter maps to `[0, 1]`, linearly or,
//! with `log`, linearly in its logarithm, and the box `[0, 1]^n` is the optimizer's bounds.
//! CMA-ES starts at the start point with step size [`CMA_ES_SIGMA0`] (0.3 of the box), population
//! `4 + ⌊3 ln n⌋` unless given; Nelder-Mead starts from the simplex of the start point and steps
//! of [`NELDER_MEAD_STEP`]; random search draws `population` points (default CMA-ES's) at a time
//! uniformly in the box.
//!
//! Each candidate is scored ([`Design::score`]): the objective, whether every constraint holds in
//! every case (feasible) and the violation, the sum over constraints and cases of the relative
//! excess `max(0, value - bound) / |bound|` (for `>=`, `max(0, bound - value) / |bound|`; divided
//! by 1 when the bound is 0), plus, for each case whose run ended without succeeding (diverged,
//! failed or cancelled), its shortfall `1 + (1 - end_time_s / duration_s)`, between 1 and 2: the
//! earlier a run stops, the worse its candidate ranks, which leads a search out of gains that
//! diverge. A case whose scenario did not compile, or that has no result, makes the violation
//! infinite. The optimizer is told one number per candidate ([`Evaluation::value`]):
//! the objective when feasible (capped at [`INFEASIBLE_OFFSET`]), `INFEASIBLE_OFFSET * (1 +
//! violation)` when not, `+∞` for an infinite violation or an unmeasured objective; every
//! feasible candidate ranks before every infeasible one, and the infeasible ones by violation.

use crate::bounds;
use crate::scenario::{check_name, path_error};
use crate::sweep::{prefix, set_path};
use crate::{
    FieldError, Limits, METRIC_KEYS, MOTOR_METRIC_KEYS, RunResult, WINDOW_METRIC_KEYS,
    parse_scenario_doc,
};
use crate::{MetricsReport, SearchStatus};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal, StandardUniform};
use seasim_optimize::{AskTell, Bounds, CmaEs, NelderMead, Optimizer, RandomSearch};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sim_engine::{Memo, Scenario};
use std::cmp::Ordering;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use utoipa::ToSchema;
use uuid::Uuid;

/// Most evaluations (candidates, each run in every case) one design search may ask for.
pub const MAX_DESIGN_EVALUATIONS: usize = 10_000;
/// Most parameters one design search may tune.
pub const MAX_DESIGN_PARAMETERS: usize = 32;
/// Most cases (named plus Monte Carlo) one design search may have.
pub const MAX_DESIGN_CASES: usize = 256;
/// Most constraints one design search may have.
pub const MAX_DESIGN_CONSTRAINTS: usize = 64;
/// Most runs (evaluations times cases) one design search may make.
pub const MAX_DESIGN_RUNS: usize = 200_000;
/// Longest wall-time budget of one design search (s): a week.
pub const MAX_DESIGN_WALL_TIME_S: f64 = 604_800.0;
/// [`DesignReport::stopped`] of a search its wall-time budget ended.
pub const WALL_TIME_STOP: &str = "wall time";
/// CMA-ES's initial step size in the normalised coordinates: 0.3 of each parameter's range.
pub const CMA_ES_SIGMA0: f64 = 0.3;
/// Nelder-Mead's initial simplex step in the normalised coordinates.
pub const NELDER_MEAD_STEP: f64 = 0.2;
/// The value an infeasible candidate with no violation would be told: every feasible objective
/// is told as at most this, every infeasible candidate as `INFEASIBLE_OFFSET * (1 + violation)`.
pub const INFEASIBLE_OFFSET: f64 = 1e12;
/// A constraint binds at the best design when its worst case is within this fraction of its
/// bound (relative slack at most 0.05), or violates it.
pub const BINDING_TOLERANCE: f64 = 0.05;

/// A design search request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DesignSpec {
    /// A label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The base scenario (the same JSON as a job); default the paper's.
    #[serde(default = "crate::empty_object")]
    #[schema(value_type = Object)]
    pub base: Value,
    /// The numbers searched.
    pub parameters: Vec<ParameterSpec>,
    /// The conditions the design must hold in; default one case `nominal`, the base itself.
    #[serde(default = "default_cases")]
    pub cases: Vec<CaseSpec>,
    /// Monte Carlo cases added after `cases`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<UncertaintySpec>,
    /// What is minimised; default the largest `max_abs_error_after_transient_rad` over the cases.
    #[serde(default)]
    pub objective: ObjectiveSpec,
    /// `"METRIC <= NUMBER"` or `"METRIC >= NUMBER"`, each to hold in every case.
    #[serde(default)]
    pub constraints: Vec<String>,
    /// How many evaluations the search may make.
    pub budget: BudgetSpec,
    /// The optimizer; default CMA-ES with seed 0.
    #[serde(default)]
    pub optimizer: OptimizerSpec,
}

fn default_cases() -> Vec<CaseSpec> {
    vec![CaseSpec {
        name: "nominal".into(),
        overlay: crate::empty_object(),
    }]
}

/// One searched number.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ParameterSpec {
    /// JSON path of a numeric scenario field, e.g. `gains.c` or `plant.motor.v_max`.
    pub path: String,
    /// `[lo, hi]`, `lo < hi`.
    pub range: [f64; 2],
    /// Search on a log scale (`lo > 0`).
    #[serde(default)]
    pub log: bool,
    /// Where the search starts; default the base scenario's value at `path`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<f64>,
}

/// One condition the design must hold in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CaseSpec {
    /// The case's name, unique among the cases.
    pub name: String,
    /// JSON merged into the base scenario; default `{}`.
    #[serde(default = "crate::empty_object")]
    #[schema(value_type = Object)]
    pub overlay: Value,
}

/// Monte Carlo cases: `samples` draws of the scenario fields in `parameters`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UncertaintySpec {
    /// Scenario path to its distribution.
    pub parameters: BTreeMap<String, DistributionSpec>,
    /// Number of cases drawn.
    #[serde(deserialize_with = "crate::integer::usize")]
    pub samples: usize,
    /// Seed of the draws.
    #[serde(default, deserialize_with = "crate::integer::u64")]
    pub seed: u64,
}

/// The distribution of one uncertain scenario field, by `kind`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DistributionSpec {
    /// Normal with `mean` and standard deviation `sd >= 0`.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation, at least 0.
        sd: f64,
    },
    /// Uniform on `[lo, hi]`, `lo <= hi`.
    Uniform {
        /// Lower end.
        lo: f64,
        /// Upper end.
        hi: f64,
    },
}

/// What is minimised: give `metric` (with `over`) or `parameter`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveSpec {
    /// A run metric, one of [`crate::METRIC_KEYS`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metric: Option<String>,
    /// How the metric is aggregated over the cases: `max` (default), `mean` or `pNN`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub over: Option<String>,
    /// Or the path of one of the parameters, whose value is minimised.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parameter: Option<String>,
}

impl Default for ObjectiveSpec {
    fn default() -> Self {
        Self {
            metric: Some("max_abs_error_after_transient_rad".into()),
            over: None,
            parameter: None,
        }
    }
}

/// The search's budget.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BudgetSpec {
    /// Candidates evaluated (each in every case), the start point included.
    #[serde(deserialize_with = "crate::integer::usize")]
    pub evaluations: usize,
    /// Seconds after which no further generation is asked (on a server, from the submission);
    /// unset: no limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_time_s: Option<f64>,
}

/// The optimizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct OptimizerSpec {
    /// Which optimizer.
    #[serde(default)]
    pub kind: OptimizerKind,
    /// Seed of its random draws.
    #[serde(default, deserialize_with = "crate::integer::u64")]
    pub seed: u64,
    /// Candidates per ask: CMA-ES's λ (at least 2) or random search's batch (at least 1); not
    /// for Nelder-Mead.
    #[serde(
        default,
        deserialize_with = "optional_usize",
        skip_serializing_if = "Option::is_none"
    )]
    pub population: Option<usize>,
}

/// An optional integer field: `null` or absent is `None`.
fn optional_usize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<usize>, D::Error> {
    match Option::<Value>::deserialize(d)? {
        None => Ok(None),
        Some(v) => crate::integer::usize(v)
            .map(Some)
            .map_err(serde::de::Error::custom),
    }
}

/// Which optimizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// CMA-ES.
    #[default]
    CmaEs,
    /// Nelder-Mead.
    NelderMead,
    /// Uniform random search.
    Random,
}

/// Parse a design request from JSON text; errors name the JSON path of the field at fault.
pub fn parse_design(json: &str) -> Result<DesignSpec, FieldError> {
    let de = &mut serde_json::Deserializer::from_str(json);
    let spec: DesignSpec = serde_path_to_error::deserialize(&mut *de).map_err(path_error)?;
    de.end()
        .map_err(|e| FieldError::new(FieldError::ROOT, e.to_string()))?;
    Ok(spec)
}

/// A validated parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Parameter {
    /// JSON path in the scenario.
    pub path: String,
    /// Lower end of the range.
    pub lo: f64,
    /// Upper end of the range.
    pub hi: f64,
    /// Log scale.
    pub log: bool,
    /// Start value, in the range.
    pub start: f64,
}

impl Parameter {
    /// The value at normalised coordinate `u` (clamped to `[0, 1]`): `lo` at 0 and `hi` at 1
    /// exactly, linear or log-linear in between.
    pub fn real(&self, u: f64) -> f64 {
        let u = if u.is_nan() { 0.0 } else { u.clamp(0.0, 1.0) };
        if u == 0.0 {
            return self.lo;
        }
        if u == 1.0 {
            return self.hi;
        }
        let x = if self.log {
            (self.lo.ln() + u * (self.hi.ln() - self.lo.ln())).exp()
        } else {
            self.lo + u * (self.hi - self.lo)
        };
        x.clamp(self.lo, self.hi)
    }

    /// The normalised coordinate of `x` (clamped to the range).
    pub fn unit(&self, x: f64) -> f64 {
        let x = x.clamp(self.lo, self.hi);
        let u = if self.log {
            (x.ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (x - self.lo) / (self.hi - self.lo)
        };
        u.clamp(0.0, 1.0)
    }
}

/// A case: its name and its scenario document before the candidate's values are set.
#[derive(Debug, Clone, PartialEq)]
pub struct Case {
    /// Name (`mc-K` for the K-th Monte Carlo case).
    pub name: String,
    /// The base with the case's overlay (or draws) merged in.
    pub scenario: Value,
    /// Its duration at the start point (s): what a run that stops early falls short of.
    pub duration_s: f64,
}

/// How a metric is aggregated over the cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Aggregate {
    /// The largest.
    Max,
    /// The mean.
    Mean,
    /// The nearest-rank percentile: the `ceil(p/100 · n)`-th smallest of `n`.
    Percentile(u8),
}

impl Aggregate {
    fn parse(s: &str) -> Option<Self> {
        match s {
            "max" => Some(Self::Max),
            "mean" => Some(Self::Mean),
            _ => {
                let digits = s.strip_prefix('p')?;
                if digits.is_empty()
                    || digits.len() > 2
                    || !digits.bytes().all(|b| b.is_ascii_digit())
                {
                    return None;
                }
                let p: u8 = digits.parse().ok()?;
                (1..=99).contains(&p).then_some(Self::Percentile(p))
            }
        }
    }

    /// The aggregate of `values` (non-empty; an infinite value counts as the largest).
    pub fn of(self, values: &[f64]) -> f64 {
        if values.is_empty() {
            return f64::INFINITY;
        }
        match self {
            Self::Max => values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            Self::Mean => values.iter().sum::<f64>() / values.len() as f64,
            Self::Percentile(p) => {
                let mut v = values.to_vec();
                v.sort_by(f64::total_cmp);
                let rank = (f64::from(p) / 100.0 * v.len() as f64).ceil() as usize;
                v[rank.clamp(1, v.len()) - 1]
            }
        }
    }
}

/// What is minimised.
#[derive(Debug, Clone, PartialEq)]
pub enum Objective {
    /// A metric, aggregated over the cases.
    Metric {
        /// Its name.
        metric: String,
        /// The aggregate.
        over: Aggregate,
    },
    /// The value of the parameter at this index.
    Parameter(usize),
}

/// `<=` or `>=`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Relation {
    /// The metric at most the bound.
    AtMost,
    /// The metric at least the bound.
    AtLeast,
}

/// A constraint that holds in every case.
#[derive(Debug, Clone, PartialEq)]
pub struct Constraint {
    /// The metric.
    pub metric: String,
    /// How it compares with the bound.
    pub relation: Relation,
    /// The bound.
    pub bound: f64,
}

impl Constraint {
    fn parse(s: &str) -> Result<Self, String> {
        let expected = || format!("expected `METRIC <= NUMBER` or `METRIC >= NUMBER`, got `{s}`");
        let (metric, relation, bound) = if let Some((m, b)) = s.split_once("<=") {
            (m, Relation::AtMost, b)
        } else if let Some((m, b)) = s.split_once(">=") {
            (m, Relation::AtLeast, b)
        } else {
            return Err(expected());
        };
        let metric = metric.trim();
        check_metric(metric)?;
        let bound: f64 = bound.trim().parse().map_err(|_| expected())?;
        if !bound.is_finite() {
            return Err(format!("the bound must be a finite number, got {bound}"));
        }
        Ok(Self {
            metric: metric.to_string(),
            relation,
            bound,
        })
    }

    /// The constraint as written canonically, e.g. `peak_abs_current_a <= 10`.
    pub fn text(&self) -> String {
        let op = match self.relation {
            Relation::AtMost => "<=",
            Relation::AtLeast => ">=",
        };
        format!("{} {op} {}", self.metric, self.bound)
    }

    /// How far `value` is past the bound, relative to it (0 when it holds, `+∞` for a value not
    /// measured).
    fn excess(&self, value: Option<f64>) -> f64 {
        let Some(v) = value.filter(|v| !v.is_nan()) else {
            return f64::INFINITY;
        };
        (self.signed_excess(v) / self.scale()).max(0.0)
    }

    fn signed_excess(&self, v: f64) -> f64 {
        match self.relation {
            Relation::AtMost => v - self.bound,
            Relation::AtLeast => self.bound - v,
        }
    }

    fn scale(&self) -> f64 {
        if self.bound == 0.0 {
            1.0
        } else {
            self.bound.abs()
        }
    }
}

fn check_metric(m: &str) -> Result<&'static str, String> {
    METRIC_KEYS
        .iter()
        .find(|k| **k == m)
        .copied()
        .ok_or_else(|| {
            format!(
                "unknown metric `{m}`; the metrics are {}",
                METRIC_KEYS.join(", ")
            )
        })
}

/// A validated design search, ready to run ([`run_design`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    name: Option<String>,
    base: Value,
    parameters: Vec<Parameter>,
    cases: Vec<Case>,
    objective: Objective,
    constraints: Vec<Constraint>,
    evaluations: usize,
    wall_time: Option<Duration>,
    optimizer: Optimizer,
    limits: Limits,
}

impl DesignSpec {
    /// Validate the request for `limits` into a [`Design`]; errors name the JSON path of the field
    /// at fault. Every case's scenario is compiled at the start point, and the base with each
    /// parameter at either end of its range (the others at their start).
    pub fn design(&self, limits: &Limits) -> Result<Design, FieldError> {
        check_name("name", self.name.as_deref(), &bounds::DESIGN_NAME)?;
        if !self.base.is_object() {
            return Err(FieldError::new("base", "must be a scenario object"));
        }
        let base_spec = parse_scenario_doc(&self.base).map_err(|e| prefix("base", e))?;
        base_spec
            .compile_with(limits, &Memo::new())
            .map_err(|e| prefix("base", e))?;
        let effective = serde_json::to_value(&base_spec).unwrap_or_else(|_| crate::empty_object());

        if self.parameters.is_empty() {
            return Err(FieldError::new(
                "parameters",
                "needs at least one parameter",
            ));
        }
        if self.parameters.len() > MAX_DESIGN_PARAMETERS {
            return Err(FieldError::new(
                "parameters",
                format!(
                    "at most {MAX_DESIGN_PARAMETERS} parameters, got {}",
                    self.parameters.len()
                ),
            ));
        }
        let mut parameters = Vec::with_capacity(self.parameters.len());
        for (i, p) in self.parameters.iter().enumerate() {
            if let Some(j) = self.parameters[..i].iter().position(|q| q.path == p.path) {
                return Err(FieldError::new(
                    format!("parameters[{i}].path"),
                    format!("`{}` is already parameters[{j}]", p.path),
                ));
            }
            parameters.push(p.check(i, &self.base, &effective)?);
        }
        let start: Vec<f64> = parameters.iter().map(|p| p.start).collect();
        let memo = Memo::new();
        // Both ends of every range are values the scenario takes.
        for (i, p) in parameters.iter().enumerate() {
            for (end, v) in [("lo", p.lo), ("hi", p.hi)] {
                let mut values = start.clone();
                values[i] = v;
                let doc = with_values(&self.base, &parameters, &values)
                    .map_err(|e| FieldError::new(format!("parameters[{i}].path"), e))?;
                compile_doc(&doc, limits, &memo).map_err(|e| {
                    FieldError::new(
                        format!("parameters[{i}].range"),
                        format!("at {end} = {v}: {}: {}", e.field, e.reason),
                    )
                })?;
            }
        }

        let objective = self.objective(&parameters)?;
        let constraints = self.constraints()?;
        let n = self.budget.evaluations;
        if n == 0 {
            return Err(FieldError::new("budget.evaluations", "must be at least 1"));
        }
        if n > MAX_DESIGN_EVALUATIONS {
            return Err(FieldError::new(
                "budget.evaluations",
                format!("at most {MAX_DESIGN_EVALUATIONS} evaluations, got {n}"),
            ));
        }

        let wall_time = self
            .budget
            .wall_time_s
            .map(|t| bounds::DESIGN_BUDGET.check("wall_time_s", t, |f| format!("budget.{f}")))
            .transpose()?
            .map(Duration::from_secs_f64);

        let mut cases = self.cases(&parameters)?;
        let runs = n.saturating_mul(cases.len());
        if runs > MAX_DESIGN_RUNS {
            return Err(FieldError::new(
                "budget.evaluations",
                format!(
                    "{n} evaluations of {} cases are {runs} runs, above the limit of \
                     {MAX_DESIGN_RUNS}",
                    cases.len()
                ),
            ));
        }
        for (k, c) in cases.iter_mut().enumerate() {
            let named = k < self.cases.len();
            let doc = with_values(&c.scenario, &parameters, &start).map_err(|e| {
                FieldError::new(format!("cases[{k}]"), format!("case `{}`: {e}", c.name))
            })?;
            let compiled = compile_doc(&doc, limits, &memo).map_err(|e| {
                if named {
                    prefix(&format!("cases[{k}].overlay"), e)
                } else {
                    self.sample_error(k - self.cases.len(), e)
                }
            })?;
            check_measurable(c, &compiled, &objective, &constraints)?;
            c.duration_s = compiled.duration_s;
        }
        let unit_start: Vec<f64> = parameters.iter().map(|p| p.unit(p.start)).collect();
        let optimizer = self.optimizer.build(&unit_start)?;
        Ok(Design {
            name: self.name.clone(),
            base: self.base.clone(),
            parameters,
            cases,
            objective,
            constraints,
            evaluations: n,
            wall_time,
            optimizer,
            limits: *limits,
        })
    }

    /// The named cases, then the Monte Carlo ones.
    fn cases(&self, parameters: &[Parameter]) -> Result<Vec<Case>, FieldError> {
        let samples = self.uncertainty.as_ref().map_or(0, |u| u.samples);
        if self.cases.len() > MAX_DESIGN_CASES {
            return Err(FieldError::new(
                "cases",
                format!("at most {MAX_DESIGN_CASES} cases, got {}", self.cases.len()),
            ));
        }
        if self.cases.len() + samples > MAX_DESIGN_CASES {
            return Err(FieldError::new(
                "uncertainty.samples",
                format!(
                    "at most {MAX_DESIGN_CASES} cases in all, got {} named and {samples} samples",
                    self.cases.len()
                ),
            ));
        }
        if self.cases.len() + samples == 0 {
            return Err(FieldError::new(
                "cases",
                "needs at least one case (or uncertainty samples)",
            ));
        }
        let mut cases = Vec::with_capacity(self.cases.len() + samples);
        for (k, c) in self.cases.iter().enumerate() {
            let field = format!("cases[{k}].name");
            if c.name.is_empty() {
                return Err(FieldError::new(field, "must not be empty"));
            }
            check_name(&field, Some(&c.name), &bounds::CASE_NAME)?;
            if let Some(j) = self.cases[..k].iter().position(|d| d.name == c.name) {
                return Err(FieldError::new(
                    field,
                    format!("`{}` is already the name of cases[{j}]", c.name),
                ));
            }
            if !c.overlay.is_object() {
                return Err(FieldError::new(
                    format!("cases[{k}].overlay"),
                    "must be an object",
                ));
            }
            let mut scenario = self.base.clone();
            merge(&mut scenario, &c.overlay);
            cases.push(Case {
                name: c.name.clone(),
                scenario,
                duration_s: 0.0,
            });
        }
        if let Some(u) = &self.uncertainty {
            for (k, draw) in u.draws(parameters)?.into_iter().enumerate() {
                let name = format!("mc-{k}");
                if let Some(j) = self.cases.iter().position(|c| c.name == name) {
                    return Err(FieldError::new(
                        format!("cases[{j}].name"),
                        format!("`{name}` is the name of a Monte Carlo case"),
                    ));
                }
                let mut scenario = self.base.clone();
                for (path, v) in &draw {
                    set_path(&mut scenario, path, *v).map_err(|e| {
                        FieldError::new(format!("uncertainty.parameters.{path}"), e)
                    })?;
                }
                cases.push(Case {
                    name,
                    scenario,
                    duration_s: 0.0,
                });
            }
        }
        Ok(cases)
    }

    /// The error of Monte Carlo sample `k`'s scenario: under the uncertain path it names, if it
    /// names one.
    fn sample_error(&self, k: usize, e: FieldError) -> FieldError {
        let Some(u) = &self.uncertainty else {
            return e;
        };
        let field = if u.parameters.contains_key(&e.field) {
            format!("uncertainty.parameters.{}", e.field)
        } else {
            "uncertainty".to_string()
        };
        FieldError::new(
            field,
            format!(
                "Monte Carlo case mc-{k} (seed {}): {}: {}",
                u.seed, e.field, e.reason
            ),
        )
    }

    fn objective(&self, parameters: &[Parameter]) -> Result<Objective, FieldError> {
        let o = &self.objective;
        match (&o.metric, &o.parameter) {
            (Some(m), None) => {
                let metric = check_metric(m)
                    .map_err(|r| FieldError::new("objective.metric", r))?
                    .to_string();
                let over = match o.over.as_deref() {
                    None => Aggregate::Max,
                    Some(s) => Aggregate::parse(s).ok_or_else(|| {
                        FieldError::new(
                            "objective.over",
                            format!(
                                "must be `max`, `mean` or `pNN` with NN from 1 to 99, got `{s}`"
                            ),
                        )
                    })?,
                };
                Ok(Objective::Metric { metric, over })
            }
            (None, Some(p)) => {
                if o.over.is_some() {
                    return Err(FieldError::new(
                        "objective.over",
                        "applies to a metric; a parameter has one value in every case",
                    ));
                }
                let i = parameters
                    .iter()
                    .position(|q| q.path == *p)
                    .ok_or_else(|| {
                        let paths: Vec<&str> = parameters.iter().map(|q| q.path.as_str()).collect();
                        FieldError::new(
                            "objective.parameter",
                            format!(
                                "`{p}` is not one of the parameters' paths ({})",
                                paths.join(", ")
                            ),
                        )
                    })?;
                Ok(Objective::Parameter(i))
            }
            _ => Err(FieldError::new(
                "objective",
                "give exactly one of `metric` and `parameter`",
            )),
        }
    }

    fn constraints(&self) -> Result<Vec<Constraint>, FieldError> {
        if self.constraints.len() > MAX_DESIGN_CONSTRAINTS {
            return Err(FieldError::new(
                "constraints",
                format!(
                    "at most {MAX_DESIGN_CONSTRAINTS} constraints, got {}",
                    self.constraints.len()
                ),
            ));
        }
        self.constraints
            .iter()
            .enumerate()
            .map(|(i, c)| {
                Constraint::parse(c).map_err(|r| FieldError::new(format!("constraints[{i}]"), r))
            })
            .collect()
    }
}

/// Every metric the objective and the constraints name is measured in `case`: a motor metric
/// needs the electromechanical plant, a metric of the window after the transient a run longer
/// than `metrics.transient_s`.
fn check_measurable(
    case: &Case,
    compiled: &Scenario,
    objective: &Objective,
    constraints: &[Constraint],
) -> Result<(), FieldError> {
    let named = std::iter::once(match objective {
        Objective::Metric { metric, .. } => Some(("objective.metric".to_string(), metric.as_str())),
        Objective::Parameter(_) => None,
    })
    .flatten()
    .chain(
        constraints
            .iter()
            .enumerate()
            .map(|(i, c)| (format!("constraints[{i}]"), c.metric.as_str())),
    );
    for (field, metric) in named {
        if compiled.motor.is_none() && MOTOR_METRIC_KEYS.contains(&metric) {
            return Err(FieldError::new(
                field,
                format!(
                    "`{metric}` is measured on the electromechanical plant only, and case `{}` \
                     has the reduced plant",
                    case.name
                ),
            ));
        }
        if WINDOW_METRIC_KEYS.contains(&metric)
            && compiled.duration_s <= compiled.metrics.transient_s
        {
            return Err(FieldError::new(
                field,
                format!(
                    "`{metric}` is measured after metrics.transient_s ({} s), and case `{}` ends \
                     at duration_s = {} s: lengthen duration_s or shorten metrics.transient_s",
                    compiled.metrics.transient_s, case.name, compiled.duration_s
                ),
            ));
        }
    }
    Ok(())
}

impl ParameterSpec {
    fn check(&self, i: usize, base: &Value, effective: &Value) -> Result<Parameter, FieldError> {
        let f = |name: &str| format!("parameters[{i}].{name}");
        let [lo, hi] = self.range;
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(FieldError::new(f("range"), "lo and hi must be finite"));
        }
        if lo >= hi {
            return Err(FieldError::new(
                f("range"),
                format!("needs lo < hi, got [{lo}, {hi}]"),
            ));
        }
        if self.log && lo <= 0.0 {
            return Err(FieldError::new(
                f("range"),
                format!("a log range needs lo > 0, got [{lo}, {hi}]"),
            ));
        }
        // The path names a numeric field: the base with a number there parses.
        let mut doc = base.clone();
        set_path(&mut doc, &self.path, lo).map_err(|e| FieldError::new(f("path"), e))?;
        parse_scenario_doc(&doc).map_err(|e| {
            FieldError::new(
                f("path"),
                format!(
                    "`{}` is not a numeric scenario field: {}: {}",
                    self.path, e.field, e.reason
                ),
            )
        })?;
        let start = if let Some(s) = self.start {
            if !(s.is_finite() && lo <= s && s <= hi) {
                return Err(FieldError::new(
                    f("start"),
                    format!("{s} is not in the range [{lo}, {hi}]"),
                ));
            }
            s
        } else {
            let v = get_path(effective, &self.path).ok_or_else(|| {
                FieldError::new(
                    f("start"),
                    format!(
                        "the base scenario leaves `{}` out and it has no default: give a start",
                        self.path
                    ),
                )
            })?;
            let s = v.as_f64().ok_or_else(|| {
                FieldError::new(
                    f("path"),
                    format!("`{}` is {v} in the base scenario, not a number", self.path),
                )
            })?;
            if !(lo <= s && s <= hi) {
                return Err(FieldError::new(
                    f("range"),
                    format!(
                        "[{lo}, {hi}] does not contain the start, the base scenario's {} = {s}",
                        self.path
                    ),
                ));
            }
            s
        };
        Ok(Parameter {
            path: self.path.clone(),
            lo,
            hi,
            log: self.log,
            start,
        })
    }
}

impl UncertaintySpec {
    /// The draws, sample by sample, each `(path, value)` in the paths' sorted order.
    fn draws(&self, parameters: &[Parameter]) -> Result<Vec<Vec<(String, f64)>>, FieldError> {
        if self.parameters.is_empty() {
            return Err(FieldError::new(
                "uncertainty.parameters",
                "needs at least one uncertain field",
            ));
        }
        for (path, d) in &self.parameters {
            let field = format!("uncertainty.parameters.{path}");
            if parameters.iter().any(|p| p.path == *path) {
                return Err(FieldError::new(
                    field,
                    "is a design parameter; a field cannot be both searched and uncertain",
                ));
            }
            match *d {
                DistributionSpec::Normal { mean, sd } => {
                    if !(mean.is_finite() && sd.is_finite() && sd >= 0.0) {
                        return Err(FieldError::new(
                            format!("{field}.sd"),
                            format!("needs a finite mean and sd >= 0, got mean {mean}, sd {sd}"),
                        ));
                    }
                }
                DistributionSpec::Uniform { lo, hi } => {
                    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                        return Err(FieldError::new(
                            format!("{field}.hi"),
                            format!("needs finite lo <= hi, got [{lo}, {hi}]"),
                        ));
                    }
                }
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        Ok((0..self.samples)
            .map(|_| {
                self.parameters
                    .iter()
                    .map(|(path, d)| {
                        let v = match *d {
                            DistributionSpec::Normal { mean, sd } => {
                                let z: f64 = StandardNormal.sample(&mut rng);
                                mean + sd * z
                            }
                            DistributionSpec::Uniform { lo, hi } => {
                                let u: f64 = StandardUniform.sample(&mut rng);
                                (lo + u * (hi - lo)).min(hi)
                            }
                        };
                        (path.clone(), v)
                    })
                    .collect()
            })
            .collect())
    }
}

impl OptimizerSpec {
    fn build(&self, start: &[f64]) -> Result<Optimizer, FieldError> {
        let n = start.len();
        let bounds = Bounds::new(vec![0.0; n], vec![1.0; n])
            .map_err(|e| FieldError::new("parameters", e.to_string()))?;
        let default_population = 4 + (3.0 * (n as f64).ln()).floor() as usize;
        let population = |min: usize| -> Result<usize, FieldError> {
            let p = self.population.unwrap_or(default_population);
            if p < min || p > MAX_DESIGN_EVALUATIONS {
                return Err(FieldError::new(
                    "optimizer.population",
                    format!("must be in [{min}, {MAX_DESIGN_EVALUATIONS}], got {p}"),
                ));
            }
            Ok(p)
        };
        let err = |e: seasim_optimize::Error| FieldError::new("optimizer", e.to_string());
        Ok(match self.kind {
            OptimizerKind::CmaEs => CmaEs::new(
                start,
                CMA_ES_SIGMA0,
                Some(bounds),
                Some(population(2)?),
                self.seed,
            )
            .map_err(err)?
            .into(),
            OptimizerKind::NelderMead => {
                if self.population.is_some() {
                    return Err(FieldError::new(
                        "optimizer.population",
                        "does not apply to nelder-mead, which asks one move at a time",
                    ));
                }
                NelderMead::new(start, NELDER_MEAD_STEP, Some(bounds))
                    .map_err(err)?
                    .into()
            }
            OptimizerKind::Random => RandomSearch::new(bounds, population(1)?, self.seed)
                .map_err(err)?
                .into(),
        })
    }
}

/// `patch` merged into `doc`: objects key by key, recursively; `null` removes the key; any other
/// value replaces the one in `doc`.
fn merge(doc: &mut Value, patch: &Value) {
    match (doc, patch) {
        (Value::Object(d), Value::Object(p)) => {
            for (k, v) in p {
                if v.is_null() {
                    d.remove(k);
                } else if let Some(existing) = d.get_mut(k)
                    && existing.is_object()
                    && v.is_object()
                {
                    merge(existing, v);
                } else {
                    let mut fresh = crate::empty_object();
                    if v.is_object() {
                        merge(&mut fresh, v);
                    } else {
                        fresh = v.clone();
                    }
                    d.insert(k.clone(), fresh);
                }
            }
        }
        (d, p) => *d = p.clone(),
    }
}

/// The value at `path` (`a.b[2].c`) in `doc`, if there is one.
fn get_path<'a>(doc: &'a Value, path: &str) -> Option<&'a Value> {
    let mut cur = doc;
    for seg in path.split('.') {
        let (key, mut rest) = match seg.find('[') {
            Some(p) => (&seg[..p], &seg[p..]),
            None => (seg, ""),
        };
        cur = cur.as_object()?.get(key)?;
        while let Some(r) = rest.strip_prefix('[') {
            let close = r.find(']')?;
            let idx: usize = r[..close].parse().ok()?;
            cur = cur.as_array()?.get(idx)?;
            rest = &r[close + 1..];
        }
        if !rest.is_empty() {
            return None;
        }
    }
    Some(cur)
}

/// `doc` with each parameter's value set at its path.
fn with_values(doc: &Value, parameters: &[Parameter], values: &[f64]) -> Result<Value, String> {
    let mut doc = doc.clone();
    for (p, v) in parameters.iter().zip(values) {
        set_path(&mut doc, &p.path, *v)?;
    }
    Ok(doc)
}

fn compile_doc(doc: &Value, limits: &Limits, memo: &Memo) -> Result<Scenario, FieldError> {
    Ok(parse_scenario_doc(doc)?
        .compile_with(limits, memo)?
        .scenario)
}

/// What became of one case's run: its result, or why it could not be made.
pub type CaseOutcome = Result<RunResult, String>;

/// One case of an evaluated candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CaseReport {
    /// The case.
    pub name: String,
    /// How its run ended; null when there is no run to read: its scenario did not compile, or its
    /// job ended without a result (`message` says why).
    pub status: Option<crate::JobStatus>,
    /// Why it did not succeed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    /// Its metrics, when it ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metrics: Option<MetricsReport>,
}

/// A constraint at an evaluated candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ConstraintReport {
    /// The constraint, e.g. `peak_abs_current_a <= 10`.
    pub constraint: String,
    /// The worst value over the cases (the largest for `<=`, the smallest for `>=`); null when a
    /// case did not run or left the metric null.
    pub worst: Option<f64>,
    /// The case with the worst value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worst_case: Option<String>,
    /// Whether it holds in every case.
    pub satisfied: bool,
    /// Whether it binds: violated, or its worst case within [`BINDING_TOLERANCE`] of the bound.
    pub binding: bool,
}

/// A scored candidate ([`Design::score`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The objective (`+∞` when a case did not measure it).
    pub objective: f64,
    /// Every constraint holds in every case, and every case succeeded.
    pub feasible: bool,
    /// The sum of the relative constraint excesses over constraints and cases and of the
    /// shortfalls of the runs that did not succeed; 0 when feasible, `+∞` when a case has no
    /// result or left a constrained metric null.
    pub violation: f64,
    /// The cases, in order.
    pub cases: Vec<CaseReport>,
    /// The constraints, in order.
    pub constraints: Vec<ConstraintReport>,
}

impl Evaluation {
    /// The value told to the optimizer: the objective (at most [`INFEASIBLE_OFFSET`]) when
    /// feasible, `INFEASIBLE_OFFSET * (1 + violation)` when not; `+∞` for an infinite violation or
    /// objective.
    pub fn value(&self) -> f64 {
        if self.feasible {
            if self.objective.is_finite() {
                self.objective.min(INFEASIBLE_OFFSET)
            } else {
                f64::INFINITY
            }
        } else {
            INFEASIBLE_OFFSET * (1.0 + self.violation)
        }
    }
}

impl Design {
    /// The label.
    pub fn name(&self) -> Option<&str> {
        self.name.as_deref()
    }

    /// The limits it was validated under, which its cases' scenarios compile under.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The parameters, in the request's order.
    pub fn parameters(&self) -> &[Parameter] {
        &self.parameters
    }

    /// The cases: the named ones, then the Monte Carlo ones.
    pub fn cases(&self) -> &[Case] {
        &self.cases
    }

    /// The objective.
    pub fn objective(&self) -> &Objective {
        &self.objective
    }

    /// The constraints.
    pub fn constraints(&self) -> &[Constraint] {
        &self.constraints
    }

    /// The budget of evaluations.
    pub fn budget(&self) -> usize {
        self.evaluations
    }

    /// The wall-time budget, if any.
    pub fn wall_time(&self) -> Option<Duration> {
        self.wall_time
    }

    /// The start point, in the parameters' units.
    pub fn start(&self) -> Vec<f64> {
        self.parameters.iter().map(|p| p.start).collect()
    }

    /// The values of the normalised candidate `unit`, in the parameters' units.
    pub fn real(&self, unit: &[f64]) -> Vec<f64> {
        self.parameters
            .iter()
            .zip(unit)
            .map(|(p, u)| p.real(*u))
            .collect()
    }

    /// A fresh optimizer for the search, in normalised coordinates, at the start point; the same
    /// every time.
    pub fn optimizer(&self) -> Optimizer {
        self.optimizer.clone()
    }

    /// The scenario of the design `values` (in the parameters' units): the base with each value at
    /// its path, as a job would take it (every field given).
    pub fn scenario_json(&self, values: &[f64]) -> Result<Value, FieldError> {
        let doc = with_values(&self.base, &self.parameters, values)
            .map_err(|e| FieldError::new("parameters", e))?;
        let spec = parse_scenario_doc(&doc)?;
        serde_json::to_value(&spec).map_err(|e| FieldError::new(FieldError::ROOT, e.to_string()))
    }

    /// Each case's engine scenario at `values` (in the parameters' units), compiled once: the
    /// base with the case's overlay and the values merged at their paths. A candidate inside the
    /// ranges can still make a scenario the engine refuses (fields that are checked together);
    /// that case's entry is the error.
    pub fn scenarios(&self, values: &[f64]) -> Vec<(String, Result<Scenario, FieldError>)> {
        self.scenarios_in(values, &Memo::new())
    }

    /// [`Design::scenarios`], keeping the bounds it computes in `memo` (one memo serves a search).
    pub fn scenarios_in(
        &self,
        values: &[f64],
        memo: &Memo,
    ) -> Vec<(String, Result<Scenario, FieldError>)> {
        self.cases
            .iter()
            .map(|c| {
                let sc = with_values(&c.scenario, &self.parameters, values)
                    .map_err(|e| FieldError::new("parameters", e))
                    .and_then(|doc| compile_doc(&doc, &self.limits, memo));
                (c.name.clone(), sc)
            })
            .collect()
    }

    /// Each case's scenario at `values` (in the parameters' units) as a job takes it: the
    /// canonical JSON (every field given) of the base with the case's overlay and the values,
    /// checked to compile under the design's limits; a case whose scenario the engine refuses
    /// is the error.
    pub fn case_scenarios(
        &self,
        values: &[f64],
        memo: &Memo,
    ) -> Vec<(String, Result<String, FieldError>)> {
        self.cases
            .iter()
            .map(|c| {
                let text = with_values(&c.scenario, &self.parameters, values)
                    .map_err(|e| FieldError::new("parameters", e))
                    .and_then(|doc| {
                        let spec = parse_scenario_doc(&doc)?;
                        spec.compile_with(&self.limits, memo)?;
                        serde_json::to_string(&spec)
                            .map_err(|e| FieldError::new(FieldError::ROOT, e.to_string()))
                    });
                (c.name.clone(), text)
            })
            .collect()
    }

    /// Score the candidate `values` (in the parameters' units) from its cases' outcomes, in case
    /// order (a missing outcome counts as a run that could not be made).
    pub fn score(&self, values: &[f64], outcomes: &[CaseOutcome]) -> Evaluation {
        let cases: Vec<CaseReport> = self
            .cases
            .iter()
            .enumerate()
            .map(|(k, c)| match outcomes.get(k) {
                Some(Ok(r)) => CaseReport {
                    name: c.name.clone(),
                    status: Some(r.status),
                    message: r.message.clone(),
                    metrics: Some(r.metrics),
                },
                Some(Err(m)) => CaseReport {
                    name: c.name.clone(),
                    status: None,
                    message: Some(m.clone()),
                    metrics: None,
                },
                None => CaseReport {
                    name: c.name.clone(),
                    status: None,
                    message: Some("no outcome".into()),
                    metrics: None,
                },
            })
            .collect();
        let succeeded = |k: usize| matches!(outcomes.get(k), Some(Ok(r)) if r.status == crate::JobStatus::Succeeded);
        let metric = |k: usize, m: &str| -> Option<f64> {
            if !succeeded(k) {
                return None;
            }
            cases[k].metrics.as_ref()?.get(m)
        };
        let all_ran = (0..cases.len()).all(succeeded);

        let objective = match &self.objective {
            Objective::Parameter(i) => values.get(*i).copied().unwrap_or(f64::INFINITY),
            Objective::Metric { metric: m, over } => {
                let v: Vec<f64> = (0..cases.len())
                    .map(|k| metric(k, m).unwrap_or(f64::INFINITY))
                    .collect();
                over.of(&v)
            }
        };

        let mut violation: f64 = (0..cases.len())
            .map(|k| match outcomes.get(k) {
                Some(Ok(r)) if r.status == crate::JobStatus::Succeeded => 0.0,
                Some(Ok(r)) => shortfall(r.end_time_s, self.cases[k].duration_s),
                _ => f64::INFINITY,
            })
            .sum();
        let constraints: Vec<ConstraintReport> = self
            .constraints
            .iter()
            .map(|c| {
                let mut worst: Option<(f64, usize)> = None;
                let mut measured = true;
                for k in 0..cases.len() {
                    let v = metric(k, &c.metric);
                    if succeeded(k) {
                        violation += c.excess(v);
                    }
                    match v {
                        Some(v) if !v.is_nan() => {
                            let s = c.signed_excess(v);
                            if worst.is_none_or(|(w, _)| s > c.signed_excess(w)) {
                                worst = Some((v, k));
                            }
                        }
                        _ => measured = false,
                    }
                }
                let worst = worst.filter(|_| measured);
                let slack = worst.map(|(w, _)| -c.signed_excess(w) / c.scale());
                ConstraintReport {
                    constraint: c.text(),
                    worst: worst.map(|(w, _)| w),
                    worst_case: worst.map(|(_, k)| cases[k].name.clone()),
                    satisfied: slack.is_some_and(|s| s >= 0.0),
                    binding: slack.is_none_or(|s| s <= BINDING_TOLERANCE),
                }
            })
            .collect();
        let feasible = all_ran && violation == 0.0;
        Evaluation {
            objective,
            feasible,
            violation: if feasible { 0.0 } else { violation },
            cases,
            constraints,
        }
    }
}

/// One evaluated candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct HistoryEntry {
    /// Its position: 0 is the start point, then the optimizer's candidates in the order asked.
    pub index: usize,
    /// The parameters' values, in their order.
    pub values: Vec<f64>,
    /// The same in normalised coordinates, as the optimizer asked them (the start's: its
    /// normalised start point).
    pub unit: Vec<f64>,
    /// The objective; null when not measured (infinite).
    pub objective: Option<f64>,
    /// Whether every constraint held in every case.
    pub feasible: bool,
    /// The violation; null when infinite (a case did not succeed).
    pub violation: Option<f64>,
    /// The value told to the optimizer ([`Evaluation::value`]); null when infinite.
    pub value: Option<f64>,
    /// On a server, the job that ran each of its cases, in case order; null for a case whose
    /// scenario did not compile, which has no job.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub job_ids: Vec<Option<Uuid>>,
}

/// The best candidate of a search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct BestDesign {
    /// Its index in the history.
    pub index: usize,
    /// Parameter path to value.
    pub values: BTreeMap<String, f64>,
    /// The objective; null when not measured.
    pub objective: Option<f64>,
    /// Whether every constraint holds in every case.
    pub feasible: bool,
    /// The violation; null when infinite.
    pub violation: Option<f64>,
    /// Every case's outcome and metrics.
    pub cases: Vec<CaseReport>,
    /// Every constraint's worst case, and whether it binds.
    pub constraints: Vec<ConstraintReport>,
    /// The design's scenario (the base with the values), ready to submit as a job.
    #[schema(value_type = Object)]
    pub scenario: Value,
}

/// The answer of a design search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DesignReport {
    /// The label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The parameters' paths, in the order of each entry's `values`.
    pub parameters: Vec<String>,
    /// Evaluations made.
    pub evaluations: usize,
    /// Why the search ended: `budget`, or the optimizer's reason to stop; null while it goes on.
    pub stopped: Option<String>,
    /// The best candidate: the feasible one with the smallest objective, else the one with the
    /// smallest violation; ties go to the earlier.
    pub best: BestDesign,
    /// Every evaluation, in order.
    pub history: Vec<HistoryEntry>,
}

/// Links of a server's design search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DesignLinks {
    /// The search.
    #[serde(rename = "self")]
    pub self_: String,
    /// Its Rerun recording: the objective and the parameters against the evaluations.
    pub recording: String,
}

impl DesignLinks {
    /// The links of search `id`.
    pub fn new(id: Uuid) -> Self {
        Self {
            self_: format!("/v1/designs/{id}"),
            recording: format!("/v1/designs/{id}/recording.rrd"),
        }
    }
}

/// The answer to `POST /v1/designs`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DesignAccepted {
    /// The search's id.
    pub id: Uuid,
    /// `running`.
    pub status: SearchStatus,
    /// The evaluations it may make.
    pub budget: usize,
    /// Its cases (named, then Monte Carlo): each evaluation is one job per case.
    pub cases: Vec<String>,
    /// Where to follow it.
    pub links: DesignLinks,
}

/// A server's design search: how it stands and its answer so far. Every field but the
/// bookkeeping (`id`, `status`, `pending`, times, links) is what [`run_design`] reports for the
/// same evaluations, so a search ended on a server answers as `seasim design` does locally.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DesignView {
    /// Id.
    pub id: Uuid,
    /// Label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Status.
    pub status: SearchStatus,
    /// The parameters' paths, in the order of each history entry's `values`.
    pub parameters: Vec<String>,
    /// The cases, in the order of each history entry's `job_ids`.
    pub cases: Vec<String>,
    /// The evaluations it may make.
    pub budget: usize,
    /// Evaluations made (whose every job has ended).
    pub evaluations: usize,
    /// Why the search ended (`budget`, or the optimizer's reason to stop); null while it runs.
    #[serde(default)]
    pub stopped: Option<String>,
    /// The best candidate so far ([`DesignReport::best`]); null before the first evaluation.
    #[serde(default)]
    pub best: Option<BestDesign>,
    /// Every evaluation made, in order, with the jobs of its cases.
    pub history: Vec<HistoryEntry>,
    /// The jobs of the generation being evaluated that have not ended yet.
    pub pending: Vec<Uuid>,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Creation time (ms since the Unix epoch).
    pub created_ms: i64,
    /// When it ended.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended_ms: Option<i64>,
    /// Links.
    pub links: DesignLinks,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// A design search in progress: the optimizer and every candidate evaluated so far.
///
/// It is fed its candidates' outcomes in the order it asks for them: [`DesignSearch::pending`]
/// names the candidates to evaluate next (the rest of the current generation, which can be
/// evaluated in any order and in parallel), and [`DesignSearch::record`] takes the outcomes of the
/// first of them. Between the two nothing is random and nothing depends on time, so replaying
/// the recorded outcomes of a search in order into a new `DesignSearch` rebuilds it exactly: a
/// server keeps only a search's evaluations and resumes it in any process.
#[derive(Debug, Clone)]
pub struct DesignSearch<'a> {
    design: &'a Design,
    optimizer: Optimizer,
    history: Vec<HistoryEntry>,
    best: Option<(usize, Vec<f64>, Evaluation)>,
    /// The generation being evaluated, as (normalised, real) candidates: the start point alone
    /// before the optimizer's first ask.
    generation: Vec<(Vec<f64>, Vec<f64>)>,
    /// Whether the generation is the optimizer's, to be told its values.
    asked: bool,
    /// The values of the generation's candidates recorded so far.
    told: Vec<f64>,
    stopped: Option<String>,
}

impl<'a> DesignSearch<'a> {
    /// A search of `design` that has evaluated nothing: its first candidate is the start point.
    pub fn new(design: &'a Design) -> Self {
        let start = design.start();
        let unit_start = design.parameters.iter().map(|p| p.unit(p.start)).collect();
        Self {
            design,
            optimizer: design.optimizer(),
            history: Vec::new(),
            best: None,
            generation: vec![(unit_start, start)],
            asked: false,
            told: Vec::new(),
            stopped: None,
        }
    }

    /// The candidates to evaluate next, in the parameters' units and in the order their outcomes
    /// are to be recorded: the rest of the current generation, up to the budget. Once a
    /// generation is recorded this tells the optimizer its values and asks the next one. Empty
    /// when the search has ended ([`DesignSearch::stopped`] says why).
    pub fn pending(&mut self) -> Vec<Vec<f64>> {
        loop {
            if self.stopped.is_some() {
                return Vec::new();
            }
            let left = self.design.evaluations.saturating_sub(self.history.len());
            let recorded = self.told.len();
            if recorded < self.generation.len() {
                if left == 0 {
                    // A generation larger than the rest of the budget is evaluated up to it and
                    // not told.
                    self.stopped = Some("budget".into());
                    continue;
                }
                return self.generation[recorded..]
                    .iter()
                    .take(left)
                    .map(|(_, values)| values.clone())
                    .collect();
            }
            if self.asked
                && let Err(e) = self.optimizer.tell(&self.told)
            {
                self.stopped = Some(format!("the optimizer refused its values: {e}"));
                continue;
            }
            self.generation.clear();
            self.told.clear();
            if left == 0 {
                self.stopped = Some("budget".into());
                continue;
            }
            if let Some(reason) = self.optimizer.stop() {
                self.stopped = Some(reason.to_string());
                continue;
            }
            let asked = self.optimizer.ask();
            if asked.is_empty() {
                self.stopped = Some("the optimizer asked no candidates".into());
                continue;
            }
            self.generation = asked
                .into_iter()
                .map(|unit| {
                    let values = self.design.real(&unit);
                    (unit, values)
                })
                .collect();
            self.asked = true;
        }
    }

    /// Record the outcomes of the first pending candidate ([`DesignSearch::pending`]), one per
    /// case in case order, and return its evaluation's entry in the history; `None` when no
    /// candidate is pending.
    pub fn record(&mut self, outcomes: &[CaseOutcome]) -> Option<&HistoryEntry> {
        if self.pending().is_empty() {
            return None;
        }
        let (unit, values) = self.generation[self.told.len()].clone();
        let e = self.design.score(&values, outcomes);
        let index = self.history.len();
        let value = e.value();
        self.told.push(value);
        self.history.push(HistoryEntry {
            index,
            values: values.clone(),
            unit,
            objective: finite(e.objective),
            feasible: e.feasible,
            violation: finite(e.violation),
            value: finite(value),
            job_ids: Vec::new(),
        });
        let better = self
            .best
            .as_ref()
            .is_none_or(|(_, _, b)| rank(value, b.value()) == Ordering::Less);
        if better {
            self.best = Some((index, values, e));
        }
        self.history.last()
    }

    /// End the search now for `reason` (its wall time, say), unless it has ended already: no
    /// further candidate is pending, and the report says why.
    pub fn stop(&mut self, reason: &str) {
        self.stopped.get_or_insert_with(|| reason.to_string());
    }

    /// The evaluations recorded so far, in order.
    pub fn history(&self) -> &[HistoryEntry] {
        &self.history
    }

    /// Why the search ended (`budget`, or the optimizer's reason to stop); `None` while it goes
    /// on. Known once [`DesignSearch::pending`] has found nothing left to evaluate.
    pub fn stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }

    /// The report of the search as far as it has gone.
    pub fn report(&self) -> DesignReport {
        let design = self.design;
        let best = match &self.best {
            Some((index, values, e)) => BestDesign {
                index: *index,
                values: design
                    .parameters
                    .iter()
                    .zip(values)
                    .map(|(p, v)| (p.path.clone(), *v))
                    .collect(),
                objective: finite(e.objective),
                feasible: e.feasible,
                violation: finite(e.violation),
                cases: e.cases.clone(),
                constraints: e.constraints.clone(),
                scenario: design.scenario_json(values).unwrap_or(Value::Null),
            },
            None => BestDesign {
                index: 0,
                values: BTreeMap::new(),
                objective: None,
                feasible: false,
                violation: None,
                cases: Vec::new(),
                constraints: Vec::new(),
                scenario: Value::Null,
            },
        };
        DesignReport {
            name: design.name.clone(),
            parameters: design.parameters.iter().map(|p| p.path.clone()).collect(),
            evaluations: self.history.len(),
            stopped: self.stopped.clone(),
            best,
            history: self.history.clone(),
        }
    }
}

/// Runs each case scenario on the engine here, one after another, keeping what it computes in
/// `memo`: the evaluator `seasim design` gives [`run_design`].
pub fn engine(memo: &Memo) -> impl FnMut(&[Scenario]) -> Vec<CaseOutcome> + '_ {
    move |scenarios| {
        scenarios
            .iter()
            .map(|s| {
                sim_engine::simulate_in(s, &mut (), memo)
                    .map(|o| RunResult::from_outcome(&o, None))
                    .map_err(|e| e.to_string())
            })
            .collect()
    }
}

/// Run the search `design` describes to its end: the start point first, then ask, evaluate every
/// candidate's cases, tell, until the budget is spent or the optimizer suggests stopping.
/// `evaluate` runs one candidate's compiled case scenarios (the cases whose scenario compiled, in
/// case order) and returns their outcomes in the same order. A pure function of the design and
/// of what `evaluate` returns (the same seed, the same report), except that a wall-time budget
/// ends it at the first generation boundary after that time.
pub fn run_design(
    design: &Design,
    mut evaluate: impl FnMut(&[Scenario]) -> Vec<CaseOutcome>,
) -> DesignReport {
    let memo = Memo::new();
    let started = Instant::now();
    let mut search = DesignSearch::new(design);
    loop {
        // The start point's generation always runs, as a server queues it at submission.
        if !search.history().is_empty() && design.wall_time.is_some_and(|t| started.elapsed() >= t)
        {
            search.stop(WALL_TIME_STOP);
        }
        let pending = search.pending();
        if pending.is_empty() {
            return search.report();
        }
        for values in pending {
            let compiled = design.scenarios_in(&values, &memo);
            let runnable: Vec<Scenario> = compiled
                .iter()
                .filter_map(|(_, s)| s.as_ref().ok().cloned())
                .collect();
            let mut ran = evaluate(&runnable).into_iter();
            let outcomes: Vec<CaseOutcome> = compiled
                .iter()
                .map(|(_, s)| match s {
                    Ok(_) => ran
                        .next()
                        .unwrap_or_else(|| Err("the evaluator returned no outcome".into())),
                    Err(e) => Err(uncompiled(e)),
                })
                .collect();
            search.record(&outcomes);
        }
    }
}

/// How far short of its case's `duration_s` a run that did not succeed stopped, as a violation:
/// `1 + (1 - end_time_s / duration_s)`, from 1 (it reached the end) to 2 (it stopped at once).
fn shortfall(end_time_s: f64, duration_s: f64) -> f64 {
    let reached = if duration_s > 0.0 {
        (end_time_s / duration_s).clamp(0.0, 1.0)
    } else {
        0.0
    };
    if reached.is_nan() { 2.0 } else { 2.0 - reached }
}

/// The outcome of a case whose scenario does not compile at a candidate, as its report says it.
pub fn uncompiled(e: &FieldError) -> String {
    format!("the scenario does not compile: {e}")
}

/// The order of two told values, as the optimizers rank them: smaller first, every non-finite
/// value after every finite one.
fn rank(a: f64, b: f64) -> Ordering {
    match (a.is_finite(), b.is_finite()) {
        (true, true) => a.total_cmp(&b),
        (true, false) => Ordering::Less,
        (false, true) => Ordering::Greater,
        (false, false) => Ordering::Equal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aggregates() {
        let v = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0, 5.0, 3.0];
        assert_eq!(Aggregate::Max.of(&v), 9.0);
        assert_eq!(Aggregate::Mean.of(&v), 3.9);
        // Nearest rank: the ceil(p n / 100)-th smallest.
        assert_eq!(Aggregate::Percentile(50).of(&v), 3.0);
        assert_eq!(Aggregate::Percentile(95).of(&v), 9.0);
        assert_eq!(Aggregate::Percentile(1).of(&v), 1.0);
        assert_eq!(Aggregate::Max.of(&[1.0, f64::INFINITY]), f64::INFINITY);
        for (s, a) in [
            ("max", Some(Aggregate::Max)),
            ("p95", Some(Aggregate::Percentile(95))),
            ("p5", Some(Aggregate::Percentile(5))),
            ("p0", None),
            ("p100", None),
            ("p", None),
            ("p+5", None),
            ("min", None),
        ] {
            assert_eq!(Aggregate::parse(s), a, "{s}");
        }
    }

    #[test]
    fn normalised_coordinates_end_exactly_on_the_range() {
        for log in [false, true] {
            let p = Parameter {
                path: "gains.c".into(),
                lo: 0.3,
                hi: 70.0,
                log,
                start: 10.0,
            };
            assert_eq!((p.real(0.0), p.real(1.0)), (0.3, 70.0));
            assert_eq!((p.real(-1.0), p.real(2.0)), (0.3, 70.0));
            assert!((p.real(p.unit(10.0)) - 10.0).abs() < 1e-12);
        }
        let log = Parameter {
            path: "x".into(),
            lo: 1.0,
            hi: 100.0,
            log: true,
            start: 1.0,
        };
        assert!((log.real(0.5) - 10.0).abs() < 1e-12, "geometric midpoint");
    }

    #[test]
    fn merge_is_recursive_and_null_removes() {
        let mut doc = serde_json::json!({"plant": {"m": 1, "k": 2}, "disturbances": [1, 2]});
        merge(
            &mut doc,
            &serde_json::json!({"plant": {"m": 3, "k": null}, "disturbances": [5], "seed": 4}),
        );
        assert_eq!(
            doc,
            serde_json::json!({"plant": {"m": 3}, "disturbances": [5], "seed": 4})
        );
    }

    #[test]
    fn constraints_parse_and_measure_relative_excess() {
        let c = Constraint::parse(" peak_abs_delta_m<=0.02").expect("parses");
        assert_eq!(c.text(), "peak_abs_delta_m <= 0.02");
        assert_eq!(c.excess(Some(0.01)), 0.0);
        assert!((c.excess(Some(0.03)) - 0.5).abs() < 1e-12);
        assert_eq!(c.excess(None), f64::INFINITY);
        let g = Constraint::parse("window_s >= 0").expect("parses");
        assert_eq!(g.excess(Some(-2.0)), 2.0, "a zero bound: absolute excess");
        for bad in [
            "peak_abs_delta_m < 1",
            "speed <= 1",
            "window_s <= x",
            "window_s <= inf",
        ] {
            assert!(Constraint::parse(bad).is_err(), "{bad}");
        }
    }
}
