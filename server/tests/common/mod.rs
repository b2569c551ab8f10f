//! Test helpers: a real server on a loopback port 0 with its own temporary data directory.

#![allow(dead_code)]

pub mod pg;

use seasim_server::store::{Completion, JobStatus, NewJob, Store};
use seasim_server::{Config, Runner, RunningServer, engine_runner, start};
use serde_json::Value;
use std::time::Duration;

/// A running test server; shut it down with [`TestApp::stop`] (the data directory goes with it).
pub struct TestApp {
    pub server: RunningServer,
    pub url: String,
    pub http: reqwest::Client,
    pub dir: tempfile::TempDir,
}

/// Start a server with defaults (2 workers).
pub async fn spawn_app() -> TestApp {
    spawn_app_with(|_| {}, engine_runner()).await
}

/// Start a server with a tweaked configuration and runner.
pub async fn spawn_app_with(tweak: impl FnOnce(&mut Config), runner: Runner) -> TestApp {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut cfg = Config::local(dir.path().to_path_buf());
    cfg.workers = Some(2);
    tweak(&mut cfg);
    let server = start(cfg, runner).await.expect("server starts");
    let url = server.url();
    TestApp {
        server,
        url,
        http: reqwest::Client::new(),
        dir,
    }
}

impl TestApp {
    pub async fn stop(self) {
        self.server.shutdown().await;
    }

    pub async fn post(&self, path: &str, body: &str) -> reqwest::Response {
        self.http
            .post(format!("{}{path}", self.url))
            .header("content-type", "application/json")
            .body(body.to_string())
            .send()
            .await
            .expect("request")
    }

    pub async fn get_json(&self, path: &str) -> (u16, Value) {
        let (status, body) = self.get_bytes(path).await;
        (status, serde_json::from_slice(&body).expect("json body"))
    }

    /// GET `path`: status and raw body.
    pub async fn get_bytes(&self, path: &str) -> (u16, Vec<u8>) {
        let r = self
            .http
            .get(format!("{}{path}", self.url))
            .send()
            .await
            .expect("request");
        let status = r.status().as_u16();
        (status, r.bytes().await.expect("body").to_vec())
    }

    /// DELETE `path`: status and JSON body.
    pub async fn delete(&self, path: &str) -> (u16, Value) {
        let r = self
            .http
            .delete(format!("{}{path}", self.url))
            .send()
            .await
            .expect("request");
        let status = r.status().as_u16();
        (status, r.json().await.expect("json body"))
    }

    /// Submit a scenario; returns the job id.
    pub async fn submit(&self, scenario: &str) -> String {
        let r = self.post("/v1/jobs", scenario).await;
        assert_eq!(r.status().as_u16(), 202, "submission accepted");
        let v: Value = r.json().await.expect("json");
        v["id"].as_str().expect("id").to_string()
    }

    /// Poll a job until it runs (panics after 60 s): for tests that act on a running job, whose
    /// scenario must then be long enough not to end in between.
    pub async fn wait_running(&self, id: &str) {
        for _ in 0..6000 {
            let (_, v) = self.get_json(&format!("/v1/jobs/{id}")).await;
            match v["status"].as_str() {
                Some("running") => return,
                Some("queued") => tokio::time::sleep(Duration::from_millis(10)).await,
                _ => panic!("job {id} ended before it was seen running: {v}"),
            }
        }
        panic!("job {id} did not start in 60 s");
    }

    /// Poll a job until it ends; returns its view.
    pub async fn wait(&self, id: &str) -> Value {
        for _ in 0..6000 {
            let (code, v) = self.get_json(&format!("/v1/jobs/{id}")).await;
            assert_eq!(code, 200);
            if !matches!(v["status"].as_str(), Some("queued") | Some("running")) {
                return v;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        panic!("job {id} did not end in 60 s");
    }
}

/// GET `url` until its JSON answer satisfies `done`, or panic after `secs`.
pub async fn until(
    http: &reqwest::Client,
    url: &str,
    secs: u64,
    done: impl Fn(&Value) -> bool,
) -> Value {
    let t = std::time::Instant::now();
    loop {
        let v: Value = http
            .get(url)
            .send()
            .await
            .expect("request")
            .json()
            .await
            .expect("json");
        if done(&v) {
            return v;
        }
        assert!(
            t.elapsed().as_secs() < secs,
            "{url}: not done in {secs} s: {v}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// The result `seasim run` gives for a scenario, as JSON.
pub fn local_result(scenario: &str) -> Value {
    let spec = seasim_api::parse_scenario(scenario).expect("parses");
    let c = spec.compile().expect("compiles");
    let out = sim_engine::simulate(&c.scenario, &mut ()).expect("runs");
    serde_json::to_value(seasim_api::RunResult::from_outcome(&out, c.fit.as_ref())).expect("json")
}

/// Insert a job and end it `succeeded` at `finished_ms` with `trace`, through the store's own
/// claim and end (the store must have no other job queued); returns its id.
pub async fn ended_job(store: &dyn Store, trace: &[u8], finished_ms: i64) -> uuid::Uuid {
    ended_job_with(store, trace, Default::default(), finished_ms).await
}

/// [`ended_job`] with a trace of `layout`.
pub async fn ended_job_with(
    store: &dyn Store,
    trace: &[u8],
    layout: seasim_server::trace::Layout,
    finished_ms: i64,
) -> uuid::Uuid {
    let id = uuid::Uuid::new_v4();
    let job = NewJob {
        id,
        name: None,
        scenario: r#"{"duration_s": 0.1}"#.into(),
        sweep_id: None,
        created_ms: 1,
    };
    store.insert_jobs(&[job]).await.expect("insert");
    let claimed = store
        .claim_next("w", 600_000)
        .await
        .expect("claim")
        .expect("job");
    assert_eq!(claimed.job.id, id, "no other job queued");
    let end = Completion {
        status: JobStatus::Succeeded,
        progress: 1.0,
        result: Some("{}"),
        error: None,
        trace: Some(trace),
        layout,
        finished_ms,
    };
    assert!(
        store
            .complete(&claimed.lease, &end)
            .await
            .expect("complete")
    );
    id
}

/// A sweep's counts (`GET /v1/sweeps/{id}?rows=false`) agree with its whole view, and have no
/// rows.
pub fn assert_counts_match(counts: &serde_json::Value, view: &serde_json::Value) {
    for field in [
        "name",
        "axes",
        "points",
        "unique_points",
        "done",
        "progress",
        "by_status",
    ] {
        assert_eq!(counts[field], view[field], "{field}: {counts}");
    }
    assert_eq!(counts["rows"], serde_json::json!([]), "{counts}");
}
