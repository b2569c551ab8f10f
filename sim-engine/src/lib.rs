//! # sim-engine
//!
//! The simulation core of seasim: the UXA-90 hip joint driven by a series elastic actuator (the
//! reduced plant of eqs 1-27, or the electromechanical plant of docs/model.md section 5) under the
//! backstepping sliding-mode controller of eqs 28-46, exactly as the project's docs/model.md resolves
//! the paper's geometry, signs and typos, continuous or as a sampled digital controller; or under
//! a cascaded PID baseline.
//!
//! The crate is pure: no I/O, no async, no threads, no state of its own. A caller builds a
//! [`Scenario`], calls [`simulate`] with an [`Observer`] that receives telemetry and progress and may cancel, and gets an
//! [`Outcome`] back: the status (`succeeded`, `diverged` at a time, `cancelled`), the tracking
//! [`Metrics`] and the solver's statistics. The same scenario gives bit-identical results.
//!
//! Modules follow the concepts: [`params`] (Table I and the derived geometry), [`controller`]
//! (eqs 28-46 with exact `du_x`, `du_1` via [`jet`]s), [`reference`](mod@reference), [`disturbance`],
//! [`integrator`] (RK4 and Dormand-Prince 5(4)), [`rosenbrock`] (Rodas5P, with the exact
//! Jacobian from [`dual`] numbers), [`stability`] (the explicit-step bound),
//! [`plant`] (the reduced and the electromechanical plant, the voltage law), [`pid`] (the
//! baseline), [`sampling`] (the digital controller and its period's stability range),
//! [`margin`] (the robustness-margin search), [`metrics`], [`memo`] (the bounds and ranges a
//! caller running many scenarios keeps, and passes to [`simulate_in`]), and [`sim`] (scenario, outcome and
//! [`simulate`]; the run loops themselves are in the private `run` module).

pub mod controller;
pub mod disturbance;
pub mod dual;
pub mod error;
pub mod integrator;
pub mod jet;
pub mod margin;
pub mod memo;
pub mod metrics;
pub mod params;
pub mod pid;
pub mod plant;
pub mod reference;
pub mod rosenbrock;
mod run;
pub mod sampling;
pub mod sim;
pub mod stability;

pub use controller::{ControlOutput, Controller, Gains, Switching, SwitchingLaw};
pub use disturbance::{Disturbance, Noise, Profile, PulseShape};
pub use error::{EngineError, Refusal};
pub use memo::Memo;
pub use metrics::{Metrics, MetricsConfig, MotorMetrics};
pub use params::{Geometry, Linkage, PlantParams};
pub use pid::{Pid, PidGains};
pub use reference::{FourierFit, FourierSeries, Reference, SmoothStep, fit_fourier};
pub use sim::{
    CHECK_EVERY_FRACTION, CHECK_EVERY_STEPS, DEFAULT_ATOL, DEFAULT_MAX_STEPS, DEFAULT_RTOL,
    DivergenceLimits, Law, Observer, Outcome, Progress, Recorder, Sample, SampledReport, Scenario,
    Solver, SolverKind, SolverStats, Status, simulate, simulate_in,
};
pub use stability::{Method, StabilityBound};
