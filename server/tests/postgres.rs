//! The team deployment, end to end: `--role api` and `--role worker` processes of the real binary
//! sharing a PostgreSQL database (created and dropped per test). Skipped, with a note, unless
//! `SEASIM_TEST_DATABASE_URL` is set; `.ci/run` sets it.

mod common;

use common::pg::{Proc, TestDb};
use common::{get_json_at, job_ended, spawn_app, until};
use futures_util::StreamExt;
use serde_json::{Value, json};
use sqlx::Row;
use std::collections::HashMap;
use std::time::{Duration, Instant};

async fn post(http: &reqwest::Client, url: &str, body: &Value) -> (u16, Value) {
    let r = http
        .post(url)
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .expect("request");
    (r.status().as_u16(), r.json().await.expect("json"))
}

/// The id and attempt of a job running on `w`, if the store says there is one.
async fn held_by(pool: &sqlx::PgPool, w: &Proc) -> Option<(uuid::Uuid, i64)> {
    sqlx::query(
        "SELECT id, attempts FROM jobs WHERE status = 'running' AND lease_worker LIKE $1 || '%' LIMIT 1",
    )
    .bind(w.worker_prefix())
    .fetch_optional(pool)
    .await
    .expect("query")
    .map(|r| (r.get("id"), r.get("attempts")))
}

/// Wait until `w` runs a job.
async fn running_on(pool: &sqlx::PgPool, w: &Proc) -> (uuid::Uuid, i64) {
    let t = Instant::now();
    loop {
        if let Some(job) = held_by(pool, w).await {
            return job;
        }
        assert!(t.elapsed().as_secs() < 60, "no job ran on the worker");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// Wait until `w` runs a job, then stop it (`SIGSTOP`) in the middle of one; returns the job its
/// lease holds and the attempt, which cannot end while `w` is stopped.
async fn stopped_mid_job(pool: &sqlx::PgPool, w: &Proc) -> (uuid::Uuid, i64) {
    running_on(pool, w).await;
    w.stop_when(|| held_by(pool, w)).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_300_point_sweep_survives_a_killed_worker_and_an_api_restart() {
    let Some(db) =
        TestDb::create("a_300_point_sweep_survives_a_killed_worker_and_an_api_restart").await
    else {
        return;
    };
    let http = reqwest::Client::new();
    let pool = db.pool().await;
    let mut api_proc = db.api();
    let workers: Vec<Proc> = (0..3).map(|_| db.worker("1")).collect();
    let spec = json!({
        "name": "k2 line",
        "base": {"duration_s": 0.4},
        "axes": [{"path": "gains.k2", "range": {"start": 1, "stop": 30, "num": 300}}]
    });
    let (code, acc) = post(&http, &format!("{}/v1/sweeps", api_proc.url), &spec).await;
    assert_eq!(code, 202, "{acc}");
    assert_eq!(
        (acc["points"].as_u64(), acc["unique_points"].as_u64()),
        (Some(300), Some(300))
    );
    let sweep = acc["id"].as_str().expect("id").to_string();

    // SIGKILL the first worker in the middle of a job.
    let (killed_job, killed_attempt) = stopped_mid_job(&pool, &workers[0]).await;
    workers[0].signal("KILL");
    let killed_prefix = workers[0].worker_prefix();

    // Restart the API process once, while the sweep runs.
    api_proc.signal("TERM");
    api_proc.wait();
    api_proc = db.api();

    let table = until(
        &http,
        &format!("{}/v1/sweeps/{sweep}", api_proc.url),
        300,
        |v| v["done"] == v["points"],
    )
    .await;
    let rows = table["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 300);
    assert!(rows.iter().all(|r| r["status"] == "succeeded"), "{table}");
    // The counts alone, as a progress poll asks them, agree with the table.
    let (_, counts) = get_json_at(
        &http,
        &format!("{}/v1/sweeps/{sweep}?rows=false", api_proc.url),
    )
    .await;
    common::assert_counts_match(&counts, &table);

    // Every job ended exactly once, by its last attempt, and no attempt is left running.
    let per_job = sqlx::query(
        "SELECT j.id, j.attempts, count(a.*) AS rows, \
           count(*) FILTER (WHERE a.outcome = 'ended') AS ended, \
           max(a.attempt) FILTER (WHERE a.outcome = 'ended') AS ended_attempt, \
           count(*) FILTER (WHERE a.outcome = 'running') AS running \
         FROM jobs j JOIN job_attempts a ON a.job_id = j.id GROUP BY j.id, j.attempts",
    )
    .fetch_all(&pool)
    .await
    .expect("query");
    assert_eq!(per_job.len(), 300);
    for r in &per_job {
        let (attempts, rows, ended, ended_attempt, running): (i64, i64, i64, Option<i64>, i64) = (
            r.get("attempts"),
            r.get("rows"),
            r.get("ended"),
            r.get("ended_attempt"),
            r.get("running"),
        );
        assert_eq!(
            ended,
            1,
            "job {} ended {ended} times",
            r.get::<uuid::Uuid, _>("id")
        );
        assert_eq!(ended_attempt, Some(attempts));
        assert_eq!(rows, attempts);
        assert_eq!(running, 0);
    }
    // The killed worker's job: its attempt expired and another worker ended the job.
    let killed = sqlx::query(
        "SELECT attempt, worker_id, outcome FROM job_attempts WHERE job_id = $1 ORDER BY attempt",
    )
    .bind(killed_job)
    .fetch_all(&pool)
    .await
    .expect("query");
    let killed: Vec<(i64, String, String)> = killed
        .iter()
        .map(|r| (r.get("attempt"), r.get("worker_id"), r.get("outcome")))
        .collect();
    let (a, w, o) = &killed[(killed_attempt - 1) as usize];
    assert_eq!((*a, o.as_str()), (killed_attempt, "expired"), "{killed:?}");
    assert!(w.starts_with(&killed_prefix));
    let (_, w_last, o_last) = killed.last().expect("attempts");
    assert_eq!(o_last, "ended");
    assert!(!w_last.starts_with(&killed_prefix), "{killed:?}");
    let workers_used: i64 = sqlx::query(
        "SELECT count(DISTINCT worker_id) AS n FROM job_attempts WHERE outcome = 'ended'",
    )
    .fetch_one(&pool)
    .await
    .expect("query")
    .get("n");
    assert!(workers_used >= 2, "{workers_used} workers ended jobs");

    // The same sweep on the embedded store gives the same table, bit for bit.
    let local = spawn_app().await;
    let r = local.post("/v1/sweeps", &spec.to_string()).await;
    assert_eq!(r.status().as_u16(), 202);
    let lid = r.json::<Value>().await.expect("json")["id"]
        .as_str()
        .expect("id")
        .to_string();
    let ltable = until(&http, &format!("{}/v1/sweeps/{lid}", local.url), 300, |v| {
        v["done"] == v["points"]
    })
    .await;
    let by_index: HashMap<i64, &Value> = ltable["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|r| (r["index"].as_i64().expect("index"), r))
        .collect();
    for r in rows {
        let l = by_index[&r["index"].as_i64().expect("index")];
        assert_eq!(r["values"], l["values"]);
        // serde_json parses floats exactly (float_roundtrip): equal values are equal bits.
        assert_eq!(r["metrics"], l["metrics"], "point {}", r["index"]);
    }
    local.stop().await;
    drop(workers);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_paused_worker_cannot_overwrite_the_attempt_that_replaced_it() {
    let Some(db) =
        TestDb::create("a_paused_worker_cannot_overwrite_the_attempt_that_replaced_it").await
    else {
        return;
    };
    let http = reqwest::Client::new();
    let pool = db.pool().await;
    let api_proc = db.api();
    let mut first = db.worker("1");
    // About a second of simulation.
    let (code, acc) = post(
        &http,
        &format!("{}/v1/jobs", api_proc.url),
        &json!({"duration_s": 25, "solver": {"kind": "rk4"}}),
    )
    .await;
    assert_eq!(code, 202);
    let id = acc["id"].as_str().expect("id").to_string();
    let (job, attempt) = stopped_mid_job(&pool, &first).await;
    assert_eq!((job.to_string(), attempt), (id.clone(), 1));
    let second = db.worker("1");
    let url = format!("{}/v1/jobs/{id}", api_proc.url);
    let done = until(&http, &url, 120, job_ended).await;
    assert_eq!(done["status"], "succeeded");
    assert_eq!(done["attempts"], 2);
    let stored = |pool: &sqlx::PgPool| {
        let pool = pool.clone();
        async move {
            let r =
                sqlx::query("SELECT status, result, finished_ms, attempts FROM jobs WHERE id = $1")
                    .bind(job)
                    .fetch_one(&pool)
                    .await
                    .expect("query");
            (
                r.get::<String, _>("status"),
                r.get::<Option<String>, _>("result"),
                r.get::<Option<i64>, _>("finished_ms"),
                r.get::<i64, _>("attempts"),
            )
        }
    };
    let before = stored(&pool).await;

    // Resumed, the first worker finds its attempt superseded and discards its end.
    first.assert_running();
    first.signal("CONT");
    let metrics = format!("{}/metrics", first.url);
    let t = Instant::now();
    loop {
        let answer = http.get(&metrics).send().await;
        if answer.is_err() {
            // Say how the worker ended, if it did.
            first.assert_running();
        }
        let text = answer.expect("metrics").text().await.expect("text");
        if text
            .lines()
            .any(|l| l == "seasim_attempts_superseded_total 1")
        {
            break;
        }
        assert!(
            t.elapsed().as_secs() < 60,
            "the resumed worker never gave up its attempt:\n{text}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(stored(&pool).await, before);
    let att: Vec<(i64, String, String)> = sqlx::query(
        "SELECT attempt, worker_id, outcome FROM job_attempts WHERE job_id = $1 ORDER BY attempt",
    )
    .bind(job)
    .fetch_all(&pool)
    .await
    .expect("query")
    .iter()
    .map(|r| (r.get("attempt"), r.get("worker_id"), r.get("outcome")))
    .collect();
    assert_eq!(att.len(), 2, "{att:?}");
    assert_eq!((att[0].0, att[0].2.as_str()), (1, "expired"));
    assert!(att[0].1.starts_with(&first.worker_prefix()));
    assert_eq!((att[1].0, att[1].2.as_str()), (2, "ended"));
    assert!(att[1].1.starts_with(&second.worker_prefix()));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_through_the_api_stops_a_job_in_a_worker_process() {
    let Some(db) = TestDb::create("cancel_through_the_api_stops_a_job_in_a_worker_process").await
    else {
        return;
    };
    let http = reqwest::Client::new();
    let pool = db.pool().await;
    let api_proc = db.api();
    let w = db.worker("1");
    let (_, acc) = post(
        &http,
        &format!("{}/v1/jobs", api_proc.url),
        &json!({"duration_s": 600, "solver": {"kind": "rk4"}}),
    )
    .await;
    let id = acc["id"].as_str().expect("id").to_string();
    // Ten minutes of RK4: the job is still running when the cancel arrives.
    running_on(&pool, &w).await;
    let asked = Instant::now();
    let r = http
        .delete(format!("{}/v1/jobs/{id}", api_proc.url))
        .send()
        .await
        .expect("delete");
    assert_eq!(r.status().as_u16(), 202);
    let done = until(
        &http,
        &format!("{}/v1/jobs/{id}", api_proc.url),
        60,
        job_ended,
    )
    .await;
    eprintln!(
        "cancel reached the worker and ended the job in {:?}",
        asked.elapsed()
    );
    assert_eq!(done["status"], "cancelled");
    assert!(done["result"]["end_time_s"].as_f64().expect("end time") < 600.0);
    let outcome: String = sqlx::query("SELECT outcome FROM job_attempts WHERE job_id = $1")
        .bind(uuid::Uuid::parse_str(&id).expect("uuid"))
        .fetch_one(&pool)
        .await
        .expect("query")
        .get("outcome");
    assert_eq!(
        outcome, "ended",
        "the worker itself stored the cancelled end"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_websocket_on_the_api_streams_a_job_running_in_a_worker_process() {
    let Some(db) =
        TestDb::create("a_websocket_on_the_api_streams_a_job_running_in_a_worker_process").await
    else {
        return;
    };
    let http = reqwest::Client::new();
    let api_proc = db.api();
    let _w = db.worker("1");
    let (_, acc) = post(
        &http,
        &format!("{}/v1/jobs", api_proc.url),
        &json!({"duration_s": 20, "solver": {"kind": "rk4"}}),
    )
    .await;
    let id = acc["id"].as_str().expect("id").to_string();
    let ws_url = format!("{}/v1/jobs/{id}/stream", api_proc.url.replace("http", "ws"));
    let (mut ws, _) = tokio_tungstenite::connect_async(&ws_url).await.expect("ws");
    let mut msgs = Vec::new();
    while let Some(m) = ws.next().await {
        let m = m.expect("message");
        if m.is_text() {
            msgs.push(serde_json::from_str::<Value>(m.to_text().expect("text")).expect("json"));
        }
    }
    let count = |k: &str| msgs.iter().filter(|m| m["type"] == k).count();
    assert_eq!(
        msgs.first().map(|m| m["type"].clone()),
        Some(json!("state"))
    );
    assert!(
        count("progress") >= 3,
        "{} progress messages",
        count("progress")
    );
    assert!(count("sample") >= 10, "{} samples", count("sample"));
    let times: Vec<f64> = msgs
        .iter()
        .filter(|m| m["type"] == "sample")
        .map(|m| m["t"].as_f64().expect("t"))
        .collect();
    assert!(
        times.windows(2).all(|w| w[1] > w[0]),
        "samples in time order"
    );
    let fin = msgs.last().expect("final");
    assert_eq!(fin["type"], "final");
    assert_eq!(fin["status"], "succeeded");
    let (_, job) = get_json_at(&http, &format!("{}/v1/jobs/{id}", api_proc.url)).await;
    assert_eq!(fin["result"], job["result"]);
}
