//! `/v1/designs`: design searches, whose candidates' cases are jobs (see [`crate::designs`]).

use super::ApiQuery;
use crate::designs;
use crate::error::AppError;
use crate::routes::jobs::{DeleteQuery, before_insert, insert_failed, purge_asked, stop};
use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{DesignRecord, NewDesign, SearchStatus};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, header};
use axum::response::{IntoResponse, Response};
use seasim_api::design::{DesignAccepted, DesignLinks, DesignSpec, DesignView, parse_design};
use uuid::Uuid;

/// Start a design search: the values of the scenario's `parameters` that minimise the
/// `objective` over the `cases` subject to the `constraints`, found by the `optimizer` within
/// the `budget`, each case of each candidate a job in the queue.
#[utoipa::path(post, path = "/v1/designs", operation_id = "submit_design", request_body = DesignSpec,
    responses((status = 202, body = DesignAccepted), (status = 400, description = "Malformed"),
              (status = 413, description = "Body too large"), (status = 415, description = "The body is not declared application/json"),
              (status = 422, description = "A parameter, case, objective, constraint, budget or optimizer is invalid, named"),
              (status = 429, description = "Queue full or `--submit-rate` reached; see Retry-After"),
              (status = 503, description = "The server is shutting down")), tag = "designs")]
pub async fn submit(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<Response, AppError> {
    let text = super::submission(&state, &headers, body)?;
    let spec: DesignSpec = parse_design(&text).map_err(AppError::Malformed)?;
    let id = Uuid::new_v4();
    let stored = serde_json::to_string(&spec).map_err(|e| AppError::Internal(e.to_string()))?;
    let (design, runs, jobs) = {
        let st = state.clone();
        super::off_runtime(&state, move || {
            designs::first_generation(&spec, &st.limits, &st.memo, id)
        })
        .await?
        .map_err(AppError::Invalid)?
    };
    let new = NewDesign {
        id,
        name: design.name().map(str::to_string),
        spec: stored,
        created_ms: now_ms(),
    };
    state.queue.reserve(jobs.len())?;
    before_insert(&state, &jobs);
    if let Err(e) = state.store.insert_design(&new, &runs, &jobs).await {
        insert_failed(&state, &jobs);
        return Err(e.into());
    }
    state.queue.notify.notify_one();
    if jobs.is_empty() {
        // The start point's cases all failed to compile: it is evaluated already.
        state.search_wake.notify_one();
    }
    let links = DesignLinks::new(id);
    let location = links.self_.clone();
    Ok(super::accepted(
        DesignAccepted {
            id,
            status: SearchStatus::Running,
            budget: design.budget(),
            cases: design.cases().iter().map(|c| c.name.clone()).collect(),
            links,
        },
        &location,
    ))
}

/// The stored search `id`, or 404 (an id that is not a UUID names no search).
async fn stored(state: &AppState, id: &str) -> Result<DesignRecord, AppError> {
    let not_found = || AppError::NotFound(format!("design search {id}"));
    let id = Uuid::parse_str(id).map_err(|_| not_found())?;
    state.store.get_design(id).await?.ok_or_else(not_found)
}

/// A design search: its status, the best candidate so far (its values, per-case metrics, which
/// constraints bind, and its scenario, ready to submit as a job), and the history of its
/// evaluations with their jobs.
#[utoipa::path(get, path = "/v1/designs/{id}", operation_id = "get_design", params(("id" = Uuid, Path, description = "Design search id")),
    responses((status = 200, body = DesignView), (status = 404, description = "No such design search")), tag = "designs")]
pub async fn get(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<DesignView>, AppError> {
    let d = stored(&state, &id).await?;
    Ok(Json(designs::view(&state, d).await?))
}

/// The search in Rerun: the objective of each evaluation and the best so far, the violation, and
/// each parameter against the evaluations, on one `evaluation` timeline, with a summary of the
/// best candidate. Made from the search as it stands (a running one's evaluations so far).
#[utoipa::path(get, path = "/v1/designs/{id}/recording.rrd", operation_id = "get_design_recording", params(("id" = Uuid, Path, description = "Design search id")),
    responses((status = 200, description = "The .rrd file", content_type = "application/octet-stream"),
              (status = 404, description = "No such design search")), tag = "designs")]
pub async fn recording(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let d = stored(&state, &id).await?;
    let view = designs::view(&state, d).await?;
    let id = view.id;
    let tmp = state
        .config
        .data_dir
        .join(format!("design-{id}.{}.rrd.tmp", Uuid::new_v4()));
    let bytes =
        tokio::task::spawn_blocking(move || crate::viz::render_design_recording(&view, &tmp))
            .await
            .map_err(|e| AppError::Internal(format!("recording of design search {id}: {e}")))?
            .map_err(|e| AppError::Internal(format!("recording of design search {id}: {e}")))?;
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"design-{id}.rrd\""),
            ),
        ],
        bytes,
    )
        .into_response())
}

/// Cancel a running search (the jobs of its pending candidates too), or with `?purge=true`
/// remove an ended one with its jobs, traces and recordings.
#[utoipa::path(delete, path = "/v1/designs/{id}", operation_id = "remove_design", params(("id" = Uuid, Path, description = "Design search id"), DeleteQuery),
    responses((status = 200, body = DesignView, description = "Cancelled (the view after), or purged (the view before)"),
              (status = 400, description = "`purge` is not `true` or `false`"),
              (status = 404, description = "No such design search"),
              (status = 409, description = "Already ended (cancel); not ended, or a job of it still running (purge)")), tag = "designs")]
pub async fn remove(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<DeleteQuery>,
) -> Result<Json<DesignView>, AppError> {
    let purge = purge_asked(q.purge.as_deref())?;
    let d = stored(&state, &id).await?;
    if purge {
        let did = d.id;
        let view = designs::view(&state, d).await?;
        let Some(jobs) = state.store.remove_design(did).await? else {
            return Err(AppError::Conflict(format!(
                "design search {did} has not ended, or a job of it is still running; cancel it \
                 (DELETE /v1/designs/{did}) or wait, then purge it (DELETE /v1/designs/{did}?purge=true)"
            )));
        };
        crate::retention::remove_recordings(&state, &jobs).await;
        return Ok(Json(view));
    }
    if !state
        .store
        .end_design(
            d.id,
            SearchStatus::Cancelled,
            Some("cancelled by a user"),
            now_ms(),
        )
        .await?
    {
        return Err(AppError::Conflict(format!(
            "design search {id} has already ended ({}): nothing to cancel; purge it with \
             DELETE /v1/designs/{id}?purge=true",
            d.status.as_str(),
            id = d.id
        )));
    }
    // No generation is added to an ended search, so the jobs to stop are among those stored now.
    let d = stored(&state, &id).await?;
    let ids: Vec<Uuid> = d.runs.iter().filter_map(|r| r.job_id).collect();
    for job in state.store.get_jobs(&ids).await? {
        if !job.status.is_final() {
            stop(&state, job.id).await?;
        }
    }
    Ok(Json(designs::view(&state, d).await?))
}
