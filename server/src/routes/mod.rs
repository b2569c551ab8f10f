//! HTTP handlers, by resource.

pub mod jobs;
pub mod ops;
pub mod sweeps;

use crate::error::AppError;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::http::StatusCode;

/// The request body, with an over-limit body turned into a JSON 413.
pub fn body(b: Result<Bytes, BytesRejection>, limit: usize) -> Result<String, AppError> {
    let bytes = b.map_err(|r| {
        if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
            AppError::TooLarge { limit }
        } else {
            AppError::Malformed(seasim_api::FieldError::new("", r.body_text()))
        }
    })?;
    String::from_utf8(bytes.to_vec()).map_err(|e| {
        AppError::Malformed(seasim_api::FieldError::new(
            "",
            format!("body is not UTF-8: {e}"),
        ))
    })
}
