//! `/v1/margins`: robustness-margin searches, whose runs are jobs (see [`crate::margins`]).

use super::{ApiQuery, Submission, enqueue, searches};
use crate::error::AppError;
use crate::margins;
use crate::routes::jobs::{DeleteQuery, purge_asked};
use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{MarginRecord, NewSearch, SearchStatus};
use axum::Json;
use axum::extract::{Path, State};
use axum::response::Response;
use seasim_api::margin::{MarginAccepted, MarginLinks, MarginRequest, MarginView, parse_margin};
use uuid::Uuid;

/// Start a margin search: the largest scale of one disturbance's amplitude for which a run of
/// the scenario neither diverges nor exceeds `criterion.tolerance_rad` on `max |e|` after the
/// transient, found by bisection, each run a job in the queue.
#[utoipa::path(post, path = "/v1/margins", operation_id = "submit_margin", request_body = MarginRequest,
    responses((status = 202, body = MarginAccepted), (status = 400, description = "Malformed"),
              (status = 413, description = "Body too large"), (status = 415, description = "The body is not declared application/json"),
              (status = 422, description = "The scenario or the criterion is invalid, named"),
              (status = 429, description = "Queue full or `--submit-rate` reached; see Retry-After"),
              (status = 503, description = "The server is shutting down")), tag = "margins")]
pub async fn submit(
    State(state): State<AppState>,
    Submission(text): Submission,
) -> Result<Response, AppError> {
    let req: MarginRequest = parse_margin(&text).map_err(AppError::Malformed)?;
    let plan = {
        let limits = state.limits;
        super::off_runtime(&state, move || req.plan(&limits))
            .await?
            .map_err(AppError::Invalid)?
    };
    let id = Uuid::new_v4();
    let (run, job) = margins::first_run(&plan, id, state.limits)?;
    let margin = NewSearch {
        id,
        name: plan.name.clone(),
        spec: serde_json::to_string(&plan.request())
            .map_err(|e| AppError::Internal(e.to_string()))?,
        created_ms: now_ms(),
        limits: state.limits,
    };
    let jobs = std::slice::from_ref(&job);
    enqueue(&state, jobs, state.store.insert_margin(&margin, &run, &job)).await?;
    let links = MarginLinks::new(id);
    let location = links.self_.clone();
    Ok(super::accepted(
        MarginAccepted {
            id,
            status: SearchStatus::Running,
            links,
        },
        &location,
    ))
}

/// A margin search: its status, its answer so far (`margin`, `bracket`) and its runs.
#[utoipa::path(get, path = "/v1/margins/{id}", operation_id = "get_margin", params(("id" = Uuid, Path, description = "Margin search id")),
    responses((status = 200, body = MarginView), (status = 404, description = "No such margin search")), tag = "margins")]
pub async fn get(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<MarginView>, AppError> {
    let m = searches::stored::<MarginRecord>(&state, &id).await?;
    Ok(Json(margins::view(&state, &m).await?))
}

/// Cancel a running search (its pending run's job too), or with `?purge=true` remove an ended
/// one with its jobs, traces and recordings.
#[utoipa::path(delete, path = "/v1/margins/{id}", operation_id = "remove_margin", params(("id" = Uuid, Path, description = "Margin search id"), DeleteQuery),
    responses((status = 200, body = MarginView, description = "Cancelled (the view after), or purged (the view before)"),
              (status = 400, description = "`purge` is not `true` or `false`"),
              (status = 404, description = "No such margin search"),
              (status = 409, description = "Already ended (cancel); not ended, or a run's job still running (purge)")), tag = "margins")]
pub async fn remove(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<DeleteQuery>,
) -> Result<Json<MarginView>, AppError> {
    let purge = purge_asked(q.purge.as_deref())?;
    Ok(Json(
        searches::remove::<MarginRecord>(&state, &id, purge).await?,
    ))
}
