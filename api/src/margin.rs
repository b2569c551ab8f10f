//! A robustness-margin search as a client asks for it and gets it back (see
//! `sim_engine::margin`): run locally by `seasim margin` ([`MarginSpec`] -> [`MarginReport`]),
//! or on a server, whose `POST /v1/margins` takes a [`MarginRequest`], runs each step of the
//! search as a job and answers `GET /v1/margins/{id}` with a [`MarginView`].

use crate::bounds::{self, MAX_TORQUE_NM};
use crate::scenario::{Limits, check_name, path_error};
use crate::sweep::prefix;
use crate::{
    DisturbanceSpec, FieldError, JobStatus, ScenarioSpec, SearchStatus, parse_scenario_doc,
};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sim_engine::Memo;
use sim_engine::margin::{Margin, MarginCriterion, MarginRun};
use utoipa::ToSchema;
use uuid::Uuid;

/// Which disturbance to scale and what a run must achieve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MarginSpec {
    /// The disturbance of the scenario whose amplitude is scaled (its index in `disturbances`).
    #[serde(deserialize_with = "crate::integer::usize")]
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

impl MarginSpec {
    /// The engine's criterion, each number checked; `name` gives a field's name in errors (the
    /// CLI names its options, the server its JSON fields). The disturbance's index is checked
    /// against the scenario by the search itself.
    pub fn criterion(&self, name: impl Fn(&str) -> String) -> Result<MarginCriterion, FieldError> {
        let check = |field: &str, v: f64| bounds::MARGIN.check(field, v, &name);
        Ok(MarginCriterion {
            disturbance: self.disturbance,
            tolerance_rad: check("tolerance_rad", self.tolerance_rad)?,
            rel_tol: check("rel_tol", self.rel_tol)?,
            max_scale: check("max_scale", self.max_scale)?,
        })
    }
}

impl From<MarginCriterion> for MarginSpec {
    fn from(c: MarginCriterion) -> Self {
        Self {
            disturbance: c.disturbance,
            tolerance_rad: c.tolerance_rad,
            rel_tol: c.rel_tol,
            max_scale: c.max_scale,
        }
    }
}

/// One run of the search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarginRunReport {
    /// The job that ran it (searches run by a server).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub job_id: Option<Uuid>,
    /// The disturbance's scale.
    pub scale: f64,
    /// Whether the run passed (ran to the end within the tolerance).
    pub passed: bool,
    /// How it ended.
    pub status: String,
    /// Its largest error after the transient (rad); null where its window was empty (a run that
    /// diverged before the transient ended).
    pub max_abs_error_after_transient_rad: Option<f64>,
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
            job_id: None,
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

/// `POST /v1/margins`: a scenario and the margin search to make on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MarginRequest {
    /// A label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The scenario (the same JSON as a job, and validated as one); default the paper's, which
    /// has no disturbance.
    #[serde(default = "crate::empty_object")]
    #[schema(value_type = ScenarioSpec)]
    pub scenario: Value,
    /// The disturbance to scale and what a run must achieve.
    pub criterion: MarginSpec,
}

/// Parse a margin request from JSON text; errors name the JSON path of the field at fault. Its
/// scenario, like a sweep's base, is parsed by [`MarginRequest::plan`], with the values.
pub fn parse_margin(json: &str) -> Result<MarginRequest, FieldError> {
    let de = &mut serde_json::Deserializer::from_str(json);
    let req: MarginRequest = serde_path_to_error::deserialize(&mut *de).map_err(path_error)?;
    de.end()
        .map_err(|e| FieldError::new(FieldError::ROOT, e.to_string()))?;
    Ok(req)
}

/// A margin search ready to run: its scenario parsed and its criterion checked, against the
/// scenario too. Each run's scenario comes from [`MarginPlan::scenario_at`].
#[derive(Debug, Clone, PartialEq)]
pub struct MarginPlan {
    /// Label.
    pub name: Option<String>,
    /// The scenario at scale 1.
    pub scenario: ScenarioSpec,
    /// The criterion. Its `max_scale` is at most the scale that takes the disturbance's
    /// amplitude to the largest a scenario may have ([`MAX_TORQUE_NM`]), so that every run's
    /// scenario is one a job accepts.
    pub criterion: MarginCriterion,
}

impl MarginRequest {
    /// Validate the request for a server with `limits`: the name, the scenario as a job of it
    /// would be (errors under `scenario`), the criterion (errors under `criterion`) and the
    /// disturbance it names.
    pub fn plan(&self, limits: &Limits) -> Result<MarginPlan, FieldError> {
        let plan = self.checked()?;
        plan.scenario
            .compile_with(limits, &Memo::new())
            .map_err(|e| prefix("scenario", e))?;
        Ok(plan)
    }

    /// The plan of a request that [`MarginRequest::plan`] accepted before (a stored one): parsed
    /// and checked again, its scenario not compiled, since each run's job compiles its own.
    pub fn checked(&self) -> Result<MarginPlan, FieldError> {
        check_name("name", self.name.as_deref(), &bounds::MARGIN_NAME)?;
        let scenario = parse_scenario_doc(&self.scenario).map_err(|e| prefix("scenario", e))?;
        let mut criterion = self.criterion.criterion(|f| format!("criterion.{f}"))?;
        let n = scenario.disturbances.len();
        let d = scenario.disturbances.get(criterion.disturbance).ok_or_else(|| {
            FieldError::new(
                "criterion.disturbance",
                format!(
                    "the scenario has {n} disturbances (numbered from 0), so there is no number {}",
                    criterion.disturbance
                ),
            )
        })?;
        let amplitude = d.amplitude().abs();
        if amplitude == 0.0 {
            return Err(FieldError::new(
                "criterion.disturbance",
                format!(
                    "scenario.disturbances[{}] has an amplitude of 0: scaling it changes nothing",
                    criterion.disturbance
                ),
            ));
        }
        criterion.max_scale = criterion.max_scale.min(MAX_TORQUE_NM / amplitude);
        Ok(MarginPlan {
            name: self.name.clone(),
            scenario,
            criterion,
        })
    }
}

impl MarginPlan {
    /// The scenario of the run at `scale`: the disturbance's amplitude times `scale`.
    pub fn scenario_at(&self, scale: f64) -> ScenarioSpec {
        let mut sc = self.scenario.clone();
        let d = &mut sc.disturbances[self.criterion.disturbance];
        *d = d.scaled(scale);
        sc
    }

    /// The request this plan is, in canonical form (the scenario as parsed, `max_scale` the one
    /// the search uses): what a server stores.
    pub fn request(&self) -> MarginRequest {
        MarginRequest {
            name: self.name.clone(),
            scenario: serde_json::to_value(&self.scenario)
                .unwrap_or_else(|_| crate::empty_object()),
            criterion: self.criterion.into(),
        }
    }
}

impl DisturbanceSpec {
    /// The amplitude a margin search scales: the torque, or the RMS for noise (N m); the same
    /// field that `sim_engine::Disturbance::scaled` scales.
    pub fn amplitude(&self) -> f64 {
        match self {
            DisturbanceSpec::Constant { torque_nm }
            | DisturbanceSpec::Step { torque_nm, .. }
            | DisturbanceSpec::Pulse { torque_nm, .. }
            | DisturbanceSpec::Periodic { torque_nm, .. } => *torque_nm,
            DisturbanceSpec::Sinusoid { amplitude_nm, .. } => *amplitude_nm,
            DisturbanceSpec::Noise { rms_nm, .. } => *rms_nm,
        }
    }

    /// The same disturbance with its amplitude times `k`.
    pub fn scaled(&self, k: f64) -> Self {
        let mut d = self.clone();
        match &mut d {
            DisturbanceSpec::Constant { torque_nm }
            | DisturbanceSpec::Step { torque_nm, .. }
            | DisturbanceSpec::Pulse { torque_nm, .. }
            | DisturbanceSpec::Periodic { torque_nm, .. } => *torque_nm *= k,
            DisturbanceSpec::Sinusoid { amplitude_nm, .. } => *amplitude_nm *= k,
            DisturbanceSpec::Noise { rms_nm, .. } => *rms_nm *= k,
        }
        d
    }
}

/// The run a server's search waits for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarginPending {
    /// The disturbance's scale.
    pub scale: f64,
    /// The job that runs it.
    pub job_id: Uuid,
    /// The job's status.
    pub status: JobStatus,
}

/// Links of a margin search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarginLinks {
    /// The search.
    #[serde(rename = "self")]
    pub self_: String,
}

impl MarginLinks {
    /// The links of search `id`.
    pub fn new(id: Uuid) -> Self {
        Self {
            self_: format!("/v1/margins/{id}"),
        }
    }
}

/// The answer to `POST /v1/margins`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarginAccepted {
    /// The search's id.
    pub id: Uuid,
    /// `running`.
    pub status: SearchStatus,
    /// Where to follow it.
    pub links: MarginLinks,
}

/// A server's margin search: how it stands and its answer so far ([`MarginReport`]'s fields).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarginView {
    /// Id.
    pub id: Uuid,
    /// Label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Status.
    pub status: SearchStatus,
    /// The criterion as the search uses it (see [`MarginPlan::criterion`] for `max_scale`).
    pub criterion: MarginSpec,
    /// The largest scale that passed so far (the answer once `status` is `succeeded`).
    pub margin: f64,
    /// `[largest passing, smallest failing]` scale so far.
    pub bracket: [Option<f64>; 2],
    /// The runs that have ended, in order.
    pub runs: Vec<MarginRunReport>,
    /// The run not ended yet, while the search runs; null when none is.
    #[serde(default)]
    pub pending: Option<MarginPending>,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Creation time (ms since the Unix epoch).
    pub created_ms: i64,
    /// When it ended.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended_ms: Option<i64>,
    /// Links.
    pub links: MarginLinks,
}
