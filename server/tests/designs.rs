//! Design searches on the server (`/v1/designs`): the answer equals the local search's,
//! evaluation for evaluation; the search survives a killed server (SQLite), and a killed worker and
//! a killed and restarted API process (PostgreSQL); bad input is refused by name; a search can be
//! cancelled and purged.

mod common;

use common::{
    assert_search_refusals, search_across_a_killed_server, search_across_a_killed_worker,
    search_ended, spawn_app, submit_search, until,
};
use seasim_api::Limits;
use seasim_api::design::{engine, parse_design, run_design};
use serde_json::{Value, json};
use sim_engine::Memo;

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

/// Submit a search of `body` to the server at `base`; its id. It names the request's cases.
async fn submit(http: &reqwest::Client, base: &str, body: &Value) -> String {
    let (id, v) = submit_search(http, base, "designs", body).await;
    assert_eq!(v["cases"], json!(["nominal", "heavy"]), "{v}");
    id
}

#[tokio::test]
async fn a_search_on_the_server_equals_the_local_search_evaluation_for_evaluation() {
    let app = spawn_app().await;
    let body = request();
    let id = submit(&app.http, &app.url, &body).await;
    let url = format!("{}/v1/designs/{id}", app.url);
    let view = until(&app.http, &url, 300, search_ended).await;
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
    app.assert_purged_only_with_its_search(job, &format!("/v1/designs/{id}"))
        .await;
    app.stop().await;
}

#[tokio::test]
async fn bad_requests_are_refused_naming_the_field() {
    let cases = [
        (
            "/parameters/0/path",
            json!("gains.cc"),
            422,
            "parameters[0].path",
        ),
        (
            "/parameters/0/range",
            json!([200, 300]),
            422,
            "parameters[0].range",
        ),
        (
            "/constraints",
            json!(["peak_abs_speed <= 1"]),
            422,
            "constraints[0]",
        ),
        (
            "/budget/evaluations",
            json!(10_001),
            422,
            "budget.evaluations",
        ),
        (
            "/objective",
            json!({"metric": "rms_error_rad", "over": "p100"}),
            422,
            "objective.over",
        ),
        (
            "/cases/1/overlay",
            json!({"plant": {"m": -1}}),
            422,
            "cases[1].overlay.plant.m",
        ),
        ("/optimizer/kind", json!("bfgs"), 400, "optimizer.kind"),
    ];
    assert_search_refusals("/v1/designs", &request(), "budget", &cases).await;
}

#[tokio::test]
async fn a_wall_time_budget_ends_the_search_after_the_generation_under_way() {
    let app = spawn_app().await;
    let mut body = request();
    // A millisecond from the submission has passed once the start point's jobs have run.
    body["budget"]["wall_time_s"] = json!(0.001);
    let id = submit(&app.http, &app.url, &body).await;
    let url = format!("{}/v1/designs/{id}", app.url);
    let view = until(&app.http, &url, 60, search_ended).await;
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
    let path = format!("/v1/designs/{id}");
    app.cancel_search(&path).await;
    // Its two jobs stop; no further candidate is added.
    let jobs = app.assert_all_jobs_cancelled(2).await;
    let (_, v) = app.get_json(&path).await;
    assert_eq!(v["pending"], json!([]), "{v}");

    app.purge_search(&path, &jobs).await;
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
    let body = request_for(LONG_S, 13);
    let started = |v: &Value| v["history"].as_array().is_some_and(|h| !h.is_empty());
    let (accepted, _, view) =
        search_across_a_killed_server("designs", &body, started, MID_RUN_SQL).await;
    assert_eq!(accepted["cases"], json!(["nominal", "heavy"]), "{accepted}");
    assert_matches_local(&view, &body);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_search_survives_a_killed_worker_and_an_api_restart_on_postgresql() {
    let body = request_for(LONG_S, 13);
    let Some((accepted, _, view)) = search_across_a_killed_worker(
        "a_design_survives_a_killed_worker_and_an_api_restart",
        "designs",
        &body,
        // The worker is killed once one of the search's jobs runs: no view to wait for before.
        |_| true,
        MID_RUN_SQL,
        true,
    )
    .await
    else {
        return;
    };
    assert_eq!(accepted["cases"], json!(["nominal", "heavy"]), "{accepted}");
    assert_matches_local(&view, &body);
}

/// A stored search is rebuilt under the limits it was accepted under, whatever the server's are
/// now: one of 5 s cases accepted under a 10 s limit replays on a server whose limit is 2 s; a
/// search stored before searches kept their limits is rebuilt under the server's, which refuse it.
#[test]
fn a_stored_search_is_rebuilt_under_the_limits_it_was_accepted_under() {
    use seasim_server::store::{DesignRecord, SearchStatus};
    let spec = parse_design(&request_for(5.0, 6).to_string()).expect("parses");
    let accepted = Limits {
        max_duration_s: 10.0,
        ..Limits::DEFAULT
    };
    let today = Limits {
        max_duration_s: 2.0,
        ..Limits::DEFAULT
    };
    let stored = |limits| DesignRecord {
        id: uuid::Uuid::new_v4(),
        name: None,
        spec: serde_json::to_string(&spec).expect("json"),
        created_ms: 0,
        status: SearchStatus::Running,
        ended_ms: None,
        error: None,
        limits,
        runs: Vec::new(),
    };
    let design = seasim_server::designs::rebuild(&today, &stored(Some(accepted))).expect("rebuilt");
    assert_eq!(design.limits(), &accepted);
    let Err(refused) = seasim_server::designs::rebuild(&today, &stored(None)) else {
        panic!("a search without stored limits is rebuilt under the server's, which refuse it");
    };
    assert!(refused.contains("duration_s"), "{refused}");
}
