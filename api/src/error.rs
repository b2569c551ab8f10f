//! The one error a client can get back for a scenario: which field, and why.

use serde::{Deserialize, Serialize};
use thiserror::Error;
use utoipa::ToSchema;

/// A scenario field that cannot be accepted.
#[derive(Debug, Clone, PartialEq, Eq, Error, Serialize, Deserialize, ToSchema)]
#[error("{field}: {reason}")]
pub struct FieldError {
    /// JSON path of the field, e.g. `gains.c` or `disturbances[1].width_s`; `$` for the document
    /// as a whole (malformed JSON, whose reason gives the line and column).
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl FieldError {
    /// The field of an error in the document as a whole.
    pub const ROOT: &'static str = "$";

    /// A field error.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

impl From<sim_engine::EngineError> for FieldError {
    fn from(e: sim_engine::EngineError) -> Self {
        match e {
            sim_engine::EngineError::InvalidField { field, reason } => FieldError { field, reason },
        }
    }
}
