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

/// Every operation documents the error answers it can give, each with the JSON error body; the
/// query parameters the server checks carry their types, enums and ranges.
#[tokio::test]
async fn the_openapi_document_lists_every_error_answer_with_its_body() {
    let (app, _dir) = app().await;
    let (_, doc) = call(
        &app,
        Request::get("/openapi.json")
            .body(Body::empty())
            .expect("req"),
    )
    .await;
    let paths = doc["paths"].as_object().expect("paths");
    let mut operations = 0;
    for (path, item) in paths {
        for (method, op) in item.as_object().expect("path item") {
            operations += 1;
            let responses = op["responses"].as_object().expect("responses");
            let mut must: Vec<&str> = vec!["500"];
            if path.starts_with("/v1/") {
                must.extend(["401", "408"]);
            }
            for code in must {
                assert!(
                    responses.contains_key(code),
                    "{method} {path} documents {code}"
                );
            }
            for (code, r) in responses {
                let body = &r["content"]["application/json"]["schema"]["$ref"];
                if (code.starts_with('4') || code.starts_with('5')) && code != "408" {
                    assert_eq!(
                        body, "#/components/schemas/ErrorBody",
                        "{method} {path} {code} has the error body"
                    );
                }
            }
        }
    }
    assert_eq!(operations, 21);
    let params = |path: &str| doc["paths"][path]["get"]["parameters"].clone();
    let find = |ps: &Value, name: &str| {
        ps.as_array()
            .expect("parameters")
            .iter()
            .find(|p| p["name"] == name)
            .cloned()
            .unwrap_or_else(|| panic!("parameter {name}"))
    };
    let list = params("/v1/jobs");
    assert_eq!(find(&list, "limit")["schema"]["minimum"], 1);
    assert_eq!(find(&list, "limit")["schema"]["maximum"], 1000);
    assert_eq!(find(&list, "offset")["schema"]["minimum"], 0);
    assert_eq!(
        find(&list, "status")["schema"]["$ref"],
        "#/components/schemas/JobStatus"
    );
    let recording = params("/v1/sweeps/{id}/recording.rrd");
    assert_eq!(find(&recording, "points")["schema"]["type"], "string");
    let table = params("/v1/sweeps/{id}");
    let sorts = find(&table, "sort")["schema"]["enum"].clone();
    assert_eq!(sorts, serde_json::json!(seasim_api::METRIC_KEYS));
    assert_eq!(
        find(&table, "order")["schema"]["enum"],
        serde_json::json!(["asc", "desc"])
    );
    let trace = params("/v1/jobs/{id}/trace");
    assert_eq!(
        find(&trace, "format")["schema"]["enum"],
        serde_json::json!(["json", "csv"])
    );
    assert_eq!(find(&trace, "every")["schema"]["minimum"], 1);
}

/// A query the server cannot even split into parameters, or a parameter of the wrong type, is a
/// JSON 400 like any other bad parameter.
#[tokio::test]
async fn malformed_queries_answer_json_400s_naming_the_parameter() {
    let (app, _dir) = app().await;
    for (uri, field) in [
        ("/v1/jobs?limit=abc", "limit"),
        ("/v1/jobs?offset=1.5", "offset"),
        ("/v1/jobs?limit=%FF", "limit"),
        ("/v1/jobs?limit=1&limit=2", ""),
    ] {
        let (code, v) = call(&app, Request::get(uri).body(Body::empty()).expect("req")).await;
        assert_eq!(code, StatusCode::BAD_REQUEST, "{uri}: {v}");
        assert_eq!(v["error"], "invalid_query", "{uri}: {v}");
        assert_eq!(v["field"], field, "{uri}: {v}");
    }
}

/// A body that is not JSON is refused as a whole (`field: "$"`), with where it broke.
#[tokio::test]
async fn a_malformed_body_names_the_document_and_where_it_broke() {
    let (app, _dir) = app().await;
    for (path, body, at) in [
        ("/v1/jobs", "{\"duration_s\" 6}", "line 1 column 15"),
        (
            "/v1/sweeps",
            "{\n  \"base\": {},\n  axes: []}",
            "line 3 column 3",
        ),
        ("/v1/margins", "not json", "line 1 column 2"),
    ] {
        let (code, v) = call(
            &app,
            Request::post(path)
                .header("content-type", "application/json")
                .body(Body::from(body))
                .expect("req"),
        )
        .await;
        assert_eq!(code, StatusCode::BAD_REQUEST, "{path}: {v}");
        assert_eq!(v["field"], "$", "{path}: {v}");
        assert!(
            v["message"].as_str().is_some_and(|m| m.contains(at)),
            "{path}: {v}"
        );
    }
}
