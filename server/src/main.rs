//! `seasim-server`: the seasim HTTP/WebSocket service.
//!
//! `seasim-server` serves until SIGTERM or Ctrl-C; `seasim-server healthcheck` asks a running one
//! whether it is alive. (`seasim-demo` runs the paper's scenario through a server of its own.)

use clap::{Parser, Subcommand};
use seasim_server::{Config, engine_runner, start};
use std::process::ExitCode;
use std::time::Duration;

/// Simulation service for an SEA-driven humanoid hip joint.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    config: Config,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Ask the server at `--addr` (0.0.0.0 read as 127.0.0.1) whether it is alive: exit 0 if
    /// `/healthz` answers 200, 1 otherwise. For container health checks.
    Healthcheck,
}

/// Exit 0 if the server at `addr` answers `/healthz` with 200.
async fn healthcheck(mut addr: std::net::SocketAddr) -> ExitCode {
    if addr.ip().is_unspecified() {
        addr.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
    }
    let healthy = match reqwest::Client::builder()
        .timeout(Duration::from_secs(5))
        .build()
    {
        Ok(c) => c
            .get(format!("http://{addr}/healthz"))
            .send()
            .await
            .is_ok_and(|r| r.status() == reqwest::StatusCode::OK),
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
        () = ctrl_c => {}
        () = term => {}
    }
}

#[tokio::main]
async fn main() -> ExitCode {
    seasim_server::init_logging();
    let cli = Cli::parse();
    if let Some(Command::Healthcheck) = cli.command {
        return healthcheck(cli.config.addr).await;
    }
    let server = match start(cli.config, engine_runner()).await {
        Ok(s) => s,
        Err(e) => {
            eprintln!("seasim-server: {e}");
            return ExitCode::from(1);
        }
    };
    // One machine-readable line on stdout: scripts and tests read the address from it.
    println!("seasim-server listening on {}", server.url());
    if let Some(hub) = server.state.viz.hub_url() {
        println!("rerun hub at {hub}");
    }
    shutdown_signal().await;
    tracing::info!("shutting down");
    server.shutdown().await;
    ExitCode::SUCCESS
}
