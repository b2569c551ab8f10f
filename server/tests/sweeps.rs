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
        "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.5}},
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
        let scenario = serde_json::json!({"duration_s": 1.0, "metrics": {"transient_s": 0.5},
            "gains": {"k1": k1, "k2": k2}});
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
    let csv = app.get_text(&format!("/v1/sweeps/{id}/results.csv")).await;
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
    // The counts alone (a progress poll): the table's figures, no rows; a bad parameter named.
    let id = acc["id"].as_str().expect("id");
    let (code, counts) = app.get_json(&format!("/v1/sweeps/{id}?rows=false")).await;
    assert_eq!(code, 200, "{counts}");
    common::assert_counts_match(&counts, &table);
    assert_eq!(counts["by_status"]["succeeded"], 3, "{counts}");
    for (query, field) in [("rows=maybe", "rows"), ("rows=false&sort=speed", "sort")] {
        let (code, e) = app.get_json(&format!("/v1/sweeps/{id}?{query}")).await;
        assert_eq!(
            (code, e["field"].as_str()),
            (400, Some(field)),
            "{query}: {e}"
        );
    }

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
    for rows in ["", "?rows=false"] {
        let (code, _) = app
            .get_json(&format!(
                "/v1/sweeps/00000000-0000-0000-0000-000000000000{rows}"
            ))
            .await;
        assert_eq!(code, 404, "{rows}");
    }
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

/// With the default settings an idle server takes a sweep of the most points a sweep may have:
/// the queue bound counts the points, and holds ten such sweeps.
#[tokio::test]
async fn a_sweep_of_the_most_points_is_accepted_with_the_default_queue() {
    let app = spawn_app().await;
    let body = format!(
        r#"{{"base": {{"duration_s": 0.01}}, "axes": [
            {{"path": "gains.k1", "range": {{"start": 1, "stop": 2, "num": {}}}}}]}}"#,
        seasim_api::MAX_SWEEP_POINTS
    );
    let r = app.post("/v1/sweeps", &body).await;
    assert_eq!(r.status().as_u16(), 202);
    let acc: Value = r.json().await.expect("json");
    assert_eq!(acc["points"], seasim_api::MAX_SWEEP_POINTS);
    let (_, page) = app.get_json("/v1/jobs?limit=1").await;
    assert_eq!(page["total"], seasim_api::MAX_SWEEP_POINTS);
    app.stop().await;
}

/// Submit a sweep and wait for all its points; its id.
async fn run_sweep(app: &common::TestApp, body: &str) -> String {
    let r = app.post("/v1/sweeps", body).await;
    assert_eq!(r.status().as_u16(), 202);
    let id = r.json::<Value>().await.expect("json")["id"]
        .as_str()
        .expect("id")
        .to_string();
    wait_sweep(app, &id).await;
    id
}

/// The metrics after the transient, which an empty window leaves unmeasured.
const WINDOW_METRICS: [&str; 7] = [
    "max_abs_error_after_transient_rad",
    "rms_error_rad",
    "iae_rad_s",
    "ise_rad2_s",
    "itae_rad_s2",
    "rms_u_eq_m_s2",
    "total_variation_u_eq_m_s2",
];

/// A sweep over the controller period whose long periods diverge within milliseconds: sorted by
/// an error metric either way, through the API and the page, the diverged points come last and
/// carry no error figure (null, never a 0 that reads as perfect tracking).
#[tokio::test]
async fn diverged_points_come_last_and_show_no_error_figure() {
    let app = spawn_app().await;
    let id = run_sweep(
        &app,
        r#"{"base": {"duration_s": 2, "gains": {"set": "digital"}},
            "axes": [{"path": "sampling.period_s", "values": [0.02, 0.001, 0.05, 0.003]}]}"#,
    )
    .await;
    for key in ["max_abs_error_after_transient_rad", "rms_error_rad"] {
        for order in ["asc", "desc"] {
            let (code, v) = app
                .get_json(&format!("/v1/sweeps/{id}?sort={key}&order={order}"))
                .await;
            assert_eq!(code, 200, "{v}");
            let rows = v["rows"].as_array().expect("rows");
            let statuses: Vec<&str> = rows
                .iter()
                .map(|r| r["status"].as_str().expect("s"))
                .collect();
            assert_eq!(
                statuses,
                ["succeeded", "succeeded", "diverged", "diverged"],
                "{key} {order}"
            );
            let figures: Vec<f64> = rows[..2]
                .iter()
                .map(|r| r["metrics"][key].as_f64().expect("a figure"))
                .collect();
            let sorted = if order == "asc" {
                figures[0] <= figures[1]
            } else {
                figures[0] >= figures[1]
            };
            assert!(sorted, "{key} {order}: {figures:?}");
            for r in &rows[2..] {
                for k in WINDOW_METRICS {
                    assert!(r["metrics"][k].is_null(), "{k} of {r}");
                }
                assert_eq!(r["metrics"]["window_s"], 0.0);
            }

            // The page lists the rows in the same order.
            let html = String::from_utf8(
                app.get_bytes(&format!("/sweeps/{id}?sort={key}&order={order}"))
                    .await
                    .1,
            )
            .expect("utf-8");
            let at = |s: &str| html.match_indices(s).map(|(i, _)| i).collect::<Vec<_>>();
            let (ok, bad) = (
                at(r#"<td class="succeeded">"#),
                at(r#"<td class="diverged">"#),
            );
            assert_eq!((ok.len(), bad.len()), (2, 2));
            assert!(
                ok[1] < bad[0],
                "{key} {order}: diverged rows before succeeded ones"
            );
        }
    }
    // The diverged job's own result: partial metrics up to where it stopped, no 0.0 error figure.
    let (_, v) = app.get_json(&format!("/v1/sweeps/{id}")).await;
    let diverged = v["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .find(|r| r["status"] == "diverged")
        .expect("a diverged point");
    let (_, job) = app
        .get_json(&format!(
            "/v1/jobs/{}",
            diverged["job_id"].as_str().expect("job")
        ))
        .await;
    let result = &job["result"];
    assert!(
        result["message"]
            .as_str()
            .expect("message")
            .starts_with("diverged at t = ")
    );
    let end = result["end_time_s"].as_f64().expect("end");
    assert!(end > 0.0 && end < 0.1, "{result}");
    for k in WINDOW_METRICS {
        assert!(result["metrics"][k].is_null(), "{k}: {result}");
    }
    assert!(
        result["metrics"]["max_abs_error_rad"]
            .as_f64()
            .expect("whole-run max")
            > 0.0
    );
    // Its progress is where it stopped, not 100 %.
    let progress = job["progress"].as_f64().expect("progress");
    assert!(
        (progress - end / 2.0).abs() < 1e-12,
        "{progress} for {end} s of 2 s"
    );
    app.stop().await;
}

/// A run no longer than the transient measured nothing after it: those metrics are null, and
/// its result says why, naming the two fields to change.
#[tokio::test]
async fn an_empty_metrics_window_is_null_with_a_warning() {
    let app = spawn_app().await;
    let id = app.submit(r#"{"duration_s": 1.0}"#).await;
    let v = app.wait(&id).await;
    assert_eq!(v["status"], "succeeded");
    let r = &v["result"];
    for k in WINDOW_METRICS {
        assert!(r["metrics"][k].is_null(), "{k}: {r}");
    }
    let warnings = r["warnings"].as_array().expect("warnings");
    assert_eq!(warnings.len(), 1, "{r}");
    let w = warnings[0].as_str().expect("text");
    assert!(
        w.contains("duration_s") && w.contains("metrics.transient_s"),
        "{w}"
    );
    // A run with a window has figures and no warning.
    let v = app.wait(&app.submit(r#"{"duration_s": 1.5}"#).await).await;
    assert!(
        v["result"]["metrics"]["rms_error_rad"]
            .as_f64()
            .expect("rms")
            > 0.0
    );
    assert!(v["result"].get("warnings").is_none(), "{v}");
    app.stop().await;
}

/// On a two-axis grid's heat map the points that did not succeed have a colour of their own,
/// named in a legend; a grid where every point succeeded has no such entry.
#[tokio::test]
async fn the_heat_map_shows_points_that_did_not_succeed_in_their_own_colour() {
    let app = spawn_app().await;
    let mut pages = Vec::new();
    for periods in ["[0.001, 0.02]", "[0.001, 0.003]"] {
        let body = format!(
            r#"{{"base": {{"duration_s": 1.5, "gains": {{"set": "digital"}}}},
                "axes": [{{"path": "sampling.period_s", "values": {periods}}},
                         {{"path": "gains.k2", "values": [40, 60]}}]}}"#
        );
        let id = run_sweep(&app, &body).await;
        let (code, html) = app.get_bytes(&format!("/sweeps/{id}")).await;
        assert_eq!(code, 200);
        pages.push(String::from_utf8(html).expect("utf-8"));
    }
    assert!(pages[0].contains("did not succeed"), "{}", pages[0]);
    assert!(
        pages[0].contains(r##"fill="#D62728""##),
        "the cells' colour"
    );
    assert!(!pages[1].contains("did not succeed"));
    app.stop().await;
}
