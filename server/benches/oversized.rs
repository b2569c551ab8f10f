//! Oversized requests benchmark (not a timed test; `harness = false`):
//!
//! `cargo bench -p seasim-server --bench oversized`
//!
//! An in-process server on loopback port 0 is sent, `SEASIM_OVERSIZED_ROUNDS` times (default 20),
//! a sweep body just under the 4 MiB body limit made of range axes, while a second client asks
//! `/healthz` over and over. Reported: the latency of each refusal (it must be `422` from the size
//! check) and of the `/healthz` answers during the refusals, as median and maximum. Targets (both
//! under 50 ms) are reported, not enforced.

use seasim_server::{Config, engine_runner, start};
use serde_json::json;
use std::process::ExitCode;
use std::time::{Duration, Instant};

mod common;

use common::BenchResult;

const TARGET_MS: f64 = 50.0;

fn stats(mut ms: Vec<f64>) -> (f64, f64) {
    ms.sort_by(f64::total_cmp);
    (ms[ms.len() / 2], ms[ms.len() - 1])
}

async fn run() -> BenchResult<serde_json::Value> {
    let rounds: usize = std::env::var("SEASIM_OVERSIZED_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let mut cfg = Config::local(dir.path().to_path_buf());
    cfg.workers = Some(1);
    let server = start(cfg, engine_runner()).await?;
    let url = server.url();
    let axis = r#"{"path": "gains.k1", "range": {"start": 1, "stop": 2, "num": 10000}}"#;
    let n = (4 * 1024 * 1024 - 100) / (axis.len() + 1);
    let body = format!(r#"{{"axes": [{}]}}"#, vec![axis; n].join(","));
    let http = reqwest::Client::new();

    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let health = {
        let (http, url, stop) = (http.clone(), url.clone(), stop.clone());
        tokio::spawn(async move {
            let mut ms = Vec::new();
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let t = Instant::now();
                let ok = http
                    .get(format!("{url}/healthz"))
                    .send()
                    .await
                    .is_ok_and(|r| r.status().is_success());
                if !ok {
                    return Err("/healthz did not answer 200".to_string());
                }
                ms.push(t.elapsed().as_secs_f64() * 1e3);
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
            Ok(ms)
        })
    };
    let mut refused = Vec::new();
    for _ in 0..rounds {
        let t = Instant::now();
        let r = http
            .post(format!("{url}/v1/sweeps"))
            .header("content-type", "application/json")
            .body(body.clone())
            .send()
            .await
            .map_err(|e| e.to_string())?;
        let status = r.status().as_u16();
        let _ = r.bytes().await.map_err(|e| e.to_string())?;
        refused.push(t.elapsed().as_secs_f64() * 1e3);
        if status != 422 {
            return Err(format!("the oversized sweep got {status}, not 422"));
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let health = health.await.map_err(|e| e.to_string())??;
    server.shutdown().await;
    let (refused_p50, refused_max) = stats(refused);
    let (health_p50, health_max) = stats(health.clone());
    Ok(json!({
        "body_bytes": body.len(),
        "axes": n,
        "rounds": rounds,
        "refused_ms": {"median": refused_p50, "max": refused_max},
        "healthz_ms": {"median": health_p50, "max": health_max, "requests": health.len()},
        "target_ms": TARGET_MS,
        "met": refused_max < TARGET_MS && health_max < TARGET_MS,
    }))
}

fn main() -> ExitCode {
    // Targets are reported, not enforced.
    common::main_with(
        "oversized",
        tokio::runtime::Builder::new_multi_thread(),
        async { run().await.map(|report| (report, true)) },
    )
}
