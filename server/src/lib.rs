//! # seasim-server
//!
//! The networked service around `sim-engine`: scenario jobs over HTTP (`/v1/jobs`), live states over
//! WebSocket, a worker pool that runs simulations off the async runtime, a durable store (SQLite by
//! default) that is also the queue, gain sweeps (`/v1/sweeps`) and robustness-margin searches
//! (`/v1/margins`).
//!
//! With a PostgreSQL store the service runs as several processes on several machines: API
//! processes (`--role api`) and worker processes (`--role worker`) coordinate through the
//! database (leases, `LISTEN/NOTIFY`; see [`store`] and [`relay`]).
//!
//! Start it with [`app::start`]; the binary `seasim-server` wraps that with flags and signals.

pub mod access;
pub mod app;
pub mod config;
pub mod designs;
pub mod error;
pub mod live;
pub mod margins;
pub mod pages;
pub mod relay;
pub mod retention;
pub mod routes;
pub mod sim_thread;
pub mod state;
pub mod stats;
pub mod store;
pub mod trace;
pub mod viz;
pub mod worker;
pub mod ws;

pub use app::{RunningServer, build_state, router, start, start_with_store};
pub use config::{Config, Role};
pub use error::AppError;
pub use state::{AppState, Runner, engine_runner};

/// Log to stderr at `RUST_LOG`'s levels (default: `info`, with the HTTP and SQL layers' own
/// logs at `warn`), as the binaries that run a server do.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,tower_http=warn,sqlx=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
}
