//! `seasim-server`: the seasim HTTP/WebSocket service.
//!
//! `seasim-server` serves until SIGTERM or Ctrl-C; `seasim-server demo` starts the server, runs the
//! paper's scenario through its HTTP API end to end, prints the metrics and stops.

use clap::parser::ValueSource;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use seasim_client::Client;
use seasim_server::{Config, engine_runner, start};
use std::process::ExitCode;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(
    name = "seasim-server",
    version,
    about = "Simulation service for an SEA-driven humanoid hip joint"
)]
struct Cli {
    #[command(flatten)]
    config: Config,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Start the server, submit the paper's scenario over HTTP, wait, print its result, stop.
    /// It talks only to itself: it listens on a free loopback port unless `--addr` is given.
    Demo,
    /// Ask the server at `--addr` (0.0.0.0 read as 127.0.0.1) whether it is alive: exit 0 if
    /// `/healthz` answers 200, 1 otherwise. For container health checks.
    Healthcheck,
}

/// Exit 0 if the server at `addr` answers `/healthz` with 200.
async fn healthcheck(mut addr: std::net::SocketAddr) -> ExitCode {
    if addr.ip().is_unspecified() {
        addr.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
    }
    let healthy = match Client::new(&format!("http://{addr}"), None) {
        Ok(c) => tokio::time::timeout(Duration::from_secs(5), c.healthy())
            .await
            .unwrap_or(false),
        Err(_) => false,
    };
    if healthy {
        ExitCode::SUCCESS
    } else {
        eprintln!("seasim-server healthcheck: http://{addr}/healthz did not answer 200");
        ExitCode::from(1)
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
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
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,tower_http=warn,sqlx=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let matches = Cli::command().get_matches();
    let mut cli = match Cli::from_arg_matches(&matches) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    if let Some(Command::Healthcheck) = cli.command {
        return healthcheck(cli.config.addr).await;
    }
    if matches!(cli.command, Some(Command::Demo))
        && matches.value_source("addr") == Some(ValueSource::DefaultValue)
    {
        cli.config.addr = std::net::SocketAddr::from(([127, 0, 0, 1], 0));
    }
    let server = match start(cli.config, engine_runner()).await {
        Ok(s) => s,
        Err(e) => {
            eprintln!("seasim-server: {e}");
            return ExitCode::from(1);
        }
    };
    let code = match cli.command {
        Some(Command::Demo) => match demo(&server.url()).await {
            Ok(result) => {
                println!("{result}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("seasim-server demo: {e}");
                ExitCode::from(1)
            }
        },
        Some(Command::Healthcheck) => ExitCode::SUCCESS,
        None => {
            // One machine-readable line on stdout: scripts and tests read the address from it.
            println!("seasim-server listening on {}", server.url());
            if let Some(hub) = server.state.viz.hub_url() {
                println!("rerun hub at {hub}");
            }
            shutdown_signal().await;
            tracing::info!("shutting down");
            ExitCode::SUCCESS
        }
    };
    server.shutdown().await;
    code
}
