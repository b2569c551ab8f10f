//! Sweeps end to end: the table of a sweep equals the results of its points run one by one.

mod common;

use common::spawn_app;
use serde_json::Value;
use std::collections::HashMap;
use std::time::Duration;

async fn wait_sweep(app: &common::TestApp, id: &str) -> Value {
    for _ in 0..12000 {
        let (code, v) = app.get_json(&format!("/v1/sweeps/{id}")).await;
        assert_eq!(code, 200);
        if v["done"] == v["points"] {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!("sweep {id} did not finish");
}

#[tokio::test]
async fn a_50_point_sweep_table_matches_50_single_jobs() {
    let app = spawn_app().await;
    let sweep = r#"{
        "name": "k1 x k2",
        "base": {"duration_s": 1.0},
        "axes": [
            {"path": "gains.k1", "values": [0.5, 1, 2, 5, 10]},
            {"path": "gains.k2", "range": {"start": 1, "stop": 50, "num": 10, "log": true}}
        ]
    }"#;
    let r = app.post("/v1/sweeps", sweep).await;
    assert_eq!(r.status().as_u16(), 202);
    let acc: Value = r.json().await.expect("json");
    assert_eq!(acc["points"], 50);
    assert_eq!(acc["unique_points"], 50);
    let id = acc["id"].as_str().expect("id").to_string();
    let table = wait_sweep(&app, &id).await;
    let rows = table["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 50);
    assert_eq!(table["progress"], 1.0);

    // The same 50 points as single jobs.
    let mut singles = Vec::new();
    for row in rows {
        let k1 = row["values"]["gains.k1"].as_f64().expect("k1");
        let k2 = row["values"]["gains.k2"].as_f64().expect("k2");
        let scenario = serde_json::json!({"duration_s": 1.0, "gains": {"k1": k1, "k2": k2}});
        singles.push((row.clone(), app.submit(&scenario.to_string()).await));
    }
    for (row, job) in singles {
        let v = app.wait(&job).await;
        assert_eq!(v["status"], row["status"]);
        assert_eq!(
            v["result"]["metrics"], row["metrics"],
            "point {}",
            row["index"]
        );
    }

    // Sorting by a metric, both ways.
    let (_, asc) = app
        .get_json(&format!("/v1/sweeps/{id}?sort=settling_time_s&order=asc"))
        .await;
    let st: Vec<f64> = asc["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .filter_map(|r| r["metrics"]["settling_time_s"].as_f64())
        .collect();
    assert!(
        st.len() >= 2 && st.windows(2).all(|w| w[0] <= w[1]),
        "{st:?}"
    );
    let (_, desc) = app
        .get_json(&format!("/v1/sweeps/{id}?sort=rms_error_rad&order=desc"))
        .await;
    let rms: Vec<f64> = desc["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|r| r["metrics"]["rms_error_rad"].as_f64().expect("rms"))
        .collect();
    assert!(rms.windows(2).all(|w| w[0] >= w[1]));
    let (code, bad) = app.get_json(&format!("/v1/sweeps/{id}?sort=speed")).await;
    assert_eq!(code, 400);
    assert_eq!(bad["field"], "sort");

    // The CSV has the same numbers.
    let csv = app
        .http
        .get(format!("{}/v1/sweeps/{id}/results.csv", app.url))
        .send()
        .await
        .expect("csv")
        .text()
        .await
        .expect("text");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert_eq!(
        &header[..5],
        &["index", "gains.k1", "gains.k2", "job_id", "status"]
    );
    let col = header
        .iter()
        .position(|h| *h == "rms_error_rad")
        .expect("rms column");
    let by_index: HashMap<i64, &Value> = rows
        .iter()
        .map(|r| (r["index"].as_i64().expect("index"), r))
        .collect();
    let mut n = 0;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let row = by_index[&f[0].parse::<i64>().expect("index")];
        let v: f64 = f[col].parse().expect("f64");
        assert_eq!(Some(v), row["metrics"]["rms_error_rad"].as_f64());
        n += 1;
    }
    assert_eq!(n, 50);
    app.stop().await;
}

#[tokio::test]
async fn identical_points_run_once_and_bad_sweeps_name_the_field() {
    let app = spawn_app().await;
    let sweep = r#"{"base": {"duration_s": 0.2},
        "axes": [{"path": "gains.rho", "values": [3, 3.0, 4]}]}"#;
    let r = app.post("/v1/sweeps", sweep).await;
    assert_eq!(r.status().as_u16(), 202);
    let acc: Value = r.json().await.expect("json");
    assert_eq!(acc["points"], 3);
    assert_eq!(acc["unique_points"], 2);
    let table = wait_sweep(&app, acc["id"].as_str().expect("id")).await;
    let rows = table["rows"].as_array().expect("rows");
    assert_eq!(rows[0]["job_id"], rows[1]["job_id"]);
    assert_ne!(rows[0]["job_id"], rows[2]["job_id"]);
    let (_, page) = app.get_json("/v1/jobs").await;
    assert_eq!(page["total"], 2, "two runs for three points");

    let cases: &[(&str, u16, &str)] = &[
        (r#"{"axes": []}"#, 422, "axes"),
        (r#"{"axes": [{"path": "gains.c"}]}"#, 422, "axes[0]"),
        (
            r#"{"axes": [{"path": "gains.c", "values": [1, -2]}]}"#,
            422,
            "gains.c",
        ),
        (
            r#"{"axes": [{"path": "gains.cc", "values": [1]}]}"#,
            422,
            "gains.cc",
        ),
        (
            r#"{"axes": [{"path": "gains.c", "values": [1]}], "modes": 1}"#,
            400,
            "modes",
        ),
        (
            r#"{"axes": [{"path": "gains.c", "values": [1]}], "mode": {"random": {"samples": 0}}}"#,
            422,
            "mode.random.samples",
        ),
    ];
    for (body, code, field) in cases {
        let r = app.post("/v1/sweeps", body).await;
        assert_eq!(r.status().as_u16(), *code, "{body}");
        let v: Value = r.json().await.expect("json");
        assert_eq!(v["field"], *field, "{body}: {v}");
    }
    let (code, _) = app
        .get_json("/v1/sweeps/00000000-0000-0000-0000-000000000000")
        .await;
    assert_eq!(code, 404);
    app.stop().await;
}

/// A sweep request's size is checked from its axes before anything is expanded: a body of almost
/// 4 MiB of range axes is refused by that check (the error it gives, not the expansion's).
#[tokio::test]
async fn an_oversized_sweep_is_refused_by_the_size_check() {
    let app = spawn_app().await;
    let axis = r#"{"path": "gains.k1", "range": {"start": 1, "stop": 2, "num": 10000}}"#;
    let n = (4 * 1024 * 1024 - 100) / (axis.len() + 1);
    let body = format!(r#"{{"axes": [{}]}}"#, vec![axis; n].join(","));
    assert!(body.len() < 4 * 1024 * 1024);
    let r = app.post("/v1/sweeps", &body).await;
    assert_eq!(r.status().as_u16(), 422);
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["field"], "axes");
    assert_eq!(v["message"], format!("at most 32 axes, got {n}"));
    // Within the axis count, the grid's size is the product of the axes' sizes, not built.
    let grid = r#"{"axes": [
        {"path": "gains.k1", "range": {"start": 1, "stop": 2, "num": 10000}},
        {"path": "gains.k2", "range": {"start": 1, "stop": 2, "num": 10000}},
        {"path": "gains.c", "range": {"start": 1, "stop": 2, "num": 10000}}]}"#;
    let r = app.post("/v1/sweeps", grid).await;
    assert_eq!(r.status().as_u16(), 422);
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["message"], "the grid has more than 10000 points");
    let (_, page) = app.get_json("/v1/jobs").await;
    assert_eq!(page["total"], 0);
    app.stop().await;
}
