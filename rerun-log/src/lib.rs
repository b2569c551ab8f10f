//! # seasim-rerun
//!
//! What a seasim run looks like in the Rerun viewer, and how it gets there.
//!
//! - [`log_static`]: the scenario as a text document, series names and colours (`SeriesLines`), the
//!   pelvis points, and a blueprint laying out the views;
//! - [`log_samples`]: telemetry in columns (`send_columns`) on the `sim_time` timeline, and the
//!   linkage (link E-D-C, SEA B-C) moving with `phi` at up to 50 Hz;
//! - [`write_rrd`]: a complete `.rrd` file of a run;
//! - [`LiveStreamer`]: live streaming to a viewer or hub over gRPC from a thread of its own. The
//!   simulation only ever `try_send`s batches into a bounded channel: a missing, slow or dead viewer
//!   never slows, blocks or fails a run; what cannot be delivered is dropped and counted.
//!
//! Every SDK call happens on a plain thread of this crate, never on an async runtime's thread (the
//! SDK panics on a current-thread tokio runtime).

pub mod live;
mod recording;

pub use live::{Hub, LiveJob, LiveReport, LiveStreamer, serve_hub};
pub use recording::{
    APP_ID, JobMeta, MOTOR_SERIES, SERIES, Series, log_samples, log_static, write_rrd,
};
pub use rerun;
