//! `seasim-demo`: the README's main job. It starts a seasim server in this process on the embedded
//! default store (SQLite under `--data-dir`), submits the paper's scenario to it over HTTP with
//! the Rust client, waits, prints the result as JSON and stops the server.
//!
//! It talks only to itself: the server listens on a free loopback port unless `--addr` is given,
//! so a server already on 8080 does not stop it. Every server flag applies (`--workers`,
//! `--data-dir`, `--rerun-url`, ...).

use clap::parser::ValueSource;
use clap::{CommandFactory, FromArgMatches, Parser};
use seasim_client::Client;
use seasim_server::{Config, engine_runner, start};
use std::process::ExitCode;

/// Run the paper's scenario through a seasim server of its own, end to end.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    config: Config,
}

/// Submit the paper's scenario to the server at `base` and wait for it; its result as JSON.
async fn demo(base: &str) -> Result<String, String> {
    let client = Client::new(base, None).map_err(|e| e.to_string())?;
    let id = client
        .submit("{}".into())
        .await
        .map_err(|e| e.to_string())?
        .value
        .id;
    eprintln!("submitted the paper's scenario as job {id}");
    let mut last = -1.0;
    let job = client
        .wait_job(id, |j| {
            if j.progress - last >= 0.25 || j.status.is_final() {
                eprintln!("job {id}: {} {:.0} %", j.status, j.progress * 100.0);
                last = j.progress;
            }
        })
        .await
        .map_err(|e| e.to_string())?;
    serde_json::to_string_pretty(&job.value.result).map_err(|e| e.to_string())
}

#[tokio::main]
async fn main() -> ExitCode {
    seasim_server::init_logging();
    let matches = Cli::command().get_matches();
    let mut cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    if matches.value_source("addr") == Some(ValueSource::DefaultValue) {
        cli.config.addr = std::net::SocketAddr::from(([127, 0, 0, 1], 0));
    }
    let server = match start(cli.config, engine_runner()).await {
        Ok(s) => s,
        Err(e) => {
            eprintln!("seasim-demo: {e}");
            return ExitCode::from(1);
        }
    };
    let code = match demo(&server.url()).await {
        Ok(result) => {
            println!("{result}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("seasim-demo: {e}");
            ExitCode::from(1)
        }
    };
    server.shutdown().await;
    code
}
