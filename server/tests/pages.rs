//! The web pages over a real server: what each page shows, their refresh while work runs, the
//! plots (SVG drawn by the server), and their errors. A real browser renders them in
//! `tests/web` (run by `.ci/run`).

mod common;

use common::spawn_app;
use serde_json::Value;

async fn page(app: &common::TestApp, path: &str) -> (u16, String) {
    let (code, body) = app.get_bytes(path).await;
    (code, String::from_utf8(body).expect("UTF-8 page"))
}

async fn wait_sweep(app: &common::TestApp, id: &str) -> Value {
    for _ in 0..6000 {
        let (_, v) = app.get_json(&format!("/v1/sweeps/{id}")).await;
        if v["done"] == v["points"] {
            return v;
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    panic!("sweep {id} did not end");
}

#[tokio::test]
async fn the_pages_show_jobs_sweeps_plots_and_metrics() {
    let app = spawn_app().await;
    let (code, empty) = page(&app, "/").await;
    assert_eq!(code, 200);
    assert!(empty.contains("No jobs yet") && empty.contains("No sweeps yet"));

    let id = app
        .submit(r#"{"name": "short <run>", "duration_s": 0.5, "metrics": {"transient_s": 0.1}}"#)
        .await;
    let job = app.wait(&id).await;
    let (code, html) = page(&app, &format!("/jobs/{id}")).await;
    assert_eq!(code, 200);
    // Names are escaped; the plot is inline SVG; every metric is in the table, as the API says.
    assert!(
        html.contains("short &#60;run&#62;") || html.contains("short &lt;run&gt;"),
        "{html}"
    );
    assert!(!html.contains("short <run>"));
    assert!(html.contains("<svg") && html.contains("tracking error"));
    assert!(
        !html.contains("http-equiv=\"refresh\""),
        "an ended job's page stays still"
    );
    let rms = job["result"]["metrics"]["rms_error_rad"]
        .as_f64()
        .unwrap_or(f64::NAN);
    assert!(
        html.contains(&format!("{rms:.4e}")),
        "rms {rms} in the page"
    );
    for link in ["trace?format=csv", "recording.rrd", "open-in-rerun"] {
        assert!(html.contains(link), "{link}");
    }
    let recording = format!("{}/v1/jobs/{id}/recording.rrd", app.url);
    let encoded: String = recording.replace(':', "%3A").replace('/', "%2F");
    assert!(
        html.contains(&format!(
            "https://app.rerun.io/version/0.36.3/?url={encoded}"
        )),
        "open in Rerun links the recording"
    );

    // A long job: its page refreshes itself and has no plot yet.
    let long = app
        .submit(r#"{"duration_s": 600, "solver": {"kind": "rk4"}}"#)
        .await;
    let (_, html) = page(&app, &format!("/jobs/{long}")).await;
    assert!(html.contains("http-equiv=\"refresh\""));
    assert!(html.contains("The plots appear when the job ends"));
    let (_, index) = page(&app, "/").await;
    assert!(
        index.contains("http-equiv=\"refresh\""),
        "running work: the list refreshes"
    );
    assert!(index.contains(&format!("/jobs/{id}")) && index.contains(&format!("/jobs/{long}")));
    let (code, _) = app.delete(&format!("/v1/jobs/{long}")).await;
    assert!(code == 200 || code == 202);
    app.wait(&long).await;

    // A two-axis grid: a heat map with one cell per point; the table sorted as asked.
    let r = app
        .post(
            "/v1/sweeps",
            r#"{"name": "c x k2", "base": {"duration_s": 0.3, "metrics": {"transient_s": 0.1}},
               "axes": [{"path": "gains.c", "values": [2, 10, 40]},
                        {"path": "gains.k2", "values": [1, 5]}]}"#,
        )
        .await;
    let grid: Value = r.json().await.expect("json");
    let grid = grid["id"].as_str().expect("id").to_string();
    let v = wait_sweep(&app, &grid).await;
    let (code, html) = page(
        &app,
        &format!("/sweeps/{grid}?sort=rms_error_rad&order=desc"),
    )
    .await;
    assert_eq!(code, 200);
    assert!(
        html.contains("log10 rms_error_rad"),
        "heat map of the sorted metric"
    );
    let mut rms: Vec<f64> = v["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|r| r["metrics"]["rms_error_rad"].as_f64().expect("rms"))
        .collect();
    rms.sort_by(|a, b| b.total_cmp(a));
    let at = |x: f64| {
        html.find(&format!("{x:.4e}"))
            .expect("every point's metric")
    };
    assert!(at(rms[0]) < at(rms[5]), "largest first");
    assert!(
        html.contains("sort=rms_error_rad&amp;order=asc")
            || html.contains("sort=rms_error_rad&#38;order=asc"),
        "clicking again reverses"
    );
    let (_, index) = page(&app, "/").await;
    assert!(index.contains(&format!("/sweeps/{grid}")) && index.contains("gains.c × gains.k2"));

    // One axis: the metric against it; three axes: the table only, said so.
    let r = app
        .post(
            "/v1/sweeps",
            r#"{"base": {"duration_s": 0.2, "metrics": {"transient_s": 0.1}},
               "axes": [{"path": "gains.k2", "values": [1, 5, 20]}]}"#,
        )
        .await;
    let one: Value = r.json().await.expect("json");
    let one = one["id"].as_str().expect("id").to_string();
    wait_sweep(&app, &one).await;
    let (_, html) = page(&app, &format!("/sweeps/{one}")).await;
    assert!(html.contains("max_abs_error_after_transient_rad against gains.k2"));
    let r = app
        .post(
            "/v1/sweeps",
            r#"{"base": {"duration_s": 0.1}, "axes": [{"path": "gains.k1", "values": [1]},
               {"path": "gains.k2", "values": [5]}, {"path": "gains.c", "values": [10]}]}"#,
        )
        .await;
    let three: Value = r.json().await.expect("json");
    let three = three["id"].as_str().expect("id").to_string();
    wait_sweep(&app, &three).await;
    let (_, html) = page(&app, &format!("/sweeps/{three}")).await;
    assert!(html.contains("sweeps of 3 axes are shown as a table only"));
    app.stop().await;
}

#[tokio::test]
async fn unknown_pages_and_bad_sorts_are_refused() {
    let app = spawn_app().await;
    let nobody = uuid::Uuid::new_v4();
    for path in [
        format!("/jobs/{nobody}"),
        format!("/sweeps/{nobody}"),
        "/jobs/not-a-uuid".into(),
    ] {
        let (code, body) = page(&app, &path).await;
        assert_eq!(code, 404, "{path}: {body}");
        // A browser asked: an HTML page, not the API's JSON.
        assert!(
            body.starts_with("<!doctype html>") && body.contains("404 Not Found"),
            "{path}: {body}"
        );
    }
    let r = app
        .post(
            "/v1/sweeps",
            r#"{"base": {"duration_s": 0.1}, "axes": [{"path": "gains.k2", "values": [1, 5]}]}"#,
        )
        .await;
    let v: Value = r.json().await.expect("json");
    let id = v["id"].as_str().expect("id");
    let (code, body) = page(&app, &format!("/sweeps/{id}?sort=speed")).await;
    assert_eq!(code, 400, "{body}");
    assert!(
        body.starts_with("<!doctype html>") && body.contains("<code>sort</code>: unknown metric"),
        "{body}"
    );
    app.stop().await;
}

#[tokio::test]
async fn with_a_token_a_browser_signs_in_and_its_cookie_only_reads() {
    let app = common::spawn_app_with(
        |c| c.token = Some("page-token".into()),
        seasim_server::engine_runner(),
    )
    .await;
    // Not signed in: the pages send the browser to the form; the API answers 401.
    let http = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .expect("client");
    let r = http
        .get(format!("{}/", app.url))
        .send()
        .await
        .expect("request");
    assert_eq!(r.status().as_u16(), 303);
    assert_eq!(r.headers()["location"], "/login");
    let (code, _) = page(&app, "/v1/jobs").await;
    assert_eq!(code, 401);
    let (code, form) = page(&app, "/login").await;
    assert_eq!(code, 200);
    assert!(form.contains("name=\"token\""));

    let sign_in = |token: &'static str| {
        let (http, url) = (http.clone(), app.url.clone());
        async move {
            http.post(format!("{url}/login"))
                .form(&[("token", token)])
                .send()
                .await
                .expect("request")
        }
    };
    let r = sign_in("wrong").await;
    assert_eq!(r.status().as_u16(), 401);
    assert!(r.headers().get("set-cookie").is_none());
    assert!(r.text().await.expect("page").contains("login-failed"));
    let r = sign_in("page-token").await;
    assert_eq!(r.status().as_u16(), 303);
    let cookie = r.headers()["set-cookie"]
        .to_str()
        .expect("cookie")
        .to_string();
    assert!(cookie.starts_with("seasim_token=page-token;"), "{cookie}");
    assert!(
        cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
        "{cookie}"
    );
    let jar = "seasim_token=page-token";

    // The cookie reads pages and the API...
    for path in ["/", "/v1/jobs"] {
        let r = http
            .get(format!("{}{path}", app.url))
            .header("cookie", jar)
            .send()
            .await
            .expect("request");
        assert_eq!(r.status().as_u16(), 200, "{path}");
    }
    // ...but never submits: that takes the bearer token.
    let r = http
        .post(format!("{}/v1/jobs", app.url))
        .header("cookie", jar)
        .header("content-type", "application/json")
        .body("{}")
        .send()
        .await
        .expect("request");
    assert_eq!(r.status().as_u16(), 401);
    let r = http
        .get(format!("{}/", app.url))
        .bearer_auth("page-token")
        .send()
        .await
        .expect("request");
    assert_eq!(r.status().as_u16(), 200);
    app.stop().await;
}

/// `list_sweeps` on both backends: newest first, points counted once each (identical points share
/// a job), ended points counted by their job's status.
async fn sweep_listing(store: std::sync::Arc<dyn seasim_server::store::Store>) {
    use seasim_server::store::{NewJob, NewSweep, SweepPointRecord};
    let job = |created_ms| NewJob {
        id: uuid::Uuid::new_v4(),
        name: None,
        scenario: r#"{"duration_s": 0.1}"#.into(),
        sweep_id: None,
        created_ms,
        limits: seasim_api::Limits::default(),
    };
    let mut made = Vec::new();
    for (n, created_ms) in [(1usize, 10i64), (2, 20)] {
        let id = uuid::Uuid::new_v4();
        let jobs: Vec<NewJob> = (0..2)
            .map(|_| NewJob {
                sweep_id: Some(id),
                ..job(created_ms)
            })
            .collect();
        // Three points over two jobs: points 1 and 2 are the same scenario.
        let points: Vec<SweepPointRecord> = (0..3)
            .map(|i| SweepPointRecord {
                index: i,
                values: vec![i as f64],
                job_id: jobs[usize::from(i > 0)].id,
            })
            .collect();
        let sweep = NewSweep {
            id,
            name: Some(format!("sweep {n}")),
            spec: "{}".into(),
            axes: vec!["gains.k2".into()],
            created_ms,
        };
        store
            .insert_sweep(&sweep, &points, &jobs)
            .await
            .expect("insert sweep");
        made.push((id, jobs));
    }
    // The second sweep's shared job ends (cancelled while queued): two of its points are done.
    assert!(
        store
            .cancel_queued(made[1].1[1].id, 30)
            .await
            .expect("cancel")
    );
    let list = store.list_sweeps(10).await.expect("list");
    assert_eq!(list.len(), 2);
    assert_eq!(list[0].id, made[1].0, "newest first");
    assert_eq!((list[0].points, list[0].done), (3, 2));
    assert_eq!((list[1].points, list[1].done), (3, 0));
    assert_eq!(list[0].axes, vec!["gains.k2".to_string()]);
    assert_eq!(list[0].name.as_deref(), Some("sweep 2"));
    assert_eq!(store.list_sweeps(1).await.expect("list").len(), 1);
}

#[tokio::test]
async fn sweeps_are_listed_newest_first_with_their_progress_on_sqlite() {
    common::with_sqlite_store(sweep_listing).await;
}

#[tokio::test]
async fn sweeps_are_listed_newest_first_with_their_progress_on_postgres() {
    common::pg::with_pg_store("sweeps_listed_on_postgres", sweep_listing).await;
}

/// Wait until the search at `path` (`/v1/designs/ID` or `/v1/margins/ID`) has ended.
async fn wait_search(app: &common::TestApp, path: &str) -> Value {
    for _ in 0..30_000 {
        let (_, v) = app.get_json(path).await;
        if v["status"] != "running" {
            return v;
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    panic!("{path} did not end");
}

#[tokio::test]
async fn design_and_margin_searches_have_pages_linked_from_the_front_page() {
    let app = spawn_app().await;
    let (_, empty) = page(&app, "/").await;
    assert!(
        empty.contains("No design or margin searches yet"),
        "{empty}"
    );
    let design = serde_json::json!({
        "name": "gains <c>",
        "base": {"duration_s": 1.0, "metrics": {"transient_s": 0.3}, "gains": {"set": "digital"}},
        "parameters": [{"path": "gains.c", "range": [3, 300], "log": true}],
        "cases": [{"name": "nominal"}, {"name": "heavy", "overlay": {"plant": {"m": 3.0}}}],
        "constraints": ["peak_abs_u_eq_m_s2 <= 2000"],
        "budget": {"evaluations": 8}
    });
    let r = app.post("/v1/designs", &design.to_string()).await;
    assert_eq!(r.status().as_u16(), 202);
    let d: Value = r.json().await.expect("json");
    let did = d["id"].as_str().expect("id").to_string();
    let margin = serde_json::json!({
        "name": "step",
        "scenario": {"duration_s": 2.0, "gains": {"set": "digital"}, "sampling": {"period_s": 1e-3},
                     "disturbances": [{"kind": "step", "torque_nm": 1.0, "start_s": 1.2}]},
        "criterion": {"disturbance": 0, "tolerance_rad": 0.02, "rel_tol": 0.2}
    });
    let r = app.post("/v1/margins", &margin.to_string()).await;
    assert_eq!(r.status().as_u16(), 202);
    let m: Value = r.json().await.expect("json");
    let mid = m["id"].as_str().expect("id").to_string();

    let dv = wait_search(&app, &format!("/v1/designs/{did}")).await;
    let mv = wait_search(&app, &format!("/v1/margins/{mid}")).await;
    let (code, front) = page(&app, "/").await;
    assert_eq!(code, 200);
    assert!(
        front.contains(&format!("href=\"/designs/{did}\"")),
        "{front}"
    );
    assert!(
        front.contains(&format!("href=\"/margins/{mid}\"")),
        "{front}"
    );
    assert!(
        front.contains("gains &#60;c&#62;"),
        "names are escaped: {front}"
    );

    // The design's page: the convergence plot, the best candidate's values and, per case, its
    // metrics as the API has them and links to the job that ran it.
    let (code, html) = page(&app, &format!("/designs/{did}")).await;
    assert_eq!(code, 200);
    assert!(
        !html.contains("http-equiv=\"refresh\""),
        "an ended search is not refreshed"
    );
    assert!(
        html.contains("<svg") && html.contains("best feasible objective"),
        "{html}"
    );
    assert!(
        html.contains("8 of 8 evaluations, ended by budget"),
        "{html}"
    );
    let best = &dv["best"];
    let index = best["index"].as_u64().expect("index");
    assert!(
        html.contains(&format!("Best candidate: evaluation {index}")),
        "{html}"
    );
    for (c, job) in dv["history"][index as usize]["job_ids"]
        .as_array()
        .expect("jobs")
        .iter()
        .enumerate()
    {
        let job = job.as_str().expect("job");
        assert!(html.contains(&format!("href=\"/jobs/{job}\"")), "{html}");
        assert!(html.contains(&format!("href=\"/v1/jobs/{job}/recording.rrd\"")));
        let e = best["cases"][c]["metrics"]["max_abs_error_after_transient_rad"]
            .as_f64()
            .expect("metric");
        assert!(html.contains(&format!("{e:.4e}")), "{e:.4e} in {html}");
    }
    assert!(html.contains("peak_abs_u_eq_m_s2 &#60;= 2000"), "{html}");

    // The margin's page: its answer and every run, each linked to its job.
    let (code, html) = page(&app, &format!("/margins/{mid}")).await;
    assert_eq!(code, 200);
    let margin = mv["margin"].as_f64().expect("margin");
    assert!(
        html.contains(&format!("id=\"margin\">{margin:.4e}<"))
            || html.contains(&format!("id=\"margin\">{margin}<")),
        "{html}"
    );
    for r in mv["runs"].as_array().expect("runs") {
        let job = r["job_id"].as_str().expect("job");
        assert!(html.contains(&format!("href=\"/jobs/{job}\"")), "{html}");
    }
    let (code, _) = page(&app, "/designs/00000000-0000-0000-0000-000000000000").await;
    assert_eq!(code, 404);
    let (code, _) = page(&app, "/margins/not-an-id").await;
    assert_eq!(code, 404);
    app.stop().await;
}
