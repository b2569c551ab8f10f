//! The router driven in process with `tower::ServiceExt::oneshot`: no listener, no workers.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use seasim_server::store::sqlite::SqliteStore;
use seasim_server::{Config, build_state, engine_runner, router};
use serde_json::Value;
use std::sync::Arc;
use tower::ServiceExt;

async fn app() -> (axum::Router, tempfile::TempDir) {
    let dir = tempfile::tempdir().expect("dir");
    let cfg = Config::local(dir.path().to_path_buf());
    let store = SqliteStore::open(&dir.path().join("t.db"))
        .await
        .expect("store");
    let state = build_state(cfg, engine_runner(), Arc::new(store))
        .await
        .expect("state");
    (router(state), dir)
}

async fn call(app: &axum::Router, req: Request<Body>) -> (StatusCode, Value) {
    let resp = app.clone().oneshot(req).await.expect("response");
    let status = resp.status();
    let bytes = resp.into_body().collect().await.expect("body").to_bytes();
    (
        status,
        serde_json::from_slice(&bytes).unwrap_or(Value::Null),
    )
}

#[tokio::test]
async fn submit_then_read_back_without_workers() {
    let (app, _dir) = app().await;
    let (code, v) = call(
        &app,
        Request::post("/v1/jobs")
            .header("content-type", "application/json")
            .body(Body::from(r#"{"name": "x"}"#))
            .expect("req"),
    )
    .await;
    assert_eq!(code, StatusCode::ACCEPTED);
    let id = v["id"].as_str().expect("id");
    let (code, job) = call(
        &app,
        Request::get(format!("/v1/jobs/{id}"))
            .body(Body::empty())
            .expect("req"),
    )
    .await;
    assert_eq!(code, StatusCode::OK);
    assert_eq!(job["status"], "queued", "no workers: it waits");
    assert_eq!(job["name"], "x");
    let (code, tr) = call(
        &app,
        Request::get(format!("/v1/jobs/{id}/trace"))
            .body(Body::empty())
            .expect("req"),
    )
    .await;
    assert_eq!(code, StatusCode::CONFLICT, "{tr}");
}

#[tokio::test]
async fn unknown_routes_and_methods() {
    let (app, _dir) = app().await;
    let (code, v) = call(
        &app,
        Request::get("/v2/nothing")
            .body(Body::empty())
            .expect("req"),
    )
    .await;
    assert_eq!(code, StatusCode::NOT_FOUND);
    assert_eq!(v["error"], "not_found");
    let (code, _) = call(
        &app,
        Request::put("/v1/jobs").body(Body::empty()).expect("req"),
    )
    .await;
    assert_eq!(code, StatusCode::METHOD_NOT_ALLOWED);
}

#[tokio::test]
async fn the_openapi_document_describes_the_scenario_fields() {
    let (app, _dir) = app().await;
    let (code, doc) = call(
        &app,
        Request::get("/openapi.json")
            .body(Body::empty())
            .expect("req"),
    )
    .await;
    assert_eq!(code, StatusCode::OK);
    let props = &doc["components"]["schemas"]["ScenarioSpec"]["properties"];
    for f in [
        "duration_s",
        "gains",
        "switching",
        "reference",
        "disturbances",
        "plant",
        "nominal",
        "solver",
        "telemetry_hz",
        "seed",
    ] {
        assert!(props.get(f).is_some(), "ScenarioSpec.{f} documented");
    }
}

/// A page on another site can post a form (urlencoded, multipart, text/plain) without the browser
/// asking first; such bodies are refused before they are read, and nothing is stored.
#[tokio::test]
async fn a_cross_site_form_post_is_refused_with_415() {
    let (app, _dir) = app().await;
    for (path, content_type) in [
        ("/v1/jobs", Some("application/x-www-form-urlencoded")),
        ("/v1/jobs", Some("text/plain")),
        ("/v1/jobs", Some("multipart/form-data; boundary=x")),
        ("/v1/jobs", None),
        ("/v1/sweeps", Some("text/plain")),
    ] {
        let mut req = Request::post(path);
        if let Some(t) = content_type {
            req = req.header("content-type", t);
        }
        let (code, v) = call(&app, req.body(Body::from("{}")).expect("req")).await;
        assert_eq!(code, StatusCode::UNSUPPORTED_MEDIA_TYPE, "{content_type:?}");
        assert_eq!(v["error"], "unsupported_media_type");
    }
    let (code, page) = call(
        &app,
        Request::get("/v1/jobs").body(Body::empty()).expect("req"),
    )
    .await;
    assert_eq!(code, StatusCode::OK);
    assert_eq!(page["total"], 0, "a refused post stored a job");
    let (code, _) = call(
        &app,
        Request::post("/v1/jobs")
            .header("content-type", "Application/JSON; charset=utf-8")
            .body(Body::from("{}"))
            .expect("req"),
    )
    .await;
    assert_eq!(code, StatusCode::ACCEPTED);
}
