//! The web pages: `GET /` (recent jobs, sweeps and searches), `GET /jobs/{id}` (a job's plots,
//! metrics and links), `GET /sweeps/{id}` (its table, sortable by any metric, and its heat map),
//! `GET /designs/{id}` and `GET /margins/{id}` ([`searches`]), and, for a
//! server with a token, `GET`/`POST /login`, which keeps the token in a cookie ([`TOKEN_COOKIE`]:
//! HTTP only, same site) that the server accepts on `GET` requests in place of the bearer header.
//!
//! Server-rendered HTML (askama templates under `server/templates/`, compiled with the server) with
//! plots drawn here as SVG ([`plots`]); no script. A page about work still running refreshes
//! itself every two seconds.

pub mod plots;
pub mod searches;

use crate::error::AppError;
use crate::routes::{ApiQuery, jobs, sweeps};
use crate::state::AppState;
use crate::store::{ListFilter, SearchKind};
use crate::trace::{self, CHUNK_ROWS};
use askama::Template;
use axum::Form;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use plots::Cell;
use seasim_api::{JobStatus, JobView, METRIC_KEYS, MOTOR_METRIC_KEYS, SweepView};
use serde::Deserialize;
use uuid::Uuid;

/// The metrics the list of jobs shows.
const KEY_METRICS: [&str; 3] = [
    "max_abs_error_after_transient_rad",
    "rms_error_rad",
    "peak_abs_u_eq_m_s2",
];

/// Jobs and sweeps on the front page.
const RECENT: i64 = 50;

/// The cookie a signed-in browser sends the token in.
pub const TOKEN_COOKIE: &str = "seasim_token";

/// The token in a request's `Cookie` header, if any.
pub fn cookie_token(headers: &HeaderMap) -> Option<&str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|kv| {
            let (k, v) = kv.trim().split_once('=')?;
            (k == TOKEN_COOKIE).then_some(v)
        })
}

#[derive(Template)]
#[template(path = "login.html")]
struct LoginPage {
    refresh: bool,
    failed: bool,
}

/// `GET /login`: the sign-in form.
pub async fn login_form() -> Result<Response, AppError> {
    page(&LoginPage {
        refresh: false,
        failed: false,
    })
}

/// The sign-in form's fields.
#[derive(Debug, Deserialize)]
pub struct LoginForm {
    /// The token.
    pub token: String,
}

/// `POST /login`: a token the server admits is kept in the cookie and the browser goes to `/`;
/// any other gets the form again (401).
pub async fn login(
    State(state): State<AppState>,
    Form(f): Form<LoginForm>,
) -> Result<Response, AppError> {
    let token = f.token.trim();
    // A cookie value cannot hold every byte a token file can; such a token is refused here.
    let cookie = format!("{TOKEN_COOKIE}={token}; Path=/; HttpOnly; SameSite=Strict");
    let cookie = HeaderValue::from_str(&cookie).ok().filter(|_| {
        token
            .bytes()
            .all(|b| b.is_ascii_graphic() && !matches!(b, b';' | b',' | b'"' | b'\\'))
    });
    match cookie {
        Some(c) if state.tokens.admit(token) => Ok((
            StatusCode::SEE_OTHER,
            [
                (header::LOCATION, HeaderValue::from_static("/")),
                (header::SET_COOKIE, c),
            ],
        )
            .into_response()),
        _ => {
            let mut resp = page(&LoginPage {
                refresh: false,
                failed: true,
            })?;
            *resp.status_mut() = StatusCode::UNAUTHORIZED;
            Ok(resp)
        }
    }
}

/// An error on a page: the same status, code and message as the API's JSON error, as an HTML page
/// for the browser that asked.
#[derive(Debug)]
pub struct PageError(AppError);

impl<E: Into<AppError>> From<E> for PageError {
    fn from(e: E) -> Self {
        Self(e.into())
    }
}

#[derive(Template)]
#[template(path = "error.html")]
struct ErrorPage {
    refresh: bool,
    status: u16,
    reason: &'static str,
    body: seasim_api::ErrorBody,
}

impl IntoResponse for PageError {
    fn into_response(self) -> Response {
        let status = self.0.status();
        let page = ErrorPage {
            refresh: false,
            status: status.as_u16(),
            reason: status.canonical_reason().unwrap_or("error"),
            body: self.0.body(),
        };
        match page.render() {
            Ok(html) => (status, Html(html)).into_response(),
            Err(_) => self.0.into_response(),
        }
    }
}

fn page(t: &impl Template) -> Result<Response, AppError> {
    let html = t
        .render()
        .map_err(|e| AppError::Internal(format!("rendering a page: {e}")))?;
    Ok(Html(html).into_response())
}

fn created(ms: i64) -> String {
    let t = std::time::UNIX_EPOCH + std::time::Duration::from_millis(ms.max(0) as u64);
    humantime::format_rfc3339_seconds(t).to_string()
}

fn number(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() && x == x.trunc() && x.abs() < 1e15 => format!("{x}"),
        Some(x) => format!("{x:.4e}"),
        None => String::new(),
    }
}

fn percent(fraction: f64) -> u32 {
    (fraction.clamp(0.0, 1.0) * 100.0).round() as u32
}

struct JobLine {
    id: Uuid,
    short_id: String,
    name: String,
    status: &'static str,
    percent: u32,
    created: String,
    metrics: Vec<String>,
}

struct SweepLine {
    id: Uuid,
    short_id: String,
    name: String,
    axes: String,
    points: i64,
    done: i64,
    percent: u32,
    created: String,
}

struct SearchLine {
    href: String,
    kind: &'static str,
    short_id: String,
    name: String,
    status: &'static str,
    created: String,
}

#[derive(Template)]
#[template(path = "index.html")]
struct IndexPage {
    refresh: bool,
    jobs: Vec<JobLine>,
    total_jobs: i64,
    sweeps: Vec<SweepLine>,
    searches: Vec<SearchLine>,
    key_metrics: [&'static str; 3],
}

/// `GET /`: the newest jobs and sweeps.
pub async fn index(State(state): State<AppState>) -> Result<Response, PageError> {
    let (rows, total_jobs) = state
        .store
        .list_jobs(&ListFilter {
            status: None,
            limit: RECENT,
            offset: 0,
        })
        .await?;
    let jobs: Vec<JobLine> = rows
        .into_iter()
        .map(|r| {
            let v = jobs::view(&state, r);
            let m = v.result.as_ref().map(|r| &r.metrics);
            JobLine {
                id: v.id,
                short_id: v.id.to_string()[..8].to_string(),
                name: v.name.clone().unwrap_or_default(),
                status: v.status.as_str(),
                percent: percent(v.progress),
                created: created(v.created_ms),
                metrics: KEY_METRICS
                    .iter()
                    .map(|k| number(m.and_then(|m| m.get(k))))
                    .collect(),
            }
        })
        .collect();
    let sweeps: Vec<SweepLine> = state
        .store
        .list_sweeps(RECENT)
        .await?
        .into_iter()
        .map(|s| SweepLine {
            id: s.id,
            short_id: s.id.to_string()[..8].to_string(),
            name: s.name.unwrap_or_default(),
            axes: s.axes.join(" × "),
            points: s.points,
            done: s.done,
            percent: percent(s.done as f64 / s.points.max(1) as f64),
            created: created(s.created_ms),
        })
        .collect();
    let mut searches = Vec::new();
    for (kind, word, path) in [
        (SearchKind::Design, "design", "designs"),
        (SearchKind::Margin, "margin", "margins"),
    ] {
        for s in state.store.recent_searches(kind, RECENT).await? {
            searches.push((
                s.created_ms,
                SearchLine {
                    href: format!("/{path}/{}", s.id),
                    kind: word,
                    short_id: s.id.to_string()[..8].to_string(),
                    name: s.name.unwrap_or_default(),
                    status: s.status.as_str(),
                    created: created(s.created_ms),
                },
            ));
        }
    }
    searches.sort_by_key(|(created_ms, _)| std::cmp::Reverse(*created_ms));
    let searches: Vec<SearchLine> = searches
        .into_iter()
        .take(RECENT as usize)
        .map(|(_, s)| s)
        .collect();
    let refresh = jobs
        .iter()
        .any(|j| matches!(j.status, "queued" | "running"))
        || sweeps.iter().any(|s| s.done < s.points)
        || searches.iter().any(|s| s.status == "running");
    Ok(page(&IndexPage {
        refresh,
        jobs,
        total_jobs,
        sweeps,
        searches,
        key_metrics: KEY_METRICS,
    })?)
}

#[derive(Template)]
#[template(path = "job.html")]
struct JobPage {
    refresh: bool,
    id: Uuid,
    name: Option<String>,
    status: &'static str,
    ended: bool,
    percent: u32,
    message: Option<String>,
    sweep_id: Option<Uuid>,
    rerun_link: String,
    plot: Option<String>,
    plot_note: Option<String>,
    metrics: Vec<(&'static str, String)>,
}

/// The job's trace thinned for its plots, read a chunk at a time.
async fn decimated(state: &AppState, id: Uuid) -> Result<Option<plots::Decimated>, AppError> {
    let Some(shape) = state.store.trace_shape(id).await? else {
        return Ok(None);
    };
    let n = shape.rows;
    let per_bucket = n.div_ceil(plots::BUCKETS as u64).max(1);
    let mut d = plots::Decimated::default();
    let mut from = 0;
    while from < n {
        let Some(chunk) = state.store.trace_rows(id, from, CHUNK_ROWS).await? else {
            return Ok(None);
        };
        let samples = trace::samples(&chunk, shape.layout);
        if samples.is_empty() {
            break;
        }
        d.push(&samples, from, per_bucket);
        from += samples.len() as u64;
    }
    Ok(Some(d))
}

/// The URL the request reached this server at (for links another site opens).
fn origin(headers: &HeaderMap) -> String {
    let host = headers
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .unwrap_or("127.0.0.1:8080");
    format!("http://{host}")
}

/// What a URL inside a query string keeps unencoded: RFC 3986's unreserved characters.
const QUERY_VALUE: &percent_encoding::AsciiSet = &percent_encoding::NON_ALPHANUMERIC
    .remove(b'-')
    .remove(b'.')
    .remove(b'_')
    .remove(b'~');

fn job_id(id: &str) -> Result<Uuid, AppError> {
    Uuid::parse_str(id).map_err(|_| AppError::NotFound(format!("job {id}")))
}

/// `GET /jobs/{id}`.
pub async fn job(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, PageError> {
    let id = job_id(&id)?;
    let rec = state
        .store
        .get_job(id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("job {id}")))?;
    let v: JobView = jobs::view(&state, rec);
    let ended = v.status.is_final();
    let (plot, plot_note) = if ended {
        match decimated(&state, id).await? {
            None => (None, Some("This job has no trace.".to_string())),
            Some(d) => match plots::job_svg(&d) {
                Ok(svg) => (Some(svg), None),
                Err(e) => (None, Some(format!("No plot: {e}."))),
            },
        }
    } else {
        (
            None,
            Some("The plots appear when the job ends.".to_string()),
        )
    };
    let m = v.result.as_ref().map(|r| &r.metrics);
    let metrics = m.map_or_else(Vec::new, |m| {
        // The motor's metrics only where the run has them (on the electromechanical plant).
        m.values()
            .into_iter()
            .filter(|(k, v)| v.is_some() || !MOTOR_METRIC_KEYS.contains(k))
            .map(|(k, v)| (k, number(v)))
            .collect()
    });
    let recording = format!("{}/v1/jobs/{id}/recording.rrd", origin(&headers));
    Ok(page(&JobPage {
        refresh: !ended,
        id,
        name: v.name,
        status: v.status.as_str(),
        ended,
        percent: percent(v.progress),
        message: v
            .result
            .as_ref()
            .and_then(|r| r.message.clone())
            .or(v.error),
        sweep_id: v.sweep_id,
        rerun_link: format!(
            "{}/?url={}",
            state.config.rerun_web_url.trim_end_matches('/'),
            percent_encoding::utf8_percent_encode(&recording, QUERY_VALUE)
        ),
        plot,
        plot_note,
        metrics,
    })?)
}

/// Table options of a sweep page.
#[derive(Debug, Deserialize)]
pub struct SweepQuery {
    /// Sort by this metric (default `max_abs_error_after_transient_rad`); the heat map shows it.
    pub sort: Option<String>,
    /// `asc` (default) or `desc`.
    pub order: Option<String>,
}

struct Header {
    name: &'static str,
    href: String,
    sorted: bool,
}

struct PointLine {
    index: i64,
    job_id: Uuid,
    values: Vec<String>,
    status: &'static str,
    metrics: Vec<String>,
}

#[derive(Template)]
#[template(path = "sweep.html")]
struct SweepPage {
    refresh: bool,
    id: Uuid,
    name: Option<String>,
    points: usize,
    unique_points: usize,
    done: usize,
    sort: String,
    order: &'static str,
    axes: Vec<String>,
    headers: Vec<Header>,
    rows: Vec<PointLine>,
    plot: Option<String>,
    plot_note: Option<String>,
}

/// What a sweep's point shows in its plot: only a succeeded run's figure counts.
fn cell(r: &seasim_api::SweepRow, key: &str) -> Cell {
    match (r.status, r.metrics.as_ref().and_then(|m| m.get(key))) {
        (JobStatus::Succeeded, Some(m)) if m.is_finite() => Cell::Value(m),
        (JobStatus::Diverged | JobStatus::Failed | JobStatus::Cancelled, _) => Cell::NotSucceeded,
        _ => Cell::NoFigure,
    }
}

/// The plot of a sweep: a heat map of a complete two-axis grid, the metric against the axis for
/// one axis.
fn sweep_plot(v: &SweepView, key: &str) -> Result<String, String> {
    let value =
        |r: &seasim_api::SweepRow, a: &str| r.values.get(a).and_then(serde_json::Value::as_f64);
    match v.axes.as_slice() {
        [a] => {
            let pts: Vec<(f64, f64)> = v
                .rows
                .iter()
                .filter_map(|r| match cell(r, key) {
                    Cell::Value(m) => Some((value(r, a)?, m)),
                    Cell::NotSucceeded | Cell::NoFigure => None,
                })
                .collect();
            plots::axis_svg(a, key, &pts)
        }
        [a, b] => {
            let distinct = |axis: &str| {
                let mut xs: Vec<f64> = v.rows.iter().filter_map(|r| value(r, axis)).collect();
                xs.sort_by(f64::total_cmp);
                xs.dedup();
                xs
            };
            let (xs, ys) = (distinct(a), distinct(b));
            if xs.len() * ys.len() != v.points {
                return Err(format!(
                    "a heat map needs a complete grid; this sweep has {} points over {} x {} values",
                    v.points,
                    xs.len(),
                    ys.len()
                ));
            }
            let mut cells = vec![Cell::NoFigure; xs.len() * ys.len()];
            for r in &v.rows {
                let (Some(x), Some(y)) = (value(r, a), value(r, b)) else {
                    continue;
                };
                let i = xs.partition_point(|q| *q < x);
                let j = ys.partition_point(|q| *q < y);
                cells[i * ys.len() + j] = cell(r, key);
            }
            plots::heatmap_svg((a, &xs), (b, &ys), key, |i, j| cells[i * ys.len() + j])
        }
        _ => Err(format!(
            "sweeps of {} axes are shown as a table only",
            v.axes.len()
        )),
    }
}

/// `GET /sweeps/{id}?sort=&order=`.
pub async fn sweep(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(q): ApiQuery<SweepQuery>,
) -> Result<Response, PageError> {
    let sort = q
        .sort
        .unwrap_or_else(|| "max_abs_error_after_transient_rad".into());
    let desc = q.order.as_deref() == Some("desc");
    let table = sweeps::TableQuery {
        sort: Some(sort.clone()),
        order: q.order.clone(),
    };
    let v = sweeps::build(&state, &id, &table).await?;
    let headers = METRIC_KEYS
        .iter()
        .map(|k| {
            let sorted = *k == sort;
            let order = if sorted && !desc { "desc" } else { "asc" };
            Header {
                name: k,
                href: format!("/sweeps/{}?sort={k}&order={order}", v.id),
                sorted,
            }
        })
        .collect();
    let rows = v
        .rows
        .iter()
        .map(|r| PointLine {
            index: r.index,
            job_id: r.job_id,
            values: v
                .axes
                .iter()
                .map(|a| number(r.values.get(a).and_then(serde_json::Value::as_f64)))
                .collect(),
            status: r.status.as_str(),
            metrics: match &r.metrics {
                Some(m) => m.values().into_iter().map(|(_, v)| number(v)).collect(),
                None => vec![String::new(); METRIC_KEYS.len()],
            },
        })
        .collect();
    let (plot, plot_note) = match sweep_plot(&v, &sort) {
        Ok(svg) => (Some(svg), None),
        Err(e) => (None, Some(format!("No plot: {e}."))),
    };
    Ok(page(&SweepPage {
        refresh: v.done < v.points,
        id: v.id,
        name: v.name.clone(),
        points: v.points,
        unique_points: v.unique_points,
        done: v.done,
        sort,
        order: if desc { "descending" } else { "ascending" },
        axes: v.axes.clone(),
        headers,
        rows,
        plot,
        plot_note,
    })?)
}
