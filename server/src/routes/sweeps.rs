//! `/v1/sweeps`: many points of one base scenario, run as jobs, read back as one table.

use super::{ApiQuery, Submission, enqueue};
use crate::error::AppError;
use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{NewJob, NewSweep, SweepPointRecord};
use axum::Json;
use axum::extract::{Path, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use seasim_api::SweepSpec;
pub use seasim_api::{METRIC_KEYS, SweepAccepted, SweepLinks, SweepPurged, SweepRow, SweepView};
use serde::Deserialize;
use std::collections::HashMap;
use utoipa::IntoParams;
use uuid::Uuid;

/// Submit a sweep.
#[utoipa::path(post, path = "/v1/sweeps", operation_id = "submit_sweep", request_body = SweepSpec,
    responses((status = 202, body = SweepAccepted), (status = 400, description = "Malformed"),
              (status = 413, description = "Body too large"), (status = 415, description = "The body is not declared application/json"),
              (status = 422, description = "An axis or a point is invalid"), (status = 429, description = "Queue full or `--submit-rate` reached; see Retry-After"),
              (status = 503, description = "The server is shutting down")), tag = "sweeps")]
pub async fn submit(
    State(state): State<AppState>,
    Submission(text): Submission,
) -> Result<Response, AppError> {
    let spec: SweepSpec = seasim_api::parse_sweep(&text).map_err(AppError::Malformed)?;
    // The size first, from the axes alone: an oversized request is refused before anything is
    // expanded. Expanding and validating every point is then done off the runtime's threads.
    spec.check_size().map_err(AppError::Invalid)?;
    let points = {
        let (spec, limits) = (spec.clone(), state.limits);
        super::off_runtime(&state, move || spec.expand(&limits))
            .await?
            .map_err(AppError::Invalid)?
    };
    let sweep_id = Uuid::new_v4();
    let created_ms = now_ms();
    let mut by_key: HashMap<&str, Uuid> = HashMap::new();
    let mut jobs: Vec<NewJob> = Vec::new();
    let mut rows = Vec::with_capacity(points.len());
    for p in &points {
        let job_id = *by_key.entry(p.key.as_str()).or_insert_with(|| {
            let id = Uuid::new_v4();
            jobs.push(NewJob {
                id,
                name: Some(spec.name.as_deref().map_or_else(
                    || format!("sweep {sweep_id} point {}", p.index),
                    |n| format!("{n} #{}", p.index),
                )),
                scenario: p.key.clone(),
                sweep_id: Some(sweep_id),
                created_ms,
                limits: state.limits,
            });
            id
        });
        rows.push(SweepPointRecord {
            index: p.index as i64,
            values: p.values.clone(),
            job_id,
        });
    }
    let sweep = NewSweep {
        id: sweep_id,
        name: spec.name.clone(),
        spec: text.clone(),
        axes: spec.axes.iter().map(|a| a.path.clone()).collect(),
        created_ms,
    };
    enqueue(
        &state,
        &jobs,
        state.store.insert_sweep(&sweep, &rows, &jobs),
    )
    .await?;
    Ok((
        StatusCode::ACCEPTED,
        Json(SweepAccepted {
            id: sweep_id,
            points: points.len(),
            unique_points: jobs.len(),
            links: SweepLinks {
                self_: format!("/v1/sweeps/{sweep_id}"),
                results_csv: format!("/v1/sweeps/{sweep_id}/results.csv"),
                recording: format!("/v1/sweeps/{sweep_id}/recording.rrd"),
            },
        }),
    )
        .into_response())
}

/// Table options.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TableQuery {
    /// Sort rows by this metric (any key of the metrics object); default by point index.
    #[param(schema_with = super::metric_param)]
    pub sort: Option<String>,
    /// `asc` (default) or `desc`.
    #[param(schema_with = super::order_param)]
    pub order: Option<String>,
}

/// The `GET /v1/sweeps/{id}` parameter besides the table's ([`TableQuery`], read from the same
/// query): whether to send the table at all.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ViewQuery {
    /// `false`: the counts only, with `rows` empty: what a poll of a sweep's progress needs,
    /// answered without reading any point's job (default `true`).
    #[param(value_type = Option<bool>)]
    pub rows: Option<String>,
}

/// `DELETE /v1/sweeps/{id}` parameters: `purge`, which must be `true`. Kept as text so that a
/// missing or wrong value is a 400 naming it.
#[derive(Debug, Deserialize)]
pub struct PurgeQuery {
    /// The flag as given.
    pub purge: Option<String>,
}

/// Written by hand: the derive drops `required` and the description of a parameter whose schema
/// comes from a function.
impl IntoParams for PurgeQuery {
    fn into_params(
        _: impl Fn() -> Option<utoipa::openapi::path::ParameterIn>,
    ) -> Vec<utoipa::openapi::path::Parameter> {
        use utoipa::openapi::path::{ParameterBuilder, ParameterIn};
        vec![
            ParameterBuilder::new()
                .name("purge")
                .parameter_in(ParameterIn::Query)
                .required(utoipa::openapi::Required::True)
                .description(Some(
                    "Must be `true`: deleting a sweep removes its points, jobs, traces and recordings.",
                ))
                .schema(Some(super::true_param()))
                .build(),
        ]
    }
}

/// A sweep id from a path (an id that is not a UUID names no sweep).
fn parse_sweep_id(id: &str) -> Result<Uuid, AppError> {
    Uuid::parse_str(id).map_err(|_| AppError::NotFound(format!("sweep {id}")))
}

/// The metric `q` sorts by and whether descending; `None` for index order.
fn ordering(q: &TableQuery) -> Result<Option<(&str, bool)>, AppError> {
    let Some(key) = q.sort.as_deref() else {
        return Ok(None);
    };
    if !METRIC_KEYS.contains(&key) {
        return Err(AppError::BadQuery {
            field: "sort".into(),
            reason: format!("unknown metric `{key}`; one of {}", METRIC_KEYS.join(", ")),
        });
    }
    let desc = match q.order.as_deref() {
        None | Some("asc") => false,
        Some("desc") => true,
        Some(o) => {
            return Err(AppError::BadQuery {
                field: "order".into(),
                reason: format!("`{o}` is neither `asc` nor `desc`"),
            });
        }
    };
    Ok(Some((key, desc)))
}

/// A sweep's view with its rows sorted as `q` asks.
pub async fn build(state: &AppState, id: &str, q: &TableQuery) -> Result<SweepView, AppError> {
    let id = parse_sweep_id(id)?;
    let sweep = state
        .store
        .get_sweep(id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("sweep {id}")))?;
    let mut ids: Vec<Uuid> = sweep.points.iter().map(|p| p.job_id).collect();
    ids.sort();
    ids.dedup();
    let jobs = state.store.jobs_by_id(&ids).await?;
    let mut by_status: HashMap<String, usize> = HashMap::new();
    let mut done = 0;
    let mut rows = Vec::with_capacity(sweep.points.len());
    for p in &sweep.points {
        let job = jobs
            .get(&p.job_id)
            .ok_or_else(|| AppError::Internal(format!("sweep {id} lost job {}", p.job_id)))?;
        let result = job.run_result();
        *by_status
            .entry(job.status.as_str().to_string())
            .or_default() += 1;
        if job.status.is_final() {
            done += 1;
        }
        rows.push(SweepRow {
            index: p.index,
            values: sweep
                .axes
                .iter()
                .zip(&p.values)
                .map(|(a, v)| (a.clone(), serde_json::Value::from(*v)))
                .collect(),
            job_id: p.job_id,
            status: job.status,
            metrics: result.as_ref().map(|r| r.metrics),
            message: result.and_then(|r| r.message).or_else(|| job.error.clone()),
        });
    }
    if let Some((key, desc)) = ordering(q)? {
        // Only a succeeded run's figure ranks it: rows that did not succeed (diverged, failed,
        // cancelled: their metrics are partial) or have no figure (not run yet, null) go last
        // either way, in index order. Each row's value is read once, not at every comparison.
        let mut keyed: Vec<(Option<f64>, SweepRow)> = rows
            .into_iter()
            .map(|r| {
                let ranked = r.status == seasim_api::JobStatus::Succeeded;
                let v = r.metrics.as_ref().and_then(|m| m.get(key));
                (v.filter(|_| ranked), r)
            })
            .collect();
        keyed.sort_by(|(va, a), (vb, b)| match (va, vb) {
            (Some(x), Some(y)) => {
                let o = x.total_cmp(y);
                if desc { o.reverse() } else { o }
            }
            (Some(_), None) => std::cmp::Ordering::Less,
            (None, Some(_)) => std::cmp::Ordering::Greater,
            (None, None) => a.index.cmp(&b.index),
        });
        rows = keyed.into_iter().map(|(_, r)| r).collect();
    }
    let points = sweep.points.len();
    Ok(SweepView {
        id,
        name: sweep.name,
        axes: sweep.axes,
        points,
        unique_points: ids.len(),
        done,
        progress: progress(done, points),
        by_status,
        rows,
    })
}

/// A sweep's progress and results table (with `?rows=false`, its progress only).
#[utoipa::path(get, path = "/v1/sweeps/{id}", operation_id = "get_sweep", params(("id" = Uuid, Path, description = "Sweep id"), TableQuery, ViewQuery),
    responses((status = 200, body = SweepView), (status = 400, description = "A bad `sort`, `order` or `rows`, named"),
              (status = 404, description = "No such sweep")), tag = "sweeps")]
pub async fn get(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(table): ApiQuery<TableQuery>,
    ApiQuery(q): ApiQuery<ViewQuery>,
) -> Result<Json<SweepView>, AppError> {
    let rows = super::query_value::<bool>("rows", q.rows.as_deref())?.unwrap_or(true);
    if rows {
        return Ok(Json(build(&state, &id, &table).await?));
    }
    // Checked although there are no rows to sort: a bad parameter is named either way.
    ordering(&table)?;
    let id = parse_sweep_id(&id)?;
    let c = state
        .store
        .sweep_counts(id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("sweep {id}")))?;
    let points: usize = c.by_status.iter().map(|(_, n)| n).sum();
    let done: usize = c
        .by_status
        .iter()
        .filter(|(s, _)| s.is_final())
        .map(|(_, n)| n)
        .sum();
    Ok(Json(SweepView {
        id,
        name: c.name,
        axes: c.axes,
        points,
        unique_points: c.unique_points,
        done,
        progress: progress(done, points),
        by_status: c
            .by_status
            .iter()
            .map(|(s, n)| (s.as_str().to_string(), *n))
            .collect(),
        rows: Vec::new(),
    }))
}

/// The fraction of `points` that have ended (1 for a sweep of none).
fn progress(done: usize, points: usize) -> f64 {
    if points > 0 {
        done as f64 / points as f64
    } else {
        1.0
    }
}

/// A CSV writer's error, which writing to memory does not give.
fn csv_error(e: impl std::fmt::Display) -> AppError {
    AppError::Internal(format!("the sweep's CSV: {e}"))
}

/// The results table as CSV (quoted where a field needs it): index, one column per axis, job,
/// status, then every metric.
#[utoipa::path(get, path = "/v1/sweeps/{id}/results.csv", operation_id = "get_sweep_csv", params(("id" = Uuid, Path, description = "Sweep id"), TableQuery),
    responses((status = 200, description = "CSV table", content_type = "text/csv"),
              (status = 400, description = "A bad `sort` or `order`, named"), (status = 404, description = "No such sweep")), tag = "sweeps")]
pub async fn results_csv(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<TableQuery>,
) -> Result<Response, AppError> {
    let v = build(&state, &id, &q).await?;
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let head = ["index"]
        .into_iter()
        .chain(v.axes.iter().map(String::as_str))
        .chain(["job_id", "status"])
        .chain(METRIC_KEYS);
    w.write_record(head).map_err(csv_error)?;
    for r in &v.rows {
        let axes = v.axes.iter().map(|a| {
            r.values
                .get(a)
                .and_then(serde_json::Value::as_f64)
                .map_or(String::new(), |x| x.to_string())
        });
        let metrics = METRIC_KEYS.iter().map(|k| {
            r.metrics
                .as_ref()
                .and_then(|m| m.get(k))
                .map_or(String::new(), |x| x.to_string())
        });
        let record = [r.index.to_string()]
            .into_iter()
            .chain(axes)
            .chain([r.job_id.to_string(), r.status.as_str().to_string()])
            .chain(metrics);
        w.write_record(record).map_err(csv_error)?;
    }
    let out = w.into_inner().map_err(csv_error)?;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], out).into_response())
}

/// Remove an ended sweep now (`?purge=true`, required): its points, jobs, traces and recordings.
#[utoipa::path(delete, path = "/v1/sweeps/{id}", operation_id = "remove_sweep", params(("id" = Uuid, Path, description = "Sweep id"), PurgeQuery),
    responses((status = 200, body = SweepPurged), (status = 400, description = "`purge=true` missing"),
              (status = 404, description = "No such sweep"), (status = 409, description = "A job of it has not ended")), tag = "sweeps")]
pub async fn remove(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<PurgeQuery>,
) -> Result<Json<SweepPurged>, AppError> {
    let id = parse_sweep_id(&id)?;
    if !crate::routes::jobs::purge_asked(q.purge.as_deref())? {
        return Err(AppError::BadQuery {
            field: "purge".into(),
            reason: "deleting a sweep removes its data: ask for it with ?purge=true".into(),
        });
    }
    let Some(sweep) = state.store.get_sweep(id).await? else {
        return Err(AppError::NotFound(format!("sweep {id}")));
    };
    let Some(jobs) = state.store.remove_sweep(id).await? else {
        let ids: Vec<Uuid> = sweep.points.iter().map(|p| p.job_id).collect();
        let open = state
            .store
            .get_jobs(&ids)
            .await?
            .iter()
            .filter(|j| !j.status.is_final())
            .count();
        return Err(AppError::Conflict(format!(
            "sweep {id} has {open} jobs not ended; cancel them (DELETE /v1/jobs/<job id>, the \
             ids are in GET /v1/sweeps/{id}) or wait, then purge it (DELETE /v1/sweeps/{id}?purge=true)"
        )));
    };
    crate::retention::remove_recordings(&state, &jobs).await;
    Ok(Json(SweepPurged {
        id,
        jobs: jobs.len(),
    }))
}

/// Most single-point recordings one sweep recording holds.
pub const MAX_RECORDED_POINTS: usize = 100;

/// Most telemetry samples the single-point recordings of one sweep recording hold together (the
/// file is made in memory: about 200 MB of samples at this bound).
pub const MAX_RECORDED_SAMPLES: u64 = 2_000_000;

/// `GET /v1/sweeps/{id}/recording.rrd` parameters.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct RecordingQuery {
    /// The points to include a recording of, as comma-separated indices (at most 100, holding at
    /// most 2 000 000 samples together). Default: every point of a sweep of at most 100 points,
    /// none of a larger one (the `sweep` recording always covers every point).
    pub points: Option<String>,
}

/// The indices `q` names, checked against a sweep of `n` points.
fn chosen_points(q: &RecordingQuery, n: usize) -> Result<Vec<usize>, AppError> {
    let bad = |reason: String| AppError::BadQuery {
        field: "points".into(),
        reason,
    };
    let Some(list) = q.points.as_deref() else {
        return Ok(if n <= MAX_RECORDED_POINTS {
            (0..n).collect()
        } else {
            Vec::new()
        });
    };
    let mut out = Vec::new();
    for part in list.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let i: usize = part
            .parse()
            .map_err(|_| bad(format!("`{part}` is not a point index")))?;
        if i >= n {
            return Err(bad(format!(
                "point {i} does not exist: the sweep has {n} points (0 to {})",
                n.saturating_sub(1)
            )));
        }
        if !out.contains(&i) {
            out.push(i);
        }
    }
    if out.len() > MAX_RECORDED_POINTS {
        return Err(bad(format!(
            "{} points named; a recording holds at most {MAX_RECORDED_POINTS}",
            out.len()
        )));
    }
    Ok(out)
}

/// The sweep in Rerun: a `sweep` recording plotting every metric against each axis (and, for a
/// full grid of two axes, heat maps), and one recording per chosen point, all under the sweep's
/// application id with the point's axis values as its name and properties.
#[utoipa::path(get, path = "/v1/sweeps/{id}/recording.rrd", operation_id = "get_sweep_recording", params(("id" = Uuid, Path, description = "Sweep id"), RecordingQuery),
    responses((status = 200, description = "The .rrd file", content_type = "application/octet-stream"),
              (status = 400, description = "A bad `points`, named, or too many samples chosen"), (status = 404, description = "No such sweep")), tag = "sweeps")]
pub async fn recording(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<RecordingQuery>,
) -> Result<Response, AppError> {
    let view = build(
        &state,
        &id,
        &TableQuery {
            sort: None,
            order: None,
        },
    )
    .await?;
    let chosen = chosen_points(&q, view.rows.len())?;
    let mut points = Vec::with_capacity(chosen.len());
    let jobs = state
        .store
        .jobs_by_id(
            &chosen
                .iter()
                .map(|&i| view.rows[i].job_id)
                .collect::<Vec<_>>(),
        )
        .await?;
    let mut samples_total = 0;
    for &i in &chosen {
        if let Some(shape) = state.store.trace_shape(view.rows[i].job_id).await? {
            samples_total += shape.rows;
        }
    }
    if samples_total > MAX_RECORDED_SAMPLES {
        return Err(AppError::BadQuery {
            field: "points".into(),
            reason: format!(
                "the {} points chosen hold {samples_total} samples; a sweep recording holds at \
                 most {MAX_RECORDED_SAMPLES}: choose fewer with ?points=",
                chosen.len()
            ),
        });
    }
    for &i in &chosen {
        let row = &view.rows[i];
        let Some(job) = jobs.get(&row.job_id) else {
            continue;
        };
        let samples = match state.store.get_trace(job.id).await? {
            Some((shape, buf)) => crate::trace::samples(&buf, shape.layout),
            None => Vec::new(),
        };
        let compiled = job
            .compiled_scenario(&state.limits, &state.memo)
            .map_err(|e| AppError::Internal(format!("stored scenario of job {}: {e}", job.id)))?;
        let result = job.run_result();
        points.push(crate::viz::SweepPoint {
            index: row.index,
            job_id: job.id,
            scenario_json: job.scenario.clone(),
            scenario: compiled.scenario,
            samples,
            result,
        });
    }
    let sweep_id = view.id;
    let tmp = state
        .config
        .data_dir
        .join(format!("sweep-{sweep_id}.{}.rrd.tmp", Uuid::new_v4()));
    let bytes = super::render_recording(format!("recording of sweep {sweep_id}"), move || {
        crate::viz::render_sweep_recording(&view, points, &tmp)
    })
    .await?;
    Ok(super::rrd_download(&format!("sweep-{sweep_id}.rrd"), bytes))
}

#[cfg(test)]
mod tests {
    use super::{MAX_RECORDED_POINTS, RecordingQuery, chosen_points};
    use crate::error::AppError;

    fn chosen(points: Option<&str>, n: usize) -> Result<Vec<usize>, String> {
        chosen_points(
            &RecordingQuery {
                points: points.map(str::to_string),
            },
            n,
        )
        .map_err(|e| match e {
            AppError::BadQuery { field, reason } => format!("{field}: {reason}"),
            e => format!("{e:?}"),
        })
    }

    #[test]
    fn a_sweep_recordings_points_are_checked_indices_and_at_most_a_hundred() {
        assert_eq!(chosen(None, 3), Ok(vec![0, 1, 2]));
        assert_eq!(chosen(None, MAX_RECORDED_POINTS), Ok((0..100).collect()));
        assert_eq!(chosen(None, MAX_RECORDED_POINTS + 1), Ok(vec![]));
        assert_eq!(chosen(Some(""), 3), Ok(vec![]));
        assert_eq!(chosen(Some("2, 0,2"), 3), Ok(vec![2, 0]));
        assert_eq!(
            chosen(Some("1,x"), 3),
            Err("points: `x` is not a point index".into())
        );
        assert_eq!(
            chosen(Some("3"), 3),
            Err("points: point 3 does not exist: the sweep has 3 points (0 to 2)".into())
        );
        let many: Vec<String> = (0..=100).map(|i| i.to_string()).collect();
        assert_eq!(
            chosen(Some(&many.join(",")), 500),
            Err("points: 101 points named; a recording holds at most 100".into())
        );
    }
}
