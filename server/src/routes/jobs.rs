//! `/v1/jobs`: submit, inspect, list, cancel, and fetch traces.

use super::{ApiQuery, Submission, query_value};
use crate::error::AppError;
use crate::live::{LiveMsg, StopReason};
use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{JobRecord, JobStatus, ListFilter, NewJob, SearchKind};
use crate::trace;
use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use seasim_api::parse_scenario;
pub use seasim_api::{CancelAnswer, JobAccepted, JobLinks, JobPage, JobView};
use serde::Deserialize;
use utoipa::IntoParams;
use uuid::Uuid;

/// The view of a stored job, with live progress when it runs (from this process's hub, or from
/// the running attempt's last heartbeat when it runs in another process).
pub fn view(state: &AppState, r: JobRecord) -> JobView {
    // An ended job's progress is where its run stopped (stored with its end): 1 for one that
    // succeeded, the fraction reached for one that diverged or was cancelled, 0 for one cancelled
    // while queued.
    let progress = if r.status == JobStatus::Succeeded {
        1.0
    } else if r.status.is_final() {
        r.progress
    } else {
        state
            .hub
            .get(r.id)
            .map_or(r.progress, |l| l.fraction().max(r.progress))
    };
    let wall_s = match (r.started_ms, r.finished_ms) {
        (Some(a), Some(b)) => Some((b - a) as f64 / 1000.0),
        _ => None,
    };
    let result = r.run_result();
    JobView {
        id: r.id,
        name: r.name,
        status: r.status,
        progress,
        created_ms: r.created_ms,
        started_ms: r.started_ms,
        finished_ms: r.finished_ms,
        wall_s,
        attempts: r.attempts,
        worker: r.worker,
        sweep_id: r.sweep_id,
        result,
        error: r.error,
        links: JobLinks::new(r.id),
    }
}

/// Parse and validate a scenario body into a job row.
pub fn new_job(state: &AppState, text: &str, sweep_id: Option<Uuid>) -> Result<NewJob, AppError> {
    let spec = parse_scenario(text).map_err(AppError::Malformed)?;
    spec.compile_with(&state.limits, &state.memo)
        .map_err(AppError::Invalid)?;
    Ok(NewJob {
        id: Uuid::new_v4(),
        name: spec.name.clone(),
        scenario: serde_json::to_string(&spec).map_err(|e| AppError::Internal(e.to_string()))?,
        sweep_id,
        created_ms: now_ms(),
        limits: state.limits,
    })
}

/// The stored job `id`, or 404.
async fn stored_job(state: &AppState, id: Uuid) -> Result<JobRecord, AppError> {
    state
        .store
        .get_job(id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("job {id}")))
}

fn parse_id(id: &str) -> Result<Uuid, AppError> {
    Uuid::parse_str(id).map_err(|_| AppError::NotFound(format!("job {id}")))
}

/// Submit a scenario.
#[utoipa::path(post, path = "/v1/jobs", operation_id = "submit_job", request_body = seasim_api::ScenarioSpec,
    responses(
        (status = 202, description = "Accepted and queued", body = JobAccepted),
        (status = 400, description = "Malformed JSON, unknown field or wrong type"),
        (status = 413, description = "Body too large"),
        (status = 415, description = "The body is not declared application/json"),
        (status = 422, description = "A field cannot be run (range, stability bound, limits)"),
        (status = 429, description = "Queue full or `--submit-rate` reached; see Retry-After"),
        (status = 503, description = "The server is shutting down"),
    ), tag = "jobs")]
pub async fn submit(
    State(state): State<AppState>,
    Submission(text): Submission,
) -> Result<Response, AppError> {
    let job = {
        let st = state.clone();
        super::off_runtime(&state, move || new_job(&st, &text, None)).await??
    };
    let jobs = std::slice::from_ref(&job);
    super::enqueue(&state, jobs, state.store.insert_jobs(jobs)).await?;
    let links = JobLinks::new(job.id);
    let location = links.self_.clone();
    Ok(super::accepted(
        JobAccepted {
            id: job.id,
            status: JobStatus::Queued,
            links,
        },
        &location,
    ))
}

/// One job: status, progress, timing and, when done, its result.
#[utoipa::path(get, path = "/v1/jobs/{id}", operation_id = "get_job", params(("id" = Uuid, Path, description = "Job id")),
    responses((status = 200, body = JobView), (status = 404, description = "No such job")), tag = "jobs")]
pub async fn get(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<JobView>, AppError> {
    let id = parse_id(&id)?;
    let rec = stored_job(&state, id).await?;
    Ok(Json(view(&state, rec)))
}

/// Listing parameters.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Only jobs with this status.
    #[param(value_type = Option<JobStatus>)]
    pub status: Option<String>,
    /// Page size.
    #[param(value_type = Option<i64>, minimum = 1, maximum = 1000, default = 50)]
    pub limit: Option<String>,
    /// Jobs to skip.
    #[param(value_type = Option<i64>, minimum = 0, default = 0)]
    pub offset: Option<String>,
}

/// Jobs, newest first.
#[utoipa::path(get, path = "/v1/jobs", operation_id = "list_jobs", params(ListQuery), responses((status = 200, body = JobPage),
    (status = 400, description = "A bad `status`, `limit` or `offset`, named")), tag = "jobs")]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> Result<Json<JobPage>, AppError> {
    let status = q
        .status
        .as_deref()
        .map(|s| {
            JobStatus::parse(s).ok_or_else(|| AppError::BadQuery {
                field: "status".into(),
                reason: format!(
                    "unknown status `{s}`; one of queued, running, succeeded, diverged, failed, cancelled"
                ),
            })
        })
        .transpose()?;
    let limit = query_value::<i64>("limit", q.limit.as_deref())?.unwrap_or(50);
    if !(1..=1000).contains(&limit) {
        return Err(AppError::BadQuery {
            field: "limit".into(),
            reason: format!("must be between 1 and 1000, got {limit}"),
        });
    }
    let offset = query_value::<i64>("offset", q.offset.as_deref())?.unwrap_or(0);
    if offset < 0 {
        return Err(AppError::BadQuery {
            field: "offset".into(),
            reason: format!("must be >= 0, got {offset}"),
        });
    }
    let (rows, total) = state
        .store
        .list_jobs(&ListFilter {
            status,
            limit,
            offset,
        })
        .await?;
    let n = rows.len() as i64;
    Ok(Json(JobPage {
        jobs: rows.into_iter().map(|r| view(&state, r)).collect(),
        total,
        next_offset: (offset + n < total).then_some(offset + n),
    }))
}

/// `DELETE` parameters.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct DeleteQuery {
    /// `true`: remove an ended job's data now (result, trace, attempts, recording) instead of
    /// cancelling it.
    #[param(value_type = Option<bool>)]
    pub purge: Option<String>,
}

/// Whether a `DELETE` asks for `purge=true`.
pub fn purge_asked(purge: Option<&str>) -> Result<bool, AppError> {
    Ok(query_value::<bool>("purge", purge)?.unwrap_or(false))
}

/// Cancel a job, or with `?purge=true` remove an ended job's data.
#[utoipa::path(delete, path = "/v1/jobs/{id}", operation_id = "cancel_job", params(("id" = Uuid, Path, description = "Job id"), DeleteQuery),
    responses((status = 200, body = CancelAnswer, description = "Cancelled while queued, or purged"),
              (status = 202, body = CancelAnswer, description = "Running; stopping"),
              (status = 400, description = "`purge` is not `true` or `false`"),
              (status = 404, description = "No such job"),
              (status = 409, description = "Already ended (cancel); not ended, or part of a sweep or a margin search (purge)")), tag = "jobs")]
pub async fn cancel(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<DeleteQuery>,
) -> Result<Response, AppError> {
    let id = parse_id(&id)?;
    let purge = purge_asked(q.purge.as_deref())?;
    let rec = stored_job(&state, id).await?;
    if purge {
        return purge_job(&state, &rec).await;
    }
    if rec.status.is_final() {
        return Err(AppError::Conflict(format!(
            "job {id} has already ended ({}): nothing to cancel; its result is at GET /v1/jobs/{id}",
            rec.status.as_str()
        )));
    }
    match stop(&state, id).await? {
        Stopped::Cancelled => Ok((
            StatusCode::OK,
            Json(CancelAnswer {
                id,
                status: "cancelled".into(),
            }),
        )
            .into_response()),
        Stopped::Cancelling => Ok((
            StatusCode::ACCEPTED,
            Json(CancelAnswer {
                id,
                status: "cancelling".into(),
            }),
        )
            .into_response()),
        Stopped::Ended => Err(AppError::Conflict(format!(
            "job {id} has already ended: nothing to cancel; its result is at GET /v1/jobs/{id}"
        ))),
    }
}

/// What [`stop`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// The job was queued and is now cancelled.
    Cancelled,
    /// It runs; its attempt has been asked to stop.
    Cancelling,
    /// It had already ended.
    Ended,
}

/// Cancel job `id` if it is queued, or ask its attempt to stop if it runs.
pub async fn stop(state: &AppState, id: Uuid) -> Result<Stopped, AppError> {
    if state.store.cancel_queued(id, now_ms()).await? {
        state.queue.release(1);
        let live = state.hub.open(id);
        live.finish(LiveMsg::Final {
            status: JobStatus::Cancelled,
            result: None,
            error: None,
        });
        state.hub.close(id);
        return Ok(Stopped::Cancelled);
    }
    // Not queued any more: it is running (or just ended). The request reaches the attempt through
    // the store (its heartbeat reads it, whichever process runs it), and at once if it runs here.
    let running = state.store.request_cancel(id).await?;
    let here = state.hub.get(id).filter(|l| l.is_local());
    if let Some(live) = &here {
        live.request_stop(StopReason::Cancelled);
    }
    Ok(if running || here.is_some() {
        Stopped::Cancelling
    } else {
        Stopped::Ended
    })
}

/// Remove an ended job that belongs to no sweep and no margin search, with its trace, attempts and recording.
async fn purge_job(state: &AppState, rec: &JobRecord) -> Result<Response, AppError> {
    let id = rec.id;
    if !rec.status.is_final() {
        return Err(AppError::Conflict(format!(
            "job {id} is {}; cancel it (DELETE /v1/jobs/{id}), then purge it once it has ended \
             (DELETE /v1/jobs/{id}?purge=true)",
            rec.status.as_str()
        )));
    }
    if let Some(sweep) = rec.sweep_id {
        return Err(AppError::Conflict(format!(
            "job {id} belongs to sweep {sweep} and goes with it: DELETE /v1/sweeps/{sweep}?purge=true"
        )));
    }
    if state.store.remove_jobs(&[id]).await?.is_empty() {
        // Ended, of no sweep, and still there: it is a run of a margin search.
        if let Some(margin) = state.store.search_of_job(SearchKind::Margin, id).await? {
            return Err(AppError::Conflict(format!(
                "job {id} is a run of margin search {margin} and goes with it: \
                 DELETE /v1/margins/{margin}?purge=true"
            )));
        }
        if let Some(design) = state.store.search_of_job(SearchKind::Design, id).await? {
            return Err(AppError::Conflict(format!(
                "job {id} runs a case of design search {design} and goes with it: \
                 DELETE /v1/designs/{design}?purge=true"
            )));
        }
        return Err(AppError::NotFound(format!("job {id}")));
    }
    crate::retention::remove_recordings(state, &[id]).await;
    Ok(Json(CancelAnswer {
        id,
        status: "purged".into(),
    })
    .into_response())
}

/// Trace format and the samples to serve.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TraceQuery {
    /// `json` (columns) or `csv`; default from `Accept`, else JSON.
    #[param(schema_with = super::format_param)]
    pub format: Option<String>,
    /// Only samples at or after this time (s).
    #[param(value_type = Option<f64>)]
    pub from_s: Option<String>,
    /// Only samples at or before this time (s).
    #[param(value_type = Option<f64>)]
    pub to_s: Option<String>,
    /// Keep the first sample in range and every `every`-th after it (default 1: all).
    #[param(value_type = Option<u64>, minimum = 1)]
    pub every: Option<String>,
}

/// A job's telemetry, as columnar JSON or CSV, streamed (chunked) in bounded memory.
#[utoipa::path(get, path = "/v1/jobs/{id}/trace", operation_id = "get_trace", params(("id" = Uuid, Path, description = "Job id"), TraceQuery),
    responses((status = 200, description = "JSON `{t: [...], phi_d: [...], ...}` or CSV"),
              (status = 400, description = "A bad query parameter, named"),
              (status = 404, description = "No such job or no trace"), (status = 409, description = "Not finished yet")), tag = "jobs")]
pub async fn trace(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<TraceQuery>,
    headers: HeaderMap,
) -> Result<Response, AppError> {
    let id = parse_id(&id)?;
    let format = match q.format.as_deref() {
        Some("csv") => super::trace::Format::Csv,
        Some("json") => super::trace::Format::Json,
        Some(other) => {
            return Err(AppError::BadQuery {
                field: "format".into(),
                reason: format!("unknown format `{other}`; `json` or `csv`"),
            });
        }
        None => {
            if headers
                .get(header::ACCEPT)
                .and_then(|v| v.to_str().ok())
                .is_some_and(|a| a.contains("text/csv"))
            {
                super::trace::Format::Csv
            } else {
                super::trace::Format::Json
            }
        }
    };
    let sel = super::trace::Selection::new(
        query_value("from_s", q.from_s.as_deref())?,
        query_value("to_s", q.to_s.as_deref())?,
        query_value("every", q.every.as_deref())?,
    )
    .map_err(|(field, reason)| AppError::BadQuery {
        field: field.into(),
        reason,
    })?;
    let rec = stored_job(&state, id).await?;
    // Only an ended job's trace is served: a job run again after a restart may still hold the
    // trace of its interrupted attempt until its new end replaces it.
    if !rec.status.is_final() {
        return Err(AppError::Conflict(format!(
            "job {id} is {}; its trace is stored when it ends: wait for it (GET /v1/jobs/{id}) \
             or cancel it (DELETE /v1/jobs/{id})",
            rec.status.as_str()
        )));
    }
    let Some(shape) = state.store.trace_shape(id).await? else {
        return Err(AppError::NotFound(format!(
            "trace of job {id} (it ended {} without one)",
            rec.status.as_str()
        )));
    };
    Ok((
        [(header::CONTENT_TYPE, format.content_type())],
        super::trace::body(state.store.clone(), id, shape, sel, format),
    )
        .into_response())
}

/// A job's Rerun recording (`rerun FILE.rrd` opens it).
#[utoipa::path(get, path = "/v1/jobs/{id}/recording.rrd", operation_id = "get_recording", params(("id" = Uuid, Path, description = "Job id")),
    responses((status = 200, description = "The .rrd file", content_type = "application/octet-stream"),
              (status = 404, description = "No such job or no recording"), (status = 409, description = "Not finished yet")), tag = "jobs")]
pub async fn recording(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    let id = parse_id(&id)?;
    let rec = stored_job(&state, id).await?;
    if !rec.status.is_final() {
        return Err(AppError::Conflict(format!(
            "job {id} is {}; its recording is written when it ends: wait for it \
             (GET /v1/jobs/{id}) or cancel it (DELETE /v1/jobs/{id})",
            rec.status.as_str()
        )));
    }
    let path = state.config.recording_path(id);
    let file = match tokio::fs::File::open(&path).await {
        Ok(file) => file,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            render_recording(&state, &rec, &path).await?;
            tokio::fs::File::open(&path)
                .await
                .map_err(|e| AppError::Internal(format!("opening {}: {e}", path.display())))?
        }
        Err(e) => {
            return Err(AppError::Internal(format!(
                "opening {}: {e}",
                path.display()
            )));
        }
    };
    let len = file
        .metadata()
        .await
        .map_err(|e| AppError::Internal(format!("reading {}: {e}", path.display())))?
        .len();
    // Streamed from the file, with its length.
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::CONTENT_LENGTH, len.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{id}.rrd\""),
            ),
        ],
        axum::body::Body::from_stream(tokio_util::io::ReaderStream::new(file)),
    )
        .into_response())
}

/// Render a finished job's recording from its stored trace into `path` (the first request for it
/// does this; later ones read the file).
async fn render_recording(
    state: &AppState,
    rec: &JobRecord,
    path: &std::path::Path,
) -> Result<(), AppError> {
    let id = rec.id;
    let (shape, buf) =
        state.store.get_trace(id).await?.ok_or_else(|| {
            AppError::NotFound(format!("recording of job {id}: it has no telemetry"))
        })?;
    let compiled = rec
        .compiled_scenario(&state.limits, &state.memo)
        .map_err(|e| AppError::Internal(format!("stored scenario of job {id}: {e}")))?;
    let name = rec.name.clone();
    let scenario_json = rec.scenario.clone();
    let result = rec.run_result();
    let path = path.to_path_buf();
    super::render_recording(format!("recording of job {id}"), move || {
        crate::viz::render_recording(
            &id.to_string(),
            name.as_deref(),
            &scenario_json,
            &compiled.scenario,
            trace::samples(&buf, shape.layout),
            result,
            &path,
        )
    })
    .await
}
