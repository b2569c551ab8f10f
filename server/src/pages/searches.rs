//! The pages of searches: `GET /designs/{id}` (the best objective against evaluations, the best
//! candidate per case with links to its jobs, the constraints) and `GET /margins/{id}` (the
//! bracket and each run with its job), each built from the same view the JSON API answers with.

use super::{PageError, number, page, plots};
use crate::designs;
use crate::error::AppError;
use crate::margins;
use crate::state::AppState;
use askama::Template;
use axum::extract::{Path, State};
use axum::response::Response;
use seasim_api::SearchStatus;
use seasim_api::design::DesignView;
use uuid::Uuid;

/// The metrics each case of a design's best candidate shows.
const CASE_METRICS: [&str; 4] = [
    "max_abs_error_after_transient_rad",
    "rms_error_rad",
    "peak_abs_u_eq_m_s2",
    "settling_time_s",
];

fn search_id(id: &str, what: &str) -> Result<Uuid, AppError> {
    Uuid::parse_str(id).map_err(|_| AppError::NotFound(format!("{what} {id}")))
}

struct CaseLine {
    name: String,
    status: String,
    message: String,
    job_id: Option<Uuid>,
    metrics: Vec<String>,
}

struct ConstraintLine {
    constraint: String,
    worst: String,
    worst_case: String,
    satisfied: bool,
    binding: bool,
}

#[derive(Template)]
#[template(path = "design.html")]
struct DesignPage {
    refresh: bool,
    id: Uuid,
    name: Option<String>,
    status: &'static str,
    error: Option<String>,
    evaluations: usize,
    budget: usize,
    stopped: Option<String>,
    pending: usize,
    plot: Option<String>,
    best: Option<(usize, bool, String)>,
    values: Vec<(String, String)>,
    case_metrics: [&'static str; 4],
    cases: Vec<CaseLine>,
    constraints: Vec<ConstraintLine>,
}

/// The best feasible objective after each evaluation (`None` before the first feasible one).
fn convergence(v: &DesignView) -> Vec<(f64, f64)> {
    let mut best = f64::INFINITY;
    v.history
        .iter()
        .filter_map(|h| {
            if h.feasible
                && let Some(o) = h.objective
            {
                best = best.min(o);
            }
            best.is_finite().then_some(((h.index + 1) as f64, best))
        })
        .collect()
}

/// `GET /designs/{id}`.
pub async fn design(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, PageError> {
    let id = search_id(&id, "design search")?;
    let d = state
        .store
        .get_design(id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("design search {id}")))?;
    let v = designs::view(&state, d).await?;
    let points = convergence(&v);
    let plot = if points.is_empty() {
        None
    } else {
        Some(
            plots::axis_svg("evaluations", "best feasible objective", &points)
                .map_err(AppError::Internal)?,
        )
    };
    let best = v.best.as_ref();
    let best_jobs = best
        .and_then(|b| v.history.get(b.index))
        .map(|h| h.job_ids.as_slice())
        .unwrap_or_default();
    let cases = best
        .map(|b| {
            b.cases
                .iter()
                .enumerate()
                .map(|(k, c)| CaseLine {
                    name: c.name.clone(),
                    status: c.status.map_or("not run", |s| s.as_str()).to_string(),
                    message: c.message.clone().unwrap_or_default(),
                    job_id: best_jobs.get(k).copied().flatten(),
                    metrics: CASE_METRICS
                        .iter()
                        .map(|k| number(c.metrics.as_ref().and_then(|m| m.get(k))))
                        .collect(),
                })
                .collect()
        })
        .unwrap_or_default();
    let constraints = best
        .map(|b| {
            b.constraints
                .iter()
                .map(|c| ConstraintLine {
                    constraint: c.constraint.clone(),
                    worst: number(c.worst),
                    worst_case: c.worst_case.clone().unwrap_or_default(),
                    satisfied: c.satisfied,
                    binding: c.binding,
                })
                .collect()
        })
        .unwrap_or_default();
    Ok(page(&DesignPage {
        refresh: v.status == SearchStatus::Running,
        id: v.id,
        name: v.name.clone(),
        status: v.status.as_str(),
        error: v.error.clone(),
        evaluations: v.evaluations,
        budget: v.budget,
        stopped: v.stopped.clone(),
        pending: v.pending.len(),
        plot,
        best: best.map(|b| (b.index, b.feasible, number(b.objective))),
        values: best
            .map(|b| {
                b.values
                    .iter()
                    .map(|(p, x)| (p.clone(), number(Some(*x))))
                    .collect()
            })
            .unwrap_or_default(),
        case_metrics: CASE_METRICS,
        cases,
        constraints,
    })?)
}

struct RunLine {
    scale: String,
    passed: bool,
    status: String,
    error: String,
    job_id: Option<Uuid>,
}

#[derive(Template)]
#[template(path = "margin.html")]
struct MarginPage {
    refresh: bool,
    id: Uuid,
    name: Option<String>,
    status: &'static str,
    error: Option<String>,
    margin: String,
    bracket: (String, String),
    tolerance_rad: String,
    disturbance: usize,
    runs: Vec<RunLine>,
    pending: Option<(String, Uuid)>,
}

/// `GET /margins/{id}`.
pub async fn margin(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, PageError> {
    let id = search_id(&id, "margin search")?;
    let m = state
        .store
        .get_margin(id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("margin search {id}")))?;
    let v = margins::view(&state, &m).await?;
    Ok(page(&MarginPage {
        refresh: v.status == SearchStatus::Running,
        id: v.id,
        name: v.name.clone(),
        status: v.status.as_str(),
        error: v.error.clone(),
        margin: number(Some(v.margin)),
        bracket: (number(v.bracket[0]), number(v.bracket[1])),
        tolerance_rad: number(Some(v.criterion.tolerance_rad)),
        disturbance: v.criterion.disturbance,
        runs: v
            .runs
            .iter()
            .map(|r| RunLine {
                scale: number(Some(r.scale)),
                passed: r.passed,
                status: r.status.clone(),
                error: number(r.max_abs_error_after_transient_rad),
                job_id: r.job_id,
            })
            .collect(),
        pending: v
            .pending
            .as_ref()
            .map(|p| (number(Some(p.scale)), p.job_id)),
    })?)
}
