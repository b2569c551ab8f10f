//! Design searches on the server (`/v1/designs`): the answer equals the local search's,
//! evaluation for evaluation; the search survives a killed server (SQLite), and a killed worker and
//! a killed and restarted API process (PostgreSQL); bad input is refused by name; a search can be
//! cancelled and purged.

mod common;

use common::pg::{Proc, TestDb, kill_when_count};
use common::{spawn_app, until};
use seasim_api::Limits;
use seasim_api::design::{engine, parse_design, run_design};
use serde_json::{Value, json};
use sim_engine::Memo;
use std::time::Duration;

/// Two gains of the digital set searched over a nominal and a heavy leg, for `duration_s`, with
/// a budget of `evaluations`: CMA-ES's generations of 6 candidates, 2 jobs each.
fn request_for(duration_s: f64, evaluations: usize) -> Value {
    json!({
        "name": "heavy leg",
        "base": {"duration_s": duration_s, "metrics": {"transient_s": 0.3}, "gains": {"set": "digital"}},
        "parameters": [
            {"path": "gains.c", "range": [3, 300], "log": true},
            {"path": "gains.k2", "range": [3, 3000], "log": true}
        ],
        "cases": [{"name": "nominal"}, {"name": "heavy", "overlay": {"plant": {"m": 3.0}}}],
        "constraints": ["peak_abs_u_eq_m_s2 <= 2000"],
        "budget": {"evaluations": evaluations},
        "optimizer": {"kind": "cma-es", "seed": 4}
    })
}

fn request() -> Value {
    request_for(1.0, 19)
}

/// The report `seasim design` gives for the same request, as JSON.
fn local_report(body: &Value) -> Value {
    let design = parse_design(&body.to_string())
        .expect("parses")
        .design(&Limits::default())
        .expect("validates");
    let memo = Memo::new();
    let report = run_design(&design, engine(&memo));
    serde_json::to_value(report).expect("json")
}

/// Check an ended search of `body` against the local one, field by field, and that each
/// evaluation names one job per case.
fn assert_matches_local(view: &Value, body: &Value) {
    let local = local_report(body);
    assert_eq!(view["status"], "succeeded", "{view}");
    for field in ["parameters", "evaluations", "stopped", "best"] {
        assert_eq!(view[field], local[field], "{field}: {view}");
    }
    let mut history = view["history"].clone();
    for h in history.as_array_mut().expect("history") {
        let jobs = h
            .as_object_mut()
            .expect("entry")
            .remove("job_ids")
            .expect("each evaluation names its jobs");
        assert_eq!(jobs.as_array().map(Vec::len), Some(2), "{jobs}");
    }
    assert_eq!(history, local["history"]);
    assert_eq!(view["pending"], json!([]), "{view}");
}

async fn get(http: &reqwest::Client, url: &str) -> (u16, Value) {
    let r = http.get(url).send().await.expect("request");
    (r.status().as_u16(), r.json().await.expect("json"))
}

async fn submit(http: &reqwest::Client, base: &str, body: &Value) -> String {
    let r = http
        .post(format!("{base}/v1/designs"))
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .expect("request");
    assert_eq!(r.status().as_u16(), 202);
    let location = r.headers()["location"].to_str().expect("ascii").to_string();
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["status"], "running", "{v}");
    assert_eq!(v["cases"], json!(["nominal", "heavy"]), "{v}");
    let id = v["id"].as_str().expect("id").to_string();
    assert_eq!(location, format!("/v1/designs/{id}"));
    id
}

fn ended(v: &Value) -> bool {
    v["status"] != "running"
}

#[tokio::test]
async fn a_search_on_the_server_equals_the_local_search_evaluation_for_evaluation() {
    let app = spawn_app().await;
    let body = request();
    let id = submit(&app.http, &app.url, &body).await;
    let url = format!("{}/v1/designs/{id}", app.url);
    let view = until(&app.http, &url, 300, ended).await;
    assert_matches_local(&view, &body);
    assert_eq!(view["evaluations"], 19);
    assert_eq!(view["budget"], 19);
    assert_eq!(view["name"], "heavy leg");
    assert!(view["ended_ms"].as_i64() >= view["created_ms"].as_i64());
    // Each evaluation's jobs hold its cases' results, and are named after the search.
    let best = view["best"]["index"].as_u64().expect("best") as usize;
    let jobs = view["history"][best]["job_ids"].clone();
    for (c, job) in jobs.as_array().expect("jobs").iter().enumerate() {
        let j = app.wait(job.as_str().expect("id")).await;
        assert_eq!(
            j["result"]["metrics"], view["best"]["cases"][c]["metrics"],
            "{j}"
        );
        assert!(
            j["name"]
                .as_str()
                .is_some_and(|n| n.starts_with(&format!("heavy leg #{best} "))),
            "{j}"
        );
    }
    // The best design's scenario runs as a job, to the nominal case's metrics.
    let job = app.submit(&view["best"]["scenario"].to_string()).await;
    let j = app.wait(&job).await;
    assert_eq!(j["result"]["metrics"], view["best"]["cases"][0]["metrics"]);
    // A design's job goes with its search, not alone.
    let job = view["history"][0]["job_ids"][0].as_str().expect("job");
    let (code, e) = app.delete(&format!("/v1/jobs/{job}?purge=true")).await;
    assert_eq!(code, 409, "{e}");
    assert!(
        e["message"]
            .as_str()
            .is_some_and(|m| m.contains(&format!("DELETE /v1/designs/{id}?purge=true"))),
        "{e}"
    );
    app.stop().await;
}

#[tokio::test]
async fn bad_requests_are_refused_naming_the_field() {
    let app = spawn_app().await;
    let with = |f: &dyn Fn(&mut Value)| {
        let mut r = request();
        f(&mut r);
        r
    };
    let cases: Vec<(Value, u16, &str)> = vec![
        (
            with(&|r| r["parameters"][0]["path"] = json!("gains.cc")),
            422,
            "parameters[0].path",
        ),
        (
            with(&|r| r["parameters"][0]["range"] = json!([200, 300])),
            422,
            "parameters[0].range",
        ),
        (
            with(&|r| r["constraints"] = json!(["peak_abs_speed <= 1"])),
            422,
            "constraints[0]",
        ),
        (
            with(&|r| r["budget"]["evaluations"] = json!(10_001)),
            422,
            "budget.evaluations",
        ),
        (
            with(&|r| r["objective"] = json!({"metric": "rms_error_rad", "over": "p100"})),
            422,
            "objective.over",
        ),
        (
            with(&|r| r["cases"][1]["overlay"] = json!({"plant": {"m": -1}})),
            422,
            "cases[1].overlay.plant.m",
        ),
        (
            with(&|r| r["optimizer"]["kind"] = json!("bfgs")),
            400,
            "optimizer.kind",
        ),
        (
            with(&|r| {
                r.as_object_mut()
                    .expect("obj")
                    .remove("budget")
                    .map(drop)
                    .unwrap_or(())
            }),
            400,
            "",
        ),
    ];
    for (body, code, field) in cases {
        let r = app.post("/v1/designs", &body.to_string()).await;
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
        .get_json("/v1/designs/00000000-0000-0000-0000-000000000000")
        .await;
    assert_eq!(code, 404);
    let (code, _) = app.get_json("/v1/designs/not-a-uuid").await;
    assert_eq!(code, 404);
    app.stop().await;
}

#[tokio::test]
async fn a_wall_time_budget_ends_the_search_after_the_generation_under_way() {
    let app = spawn_app().await;
    let mut body = request();
    // A millisecond from the submission has passed once the start point's jobs have run.
    body["budget"]["wall_time_s"] = json!(0.001);
    let id = submit(&app.http, &app.url, &body).await;
    let url = format!("{}/v1/designs/{id}", app.url);
    let view = until(&app.http, &url, 60, ended).await;
    assert_eq!(view["status"], "succeeded", "{view}");
    assert_eq!(view["stopped"], "wall time", "{view}");
    assert_eq!(view["evaluations"], 1, "{view}");
    assert_eq!(view["pending"], json!([]), "{view}");
    // The evaluation it made is the unlimited search's first.
    let local = local_report(&request());
    let mut first = view["history"][0].clone();
    first.as_object_mut().expect("entry").remove("job_ids");
    assert_eq!(first, local["history"][0]);
    let (_, jobs) = app.get_json("/v1/jobs").await;
    assert_eq!(
        jobs["total"], 2,
        "no generation after the time ran out: {jobs}"
    );
    app.stop().await;
}

#[tokio::test]
async fn a_search_can_be_cancelled_then_purged_with_its_jobs() {
    let app = spawn_app().await;
    // The start point's runs are long (the paper's continuous law, 60 s at RK4's step, some
    // seconds of simulation each): the cancel finds them queued or running.
    let mut body = request();
    body["base"] = json!({"duration_s": 60.0, "solver": {"kind": "rk4"}});
    body["parameters"] = json!([{"path": "gains.c", "range": [1, 100], "log": true}]);
    let id = submit(&app.http, &app.url, &body).await;
    let (code, v) = app.delete(&format!("/v1/designs/{id}")).await;
    assert_eq!(code, 200, "{v}");
    assert_eq!(v["status"], "cancelled");
    assert_eq!(v["error"], "cancelled by a user");
    let (code, _) = app.delete(&format!("/v1/designs/{id}")).await;
    assert_eq!(code, 409);
    // Its two jobs stop; no further candidate is added.
    let (_, jobs) = app.get_json("/v1/jobs").await;
    assert_eq!(jobs["total"], 2, "{jobs}");
    let ids: Vec<String> = jobs["jobs"]
        .as_array()
        .expect("jobs")
        .iter()
        .map(|j| j["id"].as_str().expect("id").to_string())
        .collect();
    for job in &ids {
        assert_eq!(app.wait(job).await["status"], "cancelled");
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, jobs) = app.get_json("/v1/jobs").await;
    assert_eq!(jobs["total"], 2, "no candidate after the cancel: {jobs}");
    let url = format!("{}/v1/designs/{id}", app.url);
    let (_, v) = get(&app.http, &url).await;
    assert_eq!(v["pending"], json!([]), "{v}");

    let (code, v) = app.delete(&format!("/v1/designs/{id}?purge=true")).await;
    assert_eq!(code, 200, "{v}");
    let (code, _) = get(&app.http, &url).await;
    assert_eq!(code, 404);
    for job in &ids {
        let (code, _) = app.get_json(&format!("/v1/jobs/{job}")).await;
        assert_eq!(code, 404);
    }
    app.stop().await;
}

/// The runs' length in the tests that kill a process in the middle of a search: long enough
/// that a job is caught running.
const LONG_S: f64 = 20.0;

/// Jobs of a running design search that are running, as SQL over either store.
const MID_RUN_SQL: &str = "SELECT count(*) FROM designs d JOIN design_runs r ON r.design_id = d.id \
     JOIN jobs j ON j.id = r.job_id WHERE d.status = 'running' AND j.status = 'running'";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_search_survives_a_server_killed_in_the_middle_of_it() {
    let dir = tempfile::tempdir().expect("dir");
    let http = reqwest::Client::new();
    let data = dir.path().to_str().expect("utf-8 path");
    let args = ["--workers", "1", "--data-dir", data];
    let body = request_for(LONG_S, 13);
    let first = Proc::start(&args);
    let id = submit(&http, &first.url, &body).await;
    let url = format!("{}/v1/designs/{id}", first.url);
    let before = until(&http, &url, 120, |v| {
        v["history"].as_array().is_some_and(|h| !h.is_empty())
    })
    .await;
    assert_eq!(before["status"], "running", "{before}");
    // Killed while the search runs one of its jobs, as the database says.
    kill_when_count(first, &dir.path().join("seasim.db"), MID_RUN_SQL, 1).await;

    let second = Proc::start(&args);
    let url = format!("{}/v1/designs/{id}", second.url);
    let view = until(&http, &url, 300, ended).await;
    assert_matches_local(&view, &body);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_search_survives_a_killed_worker_and_an_api_restart_on_postgresql() {
    let Some(db) = TestDb::create("a_design_survives_a_killed_worker_and_an_api_restart").await
    else {
        return;
    };
    let http = reqwest::Client::new();
    let pg = ["--database-url", db.url.as_str(), "--lease-s", "2"];
    let api_args = [&["--role", "api"][..], &pg[..]].concat();
    let api = Proc::start(&api_args);
    let worker = |n: &'static str| {
        Proc::start(&[&["--role", "worker", "--workers", n][..], &pg[..]].concat())
    };
    let doomed = worker("1");
    let body = request_for(LONG_S, 13);
    let id = submit(&http, &api.url, &body).await;
    // Killed while it runs one of the search's jobs, as the database says.
    let pool = db.pool().await;
    let prefix = doomed.worker_prefix();
    let sql = format!("{MID_RUN_SQL} AND j.lease_worker LIKE $1 || '%'");
    let mid_run = || async {
        sqlx::query_scalar::<_, i64>(&sql)
            .bind(&prefix)
            .fetch_one(&pool)
            .await
            .ok()
            .filter(|&n| n == 1)
    };
    doomed.stop_when(mid_run).await;
    doomed.signal("KILL");
    // The API process is killed too, while the search runs, and another takes its place.
    api.signal("KILL");
    api.wait();
    let api = Proc::start(&api_args);
    let _spare = worker("2");
    let url = format!("{}/v1/designs/{id}", api.url);
    let view = until(&http, &url, 300, ended).await;
    assert_matches_local(&view, &body);
}
