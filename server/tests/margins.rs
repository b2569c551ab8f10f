//! Margin searches on the server (`/v1/margins`): the answer equals the local search's, run for
//! run; the search survives a killed server (SQLite) and a killed worker (PostgreSQL); bad input is
//! refused by name; a search can be cancelled and purged.

mod common;

use common::pg::{Proc, TestDb, kill_when_count};
use common::{spawn_app, until};
use serde_json::{Value, json};
use std::time::Duration;

/// The digital gain set at 1 kHz under heel strikes of 1 N m, for `duration_s`: a search of
/// about a dozen runs.
fn scenario_for(duration_s: f64) -> Value {
    json!({
        "duration_s": duration_s,
        "gains": {"set": "digital"},
        "sampling": {"period_s": 1e-3},
        "disturbances": [
            {"kind": "constant", "torque_nm": 0.0},
            {"kind": "periodic", "torque_nm": 1.0, "period_s": 1.2, "start_s": 0.3, "width_s": 0.03}
        ]
    })
}

fn request_for(duration_s: f64) -> Value {
    json!({
        "name": "heel strikes",
        "scenario": scenario_for(duration_s),
        "criterion": {"disturbance": 1, "tolerance_rad": 0.02, "rel_tol": 0.05}
    })
}

fn request() -> Value {
    request_for(2.0)
}

/// The search `seasim margin` makes on the same scenario, as JSON.
fn local_report(duration_s: f64) -> Value {
    let spec = seasim_api::parse_scenario(&scenario_for(duration_s).to_string()).expect("parses");
    let compiled = spec.compile().expect("compiles");
    let criterion = sim_engine::margin::MarginCriterion {
        disturbance: 1,
        tolerance_rad: 0.02,
        rel_tol: 0.05,
        max_scale: 1e3,
    };
    let m = sim_engine::margin::margin(&compiled.scenario, criterion, |_| Box::new(()))
        .expect("searches");
    serde_json::to_value(seasim_api::margin::MarginReport::from(&m)).expect("json")
}

/// The server's runs without their job ids, to compare with the local ones.
fn runs_without_jobs(view: &Value) -> Value {
    let mut runs = view["runs"].clone();
    for r in runs.as_array_mut().expect("runs") {
        let job = r
            .as_object_mut()
            .expect("run")
            .remove("job_id")
            .expect("each run names its job");
        assert!(job.is_string());
    }
    runs
}

/// Check an ended search of [`request_for`] `duration_s` against the local one, field by field.
fn assert_matches_local(view: &Value, duration_s: f64) {
    let local = local_report(duration_s);
    assert_eq!(view["status"], "succeeded", "{view}");
    assert_eq!(view["margin"], local["margin"], "{view}");
    assert_eq!(view["bracket"], local["bracket"], "{view}");
    assert_eq!(runs_without_jobs(view), local["runs"], "{view}");
    let (lo, hi) = (
        view["bracket"][0].as_f64().expect("lo"),
        view["bracket"][1].as_f64().expect("a failing scale"),
    );
    assert!(lo > 0.0 && hi > lo && hi <= lo * 1.05, "{view}");
    assert_eq!(view.get("pending"), Some(&Value::Null), "{view}");
}

async fn get(http: &reqwest::Client, url: &str) -> (u16, Value) {
    let r = http.get(url).send().await.expect("request");
    (r.status().as_u16(), r.json().await.expect("json"))
}

async fn submit(http: &reqwest::Client, base: &str, body: &Value) -> String {
    let r = http
        .post(format!("{base}/v1/margins"))
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .expect("request");
    assert_eq!(r.status().as_u16(), 202);
    let location = r.headers()["location"].to_str().expect("ascii").to_string();
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["status"], "running");
    let id = v["id"].as_str().expect("id").to_string();
    assert_eq!(location, format!("/v1/margins/{id}"));
    id
}

/// The runs' length in the tests that kill a process in the middle of a search: long enough
/// that the search is still running when the process is killed.
const LONG_S: f64 = 60.0;

fn ended(v: &Value) -> bool {
    v["status"] != "running"
}

#[tokio::test]
async fn a_search_on_the_server_equals_the_local_search_run_for_run() {
    let app = spawn_app().await;
    let id = submit(&app.http, &app.url, &request()).await;
    let url = format!("{}/v1/margins/{id}", app.url);
    // While it runs, it waits on one run, whose job is in the queue like any other.
    let (_, early) = get(&app.http, &url).await;
    if early["status"] == "running" {
        let job = early["pending"]["job_id"].as_str().expect("a pending run");
        let (code, j) = app.get_json(&format!("/v1/jobs/{job}")).await;
        assert_eq!(code, 200);
        assert!(
            j["name"]
                .as_str()
                .is_some_and(|n| n.starts_with("heel strikes scale ")),
            "{j}"
        );
    }
    let view = until(&app.http, &url, 300, ended).await;
    assert_matches_local(&view, 2.0);
    assert_eq!(view["name"], "heel strikes");
    assert_eq!(view["criterion"]["disturbance"], 1);
    assert!(view["ended_ms"].as_i64() >= view["created_ms"].as_i64());
    // Every run's job holds that run's scenario and result.
    for r in view["runs"].as_array().expect("runs") {
        let job = r["job_id"].as_str().expect("job");
        let j = app.wait(job).await;
        assert_eq!(
            j["result"]["metrics"]["max_abs_error_after_transient_rad"],
            r["max_abs_error_after_transient_rad"]
        );
    }
    // A margin's job goes with its search, not alone.
    let job = view["runs"][0]["job_id"].as_str().expect("job");
    let (code, e) = app.delete(&format!("/v1/jobs/{job}?purge=true")).await;
    assert_eq!(code, 409, "{e}");
    assert!(
        e["message"]
            .as_str()
            .is_some_and(|m| m.contains(&format!("DELETE /v1/margins/{id}?purge=true"))),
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
            with(&|r| r["criterion"]["disturbance"] = json!(2)),
            422,
            "criterion.disturbance",
        ),
        (
            with(&|r| r["criterion"]["disturbance"] = json!(0)),
            422,
            "criterion.disturbance",
        ),
        (
            with(&|r| r["criterion"]["disturbance"] = json!(-1)),
            400,
            "criterion.disturbance",
        ),
        (
            with(&|r| r["criterion"]["tolerance_rad"] = json!(0.0)),
            422,
            "criterion.tolerance_rad",
        ),
        (
            with(&|r| r["criterion"]["rel_tol"] = json!(2.0)),
            422,
            "criterion.rel_tol",
        ),
        (
            with(&|r| r["criterion"]["max_scale"] = json!(0.5)),
            422,
            "criterion.max_scale",
        ),
        (
            with(&|r| r["criterion"]["tolerance"] = json!(1.0)),
            400,
            "criterion.tolerance",
        ),
        (
            with(&|r| r["scenario"]["gains"]["k1"] = json!(-1.0)),
            422,
            "scenario.gains.k1",
        ),
        (
            with(&|r| r["scenario"]["gainz"] = json!({})),
            422,
            "scenario.gainz",
        ),
        (with(&|r| r["scenario"] = json!([1])), 422, "scenario"),
        (with(&|r| r["name"] = json!("x".repeat(201))), 422, "name"),
        (
            with(&|r| {
                r.as_object_mut()
                    .expect("obj")
                    .remove("criterion")
                    .map(drop)
                    .unwrap_or(())
            }),
            400,
            "",
        ),
    ];
    for (body, code, field) in cases {
        let r = app.post("/v1/margins", &body.to_string()).await;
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
        .get_json("/v1/margins/00000000-0000-0000-0000-000000000000")
        .await;
    assert_eq!(code, 404);
    let (code, _) = app.get_json("/v1/margins/not-a-uuid").await;
    assert_eq!(code, 404);
    app.stop().await;
}

#[tokio::test]
async fn a_search_can_be_cancelled_then_purged_with_its_jobs() {
    let app = spawn_app().await;
    // The first run is long (the paper's continuous law, 60 s at RK4's step, some seconds of
    // simulation): the cancel finds it running.
    let mut req = request();
    let sc = req["scenario"].as_object_mut().expect("scenario");
    sc.remove("sampling");
    sc.remove("gains");
    sc.insert("duration_s".into(), json!(60.0));
    sc.insert("solver".into(), json!({"kind": "rk4"}));
    let id = submit(&app.http, &app.url, &req).await;
    let (code, v) = app.delete(&format!("/v1/margins/{id}")).await;
    assert_eq!(code, 200, "{v}");
    assert_eq!(v["status"], "cancelled");
    assert_eq!(v["error"], "cancelled by a user");
    let (code, _) = app.delete(&format!("/v1/margins/{id}")).await;
    assert_eq!(code, 409);
    // Its one run's job stops; no further run is added.
    let url = format!("{}/v1/margins/{id}", app.url);
    let (_, v) = get(&app.http, &url).await;
    assert_eq!(v.get("pending"), Some(&Value::Null), "{v}");
    let (_, jobs) = app.get_json("/v1/jobs").await;
    assert_eq!(jobs["total"], 1, "{jobs}");
    let job = jobs["jobs"][0]["id"].as_str().expect("job").to_string();
    assert_eq!(app.wait(&job).await["status"], "cancelled");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (_, jobs) = app.get_json("/v1/jobs").await;
    assert_eq!(jobs["total"], 1, "no run after the cancel: {jobs}");

    let (code, v) = app.delete(&format!("/v1/margins/{id}?purge=true")).await;
    assert_eq!(code, 200, "{v}");
    let (code, _) = get(&app.http, &url).await;
    assert_eq!(code, 404);
    let (code, _) = app.get_json(&format!("/v1/jobs/{job}")).await;
    assert_eq!(code, 404);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_search_survives_a_server_killed_in_the_middle_of_it() {
    let dir = tempfile::tempdir().expect("dir");
    let http = reqwest::Client::new();
    let data = dir.path().to_str().expect("utf-8 path");
    let args = ["--workers", "1", "--data-dir", data];
    let first = Proc::start(&args);
    let id = submit(&http, &first.url, &request_for(LONG_S)).await;
    let url = format!("{}/v1/margins/{id}", first.url);
    let before = until(&http, &url, 120, |v| {
        v["runs"].as_array().is_some_and(|r| r.len() >= 3)
    })
    .await;
    assert_eq!(before["status"], "running", "{before}");
    // Killed while the search runs one of its jobs, as the database says.
    kill_when_count(
        first,
        &dir.path().join("seasim.db"),
        "SELECT count(*) FROM margins m JOIN margin_runs r ON r.margin_id = m.id \
         JOIN jobs j ON j.id = r.job_id WHERE m.status = 'running' AND j.status = 'running'",
        1,
    )
    .await;

    let second = Proc::start(&args);
    let url = format!("{}/v1/margins/{id}", second.url);
    let view = until(&http, &url, 300, ended).await;
    assert_matches_local(&view, LONG_S);
    assert!(
        view["runs"].as_array().expect("runs").len()
            > before["runs"].as_array().expect("runs").len()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_search_survives_a_killed_worker_process_on_postgresql() {
    let Some(db) = TestDb::create("a_search_survives_a_killed_worker_process_on_postgresql").await
    else {
        return;
    };
    let http = reqwest::Client::new();
    let pg = ["--database-url", db.url.as_str(), "--lease-s", "2"];
    let api = Proc::start(&[&["--role", "api"][..], &pg[..]].concat());
    let worker = |n: &'static str| {
        Proc::start(&[&["--role", "worker", "--workers", n][..], &pg[..]].concat())
    };
    let doomed = worker("1");
    let id = submit(&http, &api.url, &request_for(LONG_S)).await;
    let url = format!("{}/v1/margins/{id}", api.url);
    let before = until(&http, &url, 120, |v| {
        v["runs"].as_array().is_some_and(|r| r.len() >= 2)
    })
    .await;
    assert_eq!(before["status"], "running", "{before}");
    // Killed while it runs one of the search's jobs, as the database says.
    let pool = db.pool().await;
    let prefix = doomed.worker_prefix();
    let mid_run = || async {
        sqlx::query_scalar::<_, i64>(
            "SELECT count(*) FROM margins m JOIN margin_runs r ON r.margin_id = m.id \
             JOIN jobs j ON j.id = r.job_id WHERE m.status = 'running' AND j.status = 'running' \
             AND j.lease_worker LIKE $1 || '%'",
        )
        .bind(&prefix)
        .fetch_one(&pool)
        .await
        .ok()
        .filter(|&n| n == 1)
    };
    doomed.stop_when(mid_run).await;
    doomed.signal("KILL");
    let _spare = worker("2");
    let view = until(&http, &url, 300, ended).await;
    assert_matches_local(&view, LONG_S);
    assert!(
        view["runs"].as_array().expect("runs").len()
            > before["runs"].as_array().expect("runs").len()
    );
}
