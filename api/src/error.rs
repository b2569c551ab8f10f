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

/// The field of a scenario that a user changes to fix what the engine refuses.
pub fn field_of(refusal: sim_engine::Refusal) -> &'static str {
    use sim_engine::Refusal as R;
    match refusal {
        R::StepAboveBound => "solver.dt_s",
        R::TooManySteps => "duration_s",
        R::TooManyPeriods => "sampling.period_s",
        R::SolverNotApplicable => "solver.kind",
        R::ControllerNotApplicable => "controller",
        R::NominalTooExtreme => "nominal",
        R::PlantTooExtreme => "plant",
        R::FitHarmonics => "reference.harmonics",
        R::FitTimes => "reference.times_s",
        R::FitValues => "reference.values_rad",
        R::NoSuchDisturbance => "disturbance",
    }
}

impl From<sim_engine::EngineError> for FieldError {
    fn from(e: sim_engine::EngineError) -> Self {
        FieldError::new(field_of(e.refusal), e.reason)
    }
}
