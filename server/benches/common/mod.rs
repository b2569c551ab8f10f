//! What the benchmarks share: the server binary as a process, environment settings, `main`.

#![allow(dead_code)]

use std::future::Future;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitCode, Stdio};

/// A benchmark's error: a message.
pub type BenchResult<T> = Result<T, String>;

/// A server process, killed when dropped.
pub struct Proc {
    /// The process.
    pub child: Child,
    /// Its base URL, from its first line of output.
    pub url: String,
}

impl Proc {
    /// Start the server binary on loopback port 0 with `args`.
    pub fn start(args: &[&str]) -> BenchResult<Self> {
        let mut child = Command::new(env!("CARGO_BIN_EXE_seasim-server"))
            .args(["--addr", "127.0.0.1:0"])
            .args(args)
            .env("RUST_LOG", "error")
            .env_remove("DATABASE_URL")
            .stdout(Stdio::piped())
            .spawn()
            .map_err(|e| format!("starting seasim-server: {e}"))?;
        let mut out = BufReader::new(child.stdout.take().ok_or("no stdout")?);
        let mut line = String::new();
        out.read_line(&mut line).map_err(|e| e.to_string())?;
        std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
        let url = line
            .trim()
            .strip_prefix("seasim-server listening on ")
            .ok_or_else(|| format!("unexpected first line {line:?}"))?
            .to_string();
        Ok(Self { child, url })
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The value of environment variable `name`, or `default` when it is unset.
pub fn env_or<T: std::str::FromStr>(name: &str, default: T) -> BenchResult<T>
where
    T::Err: std::fmt::Display,
{
    match std::env::var(name) {
        Ok(v) => v.trim().parse().map_err(|e| format!("{name}={v}: {e}")),
        Err(_) => Ok(default),
    }
}

/// A benchmark's `main`: run `run` on the runtime `rt` builds, print its JSON report on stdout,
/// and exit non-zero when it failed or its report says it did not pass.
pub fn main_with(
    name: &str,
    mut rt: tokio::runtime::Builder,
    run: impl Future<Output = BenchResult<(serde_json::Value, bool)>>,
) -> ExitCode {
    let rt = match rt.enable_all().build() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("{name}: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(run) {
        Ok((report, passed)) => {
            println!(
                "{}",
                serde_json::to_string_pretty(&report).unwrap_or_default()
            );
            if passed {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("{name}: error: {e}");
            ExitCode::FAILURE
        }
    }
}
