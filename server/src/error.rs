//! One error type for every handler, mapped to a status code and a JSON body
//! `{"error": code, "field": path?, "message": text}`.

use crate::store::StoreError;
use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use seasim_api::ErrorBody;
use seasim_api::FieldError;

/// Everything a request can fail with.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The body is not a well-formed scenario document (syntax, unknown field, wrong type): 400.
    #[error("{0}")]
    Malformed(FieldError),
    /// A field has a value that cannot be run: 422.
    #[error("{0}")]
    Invalid(FieldError),
    /// A query parameter is wrong: 400.
    #[error("{field}: {reason}")]
    BadQuery {
        /// Parameter name.
        field: String,
        /// Why.
        reason: String,
    },
    /// No such job or sweep: 404.
    #[error("{0} not found")]
    NotFound(String),
    /// The request conflicts with the resource's state: 409.
    #[error("{0}")]
    Conflict(String),
    /// The queue cannot take the submission: 429 with `Retry-After`.
    #[error("the queue is full ({queued} queued, capacity {capacity}); retry later")]
    QueueFull {
        /// Jobs queued now.
        queued: usize,
        /// Capacity.
        capacity: usize,
        /// Suggested wait (s).
        retry_after_s: u64,
    },
    /// The client has made more submissions than `--submit-rate` allows: 429 with `Retry-After`.
    #[error(
        "too many submissions from {client}: at most {per_minute} a minute; retry in {retry_after_s} s"
    )]
    RateLimited {
        /// The client's address.
        client: String,
        /// The limit.
        per_minute: u32,
        /// When the next submission is allowed (s).
        retry_after_s: u64,
    },
    /// The body is over the size limit: 413.
    #[error("request body over the limit of {limit} bytes")]
    TooLarge {
        /// The limit (bytes).
        limit: usize,
    },
    /// A request body that is not `application/json`: 415.
    #[error("the body must be application/json, got {0}")]
    UnsupportedMediaType(String),
    /// A WebSocket upgrade from a page whose origin is not allowed: 403.
    #[error("origin {0} is not allowed (see --cors-origins)")]
    ForbiddenOrigin(String),
    /// Missing or wrong bearer token: 401.
    #[error("missing or invalid bearer token")]
    Unauthorized,
    /// The server is shutting down or the store is down: 503.
    #[error("{0}")]
    Unavailable(String),
    /// Anything else: 500.
    #[error("internal error: {0}")]
    Internal(String),
}

impl From<StoreError> for AppError {
    fn from(e: StoreError) -> Self {
        AppError::Internal(e.to_string())
    }
}

impl AppError {
    /// The HTTP status.
    pub fn status(&self) -> StatusCode {
        match self {
            AppError::Malformed(_) | AppError::BadQuery { .. } => StatusCode::BAD_REQUEST,
            AppError::Invalid(_) => StatusCode::UNPROCESSABLE_ENTITY,
            AppError::NotFound(_) => StatusCode::NOT_FOUND,
            AppError::Conflict(_) => StatusCode::CONFLICT,
            AppError::QueueFull { .. } | AppError::RateLimited { .. } => {
                StatusCode::TOO_MANY_REQUESTS
            }
            AppError::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            AppError::Unauthorized => StatusCode::UNAUTHORIZED,
            AppError::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            AppError::ForbiddenOrigin(_) => StatusCode::FORBIDDEN,
            AppError::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            AppError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn code(&self) -> &'static str {
        match self {
            AppError::Malformed(_) => "malformed",
            AppError::Invalid(_) => "invalid_field",
            AppError::BadQuery { .. } => "invalid_query",
            AppError::NotFound(_) => "not_found",
            AppError::Conflict(_) => "conflict",
            AppError::QueueFull { .. } => "queue_full",
            AppError::RateLimited { .. } => "rate_limited",
            AppError::TooLarge { .. } => "body_too_large",
            AppError::Unauthorized => "unauthorized",
            AppError::UnsupportedMediaType(_) => "unsupported_media_type",
            AppError::ForbiddenOrigin(_) => "forbidden_origin",
            AppError::Unavailable(_) => "unavailable",
            AppError::Internal(_) => "internal",
        }
    }
}

impl AppError {
    /// What the client is told: the error's code, field and message (logged when internal).
    pub fn body(&self) -> ErrorBody {
        if let AppError::Internal(m) = self {
            tracing::error!(error = %m, "internal error");
        }
        let field = match self {
            AppError::Malformed(f) | AppError::Invalid(f) => Some(f.field.clone()),
            AppError::BadQuery { field, .. } => Some(field.clone()),
            AppError::TooLarge { .. } => Some(seasim_api::FieldError::ROOT.to_string()),
            _ => None,
        };
        let message = match self {
            AppError::Malformed(f) | AppError::Invalid(f) => f.reason.clone(),
            AppError::BadQuery { reason, .. } => reason.clone(),
            other => other.to_string(),
        };
        ErrorBody {
            error: self.code().to_string(),
            field,
            message,
        }
    }
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let mut resp = (self.status(), Json(self.body())).into_response();
        match &self {
            AppError::QueueFull { retry_after_s, .. }
            | AppError::RateLimited { retry_after_s, .. } => {
                resp.headers_mut()
                    .insert(header::RETRY_AFTER, HeaderValue::from(*retry_after_s));
            }
            AppError::Unauthorized => {
                resp.headers_mut()
                    .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            }
            _ => {}
        }
        resp
    }
}
