//! Durability: a server process killed with SIGKILL in the middle of its jobs, restarted on the same
//! data directory, finishes every job it had accepted.

mod common;

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// Start the real binary; returns the child and its base URL (read from its first stdout line).
fn start_server(data: &std::path::Path) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_seasim-server"))
        .args(["--addr", "127.0.0.1:0", "--workers", "2", "--data-dir"])
        .arg(data)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("server starts");
    let stdout = child.stdout.take().expect("stdout");
    let mut line = String::new();
    BufReader::new(stdout)
        .read_line(&mut line)
        .expect("address line");
    let url = line
        .trim()
        .strip_prefix("seasim-server listening on ")
        .expect("address line format")
        .to_string();
    (child, url)
}

struct Killer(Child);
impl Drop for Killer {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test]
async fn sigkill_mid_run_then_restart_finishes_every_job() {
    let dir = tempfile::tempdir().expect("dir");
    let http = reqwest::Client::new();
    let (child, url) = start_server(dir.path());
    let mut server = Killer(child);
    let scenarios: Vec<String> = (0..6)
        .map(|i| {
            format!(
                r#"{{"duration_s": 8, "solver": {{"kind": "rk4"}}, "gains": {{"c": {}}}}}"#,
                8 + i
            )
        })
        .collect();
    let mut ids = Vec::new();
    for s in &scenarios {
        let v: Value = http
            .post(format!("{url}/v1/jobs"))
            .header("content-type", "application/json")
            .body(s.clone())
            .send()
            .await
            .expect("submit")
            .json()
            .await
            .expect("json");
        ids.push(v["id"].as_str().expect("id").to_string());
    }
    // Wait until two jobs are running, then kill the process without warning.
    for _ in 0..1000 {
        let v: Value = http
            .get(format!("{url}/v1/jobs?status=running"))
            .send()
            .await
            .expect("list")
            .json()
            .await
            .expect("json");
        if v["total"] == 2 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    server.0.kill().expect("SIGKILL");
    server.0.wait().expect("reaped");

    let (child, url) = start_server(dir.path());
    let _server = Killer(child);
    let mut reruns = 0;
    for (id, scenario) in ids.iter().zip(&scenarios) {
        let mut job = Value::Null;
        for _ in 0..6000 {
            job = http
                .get(format!("{url}/v1/jobs/{id}"))
                .send()
                .await
                .expect("get")
                .json()
                .await
                .expect("json");
            if !matches!(job["status"].as_str(), Some("queued") | Some("running")) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        assert_eq!(job["status"], "succeeded", "job {id}: {job}");
        assert_eq!(job["result"], common::local_result(scenario), "job {id}");
        if job["attempts"].as_i64() > Some(1) {
            reruns += 1;
        }
    }
    assert!(
        reruns >= 2,
        "the jobs running at the kill ran again ({reruns})"
    );
}
