//! Durability: a server process killed with SIGKILL in the middle of its jobs, restarted on the same
//! data directory, finishes every job it had accepted.

mod common;

use common::pg::DataDir;
use common::{job_ended, submit_at, until};

#[tokio::test]
async fn sigkill_mid_run_then_restart_finishes_every_job() {
    let data = DataDir::new("2");
    let http = reqwest::Client::new();
    let server = data.start();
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
        ids.push(submit_at(&http, &server.url, s).await);
    }
    // Stop the process while two jobs run (as its database says), then kill it without warning:
    // both jobs provably die in the middle of their run.
    data.kill_when_count(
        server,
        "SELECT count(*) FROM jobs WHERE status = 'running'",
        2,
    )
    .await;

    let server = data.start();
    let mut reruns = 0;
    for (id, scenario) in ids.iter().zip(&scenarios) {
        let job = until(
            &http,
            &format!("{}/v1/jobs/{id}", server.url),
            120,
            job_ended,
        )
        .await;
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
