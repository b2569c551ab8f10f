//! Tokens from a file open `/v1`; `--submit-rate` paces each client's submissions and nothing else.

mod common;

use common::spawn_app_with;
use seasim_server::engine_runner;
use serde_json::Value;

#[tokio::test]
async fn any_token_of_the_file_opens_v1() {
    let file = tempfile::NamedTempFile::new().expect("file");
    std::fs::write(file.path(), "# team\nalpha-1\nbravo-2\n").expect("write");
    let path = file.path().to_path_buf();
    let app = spawn_app_with(|c| c.token_file = Some(path), engine_runner()).await;
    let get = |token: Option<&'static str>| {
        let mut r = app.http.get(format!("{}/v1/jobs", app.url));
        if let Some(t) = token {
            r = r.bearer_auth(t);
        }
        async move { r.send().await.expect("request").status().as_u16() }
    };
    assert_eq!(get(None).await, 401);
    assert_eq!(get(Some("alpha-1")).await, 200);
    assert_eq!(get(Some("bravo-2")).await, 200);
    assert_eq!(get(Some("# team")).await, 401);
    assert_eq!(get(Some("alpha-")).await, 401);
    app.stop().await;
}

#[tokio::test]
async fn submissions_past_the_rate_get_429_with_retry_after() {
    let app = spawn_app_with(
        |c| {
            c.submit_rate = Some(6);
            c.submit_burst = 2;
        },
        engine_runner(),
    )
    .await;
    let scenario = r#"{"duration_s": 0.1}"#;
    for _ in 0..2 {
        assert_eq!(app.post("/v1/jobs", scenario).await.status().as_u16(), 202);
    }
    let r = app.post("/v1/jobs", scenario).await;
    assert_eq!(r.status().as_u16(), 429);
    let wait: u64 = r
        .headers()
        .get("retry-after")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse().ok())
        .expect("Retry-After in seconds");
    // 6 a minute: the next one is at most 10 s away.
    assert!((1..=10).contains(&wait), "{wait}");
    let v: Value = r.json().await.expect("json");
    assert_eq!(v["error"], "rate_limited", "{v}");
    // Sweeps draw on the same allowance; reading is not limited.
    let sweep = r#"{"base": {"duration_s": 0.1}, "axes": [{"path": "gains.k1", "values": [1]}]}"#;
    assert_eq!(app.post("/v1/sweeps", sweep).await.status().as_u16(), 429);
    for _ in 0..5 {
        assert_eq!(app.get_bytes("/v1/jobs").await.0, 200);
    }
    app.stop().await;
}
