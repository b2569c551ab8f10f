//! Durability: a server process killed with SIGKILL in the middle of its jobs, restarted on the same
//! data directory, finishes every job it had accepted.

mod common;

use common::pg::{Proc, kill_when_count};
use serde_json::Value;
use std::time::Duration;

fn start_server(data: &str) -> Proc {
    Proc::start(&["--workers", "2", "--data-dir", data])
}

#[tokio::test]
async fn sigkill_mid_run_then_restart_finishes_every_job() {
    let dir = tempfile::tempdir().expect("dir");
    let data = dir.path().to_str().expect("utf-8 path");
    let http = reqwest::Client::new();
    let server = start_server(data);
    let url = server.url.clone();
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
    // Stop the process while two jobs run (as its database says), then kill it without warning:
    // both jobs provably die in the middle of their run.
    kill_when_count(
        server,
        &dir.path().join("seasim.db"),
        "SELECT count(*) FROM jobs WHERE status = 'running'",
        2,
    )
    .await;

    let server = start_server(data);
    let url = server.url.clone();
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
