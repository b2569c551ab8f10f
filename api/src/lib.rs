//! # seasim-api
//!
//! The wire types of seasim, shared by the server and its clients: the [`ScenarioSpec`] a user
//! submits (JSON, unknown fields refused, every field optional with the paper's value as default),
//! its validation into a [`sim_engine::Scenario`] with errors that name the field
//! ([`FieldError`]), the [`RunResult`] that comes back, and the service's resources (jobs,
//! sweeps, a job's live stream, the error body) as the server sends them.
//!
//! Parsing and validation happen here, at the boundary: the engine receives only typed values that
//! make sense.

pub mod bounds;
pub mod design;
mod error;
mod integer;
pub mod margin;
mod result;
mod scenario;
mod service;
mod sweep;

pub use error::FieldError;
pub use result::{
    FitReport, METRIC_KEYS, MOTOR_METRIC_KEYS, MetricsReport, RunResult, SamplingReport,
    SolverReport, ViewerReport,
};
pub use scenario::{
    Compiled, ControllerSpec, DisturbanceSpec, GainSet, GainsSpec, InitialStateSpec, Limits,
    MetricsSpec, ParamsSpec, ReferenceSpec, SamplingSpec, ScenarioSpec, SensorNoiseSpec, ShapeSpec,
    SolverSpec, SwitchingSpec, parse_scenario, parse_scenario_doc,
};
pub use service::{
    CancelAnswer, ErrorBody, JobAccepted, JobLinks, JobPage, JobStatus, JobView, LiveMsg,
    SearchStatus, SweepAccepted, SweepLinks, SweepPurged, SweepRow, SweepView, WINDOW_METRIC_KEYS,
};
pub use sweep::{
    Axis, MAX_SWEEP_AXES, MAX_SWEEP_POINTS, RandomSample, Range, SweepMode, SweepPoint, SweepSpec,
    parse_sweep,
};

/// An empty JSON object: the default of a request's scenario document (a sweep's `base`, a margin
/// search's `scenario`, a design's `base` and a case's `overlay`), which means the paper's.
pub(crate) fn empty_object() -> serde_json::Value {
    serde_json::Value::Object(serde_json::Map::new())
}
