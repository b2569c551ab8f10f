//! # seasim-rerun
//!
//! What a seasim run looks like in the Rerun viewer, and how it gets there.
//!
//! - [`JobMeta`]: a run's recording id, name, summary and the blueprint of its views;
//! - [`log_static`]: the recording's name and properties, the scenario as a Markdown summary, the
//!   series' names and colours, the pelvis, and the blueprint;
//! - [`log_samples`]: telemetry in columns (`send_columns`) on the `sim_time` timeline, and the leg
//!   moving with `phi` (and its ghost at `phi_d`) at up to 50 Hz;
//! - [`log_end`]: the result's properties and metrics;
//! - [`write_rrd`]: a complete `.rrd` file of a run; [`sweep`]: one file holding recordings of a
//!   sweep's points and a recording that compares them; [`design`]: a design search's objective
//!   and parameters against its evaluations;
//! - [`LiveStreamer`]: live streaming to a viewer or hub over gRPC from a thread of its own. The
//!   simulation only ever `try_send`s batches into a bounded channel: a missing, slow or dead viewer
//!   never slows, blocks or fails a run; what cannot be delivered is dropped and counted.
//!
//! Every SDK call happens on a plain thread of this crate, never on an async runtime's thread (the
//! SDK panics on a current-thread tokio runtime).

pub mod blueprint;
pub mod design;
pub mod leg;
pub mod live;
mod recording;
pub mod summary;
pub mod sweep;

pub use live::{JobStream, LiveReport, LiveStreamer, ViewerHub, serve_hub};
pub use recording::{
    APP_ID, JobMeta, MOTOR_SERIES, SERIES, Series, TIMELINE, log_end, log_run, log_samples,
    log_static, write_rrd,
};
pub use rerun;
