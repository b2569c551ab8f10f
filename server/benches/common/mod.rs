//! What the benchmarks share: the server binary as a process, environment settings, `main`.

#![allow(dead_code)]

use std::future::Future;
use std::process::ExitCode;

/// A benchmark's error: a message.
pub type BenchResult<T> = Result<T, String>;

// The tests' own file for the server process: a bench target cannot name `tests/common` as a
// module, so it takes the file by its path.
#[path = "../../tests/common/server_process.rs"]
mod server_process;

// Not every benchmark starts the server as a process (`load` and `oversized` do not).
#[allow(unused_imports)]
pub use server_process::Proc;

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
