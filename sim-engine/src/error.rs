//! Errors the engine reports before a run starts. A run that goes wrong numerically is not an error:
//! it ends with [`crate::Status::Diverged`].

use thiserror::Error;

/// Why a scenario cannot be run as given.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EngineError {
    /// A scenario field is out of what the engine can run; `field` is its JSON path.
    #[error("{field}: {reason}")]
    InvalidField {
        /// JSON path of the offending field, e.g. `solver.dt_s`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

impl EngineError {
    /// An [`EngineError::InvalidField`].
    pub fn field(field: impl Into<String>, reason: impl Into<String>) -> Self {
        EngineError::InvalidField {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The JSON path of the field at fault.
    pub fn field_name(&self) -> &str {
        match self {
            EngineError::InvalidField { field, .. } => field,
        }
    }
}
