//! The `seasim-server` binary as a process on loopback port 0, killed when dropped. The tests
//! (through `common`) and the benchmarks (through `#[path]` in `benches/common`) share this file.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// A `seasim-server` process, killed when dropped.
pub struct Proc {
    /// The process.
    pub child: Child,
    /// Its base URL, from its first line of output.
    pub url: String,
}

impl Proc {
    /// Start the server binary on loopback port 0 with `args`, logging errors only and with no
    /// `DATABASE_URL` from the environment; the error says why it did not start. Its stderr is
    /// this process's; its stdout after the first line is drained for its life.
    pub fn start(args: &[&str]) -> Result<Self, String> {
        let mut child = Command::new(env!("CARGO_BIN_EXE_seasim-server"))
            .args(["--addr", "127.0.0.1:0"])
            .args(args)
            .env("RUST_LOG", "error")
            .env_remove("DATABASE_URL")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| format!("starting seasim-server: {e}"))?;
        let mut out = BufReader::new(child.stdout.take().ok_or("no stdout")?);
        let mut line = String::new();
        out.read_line(&mut line).map_err(|e| e.to_string())?;
        // Keep the pipe open (and drained) for the process's life.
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
