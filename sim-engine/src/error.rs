//! Errors the engine reports before a run starts. A run that goes wrong numerically is not an error:
//! it ends with [`crate::Status::Diverged`].

use thiserror::Error;

/// What the engine refuses to run, in its own terms. The API maps each to the field of a
/// submission that a user changes to fix it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// An RK4 step given above the stability bound of what it integrates.
    StepAboveBound,
    /// More RK4 steps than the scenario's `max_steps`.
    TooManySteps,
    /// More controller periods than the scenario's `max_steps` (each takes at least one step).
    TooManyPeriods,
    /// A solver that does not run this scenario.
    SolverNotApplicable,
    /// A controller that does not run on this plant as given.
    ControllerNotApplicable,
    /// The controller's nominal model leaves the closed loop no stable RK4 step.
    NominalTooExtreme,
    /// The plant integrated between samples, or the PID's closed loop, has no stable RK4 step.
    PlantTooExtreme,
    /// A Fourier fit asks for a number of harmonics out of range.
    FitHarmonics,
    /// A Fourier fit's sample times do not match its values or do not determine the harmonics.
    FitTimes,
    /// A Fourier fit's sample values are too few, or the least squares fails on them.
    FitValues,
    /// A disturbance number past the end of the scenario's list.
    NoSuchDisturbance,
}

/// Why a scenario cannot be run as given: what is refused and, in a sentence, why and what to
/// change.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{reason}")]
pub struct EngineError {
    /// What is refused.
    pub refusal: Refusal,
    /// Why, with the figures (the bound, the limit) and what to change.
    pub reason: String,
}

impl EngineError {
    /// An error of `refusal`, for `reason`.
    pub fn new(refusal: Refusal, reason: impl Into<String>) -> Self {
        Self {
            refusal,
            reason: reason.into(),
        }
    }
}
