//! HTTP handlers, by resource.

pub mod designs;
pub mod jobs;
pub mod margins;
pub mod ops;
mod searches;
pub mod sweeps;
pub mod trace;

use crate::error::AppError;
use crate::state::AppState;
use crate::store::{NewJob, StoreResult};
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, FromRequestParts, Query, Request};
use axum::http::request::Parts;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::Response;
use serde::de::DeserializeOwned;
use uuid::Uuid;

/// `202 Accepted` with `body` as JSON and `Location: location`, the answer to a submission.
pub fn accepted(body: impl serde::Serialize, location: &str) -> axum::response::Response {
    use axum::response::IntoResponse;
    let mut resp = (StatusCode::ACCEPTED, axum::Json(body)).into_response();
    if let Ok(v) = axum::http::HeaderValue::from_str(location) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    resp
}

/// A query string deserialized into `T`, or a JSON 400 (`invalid_query`) saying why: axum's own
/// `Query` would answer a query it cannot split (bad percent-encoding) with plain text. Query
/// structs keep their values as text and parse each with [`query_value`], so that a bad value is
/// named.
#[derive(Debug)]
pub struct ApiQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, AppError> {
        Query::<T>::from_request_parts(parts, state)
            .await
            .map(|Query(q)| ApiQuery(q))
            .map_err(|e| AppError::BadQuery {
                field: String::new(),
                reason: e.body_text(),
            })
    }
}

/// The schema of a text parameter that takes one of `values`.
fn one_of(values: &[&str], default: &str) -> utoipa::openapi::Object {
    utoipa::openapi::ObjectBuilder::new()
        .schema_type(utoipa::openapi::Type::String)
        .enum_values(Some(values.iter().copied()))
        .default(Some(default.into()))
        .build()
}

/// `sort`: a metric name.
pub fn metric_param() -> utoipa::openapi::Object {
    let mut o = one_of(
        &seasim_api::METRIC_KEYS,
        "max_abs_error_after_transient_rad",
    );
    o.default = None;
    o
}

/// `order`: `asc` or `desc`.
pub fn order_param() -> utoipa::openapi::Object {
    one_of(&["asc", "desc"], "asc")
}

/// A flag that must be `true`.
pub fn true_param() -> utoipa::openapi::Object {
    utoipa::openapi::ObjectBuilder::new()
        .schema_type(utoipa::openapi::Type::Boolean)
        .enum_values(Some([true]))
        .build()
}

/// A trace's `format`: `json` or `csv`.
pub fn format_param() -> utoipa::openapi::Object {
    let mut o = one_of(&["json", "csv"], "json");
    o.default = None;
    o
}

/// A query parameter parsed as `T`, or a 400 naming it.
pub fn query_value<T: std::str::FromStr>(
    field: &str,
    raw: Option<&str>,
) -> Result<Option<T>, AppError>
where
    T::Err: std::fmt::Display,
{
    raw.map(|v| {
        v.parse().map_err(|e| AppError::BadQuery {
            field: field.into(),
            reason: format!("`{v}`: {e}"),
        })
    })
    .transpose()
}

/// Run CPU-heavy validation (a scenario's stability bound and reference fit, a sweep's points) on
/// the blocking pool, at most [`crate::state::Inner::validations`] at once, so that the runtime's
/// threads keep answering every other request meanwhile.
pub async fn off_runtime<T: Send + 'static>(
    state: &crate::state::AppState,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, AppError> {
    let _permit = state
        .validations
        .acquire()
        .await
        .map_err(|e| AppError::Internal(e.to_string()))?;
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| AppError::Internal(format!("validation failed: {e}")))
}

/// A submission's body as text, unless the server is shutting down (503): see [`body`]. The
/// extractor of every `POST` that submits work.
#[derive(Debug)]
pub struct Submission(pub String);

impl FromRequest<AppState> for Submission {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, AppError> {
        let headers = req.headers().clone();
        let b = Bytes::from_request(req, state).await;
        if state.is_shutting_down() {
            return Err(AppError::Unavailable("the server is shutting down".into()));
        }
        body(&headers, b, state.config.body_limit).map(Submission)
    }
}

/// Store `jobs` by `insert` and wake the workers, with queue room reserved first: a refused
/// submission writes nothing. The jobs' live channels open before the insert (once a job is
/// stored a worker may claim, run and close it at once, and a channel opened after that would
/// stay open for good); a failed insert closes them and gives the room back.
pub async fn enqueue(
    state: &AppState,
    jobs: &[NewJob],
    insert: impl Future<Output = StoreResult<()>>,
) -> Result<(), AppError> {
    state.queue.reserve(jobs.len())?;
    for j in jobs {
        state.hub.open(j.id);
    }
    if let Err(e) = insert.await {
        for j in jobs {
            state.hub.close(j.id);
        }
        state.queue.release(jobs.len());
        return Err(e.into());
    }
    state.queue.notify.notify_one();
    Ok(())
}

/// An item stored under a UUID, or 404 naming `what` (an id that is not a UUID names nothing).
pub async fn stored<T>(
    what: &str,
    id: &str,
    get: impl AsyncFnOnce(Uuid) -> StoreResult<Option<T>>,
) -> Result<T, AppError> {
    let not_found = || AppError::NotFound(format!("{what} {id}"));
    let uuid = Uuid::parse_str(id).map_err(|_| not_found())?;
    get(uuid).await?.ok_or_else(not_found)
}

/// Make a recording on the blocking pool; `what` names it in an error (`recording of sweep ...`).
pub async fn render_recording<T: Send + 'static, E: std::fmt::Display + Send + 'static>(
    what: String,
    render: impl FnOnce() -> Result<T, E> + Send + 'static,
) -> Result<T, AppError> {
    tokio::task::spawn_blocking(render)
        .await
        .map_err(|e| AppError::Internal(format!("{what}: {e}")))?
        .map_err(|e| AppError::Internal(format!("{what}: {e}")))
}

/// A `.rrd` file in the answer, to be saved as `filename`.
pub fn rrd_download(filename: &str, body: impl Into<axum::body::Body>) -> Response {
    use axum::response::IntoResponse;
    (
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{filename}\""),
            ),
        ],
        body.into(),
    )
        .into_response()
}

/// Whether a `Content-Type` value is JSON (`application/json`, with any parameters).
fn is_json(content_type: &str) -> bool {
    content_type
        .split(';')
        .next()
        .is_some_and(|t| t.trim().eq_ignore_ascii_case("application/json"))
}

/// The request body as text: it must be declared `application/json` (415 otherwise: an HTML form
/// on another site can post `text/plain`, urlencoded or multipart bodies without the browser
/// asking the server first, but not JSON), and an over-limit body is a JSON 413.
pub fn body(
    headers: &HeaderMap,
    b: Result<Bytes, BytesRejection>,
    limit: usize,
) -> Result<String, AppError> {
    let content_type = headers
        .get(header::CONTENT_TYPE)
        .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned());
    match content_type.as_deref() {
        Some(t) if is_json(t) => {}
        Some(t) => return Err(AppError::UnsupportedMediaType(t.to_string())),
        None => return Err(AppError::UnsupportedMediaType("no Content-Type".into())),
    }
    let bytes = b.map_err(|r| {
        if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
            AppError::TooLarge { limit }
        } else {
            AppError::Malformed(seasim_api::FieldError::new(
                seasim_api::FieldError::ROOT,
                r.body_text(),
            ))
        }
    })?;
    String::from_utf8(bytes.to_vec()).map_err(|e| {
        AppError::Malformed(seasim_api::FieldError::new(
            seasim_api::FieldError::ROOT,
            format!("body is not UTF-8: {e}"),
        ))
    })
}
