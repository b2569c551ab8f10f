//! Test helpers: a real server on a loopback port 0 with its own temporary data directory.

#![allow(dead_code)]

pub mod pg;
mod server_process;

use seasim_server::store::sqlite::SqliteStore;
use seasim_server::store::{Completion, JobStatus, NewJob, Store};
use seasim_server::{Config, Runner, RunningServer, engine_runner, start, start_with_store};
use serde_json::Value;
use std::future::Future;
use std::sync::Arc;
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
    let server = start(config_in(&dir, tweak), runner)
        .await
        .expect("server starts");
    TestApp::on(server, dir)
}

/// Start a server on the data directory `dir` with its jobs in `store` (one the test filled or
/// wraps), the engine's runner and a tweaked configuration.
pub async fn spawn_app_on_store(
    dir: tempfile::TempDir,
    store: Arc<dyn Store>,
    tweak: impl FnOnce(&mut Config),
) -> TestApp {
    let server = start_with_store(config_in(&dir, tweak), engine_runner(), store)
        .await
        .expect("server starts");
    TestApp::on(server, dir)
}

/// The configuration of a test server on `dir`: the local defaults with 2 workers, then `tweak`.
fn config_in(dir: &tempfile::TempDir, tweak: impl FnOnce(&mut Config)) -> Config {
    let mut cfg = Config::local(dir.path().to_path_buf());
    cfg.workers = Some(2);
    tweak(&mut cfg);
    cfg
}

/// A fresh embedded store in the file `name` of a temporary directory, which goes when the
/// returned guard is dropped.
pub async fn sqlite_store(name: &str) -> (tempfile::TempDir, Arc<SqliteStore>) {
    let dir = tempfile::tempdir().expect("dir");
    let store = SqliteStore::open(&dir.path().join(name))
        .await
        .expect("store");
    (dir, Arc::new(store))
}

/// Run `check` on a fresh embedded store, removed after it.
pub async fn with_sqlite_store<F: Future<Output = ()>>(check: impl FnOnce(Arc<dyn Store>) -> F) {
    let (_dir, store) = sqlite_store("s.db").await;
    check(store).await;
}

impl TestApp {
    fn on(server: RunningServer, dir: tempfile::TempDir) -> Self {
        let url = server.url();
        TestApp {
            server,
            url,
            http: reqwest::Client::new(),
            dir,
        }
    }

    pub async fn stop(self) {
        self.server.shutdown().await;
    }

    /// Shut the server down gracefully and start another on the same data directory, its
    /// configuration made as [`spawn_app_with`] makes it.
    pub async fn restart(self, tweak: impl FnOnce(&mut Config), runner: Runner) -> TestApp {
        let TestApp { server, dir, .. } = self;
        server.shutdown().await;
        let server = start(config_in(&dir, tweak), runner)
            .await
            .expect("server restarts");
        TestApp::on(server, dir)
    }

    pub async fn post(&self, path: &str, body: &str) -> reqwest::Response {
        post_at(&self.http, &format!("{}{path}", self.url), body).await
    }

    /// Send a `method` request for `path` with no body.
    async fn send(&self, method: reqwest::Method, path: &str) -> reqwest::Response {
        self.http
            .request(method, format!("{}{path}", self.url))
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
        let r = self.send(reqwest::Method::GET, path).await;
        let status = r.status().as_u16();
        (status, r.bytes().await.expect("body").to_vec())
    }

    /// GET `path`: the body as text, whatever the status.
    pub async fn get_text(&self, path: &str) -> String {
        let r = self.send(reqwest::Method::GET, path).await;
        r.text().await.expect("text")
    }

    /// GET `path` asking for the media type `accept`: the body as text, whatever the status.
    pub async fn get_text_accepting(&self, path: &str, accept: &str) -> String {
        self.http
            .get(format!("{}{path}", self.url))
            .header("accept", accept)
            .send()
            .await
            .expect("request")
            .text()
            .await
            .expect("text")
    }

    /// DELETE `path`: status and JSON body.
    pub async fn delete(&self, path: &str) -> (u16, Value) {
        let r = self.send(reqwest::Method::DELETE, path).await;
        let status = r.status().as_u16();
        (status, r.json().await.expect("json body"))
    }

    /// Submit a scenario; returns the job id.
    pub async fn submit(&self, scenario: &str) -> String {
        submit_at(&self.http, &self.url, scenario).await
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
            if job_ended(&v) {
                return v;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        panic!("job {id} did not end in 60 s");
    }

    /// Cancel the running search at `path` (`/v1/designs/ID`, `/v1/margins/ID`): it answers
    /// cancelled by a user, and a second cancel is refused (409).
    pub async fn cancel_search(&self, path: &str) {
        let (code, v) = self.delete(path).await;
        assert_eq!(code, 200, "{v}");
        assert_eq!(v["status"], "cancelled");
        assert_eq!(v["error"], "cancelled by a user");
        let (code, _) = self.delete(path).await;
        assert_eq!(code, 409);
    }

    /// The job `job` of the search at `search_path` is not purged alone: the refusal (409) names
    /// the purge of its search.
    pub async fn assert_purged_only_with_its_search(&self, job: &str, search_path: &str) {
        let (code, e) = self.delete(&format!("/v1/jobs/{job}?purge=true")).await;
        assert_eq!(code, 409, "{e}");
        assert!(
            e["message"]
                .as_str()
                .is_some_and(|m| m.contains(&format!("DELETE {search_path}?purge=true"))),
            "{e}"
        );
    }

    /// The ids of the server's jobs, which are `n`, once each has ended cancelled; 300 ms on
    /// there is still no other. For a cancelled search, whose jobs these are: it adds none after.
    pub async fn assert_all_jobs_cancelled(&self, n: u64) -> Vec<String> {
        let (_, jobs) = self.get_json("/v1/jobs").await;
        assert_eq!(jobs["total"], n, "{jobs}");
        let ids: Vec<String> = jobs["jobs"]
            .as_array()
            .expect("jobs")
            .iter()
            .map(|j| j["id"].as_str().expect("id").to_string())
            .collect();
        for job in &ids {
            assert_eq!(self.wait(job).await["status"], "cancelled");
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        let (_, jobs) = self.get_json("/v1/jobs").await;
        assert_eq!(jobs["total"], n, "no job after the cancel: {jobs}");
        ids
    }

    /// Purge the ended search at `path`, whose jobs are `jobs`: it answers 200, and neither it
    /// nor its jobs are found after.
    pub async fn purge_search(&self, path: &str, jobs: &[String]) {
        let (code, v) = self.delete(&format!("{path}?purge=true")).await;
        assert_eq!(code, 200, "{v}");
        let (code, _) = self.get_json(path).await;
        assert_eq!(code, 404);
        for job in jobs {
            let (code, _) = self.get_json(&format!("/v1/jobs/{job}")).await;
            assert_eq!(code, 404);
        }
    }
}

/// A request a search collection refuses: the JSON pointer of a member of a valid request, the
/// value it is set to, the status the request gets and the field its error names.
pub type Refusal<'a> = (&'a str, Value, u16, &'a str);

/// On a fresh server, post to the search collection `collection` (`/v1/designs`, `/v1/margins`)
/// the valid request `request` edited as each of `cases` says, then `request` without its member
/// `required`: each is refused with its status (400 without `required`), a message and its field
/// (none without `required`). Then nothing was queued, and an unknown id and one that is no UUID
/// are not found.
pub async fn assert_search_refusals(
    collection: &str,
    request: &Value,
    required: &str,
    cases: &[Refusal<'_>],
) {
    let app = spawn_app().await;
    let edited = cases.iter().map(|(at, value, code, field)| {
        (set_at(request.clone(), at, value.clone()), *code, *field)
    });
    for (body, code, field) in edited.chain([(without(request.clone(), required), 400, "")]) {
        let r = app.post(collection, &body.to_string()).await;
        assert_eq!(r.status().as_u16(), code, "{body}");
        let e: Value = r.json().await.expect("json");
        if !field.is_empty() {
            assert_eq!(e["field"], field, "{e}");
        }
        assert!(e["message"].as_str().is_some_and(|m| !m.is_empty()), "{e}");
    }
    // Nothing was queued.
    let (_, jobs) = app.get_json("/v1/jobs").await;
    assert_eq!(jobs["total"], 0, "{jobs}");
    let (code, _) = app
        .get_json(&format!(
            "{collection}/00000000-0000-0000-0000-000000000000"
        ))
        .await;
    assert_eq!(code, 404);
    let (code, _) = app.get_json(&format!("{collection}/not-a-uuid")).await;
    assert_eq!(code, 404);
    app.stop().await;
}

/// POST the JSON `body` to `url`.
pub async fn post_at(http: &reqwest::Client, url: &str, body: &str) -> reqwest::Response {
    http.post(url)
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .expect("request")
}

/// GET `url`: status and JSON body.
pub async fn get_json_at(http: &reqwest::Client, url: &str) -> (u16, Value) {
    let r = http.get(url).send().await.expect("request");
    (r.status().as_u16(), r.json().await.expect("json"))
}

/// Submit a scenario to the server at `base`; returns the job id.
pub async fn submit_at(http: &reqwest::Client, base: &str, scenario: &str) -> String {
    let r = post_at(http, &format!("{base}/v1/jobs"), scenario).await;
    assert_eq!(r.status().as_u16(), 202, "submission accepted");
    let v: Value = r.json().await.expect("json");
    v["id"].as_str().expect("id").to_string()
}

/// Submit a search to the server at `base` (`kind` is `designs` or `margins`): it is accepted
/// (202) and running, at the location its id names. Returns its id and the answer.
pub async fn submit_search(
    http: &reqwest::Client,
    base: &str,
    kind: &str,
    body: &Value,
) -> (String, Value) {
    let r = post_at(http, &format!("{base}/v1/{kind}"), &body.to_string()).await;
    assert_eq!(r.status().as_u16(), 202);
    let location = r.headers()["location"].to_str().expect("ascii").to_string();
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["status"], "running", "{v}");
    let id = v["id"].as_str().expect("id").to_string();
    assert_eq!(location, format!("/v1/{kind}/{id}"));
    (id, v)
}

/// Submit the search `body` (`kind` is `designs` or `margins`) to the server at `base` as
/// [`submit_search`] does, and wait (120 s at most) until its view satisfies `started`: it still
/// runs then. Returns its path (`/v1/{kind}/{id}`), its answer at submission and that view.
async fn started_search(
    http: &reqwest::Client,
    base: &str,
    kind: &str,
    body: &Value,
    started: impl Fn(&Value) -> bool,
) -> (String, Value, Value) {
    let (id, accepted) = submit_search(http, base, kind, body).await;
    let path = format!("/v1/{kind}/{id}");
    let before = until(http, &format!("{base}{path}"), 120, started).await;
    assert_eq!(before["status"], "running", "{before}");
    (path, accepted, before)
}

/// Run the search `body` (`kind` is `designs` or `margins`) on a `seasim-server` process of one
/// worker on a fresh data directory. Once its view satisfies `started` (within 120 s) it still
/// runs; the process is killed while it runs one of the search's jobs (`mid_run_sql` counts
/// them), and another on the same directory ends it (within 300 s). Returns the search's answer
/// at submission, its view before the kill and its ended view.
pub async fn search_across_a_killed_server(
    kind: &str,
    body: &Value,
    started: impl Fn(&Value) -> bool,
    mid_run_sql: &str,
) -> (Value, Value, Value) {
    let data = pg::DataDir::new("1");
    let http = reqwest::Client::new();
    let first = data.start();
    let (path, accepted, before) = started_search(&http, &first.url, kind, body, started).await;
    // Killed while the search runs one of its jobs, as the database says.
    data.kill_when_count(first, mid_run_sql, 1).await;

    let second = data.start();
    let after = until(&http, &format!("{}{path}", second.url), 300, search_ended).await;
    (accepted, before, after)
}

/// Run the search `body` (`kind` is `designs` or `margins`) on PostgreSQL, in a database of its
/// own for `test`, with an API process and a worker process of one worker. Once its view
/// satisfies `started` (within 120 s) it still runs; the worker is killed while it runs one of
/// the search's jobs (`mid_run_sql` counts the search's running jobs), and where `restart_api`
/// the API process is killed too and another takes its place. A worker process of two workers
/// ends it (within 300 s). Returns the search's answer at submission, its view before the kill
/// and its ended view; `None` when PostgreSQL tests are not enabled.
pub async fn search_across_a_killed_worker(
    test: &str,
    kind: &str,
    body: &Value,
    started: impl Fn(&Value) -> bool,
    mid_run_sql: &str,
    restart_api: bool,
) -> Option<(Value, Value, Value)> {
    let db = pg::TestDb::create(test).await?;
    let http = reqwest::Client::new();
    let mut api = db.api();
    let doomed = db.worker("1");
    let (path, accepted, before) = started_search(&http, &api.url, kind, body, started).await;
    // Killed while it runs one of the search's jobs, as the database says.
    let sql = format!("{mid_run_sql} AND j.lease_worker LIKE $1 || '%'");
    pg::kill_worker_when_count(&doomed, &db, &sql, 1).await;
    if restart_api {
        // The API process is killed too, while the search runs, and another takes its place.
        api.signal("KILL");
        api.wait();
        api = db.api();
    }
    let _spare = db.worker("2");
    let after = until(&http, &format!("{}{path}", api.url), 300, search_ended).await;
    Some((accepted, before, after))
}

/// Whether a job's view says it has ended (it is neither queued nor running).
pub fn job_ended(v: &Value) -> bool {
    !matches!(v["status"].as_str(), Some("queued" | "running"))
}

/// Whether a design or margin search's view says it has ended.
pub fn search_ended(v: &Value) -> bool {
    v["status"] != "running"
}

/// `v` with the member at the JSON pointer `pointer` set to `value`: an object's member added or
/// replaced, an array's element replaced.
pub fn set_at(mut v: Value, pointer: &str, value: Value) -> Value {
    let (parent, key) = pointer.rsplit_once('/').expect("a JSON pointer");
    match v
        .pointer_mut(parent)
        .expect("the pointer's parent is in the value")
    {
        Value::Array(items) => items[key.parse::<usize>().expect("an index")] = value,
        object => object[key] = value,
    }
    v
}

/// `v`, an object, without its member `key`.
pub fn without(mut v: Value, key: &str) -> Value {
    v.as_object_mut().expect("an object").remove(key);
    v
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

/// The default scenario for `duration_s` seconds at RK4's step: slow to simulate (about a second
/// for 20 s), for tests that act on a job while it is queued or running.
pub fn slow_scenario(duration_s: u32) -> String {
    format!(r#"{{"duration_s": {duration_s}, "solver": {{"kind": "rk4"}}}}"#)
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
    ended_job_with(
        store,
        trace,
        seasim_server::trace::Layout::default(),
        finished_ms,
    )
    .await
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
        limits: seasim_api::Limits::default(),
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
