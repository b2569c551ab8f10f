//! End-to-end tests of `/v1/jobs` against a real server on port 0.

mod common;

use common::{local_result, slow_scenario, spawn_app, spawn_app_with};
use futures_util::StreamExt;
use seasim_server::engine_runner;
use serde_json::Value;
use std::sync::Arc;
use std::time::{Duration, Instant};

const SHORT: &str = r#"{"duration_s": 0.5, "name": "short"}"#;

#[tokio::test]
async fn job_metrics_equal_a_local_run_bit_for_bit() {
    let app = spawn_app().await;
    for scenario in [
        "{}",
        r#"{"duration_s": 1.5, "switching": {"kind": "tanh", "eps": 0.05},
            "disturbances": [{"kind": "noise", "rms_nm": 0.05, "cutoff_hz": 20}], "seed": 9}"#,
    ] {
        let id = app.submit(scenario).await;
        let job = app.wait(&id).await;
        assert_eq!(job["status"], "succeeded");
        let local = local_result(scenario);
        // serde_json parses floats exactly (float_roundtrip): equal values are equal bits.
        assert_eq!(job["result"], local, "server and local results differ");
        let m = job["result"]["metrics"]["rms_error_rad"]
            .as_f64()
            .expect("metric");
        let l = local["metrics"]["rms_error_rad"].as_f64().expect("metric");
        assert_eq!(m.to_bits(), l.to_bits());
    }
    app.stop().await;
}

#[tokio::test]
async fn trace_as_json_and_csv() {
    let app = spawn_app().await;
    let id = app.submit(SHORT).await;
    let (code, _) = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert_eq!(code, 200);
    app.wait(&id).await;
    let (code, tr) = app.get_json(&format!("/v1/jobs/{id}/trace")).await;
    assert_eq!(code, 200);
    let t = tr["t"].as_array().expect("t column");
    assert_eq!(t.len(), 501);
    assert_eq!(t[500].as_f64(), Some(0.5));
    let csv = app
        .get_text_accepting(&format!("/v1/jobs/{id}/trace"), "text/csv")
        .await;
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d")
    );
    let row: Vec<f64> = lines
        .nth(100)
        .expect("row 100")
        .split(',')
        .map(|x| x.parse().expect("f64"))
        .collect();
    assert_eq!(row[0], 0.1);
    assert_eq!(row[2], tr["phi"][100].as_f64().expect("phi"));
    let (code, _) = app
        .get_bytes(&format!("/v1/jobs/{id}/trace?format=xml"))
        .await;
    assert_eq!(code, 400);
    app.stop().await;
}

#[tokio::test]
async fn an_electromechanical_trace_has_the_motors_columns_bit_for_bit() {
    let app = spawn_app().await;
    let scenario = r#"{"duration_s": 0.05, "plant": {"kind": "electromechanical"},
        "controller": {"kind": "pid"}, "sampling": {"period_s": 1e-3}}"#;
    let id = app.submit(scenario).await;
    assert_eq!(app.wait(&id).await["status"], "succeeded");
    // The same run locally, with the motor's samples.
    let spec = seasim_api::parse_scenario(scenario).expect("parses");
    let compiled = spec.compile().expect("compiles");
    let mut rec = sim_engine::Recorder::default();
    sim_engine::simulate(&compiled.scenario, &mut rec).expect("runs");
    let want: Vec<Vec<f64>> = rec
        .samples
        .iter()
        .map(|s| {
            let m = s.motor.expect("motor sample");
            let mut r = s.fields().to_vec();
            r.extend([m.v_in, m.current_a]);
            r
        })
        .collect();
    assert!(want.len() > 40);

    let (code, csv) = app
        .get_bytes(&format!("/v1/jobs/{id}/trace?format=csv"))
        .await;
    assert_eq!(code, 200);
    let csv = String::from_utf8(csv).expect("utf-8");
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d,v_in_v,current_a")
    );
    let got: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().expect("f64")).collect())
        .collect();
    let bits = |rows: &[Vec<f64>]| -> Vec<Vec<u64>> {
        rows.iter()
            .map(|r| r.iter().map(|x| x.to_bits()).collect())
            .collect()
    };
    assert_eq!(bits(&got), bits(&want));

    let (code, tr) = app
        .get_json(&format!("/v1/jobs/{id}/trace?format=json"))
        .await;
    assert_eq!(code, 200);
    for (c, name) in ["v_in_v", "current_a"].iter().enumerate() {
        let col: Vec<f64> = tr[name]
            .as_array()
            .expect("column")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect();
        let exp: Vec<f64> = want.iter().map(|r| r[10 + c]).collect();
        assert_eq!(col, exp, "{name}");
    }
    // The reduced plant's trace keeps its ten columns.
    let id = app.submit(SHORT).await;
    app.wait(&id).await;
    let (_, tr) = app.get_json(&format!("/v1/jobs/{id}/trace")).await;
    assert_eq!(tr.as_object().expect("columns").len(), 10);
    app.stop().await;
}

#[tokio::test]
async fn listing_is_newest_first_with_paging_and_status_filter() {
    let app = spawn_app().await;
    let a = app.submit(SHORT).await;
    let b = app
        .submit(r#"{"duration_s": 0.2, "plant": {"k": 60000}}"#)
        .await;
    let c = app.submit(SHORT).await;
    for id in [&a, &b, &c] {
        app.wait(id).await;
    }
    let (code, page) = app.get_json("/v1/jobs?limit=2").await;
    assert_eq!(code, 200);
    assert_eq!(page["total"], 3);
    assert_eq!(page["jobs"][0]["id"], c.as_str());
    assert_eq!(page["jobs"][1]["id"], b.as_str());
    assert_eq!(page["next_offset"], 2);
    let (_, page2) = app.get_json("/v1/jobs?limit=2&offset=2").await;
    assert_eq!(page2["jobs"][0]["id"], a.as_str());
    assert!(page2.get("next_offset").is_none());
    let (_, div) = app.get_json("/v1/jobs?status=diverged").await;
    assert_eq!(div["total"], 1);
    assert_eq!(div["jobs"][0]["id"], b.as_str());
    let msg = div["jobs"][0]["result"]["message"]
        .as_str()
        .expect("message");
    assert!(msg.starts_with("diverged at t = "), "{msg}");
    let (code, bad) = app.get_json("/v1/jobs?status=done").await;
    assert_eq!(code, 400);
    assert_eq!(bad["field"], "status");
    app.stop().await;
}

/// Every class of bad input gets a JSON 4xx naming the field.
#[tokio::test]
async fn bad_input_gets_json_errors_naming_the_field() {
    let app = spawn_app_with(|c| c.body_limit = 64 * 1024, engine_runner()).await;
    let cases: &[(&str, u16, &str, &str)] = &[
        ("{\"gains\": ", 400, "gains", "EOF while parsing"),
        ("[1, 2]", 400, "", "invalid type: sequence"),
        (r#"{"gains": {"cc": 1}}"#, 400, "gains.cc", "unknown field"),
        (r#"{"duration": 1}"#, 400, "duration", "unknown field"),
        (r#"{"gains": {"c": "ten"}}"#, 400, "gains.c", "invalid type"),
        (r#"{"gains": {"c": NaN}}"#, 400, "gains.c", "expected value"),
        (
            r#"{"gains": {"c": 1e999}}"#,
            400,
            "gains.c",
            "number out of range",
        ),
        (r#"{"gains": {"c": -1}}"#, 422, "gains.c", "must be in"),
        (r#"{"duration_s": 1e6}"#, 422, "duration_s", "must be in"),
        (
            r#"{"solver": {"kind": "rk4", "dt_s": 1e-5}}"#,
            422,
            "solver.dt_s",
            "stability bound",
        ),
        (
            r#"{"solver": {"kind": "rk4", "dt_s": 1e-9}}"#,
            422,
            "duration_s",
            "over the limit",
        ),
        (
            r#"{"switching": {"kind": "sat", "eps": 0}}"#,
            422,
            "switching.eps",
            "must be in",
        ),
    ];
    for (body, code, field, reason) in cases {
        let r = app.post("/v1/jobs", body).await;
        assert_eq!(r.status().as_u16(), *code, "{body}");
        let v: Value = r.json().await.expect("json error body");
        assert_eq!(v["field"], *field, "{body}: {v}");
        let m = v["message"].as_str().expect("message");
        assert!(m.contains(reason), "{body}: {m}");
    }
    let big = format!(r#"{{"name": "{}"}}"#, "x".repeat(100 * 1024));
    let r = app.post("/v1/jobs", &big).await;
    assert_eq!(r.status().as_u16(), 413);
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["error"], "body_too_large");
    let (code, v) = app
        .get_json("/v1/jobs/00000000-0000-0000-0000-000000000000")
        .await;
    assert_eq!(code, 404);
    assert_eq!(v["error"], "not_found");
    let (code, _) = app.get_json("/v1/jobs/not-a-uuid").await;
    assert_eq!(code, 404);
    // Nothing refused was stored.
    let (_, page) = app.get_json("/v1/jobs").await;
    assert_eq!(page["total"], 0);
    app.stop().await;
}

#[tokio::test]
async fn cancel_running_and_queued_jobs() {
    let app = spawn_app_with(|c| c.workers = Some(1), engine_runner()).await;
    let long = slow_scenario(600);
    let running = app.submit(&long).await;
    let queued = app.submit(&long).await;
    app.wait_running(&running).await;
    // No trace is served before a job ends.
    for id in [&running, &queued] {
        let (code, v) = app.get_json(&format!("/v1/jobs/{id}/trace")).await;
        assert_eq!(code, 409, "trace of an unfinished job: {v}");
        let message = v["message"].as_str().unwrap_or_default();
        assert!(message.contains("its trace is stored when it ends"), "{v}");
    }
    let (code, v) = app.delete(&format!("/v1/jobs/{queued}")).await;
    assert_eq!(code, 200, "{v}");
    let t0 = Instant::now();
    let (code, v) = app.delete(&format!("/v1/jobs/{running}")).await;
    assert_eq!(code, 202, "{v}");
    let v = app.wait(&running).await;
    let stopped_in = t0.elapsed();
    assert_eq!(v["status"], "cancelled");
    assert_eq!(v["result"]["status"], "cancelled");
    assert!(stopped_in < Duration::from_secs(2), "{stopped_in:?}");
    let end = v["result"]["end_time_s"].as_f64().expect("end");
    assert!(end > 0.0 && end < 600.0);
    // Its progress is the fraction it simulated, not 100 %.
    assert_eq!(v["progress"].as_f64(), Some(end / 600.0), "{v}");
    let (_, q) = app.get_json(&format!("/v1/jobs/{queued}")).await;
    assert_eq!(q["status"], "cancelled");
    assert_eq!(q["attempts"], 0, "a job cancelled while queued never ran");
    assert_eq!(q["progress"], 0.0, "nor made any progress");
    let (code, v) = app.delete(&format!("/v1/jobs/{queued}")).await;
    assert_eq!(code, 409);
    assert!(
        v["message"]
            .as_str()
            .is_some_and(|m| m.contains(&format!("GET /v1/jobs/{queued}"))),
        "a 409 says what to do with the id: {v}"
    );
    app.stop().await;
}

#[tokio::test]
async fn websocket_stream_order_and_final_message() {
    let app = spawn_app().await;
    let id = app
        .submit(r#"{"duration_s": 2.0, "solver": {"kind": "rk4"}}"#)
        .await;
    let ws_url = format!(
        "{}/v1/jobs/{id}/stream?rate_hz=20",
        app.url.replace("http", "ws")
    );
    let (mut ws, _) = tokio_tungstenite::connect_async(&ws_url).await.expect("ws");
    let mut kinds = Vec::new();
    let mut times = Vec::new();
    let mut last: Option<Value> = None;
    while let Some(msg) = ws.next().await {
        let msg = msg.expect("message");
        if !msg.is_text() {
            continue;
        }
        let v: Value = serde_json::from_str(msg.to_text().expect("text")).expect("json");
        let kind = v["type"].as_str().expect("type").to_string();
        if kind == "sample" {
            times.push(v["t"].as_f64().expect("t"));
        }
        kinds.push(kind);
        last = Some(v);
    }
    assert_eq!(kinds.first().map(String::as_str), Some("state"));
    assert_eq!(kinds.last().map(String::as_str), Some("final"));
    assert_eq!(kinds.iter().filter(|k| *k == "final").count(), 1);
    assert!(
        times.windows(2).all(|w| w[1] > w[0]),
        "samples in time order"
    );
    // Decimated to 20 Hz of simulated time: about 41 samples over 2 s.
    assert!((30..=45).contains(&times.len()), "{} samples", times.len());
    assert!(times.windows(2).all(|w| w[1] - w[0] >= 0.05 - 1e-9));
    let fin = last.expect("final");
    assert_eq!(fin["status"], "succeeded");
    let job = app.wait(&id).await;
    assert_eq!(fin["result"], job["result"]);
    // A client joining after the end gets the state and the final message at once.
    let (mut late, _) = tokio_tungstenite::connect_async(&ws_url).await.expect("ws");
    let mut late_kinds = Vec::new();
    while let Some(Ok(m)) = late.next().await {
        if m.is_text() {
            let v: Value = serde_json::from_str(m.to_text().expect("text")).expect("json");
            late_kinds.push(v["type"].as_str().expect("type").to_string());
        }
    }
    assert_eq!(late_kinds, vec!["state", "final"]);
    app.stop().await;
}

#[tokio::test]
async fn queue_full_gets_429_with_retry_after_and_stores_nothing() {
    let app = spawn_app_with(
        |c| {
            c.workers = Some(1);
            c.queue_size = 2;
        },
        engine_runner(),
    )
    .await;
    let long = slow_scenario(600);
    let first = app.submit(&long).await;
    // Let the worker claim the first, then fill the queue.
    app.wait_running(&first).await;
    app.submit(&long).await;
    app.submit(&long).await;
    let r = app.post("/v1/jobs", &long).await;
    assert_eq!(r.status().as_u16(), 429);
    assert_eq!(
        r.headers().get("retry-after").and_then(|v| v.to_str().ok()),
        Some("1")
    );
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["error"], "queue_full");
    // A sweep that does not fit is refused whole.
    let sweep = r#"{"axes": [{"path": "gains.c", "values": [5, 10]}]}"#;
    let r = app.post("/v1/sweeps", sweep).await;
    assert_eq!(r.status().as_u16(), 429);
    let (_, page) = app.get_json("/v1/jobs").await;
    assert_eq!(page["total"], 3);
    app.stop().await;
}

#[tokio::test]
async fn a_panicking_job_fails_alone() {
    let runner: seasim_server::Runner = Arc::new(|sc, obs, memo| {
        assert!(sc.duration_s != 0.25, "injected fault");
        sim_engine::simulate_in(sc, obs, memo)
    });
    let app = spawn_app_with(|_| {}, runner).await;
    let bad = app.submit(r#"{"duration_s": 0.25}"#).await;
    let good = app.submit(SHORT).await;
    let b = app.wait(&bad).await;
    assert_eq!(b["status"], "failed");
    assert!(
        b["error"]
            .as_str()
            .expect("error")
            .contains("injected fault")
    );
    let g = app.wait(&good).await;
    assert_eq!(g["status"], "succeeded");
    // The workers survived: more jobs still run.
    let again = app.submit(SHORT).await;
    assert_eq!(app.wait(&again).await["status"], "succeeded");
    app.stop().await;
}

#[tokio::test]
async fn wall_time_limit_fails_the_job_with_the_reason() {
    let app = spawn_app_with(|c| c.max_wall_s = 0.2, engine_runner()).await;
    let id = app.submit(&slow_scenario(600)).await;
    let v = app.wait(&id).await;
    assert_eq!(v["status"], "failed");
    assert!(
        v["error"]
            .as_str()
            .expect("error")
            .contains("wall-time limit")
    );
    app.stop().await;
}

#[tokio::test]
async fn bearer_token_guards_v1_but_not_health() {
    let app = spawn_app_with(|c| c.token = Some("s3cret".into()), engine_runner()).await;
    let r = app.post("/v1/jobs", SHORT).await;
    assert_eq!(r.status().as_u16(), 401);
    let r = app
        .http
        .post(format!("{}/v1/jobs", app.url))
        .bearer_auth("s3cret")
        .header("content-type", "application/json")
        .body(SHORT)
        .send()
        .await
        .expect("req");
    assert_eq!(r.status().as_u16(), 202);
    let r = app
        .http
        .get(format!("{}/v1/jobs", app.url))
        .bearer_auth("wrong")
        .send()
        .await
        .expect("req");
    assert_eq!(r.status().as_u16(), 401);
    let (code, _) = app.get_json("/healthz").await;
    assert_eq!(code, 200);
    app.stop().await;
}

#[tokio::test]
async fn health_readiness_metrics_and_openapi() {
    let app = spawn_app().await;
    let id = app.submit(SHORT).await;
    app.wait(&id).await;
    let (code, _) = app.get_json("/healthz").await;
    assert_eq!(code, 200);
    let (code, r) = app.get_json("/readyz").await;
    assert_eq!(code, 200);
    assert_eq!(r["workers"], 2);
    let text = app.get_text("/metrics").await;
    assert!(
        text.contains("seasim_jobs{status=\"succeeded\"} 1"),
        "{text}"
    );
    assert!(text.contains("seasim_queue_depth 0"));
    assert!(text.contains("seasim_workers_busy 0"));
    let steps_line = text
        .lines()
        .find(|l| l.starts_with("seasim_sim_steps_total "))
        .expect("steps");
    let steps: u64 = steps_line
        .split(' ')
        .nth(1)
        .expect("n")
        .parse()
        .expect("u64");
    let local = local_result(SHORT);
    assert_eq!(
        Some(steps),
        local["metrics"]["steps"].as_u64(),
        "steps of the one job"
    );
    assert!(text.contains(
        "seasim_http_request_duration_seconds_bucket{le=\"+Inf\",method=\"POST\",route=\"/v1/jobs\",status=\"202\"}"
    ));
    let (code, doc) = app.get_json("/openapi.json").await;
    assert_eq!(code, 200);
    assert!(doc["openapi"].as_str().expect("version").starts_with("3."));
    for p in [
        "/v1/jobs",
        "/v1/jobs/{id}",
        "/v1/jobs/{id}/trace",
        "/v1/sweeps",
        "/v1/sweeps/{id}",
    ] {
        assert!(doc["paths"].get(p).is_some(), "{p} documented");
    }
    assert!(doc["components"]["schemas"].get("ScenarioSpec").is_some());
    app.stop().await;
}

#[tokio::test]
async fn graceful_shutdown_requeues_running_jobs_and_a_restart_finishes_them() {
    let app = spawn_app_with(|c| c.workers = Some(1), engine_runner()).await;
    let id = app.submit(&slow_scenario(20)).await;
    // About a second of simulation: still running when the shutdown comes right after.
    common::until(&app.http, &format!("{}/v1/jobs/{id}", app.url), 60, |v| {
        v["status"] == "running"
    })
    .await;
    let app = app.restart(|c| c.workers = Some(1), engine_runner()).await;
    let v = app.wait(&id).await;
    assert_eq!(v["status"], "succeeded", "{v}");
    assert_eq!(
        v["attempts"], 2,
        "ran once before the shutdown and once after: {v}"
    );
    app.stop().await;
}

#[cfg(feature = "rerun")]
#[tokio::test]
async fn a_recording_is_rendered_from_the_trace_on_first_request_then_kept() {
    let app = spawn_app().await;
    let id = app.submit(r#"{"duration_s": 0.2, "name": "rec"}"#).await;
    assert_eq!(app.wait(&id).await["status"], "succeeded");
    let file = app.dir.path().join(format!("{id}.rrd"));
    assert!(
        !file.exists(),
        "no recording is written until one is asked for"
    );

    let path = format!("/v1/jobs/{id}/recording.rrd");
    let (code, first) = app.get_bytes(&path).await;
    assert_eq!(code, 200);
    assert!(first.starts_with(b"RRF2"), "an .rrd stream");
    assert!(file.exists(), "the rendered recording is kept");
    assert_eq!(std::fs::read(&file).expect("kept file"), first);
    let (code, again) = app.get_bytes(&path).await;
    assert_eq!((code, again), (200, first));
    let leftovers: Vec<_> = std::fs::read_dir(app.dir.path())
        .expect("data dir")
        .filter_map(std::result::Result::ok)
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
    app.stop().await;
}

#[tokio::test]
async fn every_ended_job_leaves_the_live_hub() {
    let app = spawn_app().await;
    // Jobs this short can end before their submission has answered: their live channels must
    // still be opened before and closed after, never left behind.
    let mut ids = Vec::new();
    for _ in 0..40 {
        ids.push(app.submit(r#"{"duration_s": 0.002}"#).await);
    }
    for id in &ids {
        assert_eq!(app.wait(id).await["status"], "succeeded");
    }
    let mut left = usize::MAX;
    for _ in 0..200 {
        left = app.server.state.hub.all().len();
        if left == 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(left, 0, "live entries left after every job ended");
    app.stop().await;
}

/// Browsers do not apply CORS to WebSocket upgrades: the server checks `Origin` itself.
#[tokio::test]
async fn websocket_upgrades_from_other_origins_are_refused() {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let app = spawn_app_with(
        |c| c.cors_origins = vec!["http://allowed.example".into()],
        engine_runner(),
    )
    .await;
    let id = app.submit(SHORT).await;
    app.wait(&id).await;
    let ws_url = format!("{}/v1/jobs/{id}/stream", app.url.replace("http", "ws"));
    let host = app.url.trim_start_matches("http://").to_string();
    for (origin, ok) in [
        (None, true),
        (Some("http://allowed.example".to_string()), true),
        (Some(format!("http://{host}")), true),
        (Some("http://evil.example".to_string()), false),
        (Some("null".to_string()), false),
    ] {
        let mut req = ws_url.as_str().into_client_request().expect("request");
        if let Some(o) = &origin {
            req.headers_mut()
                .insert("origin", o.parse().expect("header value"));
        }
        match tokio_tungstenite::connect_async(req).await {
            Ok(_) => assert!(ok, "{origin:?} was let in"),
            Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
                assert!(!ok, "{origin:?} was refused");
                assert_eq!(resp.status().as_u16(), 403);
            }
            Err(e) => panic!("{origin:?}: {e}"),
        }
    }
    app.stop().await;
}

/// A job runs under the limits it was accepted under: one stored with a longest duration of 10 s
/// runs its 5 s, and gets its recording, on a server whose limit is now 2 s, where the same
/// scenario submitted anew is refused.
#[tokio::test]
async fn a_job_runs_under_the_limits_it_was_accepted_under() {
    use seasim_server::store::{NewJob, Store, now_ms};
    let (dir, store) = common::sqlite_store("s.db").await;
    let scenario = r#"{"duration_s": 5, "solver": {"kind": "rk4"}}"#;
    let canonical = serde_json::to_string(&seasim_api::parse_scenario(scenario).expect("parses"))
        .expect("json");
    let accepted = seasim_api::Limits {
        max_duration_s: 10.0,
        ..seasim_api::Limits::DEFAULT
    };
    let id = uuid::Uuid::new_v4();
    store
        .insert_jobs(&[NewJob {
            id,
            name: None,
            scenario: canonical,
            sweep_id: None,
            created_ms: now_ms(),
            limits: accepted,
        }])
        .await
        .expect("insert");
    let app = common::spawn_app_on_store(dir, store, |c| c.max_duration_s = 2.0).await;
    let job = app.wait(&id.to_string()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["result"], local_result(scenario));
    let (status, rrd) = app.get_bytes(&format!("/v1/jobs/{id}/recording.rrd")).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&rrd));
    let refused = app.post("/v1/jobs", scenario).await;
    assert_eq!(refused.status(), 422);
    let body: Value = refused.json().await.expect("json");
    assert_eq!(body["field"], "duration_s", "{body}");
    app.stop().await;
}
