//! `seasim`: the command-line client.
//!
//! - `seasim run [SCENARIO.json]` runs a scenario locally (no server) and prints the result as JSON;
//! - `seasim bench [SCENARIO.json]` measures the engine's throughput;
//! - `seasim design FILE` runs a design search locally and prints its report as JSON;
//! - `seasim reproduce --out DIR` reruns the paper's Figs 2 and 3 and checks its claims;
//! - `seasim submit | status | watch | cancel | trace | sweep | jobs` talk to a server
//!   (`--server URL`, `SEASIM_URL`; token `--token`, `SEASIM_TOKEN`).
//!
//! Exit codes: 0 the command ran (a diverged local run is a result, not an error; a server job
//! succeeded or was accepted), 1 a local I/O failure, 2 bad input (the message names the field;
//! for server commands, the server refused the request), 3 the server could not be reached,
//! failed (5xx) or refused the token, 4 the server's job ended diverged, failed or cancelled.

mod bench;
mod design;
mod margin;
mod remote;
mod reproduce;
mod run;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Simulate an SEA-driven humanoid hip joint under backstepping sliding-mode control.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Where a server command goes: the options of the commands that talk to a server, and only of
/// those (a local command's help does not list them).
#[derive(Debug, clap::Args)]
struct ServerArgs {
    /// The server to talk to.
    #[arg(long, env = "SEASIM_URL", default_value = seasim_client::DEFAULT_URL)]
    server: String,
    /// Bearer token for a server started with `--token` or `--token-file`.
    #[arg(long, env = "SEASIM_TOKEN", hide_env_values = true)]
    token: Option<String>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a scenario locally and print its result (status and metrics) as JSON.
    Run {
        /// Scenario JSON file (`-` for standard input). Missing: the paper's scenario.
        scenario: Option<PathBuf>,
        /// Write the telemetry as CSV to this file.
        #[arg(long)]
        trace: Option<PathBuf>,
        /// Write a Rerun recording (`.rrd`) of the run to this file.
        #[arg(long)]
        rrd: Option<PathBuf>,
        /// Indent the JSON output.
        #[arg(long)]
        pretty: bool,
    },
    /// Measure engine throughput on a scenario (default: the paper's 6 s run) and print JSON.
    Bench {
        /// Scenario JSON file. Missing: the paper's scenario.
        scenario: Option<PathBuf>,
        /// Timed repetitions (after one warm-up run); the report gives the median.
        #[arg(long, default_value_t = 5)]
        repeat: u32,
        /// Run with this solver at its defaults instead of the scenario's own.
        #[arg(long, value_enum)]
        solver: Option<bench::SolverChoice>,
    },
    /// Find the largest scale of one disturbance's amplitude that a scenario takes: the run must
    /// not diverge and its largest error after the transient must stay within the tolerance.
    /// Prints `{margin, bracket, runs}` as JSON.
    Margin {
        /// Scenario JSON file (`-` for standard input).
        scenario: PathBuf,
        /// The disturbance to scale: its index in the scenario's `disturbances` (from 0).
        #[arg(long)]
        disturbance: usize,
        /// Largest error after the transient a run may have (rad).
        #[arg(long)]
        tolerance_rad: f64,
        /// Stop when the bracket's ends are within this ratio minus 1.
        #[arg(long, default_value_t = 0.01)]
        rel_tol: f64,
        /// Largest scale tried.
        #[arg(long, default_value_t = 1000.0)]
        max_scale: f64,
        /// Indent the JSON output.
        #[arg(long)]
        pretty: bool,
    },
    /// Search a scenario's numbers (gains, periods, limits) for the design that minimises an
    /// objective over a set of cases subject to constraints, running every case locally. Prints
    /// the report (best design, its scenario, the history) as JSON and a summary on stderr.
    Design {
        /// Design JSON file (`-` for standard input).
        file: PathBuf,
        /// Write a Rerun recording (`.rrd`) of the search to this file: the objective and each
        /// parameter against the evaluations.
        #[arg(long)]
        rrd: Option<PathBuf>,
        /// Indent the JSON output.
        #[arg(long)]
        pretty: bool,
    },
    /// Rerun the paper's Fig. 2 and Fig. 3, write PNG and SVG plots and a Markdown report.
    Reproduce {
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// Submit a scenario to the server; print the job's id (or, with --wait, the job at its end).
    Submit {
        #[command(flatten)]
        at: ServerArgs,
        /// Scenario JSON file (`-` for standard input). Missing: the paper's scenario.
        scenario: Option<PathBuf>,
        /// Wait for the job to end; exit 4 unless it succeeded.
        #[arg(long)]
        wait: bool,
        /// Print the server's JSON.
        #[arg(long)]
        json: bool,
    },
    /// Show a job: status, progress and, once it ran, its metrics.
    Status {
        #[command(flatten)]
        at: ServerArgs,
        /// The job's id.
        id: String,
        /// Print the server's JSON.
        #[arg(long)]
        json: bool,
    },
    /// Follow a job live (simulated time and |e|) to its end, then show its metrics.
    Watch {
        #[command(flatten)]
        at: ServerArgs,
        /// The job's id.
        id: String,
        /// Print the server's JSON of the ended job.
        #[arg(long)]
        json: bool,
    },
    /// Cancel a queued or running job.
    Cancel {
        #[command(flatten)]
        at: ServerArgs,
        /// The job's id.
        id: String,
        /// Print the server's JSON.
        #[arg(long)]
        json: bool,
    },
    /// Save a job's telemetry as CSV.
    Trace {
        #[command(flatten)]
        at: ServerArgs,
        /// The job's id.
        id: String,
        /// The CSV file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Submit a sweep; with --wait, follow its points and show its best rows.
    Sweep {
        #[command(flatten)]
        at: ServerArgs,
        /// Sweep JSON file (`-` for standard input).
        file: PathBuf,
        /// Wait for every point to end.
        #[arg(long)]
        wait: bool,
        /// Sort the rows by this metric.
        #[arg(long, default_value = remote::DEFAULT_SORT)]
        sort: String,
        /// Largest first.
        #[arg(long)]
        desc: bool,
        /// Rows shown.
        #[arg(long, default_value_t = 10)]
        top: usize,
        /// Print the server's JSON.
        #[arg(long)]
        json: bool,
    },
    /// List the newest jobs.
    Jobs {
        #[command(flatten)]
        at: ServerArgs,
        /// Only jobs with this status (queued, running, succeeded, diverged, failed, cancelled).
        #[arg(long)]
        status: Option<String>,
        /// How many (1-1000).
        #[arg(long, default_value_t = 20)]
        limit: u32,
        /// Print the server's JSON.
        #[arg(long)]
        json: bool,
    },
}

/// A CLI failure with its exit code.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input: exit 2.
    #[error("invalid scenario: {0}")]
    Input(#[from] seasim_api::FieldError),
    /// A design request that cannot be accepted: exit 2.
    #[error("invalid design: {0}")]
    Design(seasim_api::FieldError),
    /// A file could not be read or written: exit 1.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        source: std::io::Error,
    },
    /// A command-line value that cannot be used (a job id that is not a UUID): exit 2.
    #[error("{0}")]
    Usage(String),
    /// The server refused the request (4xx): exit 2.
    #[error("{0}")]
    Refused(String),
    /// The server could not be reached, failed or refused the token: exit 3.
    #[error("{0}")]
    Server(String),
    /// The server's job ended without succeeding: exit 4.
    #[error("job {id} ended {status}{}", .message.as_deref().map_or(String::new(), |m| format!(": {m}")))]
    JobEnded {
        /// The job.
        id: uuid::Uuid,
        /// How it ended.
        status: seasim_api::JobStatus,
        /// Why, when the server says.
        message: Option<String>,
    },
    /// Anything else that stops the command: exit 1.
    #[error("{0}")]
    Other(String),
}

impl CliError {
    fn exit_code(&self) -> u8 {
        match self {
            CliError::Input(_)
            | CliError::Design(_)
            | CliError::Usage(_)
            | CliError::Refused(_) => 2,
            CliError::Server(_) => 3,
            CliError::JobEnded { .. } => 4,
            CliError::Io { .. } | CliError::Other(_) => 1,
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        CliError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Run a server command.
fn remote_command(command: Command) -> Result<(), CliError> {
    use remote::Remote;
    let (at, cmd, json) = match &command {
        Command::Submit {
            at,
            scenario,
            wait,
            json,
        } => (
            at,
            Remote::Submit {
                file: scenario.as_deref(),
                wait: *wait,
            },
            *json,
        ),
        Command::Status { at, id, json } => (at, Remote::Status(id), *json),
        Command::Watch { at, id, json } => (at, Remote::Watch(id), *json),
        Command::Cancel { at, id, json } => (at, Remote::Cancel(id), *json),
        Command::Trace { at, id, out } => (at, Remote::Trace { id, out }, false),
        Command::Sweep {
            at,
            file,
            wait,
            sort,
            desc,
            top,
            json,
        } => (
            at,
            Remote::Sweep {
                file,
                wait: *wait,
                sort: Some(sort),
                desc: *desc,
                top: *top,
            },
            *json,
        ),
        Command::Jobs {
            at,
            status,
            limit,
            json,
        } => (
            at,
            Remote::Jobs {
                status: status.as_deref(),
                limit: *limit,
            },
            *json,
        ),
        Command::Run { .. }
        | Command::Bench { .. }
        | Command::Margin { .. }
        | Command::Design { .. }
        | Command::Reproduce { .. } => {
            return Err(CliError::Other("not a server command".into()));
        }
    };
    let client = seasim_client::Client::new(&at.server, at.token.clone())
        .map_err(|e| CliError::Usage(format!("--server: {e}")))?;
    remote::run(&client, cmd, json)
}

fn main() -> ExitCode {
    // Output piped into a reader that stops early (`| head`) ends the command quietly, as it does
    // any Unix tool, instead of a panic on the failed write.
    sigpipe::reset();
    let cli = Cli::parse();
    let res = match cli.command {
        Command::Run {
            scenario,
            trace,
            rrd,
            pretty,
        } => run::run(
            scenario.as_deref(),
            trace.as_deref(),
            rrd.as_deref(),
            pretty,
        ),
        Command::Bench {
            scenario,
            repeat,
            solver,
        } => bench::bench(scenario.as_deref(), repeat, solver),
        Command::Reproduce { out } => reproduce::reproduce(&out),
        Command::Design { file, rrd, pretty } => design::design(&file, rrd.as_deref(), pretty),
        Command::Margin {
            scenario,
            disturbance,
            tolerance_rad,
            rel_tol,
            max_scale,
            pretty,
        } => margin::margin(
            &scenario,
            seasim_api::margin::MarginSpec {
                disturbance,
                tolerance_rad,
                rel_tol,
                max_scale,
            },
            pretty,
        ),
        command => remote_command(command),
    };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("seasim: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
