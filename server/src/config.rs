//! Server configuration: command-line flags, each with an environment variable.

use crate::sim_thread::{Priority, WorkerPolicy};
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;

/// Which parts of the service a process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Role {
    /// The HTTP API and the workers in one process.
    #[default]
    All,
    /// The HTTP API only (with a PostgreSQL store; workers run elsewhere).
    Api,
    /// Workers only, serving `/healthz`, `/readyz` and `/metrics` on `--addr`.
    Worker,
}

impl Role {
    /// Whether the process serves the API.
    pub fn serves_api(self) -> bool {
        self != Role::Worker
    }

    /// Whether the process runs simulations.
    pub fn runs_workers(self) -> bool {
        self != Role::Api
    }

    /// The flag's word.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::All => "all",
            Role::Api => "api",
            Role::Worker => "worker",
        }
    }
}

/// Jobs the queue holds by default: ten sweeps of the most points a sweep may have. Queued jobs are
/// rows in the store, not memory; the bound keeps one client from queueing work without end.
pub const DEFAULT_QUEUE_SIZE: usize = 10 * seasim_api::MAX_SWEEP_POINTS;

/// How the server runs.
#[derive(Debug, Clone, Args)]
pub struct Config {
    /// What this process runs: `all` (API and workers), `api` or `worker`. `api` and `worker`
    /// need a PostgreSQL `--database-url`.
    #[arg(long, env = "SEASIM_ROLE", value_enum, default_value_t = Role::All)]
    pub role: Role,
    /// PostgreSQL to use instead of the embedded SQLite file (`postgres://user@host/db`).
    #[arg(long, env = "DATABASE_URL", hide_env_values = true)]
    pub database_url: Option<String>,
    /// How long a running job's lease lasts without a heartbeat (s). A worker that dies holding
    /// a job loses it this long after its last heartbeat, and the job runs again elsewhere.
    #[arg(long, env = "SEASIM_LEASE_S", default_value_t = 20.0)]
    pub lease_s: f64,
    /// Address to listen on.
    #[arg(long, env = "SEASIM_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Directory for the job database (and recordings).
    #[arg(long, env = "SEASIM_DATA_DIR", default_value = "seasim-data")]
    pub data_dir: PathBuf,
    /// SQLite database file; default `<data-dir>/seasim.db`.
    #[arg(long, env = "SEASIM_DB")]
    pub db: Option<PathBuf>,
    /// Worker tasks running simulations; default the number of cores.
    #[arg(long, env = "SEASIM_WORKERS")]
    pub workers: Option<usize>,
    /// Scheduling of the simulation threads (Linux): `normal` (at `--worker-nice`) or `idle`
    /// (SCHED_IDLE: any other thread of the machine preempts them at once, so HTTP and the store
    /// are answered sooner with every core simulating; on a machine shared with other busy work
    /// the simulations get almost no CPU).
    #[arg(long, env = "SEASIM_WORKER_POLICY", value_enum, default_value_t = WorkerPolicy::Normal)]
    pub worker_policy: WorkerPolicy,
    /// Nice value of the simulation threads under `--worker-policy normal` (0 = the server's own
    /// priority).
    #[arg(long, env = "SEASIM_WORKER_NICE", default_value_t = 10, value_parser = clap::value_parser!(i32).range(0..=19))]
    pub worker_nice: i32,
    /// Most jobs waiting in the queue; a submission past it gets 429 (a sweep's or a margin
    /// search's jobs count one each).
    #[arg(long, env = "SEASIM_QUEUE_SIZE", default_value_t = DEFAULT_QUEUE_SIZE)]
    pub queue_size: usize,
    /// Longest simulated duration a job may ask for (s).
    #[arg(long, env = "SEASIM_MAX_DURATION_S", default_value_t = seasim_api::Limits::DEFAULT.max_duration_s)]
    pub max_duration_s: f64,
    /// Most integrator steps a job may take.
    #[arg(long, env = "SEASIM_MAX_STEPS", default_value_t = seasim_api::Limits::DEFAULT.max_steps)]
    pub max_steps: u64,
    /// Most wall-clock time a job may run (s); past it the job fails.
    #[arg(long, env = "SEASIM_MAX_WALL_S", default_value_t = 600.0)]
    pub max_wall_s: f64,
    /// Largest request body (bytes).
    #[arg(long, env = "SEASIM_BODY_LIMIT", default_value_t = 4 * 1024 * 1024)]
    pub body_limit: usize,
    /// Timeout of a request (s); WebSocket streams are exempt.
    #[arg(long, env = "SEASIM_REQUEST_TIMEOUT_S", default_value_t = 30.0)]
    pub request_timeout_s: f64,
    /// Allowed CORS origins, comma-separated (`*` for any); none by default.
    #[arg(long, env = "SEASIM_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
    /// Bearer token required on `/v1` (unset: open, for local use).
    #[arg(
        long,
        env = "SEASIM_TOKEN",
        hide_env_values = true,
        conflicts_with = "token_file"
    )]
    pub token: Option<String>,
    /// A file of bearer tokens, one per line (blank lines and `#` comments skipped); any of them
    /// opens `/v1`. Read at start, so tokens stay off the command line and the environment.
    #[arg(long, env = "SEASIM_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// Submissions (`POST /v1/jobs`, `POST /v1/sweeps`, `POST /v1/margins`) each client address
    /// may make per minute; past it, 429 with `Retry-After`. Unset: no limit.
    #[arg(long, env = "SEASIM_SUBMIT_RATE")]
    pub submit_rate: Option<u32>,
    /// Submissions a client may make at once before `--submit-rate` paces it.
    #[arg(long, env = "SEASIM_SUBMIT_BURST", default_value_t = 10)]
    pub submit_burst: u32,
    /// Remove ended jobs, their traces and recordings this long after they ended (`30d`, `12h`,
    /// `90m`); a sweep goes, with its jobs, once all of them have. Unset: keep everything.
    #[arg(long, env = "SEASIM_RETAIN")]
    pub retain: Option<humantime::Duration>,
    /// Stream every job live to this Rerun viewer or hub (e.g. `rerun+http://127.0.0.1:9876/proxy`).
    #[arg(long, env = "SEASIM_RERUN_URL", conflicts_with = "rerun_serve")]
    pub rerun_url: Option<String>,
    /// Host a Rerun gRPC hub on this port (same IP as `--addr`); every job streams to it and viewers
    /// connect whenever they like (`rerun rerun+http://IP:PORT/proxy`).
    #[arg(long, env = "SEASIM_RERUN_SERVE")]
    pub rerun_serve: Option<u16>,
    /// Most memory the hub buffers for viewers (oldest data dropped first): `25%`, `512MiB`, ...
    #[arg(long, env = "SEASIM_RERUN_MEMORY_LIMIT", default_value = "25%")]
    pub rerun_memory_limit: String,
    /// The Rerun web viewer a job page's "open in Rerun" link opens the job's recording in (e.g.
    /// the deployment's `http://HOST:9090`; allow its origin with `--cors-origins`).
    #[arg(
        long,
        env = "SEASIM_RERUN_WEB_URL",
        default_value = "https://app.rerun.io/version/0.36.3"
    )]
    pub rerun_web_url: String,
}

impl Config {
    /// A configuration for tests and embedding: every flag at its default (the environment is
    /// not read), loopback port 0, the given data directory.
    pub fn local(data_dir: PathBuf) -> Self {
        use clap::FromArgMatches;
        let flags = Self::augment_args(clap::Command::new("seasim-server").no_binary_name(true))
            .mut_args(|a| a.env(None::<&'static str>));
        let matches = flags
            .try_get_matches_from(std::iter::empty::<String>())
            .expect("every flag has a default or is optional");
        let mut config = Self::from_arg_matches(&matches).expect("the defaults are valid");
        config.addr = SocketAddr::from(([127, 0, 0, 1], 0));
        config.data_dir = data_dir;
        config
    }

    /// Check what the flags cannot check one by one.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(url) = &self.database_url
            && !(url.starts_with("postgres://") || url.starts_with("postgresql://"))
        {
            return Err(
                "--database-url / DATABASE_URL must be a postgres:// URL (leave it unset for \
                 the embedded SQLite store)"
                    .into(),
            );
        }
        if self.role != Role::All && self.database_url.is_none() {
            return Err(format!(
                "--role {} needs a PostgreSQL store shared with the other processes: set \
                 --database-url / DATABASE_URL to postgres://... (the embedded SQLite store \
                 serves one process, --role all)",
                self.role.as_str()
            ));
        }
        let seconds = [
            ("--lease-s", self.lease_s, 1.0, 3600.0),
            (
                "--max-duration-s",
                self.max_duration_s,
                1e-6,
                seasim_api::bounds::DURATION.hi,
            ),
            ("--max-wall-s", self.max_wall_s, 1e-3, 1e7),
            ("--request-timeout-s", self.request_timeout_s, 1e-3, 1e6),
        ];
        for (flag, v, lo, hi) in seconds {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!("{flag} must be between {lo} and {hi} s, got {v}"));
            }
        }
        let counts = [
            ("--queue-size", self.queue_size as u64, 1, 10_000_000),
            ("--max-steps", self.max_steps, 1, u64::MAX),
            ("--body-limit", self.body_limit as u64, 1024, 1 << 30),
            ("--workers", self.workers.unwrap_or(1) as u64, 1, 1024),
        ];
        for (flag, v, lo, hi) in counts {
            if !(lo..=hi).contains(&v) {
                return Err(format!("{flag} must be between {lo} and {hi}, got {v}"));
            }
        }
        if let Some(r) = self.retain
            && r.as_secs() < 1
        {
            return Err(format!("--retain must be at least 1s, got {r}"));
        }
        if self.submit_rate == Some(0) {
            return Err(
                "--submit-rate must be at least 1 per minute (unset it for no limit)".into(),
            );
        }
        if !(1..=100_000).contains(&self.submit_burst) {
            return Err(format!(
                "--submit-burst must be between 1 and 100000, got {}",
                self.submit_burst
            ));
        }
        if self.token.as_deref().is_some_and(|t| t.trim().is_empty()) {
            return Err("--token / SEASIM_TOKEN is set but empty".into());
        }
        for o in &self.cors_origins {
            let o = o.trim();
            if o != "*" && !(o.starts_with("http://") || o.starts_with("https://")) {
                return Err(format!(
                    "--cors-origins: `{o}` is not `*` or an origin like https://host:port"
                ));
            }
        }
        Ok(())
    }

    /// A lease's length (ms).
    pub fn lease_ms(&self) -> i64 {
        (self.lease_s * 1000.0) as i64
    }

    /// How often a running attempt renews its lease and reads cancellation requests: a third of
    /// the lease, at most every second, so a cancel reaches the worker within a second.
    pub fn heartbeat_period(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64((self.lease_s / 3.0).min(1.0))
    }

    /// How often a process reaps expired leases: a quarter of the lease, so a dead worker's job is
    /// back in the queue at most 1.25 leases after its last heartbeat.
    pub fn reap_period(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.lease_s / 4.0)
    }

    /// The number of workers to start (none for `--role api`).
    pub fn worker_count(&self) -> usize {
        if !self.role.runs_workers() {
            return 0;
        }
        self.workers
            .unwrap_or_else(|| {
                std::thread::available_parallelism().map_or(2, std::num::NonZero::get)
            })
            .max(1)
    }

    /// The simulation threads' priority.
    pub fn worker_priority(&self) -> Priority {
        Priority {
            policy: self.worker_policy,
            nice: self.worker_nice,
        }
    }

    /// The SQLite file.
    pub fn db_path(&self) -> PathBuf {
        self.db
            .clone()
            .unwrap_or_else(|| self.data_dir.join("seasim.db"))
    }

    /// Where a job's `.rrd` recording is written.
    pub fn recording_path(&self, id: uuid::Uuid) -> PathBuf {
        self.data_dir.join(format!("{id}.rrd"))
    }

    /// Scenario limits from the configuration.
    pub fn limits(&self) -> seasim_api::Limits {
        seasim_api::Limits {
            max_duration_s: self.max_duration_s,
            max_steps: self.max_steps,
            ..seasim_api::Limits::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn api_and_worker_roles_need_a_postgres_url() {
        let mut c = Config::local(PathBuf::from("d"));
        assert_eq!(c.validate(), Ok(()));
        for role in [Role::Api, Role::Worker] {
            c.role = role;
            let e = c.validate().expect_err("refused without a URL");
            assert!(
                e.starts_with(&format!(
                    "--role {} needs a PostgreSQL store",
                    role.as_str()
                )),
                "{e}"
            );
            c.database_url = Some("sqlite://x.db".into());
            let e = c.validate().expect_err("refused with a SQLite URL");
            assert!(e.contains("must be a postgres:// URL"), "{e}");
            c.database_url = Some("postgres://u@h/db".into());
            assert_eq!(c.validate(), Ok(()));
            c.database_url = None;
        }
        c.role = Role::All;
        c.lease_s = 0.5;
        assert!(c.validate().expect_err("short lease").contains("--lease-s"));
    }

    use std::time::Duration;

    /// A flag and a way to give it a bad value.
    type Spoil = (&'static str, fn(&mut Config));

    #[test]
    fn every_value_is_checked_at_start() {
        let cases: [Spoil; 11] = [
            ("--max-wall-s", |c| c.max_wall_s = -1.0),
            ("--max-wall-s", |c| c.max_wall_s = f64::NAN),
            ("--max-wall-s", |c| c.max_wall_s = 1e300),
            ("--request-timeout-s", |c| c.request_timeout_s = 0.0),
            ("--queue-size", |c| c.queue_size = 0),
            ("--workers", |c| c.workers = Some(0)),
            ("--token", |c| c.token = Some(" ".into())),
            ("--cors-origins", |c| c.cors_origins = vec!["evil".into()]),
            ("--retain", |c| {
                c.retain = Some(Duration::from_millis(10).into());
            }),
            ("--submit-rate", |c| c.submit_rate = Some(0)),
            ("--submit-burst", |c| c.submit_burst = 0),
        ];
        for (flag, spoil) in cases {
            let mut c = Config::local(PathBuf::from("d"));
            spoil(&mut c);
            let e = c.validate().expect_err("refused");
            assert!(e.starts_with(flag), "{flag}: {e}");
        }
    }

    #[test]
    fn an_api_process_runs_no_workers() {
        let mut c = Config::local(PathBuf::from("d"));
        c.workers = Some(3);
        assert_eq!(c.worker_count(), 3);
        c.role = Role::Api;
        assert_eq!(c.worker_count(), 0);
        c.role = Role::Worker;
        assert_eq!(c.worker_count(), 3);
    }
}
