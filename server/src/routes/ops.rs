//! Operations: health, readiness, Prometheus metrics, the OpenAPI document.

use crate::error::AppError;
use crate::state::AppState;
use crate::store::JobStatus;
use axum::Json;
use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use serde_json::json;
use std::fmt::Write as _;
use utoipa::OpenApi;

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", responses((status = 200, description = "Alive")), tag = "ops")]
pub async fn healthz() -> impl IntoResponse {
    Json(json!({"status": "ok"}))
}

/// Readiness: the store answers and the server is not shutting down.
#[utoipa::path(get, path = "/readyz", responses((status = 200, description = "Ready"), (status = 503, description = "Not ready")), tag = "ops")]
pub async fn readyz(State(state): State<AppState>) -> Result<impl IntoResponse, AppError> {
    if state.is_shutting_down() {
        return Err(AppError::Unavailable("shutting down".into()));
    }
    state
        .store
        .ping()
        .await
        .map_err(|e| AppError::Unavailable(e.to_string()))?;
    Ok(Json(json!({
        "status": "ready",
        "workers": state.config.worker_count(),
        "queue_depth": state.queue.depth(),
        "queue_capacity": state.queue.capacity(),
    })))
}

/// Prometheus metrics.
#[utoipa::path(get, path = "/metrics", responses((status = 200, description = "The counters in the OpenMetrics text format (which Prometheus reads)", content_type = "application/openmetrics-text")), tag = "ops")]
pub async fn metrics(State(state): State<AppState>) -> Result<impl IntoResponse, AppError> {
    let counts = state.store.count_by_status().await?;
    let jobs: Vec<(&str, i64)> = JobStatus::ALL
        .iter()
        .map(|s| {
            let n = counts.iter().find(|(c, _)| c == s).map_or(0, |(_, n)| *n);
            (s.as_str(), n)
        })
        .collect();
    let store_bytes = state.store.disk_bytes().await?;
    let dir = state.config.data_dir.clone();
    let recording_bytes: u64 = tokio::task::spawn_blocking(move || {
        crate::retention::recordings(&dir)
            .iter()
            .map(|(_, _, len)| len)
            .sum()
    })
    .await
    .map_err(|e| AppError::Internal(e.to_string()))?;
    let text = state.stats.render(&crate::stats::Snapshot {
        jobs: &jobs,
        queue_depth: state.queue.depth(),
        queue_capacity: state.queue.capacity(),
        workers: state.config.worker_count(),
        disk: &[("store", store_bytes), ("recordings", recording_bytes)],
    });
    Ok((
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        text,
    ))
}

/// The API's OpenAPI 3 document, generated from the wire types.
#[derive(Debug, OpenApi)]
#[openapi(
    info(title = "seasim", description = "Simulation service for an SEA-driven humanoid hip joint under backstepping sliding-mode control."),
    paths(
        crate::routes::jobs::submit,
        crate::routes::jobs::list,
        crate::routes::jobs::get,
        crate::routes::jobs::cancel,
        crate::routes::jobs::trace,
        crate::routes::jobs::recording,
        crate::routes::sweeps::submit,
        crate::routes::sweeps::get,
        crate::routes::sweeps::results_csv,
        crate::routes::sweeps::recording,
        crate::routes::sweeps::remove,
        crate::routes::margins::submit,
        crate::routes::margins::get,
        crate::routes::margins::remove,
        crate::routes::designs::submit,
        crate::routes::designs::get,
        crate::routes::designs::recording,
        crate::routes::designs::remove,
        healthz, readyz, metrics,
    ),
    components(schemas(
        seasim_api::ScenarioSpec, seasim_api::RunResult, seasim_api::FieldError, seasim_api::SweepSpec,
        seasim_api::ErrorBody,
        crate::routes::jobs::JobView, crate::routes::jobs::JobAccepted, crate::routes::jobs::JobPage,
        crate::routes::sweeps::SweepView, crate::routes::sweeps::SweepAccepted,
        crate::routes::jobs::CancelAnswer, crate::routes::sweeps::SweepPurged,
        seasim_api::margin::MarginRequest, seasim_api::margin::MarginView,
        seasim_api::margin::MarginAccepted,
        seasim_api::design::DesignSpec, seasim_api::design::DesignView,
        seasim_api::design::DesignAccepted,
    )),
    tags((name = "jobs"), (name = "sweeps"), (name = "margins"), (name = "designs"), (name = "ops")),
    modifiers(&ErrorResponses, &RefDefaults)
)]
pub struct ApiDoc;

/// The error answers every operation shares, added to the generated document in one place:
/// every 4xx and 5xx answer (but 408, which the timeout layer sends without a body) carries the
/// JSON [`seasim_api::ErrorBody`]; every operation can answer 500; those under `/v1` also 401
/// (a server with `--token`) and, outside the WebSocket stream, 408 (`--request-timeout`).
#[derive(Debug)]
pub struct ErrorResponses;

impl utoipa::Modify for ErrorResponses {
    fn modify(&self, api: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::{ContentBuilder, Ref, RefOr, ResponseBuilder};
        let error_body = || {
            ContentBuilder::new()
                .schema(Some(Ref::from_schema_name("ErrorBody")))
                .build()
        };
        for (path, item) in &mut api.paths.paths {
            let ops = [&mut item.get, &mut item.post, &mut item.delete];
            for op in ops.into_iter().flatten() {
                let responses = &mut op.responses.responses;
                let mut add = |code: &str, description: &str| {
                    responses.entry(code.to_string()).or_insert_with(|| {
                        RefOr::T(ResponseBuilder::new().description(description).build())
                    });
                };
                add("500", "A fault of the server");
                if path.starts_with("/v1/") {
                    add(
                        "401",
                        "Missing or wrong bearer token (a server with `--token`)",
                    );
                    add("408", "Not answered within `--request-timeout` (no body)");
                }
                for (code, r) in responses.iter_mut() {
                    if let RefOr::T(r) = r
                        && (code.starts_with('4') || code.starts_with('5'))
                        && code != "408"
                        && r.content.is_empty()
                    {
                        r.content.insert("application/json".into(), error_body());
                    }
                }
            }
        }
    }
}

/// Every default beside a reference made the reference alone. A field whose type has a schema of
/// its own and that has a default comes out of the derive as `oneOf: [{$ref}]` with a `default`
/// beside it (`ScenarioSpec.controller`, `gains`, `solver`, ...), which client generators refuse
/// (a model property with a default value) or read as a union of one. Such a field is its
/// `$ref`, with its description; a default that the description does not mention already is
/// stated there (`Default: ...`). A `null` default (an optional field left out) is dropped.
#[derive(Debug)]
pub struct RefDefaults;

impl utoipa::Modify for RefDefaults {
    fn modify(&self, api: &mut utoipa::openapi::OpenApi) {
        if let Some(c) = api.components.as_mut() {
            for s in c.schemas.values_mut() {
                ref_defaults(s);
            }
        }
    }
}

fn ref_defaults(s: &mut utoipa::openapi::RefOr<utoipa::openapi::schema::Schema>) {
    use utoipa::openapi::RefOr;
    use utoipa::openapi::schema::{AdditionalProperties, ArrayItems, Schema};
    let RefOr::T(schema) = s else {
        return;
    };
    let collapse = match schema {
        Schema::Object(o) => {
            o.properties.values_mut().for_each(ref_defaults);
            if let Some(ap) = o.additional_properties.as_mut()
                && let AdditionalProperties::RefOr(r) = ap.as_mut()
            {
                ref_defaults(r);
            }
            false
        }
        Schema::Array(a) => {
            if let ArrayItems::RefOrSchema(item) = &mut a.items {
                ref_defaults(item);
            }
            false
        }
        Schema::AllOf(all) => {
            all.items.iter_mut().for_each(ref_defaults);
            false
        }
        Schema::AnyOf(any) => {
            any.items.iter_mut().for_each(ref_defaults);
            false
        }
        Schema::OneOf(one) => {
            one.items.iter_mut().for_each(ref_defaults);
            let refs = one.items.iter().any(|i| matches!(i, RefOr::Ref(_)));
            if refs && let Some(d) = one.default.take().filter(|d| !d.is_null()) {
                // The description is the `oneOf`'s or, as the derive writes it, its reference's.
                let description = match (&mut one.description, one.items.as_mut_slice()) {
                    (Some(text), _) => Some(text),
                    (None, [RefOr::Ref(r)]) => Some(&mut r.description),
                    _ => None,
                };
                if let Some(text) = description
                    && !text.to_lowercase().contains("default")
                {
                    let sep = if text.is_empty() { "" } else { " " };
                    let _ = write!(text, "{sep}Default: `{d}`.");
                }
            }
            refs && one.items.len() == 1 && one.title.is_none() && one.description.is_none()
        }
        _ => false,
    };
    if collapse
        && let RefOr::T(Schema::OneOf(one)) = s
        && let Some(only) = one.items.pop()
    {
        *s = only;
    }
}

/// The document this server serves: [`ApiDoc`] with every scenario field's range, the duration's
/// being this server's `--max-duration`.
pub fn document(max_duration_s: f64) -> utoipa::openapi::OpenApi {
    let mut doc = ApiDoc::openapi();
    let missing = seasim_api::bounds::apply(&mut doc, max_duration_s);
    if !missing.is_empty() {
        tracing::warn!(?missing, "ranges without a field in the OpenAPI document");
    }
    doc
}

/// `GET /openapi.json`.
pub async fn openapi(State(state): State<AppState>) -> impl IntoResponse {
    Json(document(state.limits.max_duration_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A client generator names a method after each operation: no two may share an id.
    #[test]
    fn operation_ids_are_unique() {
        let doc = document(3600.0);
        let mut ids: Vec<String> = doc
            .paths
            .paths
            .values()
            .flat_map(|item| [&item.get, &item.post, &item.delete])
            .flatten()
            .filter_map(|op| op.operation_id.clone())
            .collect();
        let n = ids.len();
        ids.sort();
        ids.dedup();
        assert_eq!((ids.len(), n), (21, 21), "{ids:?}");
    }

    /// The duration's default is stated where this server accepts it, and left out where the
    /// server's limit is below it (a default the schema refuses would make the document invalid);
    /// there the duration is required, as the server refuses a scenario without it.
    #[test]
    fn the_duration_default_is_stated_only_where_it_is_allowed() {
        let required = |max: f64| {
            let v = serde_json::to_value(document(max)).unwrap_or_default();
            v["components"]["schemas"]["ScenarioSpec"]["required"].clone()
        };
        assert_eq!(required(3600.0), serde_json::Value::Null);
        assert_eq!(required(2.0), serde_json::json!(["duration_s"]));
        let duration = |max: f64| {
            let v = serde_json::to_value(document(max)).unwrap_or_default();
            v["components"]["schemas"]["ScenarioSpec"]["properties"]["duration_s"].clone()
        };
        let d = duration(3600.0);
        assert_eq!(
            (d["default"].as_f64(), d["maximum"].as_f64()),
            (Some(6.0), Some(3600.0))
        );
        let d = duration(2.0);
        assert_eq!(
            (d.get("default"), d["maximum"].as_f64()),
            (None, Some(2.0)),
            "{d}"
        );
    }

    /// No `default` sits beside a `$ref` anywhere in the document (client generators refuse a
    /// model property with a default): such a field is its reference, with its description.
    #[test]
    fn no_default_sits_beside_a_reference() {
        fn walk(v: &serde_json::Value, at: &str, found: &mut Vec<String>) {
            match v {
                serde_json::Value::Object(o) => {
                    let has_ref = |x: &serde_json::Value| x.get("$ref").is_some();
                    let beside = o.contains_key("$ref")
                        || ["oneOf", "anyOf", "allOf"].iter().any(|k| {
                            o.get(*k)
                                .and_then(|i| i.as_array())
                                .is_some_and(|i| i.iter().any(has_ref))
                        });
                    if o.contains_key("default") && beside {
                        found.push(at.to_string());
                    }
                    for (k, x) in o {
                        walk(x, &format!("{at}/{k}"), found);
                    }
                }
                serde_json::Value::Array(a) => {
                    for (i, x) in a.iter().enumerate() {
                        walk(x, &format!("{at}/{i}"), found);
                    }
                }
                _ => {}
            }
        }
        let v = serde_json::to_value(document(3600.0)).unwrap_or_default();
        let mut found = Vec::new();
        walk(&v, "", &mut found);
        assert!(found.is_empty(), "defaults beside a $ref: {found:?}");
        let props = &v["components"]["schemas"]["ScenarioSpec"]["properties"];
        let controller = &props["controller"];
        assert_eq!(
            controller["$ref"], "#/components/schemas/ControllerSpec",
            "{controller}"
        );
        assert!(
            controller["description"]
                .as_str()
                .is_some_and(|d| d.contains("sliding-mode")),
            "{controller}"
        );
        // A default the description did not mention is stated in it.
        let solver = props["solver"]["description"].as_str().unwrap_or_default();
        let default = solver
            .split_once("Default: `")
            .and_then(|(_, d)| d.split_once('`'))
            .and_then(|(d, _)| serde_json::from_str::<serde_json::Value>(d).ok());
        assert_eq!(
            default,
            Some(serde_json::json!({"kind": "auto", "rtol": 1e-6, "atol": 1e-9})),
            "{solver}"
        );
        // An optional section stays nullable, its `null` default dropped.
        let sampling = &props["sampling"];
        assert!(sampling.get("default").is_none(), "{sampling}");
        assert!(
            sampling["oneOf"]
                .as_array()
                .is_some_and(|i| i.iter().any(|x| x["type"] == "null")),
            "{sampling}"
        );
    }

    /// A sweep axis is a `oneOf` of two closed objects, as the parser reads it: `values` (the
    /// range left out or `null`) or `range` (the values left out or `null`), and a non-empty path.
    /// The `SweepMode` variant that is a string is not given `additionalProperties`.
    #[test]
    fn a_sweep_axis_takes_exactly_one_of_values_and_range() {
        let v = serde_json::to_value(document(3600.0)).unwrap_or_default();
        let axis = &v["components"]["schemas"]["Axis"];
        let items = axis["oneOf"].as_array().cloned().unwrap_or_default();
        assert_eq!(items.len(), 2, "{axis}");
        let variants = [
            ("ValuesAxis", "values", "range"),
            ("RangeAxis", "range", "values"),
        ];
        for (item, (title, given, other)) in items.iter().zip(variants) {
            assert_eq!(item["title"], title, "{item}");
            assert_eq!(item["type"], "object", "{item}");
            assert_eq!(item["additionalProperties"], false, "{item}");
            let required: Vec<&str> = item["required"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|r| r.as_str())
                .collect();
            assert_eq!(required, ["path", given], "{item}");
            assert_eq!(
                item["properties"][other]["oneOf"],
                serde_json::json!([{"type": "null"}]),
                "{item}"
            );
            assert_eq!(item["properties"]["path"]["minLength"], 1, "{item}");
            assert!(item["properties"]["path"].get("maxLength").is_none());
        }
        assert_eq!(items[0]["properties"]["values"]["type"], "array");
        assert_eq!(items[0]["properties"]["values"]["minItems"], 1);
        assert_eq!(
            items[1]["properties"]["range"]["$ref"],
            "#/components/schemas/Range"
        );
        assert!(axis["description"].is_string(), "{axis}");
        let mode = &v["components"]["schemas"]["SweepMode"]["oneOf"];
        assert_eq!(mode[0]["type"], "string", "{mode}");
        assert!(mode[0].get("additionalProperties").is_none(), "{mode}");
        assert_eq!(mode[1]["additionalProperties"], false, "{mode}");
    }

    /// The schemas of what a client sends.
    const REQUEST_SCHEMAS: [&str; 5] = ["Range", "RandomSample", "SweepSpec", "Axis", "SweepMode"];

    /// Every range has its field in the document, every number and integer a client sends has a
    /// range, every array a length, and no object of a request takes unknown fields.
    #[test]
    fn every_number_a_client_sends_has_its_range_in_the_document() {
        let mut doc = ApiDoc::openapi();
        let missing = seasim_api::bounds::apply(&mut doc, 3600.0);
        assert!(missing.is_empty(), "{missing:?}");
        let v = serde_json::to_value(&doc).unwrap_or_default();
        let schemas = &v["components"]["schemas"];
        let names: std::collections::BTreeSet<&str> = seasim_api::bounds::SECTIONS
            .iter()
            .map(|s| s.schema)
            .chain(REQUEST_SCHEMAS)
            .collect();
        let mut objects: Vec<(String, serde_json::Value)> = Vec::new();
        for name in names {
            let s = &schemas[name];
            assert!(s.is_object(), "{name} is in the document");
            match s["oneOf"].as_array() {
                Some(vs) => objects.extend(vs.iter().map(|o| (name.to_string(), o.clone()))),
                None => objects.push((name.to_string(), s.clone())),
            }
        }
        let is = |p: &serde_json::Value, ty: &str| {
            p["type"] == ty
                || p["type"]
                    .as_array()
                    .is_some_and(|a| a.iter().any(|x| x == ty))
        };
        let (mut numbers, mut integers, mut arrays) = (0, 0, 0);
        for (name, o) in &objects {
            if o["type"] == "object" {
                assert_eq!(
                    o["additionalProperties"],
                    serde_json::Value::Bool(false),
                    "{name} refuses unknown fields: {o}"
                );
            }
            for (field, p) in o["properties"].as_object().into_iter().flatten() {
                let item = &p["items"];
                for q in [p, item] {
                    // A sweep's numbers (`Range`, `Axis`) take the range of the field their
                    // path names, checked point by point.
                    if is(q, "number") && name != "Range" && name != "Axis" {
                        assert!(
                            q.get("maximum").is_some()
                                && (q.get("minimum").is_some()
                                    || q.get("exclusiveMinimum").is_some()),
                            "{name}.{field} has a range: {p}"
                        );
                        numbers += 1;
                    }
                    if is(q, "integer") {
                        assert!(
                            q["minimum"].is_u64() && q["maximum"].is_u64(),
                            "{name}.{field} has a range: {p}"
                        );
                        integers += 1;
                    }
                }
                if is(p, "array") {
                    assert!(p["maxItems"].is_u64(), "{name}.{field} has a length: {p}");
                    arrays += 1;
                }
            }
        }
        assert!(numbers >= 50, "{numbers} numbers checked");
        assert_eq!(
            integers, 8,
            "seed, harmonics, components, num, samples, seed, disturbance, a design's evaluations"
        );
        assert!(arrays >= 5, "{arrays} arrays checked");
        let c = &schemas["GainsSpec"]["properties"]["c"];
        assert_eq!(
            (c["exclusiveMinimum"].as_f64(), c["maximum"].as_f64()),
            (Some(0.0), Some(1e4))
        );
        let seed = &schemas["ScenarioSpec"]["properties"]["seed"];
        assert_eq!(seed["maximum"].as_u64(), Some(u64::MAX), "{seed}");
        assert!(seed.get("format").is_none(), "no int64 format: {seed}");
    }
}
