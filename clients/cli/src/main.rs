//! `seasim`: the command-line client.
//!
//! - `seasim run [SCENARIO.json]` runs a scenario locally (no server) and prints the result as JSON;
//! - `seasim bench [SCENARIO.json]` measures the engine's throughput;
//! - `seasim reproduce --out DIR` reruns the paper's Figs 2 and 3 and checks its claims.
//!
//! Exit codes: 0 the command ran (a diverged run is a result, not an error), 1 an I/O failure,
//! 2 bad input (the message names the field).

mod bench;
mod reproduce;
mod run;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(
    name = "seasim",
    version,
    about = "Simulate an SEA-driven humanoid hip joint under backstepping sliding-mode control"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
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
    },
    /// Rerun the paper's Fig. 2 and Fig. 3, write PNG and SVG plots and a Markdown report.
    Reproduce {
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
}

/// A CLI failure with its exit code.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input: exit 2.
    #[error("invalid scenario: {0}")]
    Input(#[from] seasim_api::FieldError),
    /// A file could not be read or written: exit 1.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        source: std::io::Error,
    },
    /// Anything else that stops the command: exit 1.
    #[error("{0}")]
    Other(String),
}

impl CliError {
    fn exit_code(&self) -> u8 {
        match self {
            CliError::Input(_) => 2,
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

fn main() -> ExitCode {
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
        Command::Bench { scenario, repeat } => bench::bench(scenario.as_deref(), repeat),
        Command::Reproduce { out } => reproduce::reproduce(&out),
    };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("seasim: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
