//! `/v1/margins`: robustness-margin searches, whose runs are jobs (see [`crate::margins`]).

use super::ApiQuery;
use crate::error::AppError;
use crate::margins;
use crate::routes::jobs::{DeleteQuery, before_insert, insert_failed, purge_asked, stop};
use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{MarginRecord, NewMargin, SearchStatus};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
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
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, AppError> {
    let text = super::submission(&state, &headers, body)?;
    let req: MarginRequest = parse_margin(&text).map_err(AppError::Malformed)?;
    let plan = {
        let limits = state.limits;
        super::off_runtime(&state, move || req.plan(&limits))
            .await?
            .map_err(AppError::Invalid)?
    };
    let id = Uuid::new_v4();
    let (run, job) = margins::first_run(&plan, id)?;
    let margin = NewMargin {
        id,
        name: plan.name.clone(),
        spec: serde_json::to_string(&plan.request())
            .map_err(|e| AppError::Internal(e.to_string()))?,
        created_ms: now_ms(),
    };
    let jobs = std::slice::from_ref(&job);
    state.queue.reserve(1)?;
    before_insert(&state, jobs);
    if let Err(e) = state.store.insert_margin(&margin, &run, &job).await {
        insert_failed(&state, jobs);
        return Err(e.into());
    }
    state.queue.notify.notify_one();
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

/// The stored search `id`, or 404 (an id that is not a UUID names no search).
async fn stored(state: &AppState, id: &str) -> Result<MarginRecord, AppError> {
    let not_found = || AppError::NotFound(format!("margin search {id}"));
    let id = Uuid::parse_str(id).map_err(|_| not_found())?;
    state.store.get_margin(id).await?.ok_or_else(not_found)
}

/// A margin search: its status, its answer so far (`margin`, `bracket`) and its runs.
#[utoipa::path(get, path = "/v1/margins/{id}", operation_id = "get_margin", params(("id" = Uuid, Path, description = "Margin search id")),
    responses((status = 200, body = MarginView), (status = 404, description = "No such margin search")), tag = "margins")]
pub async fn get(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<MarginView>, AppError> {
    let m = stored(&state, &id).await?;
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
    let m = stored(&state, &id).await?;
    if purge {
        let view = margins::view(&state, &m).await?;
        let Some(jobs) = state.store.remove_margin(m.id).await? else {
            return Err(AppError::Conflict(format!(
                "margin search {id} has not ended, or a job of it is still running; cancel it \
                 (DELETE /v1/margins/{id}) or wait, then purge it (DELETE /v1/margins/{id}?purge=true)",
                id = m.id
            )));
        };
        crate::retention::remove_recordings(&state, &jobs).await;
        return Ok(Json(view));
    }
    if !state
        .store
        .end_margin(
            m.id,
            SearchStatus::Cancelled,
            Some("cancelled by a user"),
            now_ms(),
        )
        .await?
    {
        return Err(AppError::Conflict(format!(
            "margin search {id} has already ended ({}): nothing to cancel; purge it with \
             DELETE /v1/margins/{id}?purge=true",
            m.status.as_str(),
            id = m.id
        )));
    }
    // No run is added to an ended search, so its last run is the one to stop, if it has not
    // ended.
    let m = stored(&state, &id).await?;
    if let Some(last) = m.runs.last()
        && let Some(job) = state.store.get_job(last.job_id).await?
        && !job.status.is_final()
    {
        stop(&state, job.id).await?;
    }
    Ok(Json(margins::view(&state, &m).await?))
}
