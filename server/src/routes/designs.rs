//! `/v1/designs`: design searches, whose candidates' cases are jobs (see [`crate::designs`]).

use super::{ApiQuery, Submission, enqueue, searches};
use crate::designs;
use crate::error::AppError;
use crate::routes::jobs::{DeleteQuery, purge_asked};
use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{DesignRecord, NewSearch, SearchStatus};
use axum::Json;
use axum::extract::{Path, State};
use axum::response::Response;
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
    Submission(text): Submission,
) -> Result<Response, AppError> {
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
    let new = NewSearch {
        id,
        name: design.name().map(str::to_string),
        spec: stored,
        created_ms: now_ms(),
        limits: *design.limits(),
    };
    enqueue(&state, &jobs, state.store.insert_design(&new, &runs, &jobs)).await?;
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

/// A design search: its status, the best candidate so far (its values, per-case metrics, which
/// constraints bind, and its scenario, ready to submit as a job), and the history of its
/// evaluations with their jobs.
#[utoipa::path(get, path = "/v1/designs/{id}", operation_id = "get_design", params(("id" = Uuid, Path, description = "Design search id")),
    responses((status = 200, body = DesignView), (status = 404, description = "No such design search")), tag = "designs")]
pub async fn get(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<DesignView>, AppError> {
    let d = searches::stored::<DesignRecord>(&state, &id).await?;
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
    let d = searches::stored::<DesignRecord>(&state, &id).await?;
    let view = designs::view(&state, d).await?;
    let id = view.id;
    let tmp = state
        .config
        .data_dir
        .join(format!("design-{id}.{}.rrd.tmp", Uuid::new_v4()));
    let bytes = super::render_recording(format!("recording of design search {id}"), move || {
        crate::viz::render_design_recording(&view, &tmp)
    })
    .await?;
    Ok(super::rrd_download(&format!("design-{id}.rrd"), bytes))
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
    Ok(Json(
        searches::remove::<DesignRecord>(&state, &id, purge).await?,
    ))
}
