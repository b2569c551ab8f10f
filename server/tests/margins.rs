//! Margin searches on the server (`/v1/margins`): the answer equals the local search's, run for
//! run; the search survives a killed server (SQLite) and a killed worker (PostgreSQL); bad input is
//! refused by name; a search can be cancelled and purged.

mod common;

use common::{
    assert_search_refusals, search_across_a_killed_server, search_across_a_killed_worker,
    search_ended, spawn_app, submit_search, until,
};
use serde_json::{Value, json};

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

/// Submit a search of `body` to the server at `base`; its id.
async fn submit(http: &reqwest::Client, base: &str, body: &Value) -> String {
    submit_search(http, base, "margins", body).await.0
}

/// The runs' length in the tests that kill a process in the middle of a search: long enough
/// that the search is still running when the process is killed.
const LONG_S: f64 = 60.0;

/// Jobs of a running margin search that are running, as SQL over either store.
const MID_RUN_SQL: &str = "SELECT count(*) FROM margins m JOIN margin_runs r ON r.margin_id = m.id \
     JOIN jobs j ON j.id = r.job_id WHERE m.status = 'running' AND j.status = 'running'";

#[tokio::test]
async fn a_search_on_the_server_equals_the_local_search_run_for_run() {
    let app = spawn_app().await;
    let id = submit(&app.http, &app.url, &request()).await;
    let url = format!("{}/v1/margins/{id}", app.url);
    // While it runs, it waits on one run, whose job is in the queue like any other.
    let (_, early) = app.get_json(&format!("/v1/margins/{id}")).await;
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
    let view = until(&app.http, &url, 300, search_ended).await;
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
    app.assert_purged_only_with_its_search(job, &format!("/v1/margins/{id}"))
        .await;
    app.stop().await;
}

#[tokio::test]
async fn bad_requests_are_refused_naming_the_field() {
    let cases = [
        (
            "/criterion/disturbance",
            json!(2),
            422,
            "criterion.disturbance",
        ),
        (
            "/criterion/disturbance",
            json!(0),
            422,
            "criterion.disturbance",
        ),
        (
            "/criterion/disturbance",
            json!(-1),
            400,
            "criterion.disturbance",
        ),
        (
            "/criterion/tolerance_rad",
            json!(0.0),
            422,
            "criterion.tolerance_rad",
        ),
        ("/criterion/rel_tol", json!(2.0), 422, "criterion.rel_tol"),
        (
            "/criterion/max_scale",
            json!(0.5),
            422,
            "criterion.max_scale",
        ),
        (
            "/criterion/tolerance",
            json!(1.0),
            400,
            "criterion.tolerance",
        ),
        ("/scenario/gains/k1", json!(-1.0), 422, "scenario.gains.k1"),
        ("/scenario/gainz", json!({}), 422, "scenario.gainz"),
        ("/scenario", json!([1]), 422, "scenario"),
        ("/name", json!("x".repeat(201)), 422, "name"),
    ];
    assert_search_refusals("/v1/margins", &request(), "criterion", &cases).await;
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
    let path = format!("/v1/margins/{id}");
    app.cancel_search(&path).await;
    // Its one run's job stops; no further run is added.
    let (_, v) = app.get_json(&path).await;
    assert_eq!(v.get("pending"), Some(&Value::Null), "{v}");
    let jobs = app.assert_all_jobs_cancelled(1).await;

    app.purge_search(&path, &jobs).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_search_survives_a_server_killed_in_the_middle_of_it() {
    let started = |v: &Value| v["runs"].as_array().is_some_and(|r| r.len() >= 3);
    let (_, before, view) =
        search_across_a_killed_server("margins", &request_for(LONG_S), started, MID_RUN_SQL).await;
    assert_matches_local(&view, LONG_S);
    assert!(
        view["runs"].as_array().expect("runs").len()
            > before["runs"].as_array().expect("runs").len()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_search_survives_a_killed_worker_process_on_postgresql() {
    let started = |v: &Value| v["runs"].as_array().is_some_and(|r| r.len() >= 2);
    let Some((_, before, view)) = search_across_a_killed_worker(
        "a_search_survives_a_killed_worker_process_on_postgresql",
        "margins",
        &request_for(LONG_S),
        started,
        MID_RUN_SQL,
        false,
    )
    .await
    else {
        return;
    };
    assert_matches_local(&view, LONG_S);
    assert!(
        view["runs"].as_array().expect("runs").len()
            > before["runs"].as_array().expect("runs").len()
    );
}
