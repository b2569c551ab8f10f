//! Soak: one server process under 30 minutes of mixed load (not a timed test; `harness = false`).
//!
//! `cargo bench -p seasim-server --no-default-features --bench soak`
//!
//! The server binary runs as its own process (embedded store, temporary data directory, 2
//! workers, `--retain 10m`), so that its resident size, threads and open files are its own. Client
//! tasks on this process, all at once for `SEASIM_SOAK_S` seconds (default 1800), every job by
//! RK4 at its automatic step (jobs that run long enough to be watched and cancelled):
//! - submitters: short jobs (0.2 to 2 s simulated), about 4 a second in all;
//! - a sweep of 8 points every 10 s;
//! - trace readers: a random ended job's trace, as JSON, CSV or a selection, read to the end,
//!   or dropped after the first piece;
//! - WebSocket clients on running jobs: slow ones (one message a second, gone after 5 s) and
//!   ones that vanish at once;
//! - cancels of long jobs, and purges of ended ones;
//! - bad requests, each with the status it must get: malformed JSON (400), an invalid field
//!   (422), a form post (415), an oversized sweep (422), a bad query (400), no such job (404).
//!
//! Every `SEASIM_SOAK_SAMPLE_S` (default 10) s it reads the server's `VmRSS`, thread count and
//! open descriptors from `/proc/<pid>`. At the end it waits for every accepted job to end, then
//! prints one JSON report: request counts by kind and status, unexpected answers, the resource
//! series summarised after the warm-up (the first fifth), and jobs not ended. The exit status is
//! non-zero when an answer was unexpected or an accepted job did not end.

use futures_util::StreamExt;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashSet};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

mod common;

use common::{BenchResult, Proc, env_or};

/// What the clients saw.
#[derive(Default)]
struct Tally {
    /// `(kind, status)` -> count.
    answers: BTreeMap<(String, u16), u64>,
    /// Answers that were not the one expected, with what was expected.
    unexpected: Vec<String>,
    /// Transport errors (a refused connection, a body cut short).
    transport: Vec<String>,
    /// Every job the server accepted.
    accepted: HashSet<String>,
    /// Accepted jobs seen ended (or purged by a client after they ended).
    ended: HashSet<String>,
    /// Ended jobs that trace readers may pick.
    readable: Vec<String>,
}

type Shared = Arc<Mutex<Tally>>;

fn tally(t: &Shared) -> std::sync::MutexGuard<'_, Tally> {
    t.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Record an answer of `kind`, unexpected unless its status is in `ok`.
fn answer(t: &Shared, kind: &str, status: u16, ok: &[u16]) {
    let mut t = tally(t);
    *t.answers.entry((kind.to_string(), status)).or_default() += 1;
    if !ok.contains(&status) {
        let line = format!("{kind}: {status}, expected {ok:?}");
        if t.unexpected.len() < 50 {
            t.unexpected.push(line);
        }
    }
}

fn transport(t: &Shared, kind: &str, e: impl std::fmt::Display) {
    let mut t = tally(t);
    if t.transport.len() < 50 {
        t.transport.push(format!("{kind}: {e}"));
    }
}

/// A small deterministic generator (xorshift), one per client task.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

async fn submit(http: &reqwest::Client, url: &str, t: &Shared, body: String) -> Option<String> {
    let r = http
        .post(format!("{url}/v1/jobs"))
        .header("content-type", "application/json")
        .body(body)
        .send()
        .await;
    let r = match r {
        Ok(r) => r,
        Err(e) => {
            transport(t, "submit", e);
            return None;
        }
    };
    let status = r.status().as_u16();
    answer(t, "submit", status, &[202, 429]);
    let v: Value = r.json().await.ok()?;
    let id = v["id"].as_str()?.to_string();
    tally(t).accepted.insert(id.clone());
    Some(id)
}

async fn submitter(url: String, t: Shared, until: Instant, seed: u64) {
    let http = reqwest::Client::new();
    let mut rng = Rng(seed);
    while Instant::now() < until {
        let duration = 0.2 + rng.below(19) as f64 / 10.0;
        let k1 = 0.5 + rng.below(20) as f64 / 4.0;
        let body = json!({"duration_s": duration, "solver": {"kind": "rk4"}, "gains": {"k1": k1}})
            .to_string();
        submit(&http, &url, &t, body).await;
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

async fn sweeper(url: String, t: Shared, until: Instant) {
    let http = reqwest::Client::new();
    let mut n = 0u64;
    while Instant::now() < until {
        n += 1;
        let spec = json!({
            "name": format!("soak {n}"),
            "base": {"duration_s": 0.5, "solver": {"kind": "rk4"}},
            "axes": [{"path": "gains.k2", "values": (1..=8).map(|i| f64::from(i) * 3.0 + (n % 7) as f64).collect::<Vec<_>>()}]
        });
        match http
            .post(format!("{url}/v1/sweeps"))
            .header("content-type", "application/json")
            .body(spec.to_string())
            .send()
            .await
        {
            Ok(r) => {
                let status = r.status().as_u16();
                answer(&t, "sweep", status, &[202, 429]);
                if let Ok(v) = r.json::<Value>().await
                    && let Some(id) = v["id"].as_str()
                    && let Ok(table) = http.get(format!("{url}/v1/sweeps/{id}")).send().await
                    && let Ok(table) = table.json::<Value>().await
                {
                    let mut tl = tally(&t);
                    for row in table["rows"].as_array().into_iter().flatten() {
                        if let Some(j) = row["job_id"].as_str() {
                            tl.accepted.insert(j.to_string());
                        }
                    }
                }
            }
            Err(e) => transport(&t, "sweep", e),
        }
        tokio::time::sleep(Duration::from_secs(10)).await;
    }
}

/// Watch accepted jobs until they end; ended ones become readable.
async fn watcher(url: String, t: Shared, stop: Arc<std::sync::atomic::AtomicBool>) {
    let http = reqwest::Client::new();
    loop {
        let done = stop.load(std::sync::atomic::Ordering::Relaxed);
        let open: Vec<String> = {
            let tl = tally(&t);
            tl.accepted.difference(&tl.ended).cloned().collect()
        };
        if done && open.is_empty() {
            return;
        }
        for id in open {
            let Ok(r) = http.get(format!("{url}/v1/jobs/{id}")).send().await else {
                continue;
            };
            let status = r.status().as_u16();
            answer(&t, "get job", status, &[200]);
            let Ok(v) = r.json::<Value>().await else {
                continue;
            };
            if !matches!(v["status"].as_str(), Some("queued" | "running")) {
                let mut tl = tally(&t);
                tl.ended.insert(id.clone());
                if v["sweep_id"].is_null() {
                    tl.readable.push(id);
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

fn pick(t: &Shared, rng: &mut Rng) -> Option<String> {
    let tl = tally(t);
    let n = tl.readable.len() as u64;
    (n > 0).then(|| tl.readable[rng.below(n) as usize].clone())
}

async fn trace_reader(url: String, t: Shared, until: Instant, seed: u64) {
    let http = reqwest::Client::new();
    let mut rng = Rng(seed);
    while Instant::now() < until {
        tokio::time::sleep(Duration::from_millis(200)).await;
        let Some(id) = pick(&t, &mut rng) else {
            continue;
        };
        let query = [
            "",
            "?format=csv",
            "?from_s=0.1&to_s=0.3&every=3",
            "?format=csv&every=10",
        ][rng.below(4) as usize];
        let r = match http
            .get(format!("{url}/v1/jobs/{id}/trace{query}"))
            .send()
            .await
        {
            Ok(r) => r,
            Err(e) => {
                transport(&t, "trace", e);
                continue;
            }
        };
        // 404: purged meanwhile by the purger.
        answer(&t, "trace", r.status().as_u16(), &[200, 404]);
        let mut r = r;
        let vanish = rng.below(5) == 0;
        loop {
            match r.chunk().await {
                Ok(Some(_)) if !vanish => {}
                Ok(_) => break,
                Err(e) => {
                    transport(&t, "trace body", e);
                    break;
                }
            }
        }
    }
}

async fn ws_client(url: String, t: Shared, until: Instant, seed: u64) {
    let http = reqwest::Client::new();
    let mut rng = Rng(seed);
    let ws_base = url.replacen("http", "ws", 1);
    while Instant::now() < until {
        let body = json!({"duration_s": 5.0, "solver": {"kind": "rk4"}}).to_string();
        let Some(id) = submit(&http, &url, &t, body).await else {
            tokio::time::sleep(Duration::from_secs(1)).await;
            continue;
        };
        let slow = rng.below(2) == 0;
        match tokio_tungstenite::connect_async(format!("{ws_base}/v1/jobs/{id}/stream")).await {
            Ok((mut ws, _)) => {
                answer(&t, "websocket", 101, &[101]);
                if slow {
                    let end = Instant::now() + Duration::from_secs(5);
                    while Instant::now() < end {
                        if ws.next().await.is_none() {
                            break;
                        }
                        tokio::time::sleep(Duration::from_secs(1)).await;
                    }
                }
                drop(ws);
            }
            Err(e) => transport(&t, "websocket", e),
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

async fn canceller(url: String, t: Shared, until: Instant) {
    let http = reqwest::Client::new();
    while Instant::now() < until {
        let body = json!({"duration_s": 60.0, "solver": {"kind": "rk4"}}).to_string();
        if let Some(id) = submit(&http, &url, &t, body).await {
            tokio::time::sleep(Duration::from_millis(300)).await;
            match http.delete(format!("{url}/v1/jobs/{id}")).send().await {
                // 409: it ended first.
                Ok(r) => answer(&t, "cancel", r.status().as_u16(), &[200, 202, 409]),
                Err(e) => transport(&t, "cancel", e),
            }
        }
        tokio::time::sleep(Duration::from_secs(2)).await;
    }
}

async fn purger(url: String, t: Shared, until: Instant, seed: u64) {
    let http = reqwest::Client::new();
    let mut rng = Rng(seed);
    while Instant::now() < until {
        tokio::time::sleep(Duration::from_secs(3)).await;
        let Some(id) = pick(&t, &mut rng) else {
            continue;
        };
        tally(&t).readable.retain(|r| *r != id);
        match http
            .delete(format!("{url}/v1/jobs/{id}?purge=true"))
            .send()
            .await
        {
            // 404: retention removed it first (it ended over `--retain` ago).
            Ok(r) => answer(&t, "purge", r.status().as_u16(), &[200, 404]),
            Err(e) => transport(&t, "purge", e),
        }
    }
}

async fn bad_requests(url: String, t: Shared, until: Instant) {
    let http = reqwest::Client::new();
    let axes: Vec<Value> = (0..40)
        .map(|i| json!({"path": format!("gains.k{}", i % 2 + 1), "values": [1, 2]}))
        .collect();
    let oversized = json!({"base": {}, "axes": axes}).to_string();
    let mut n = 0u64;
    while Instant::now() < until {
        n += 1;
        let (kind, req, want) = match n % 6 {
            0 => (
                "malformed",
                http.post(format!("{url}/v1/jobs"))
                    .header("content-type", "application/json")
                    .body("{\"duration_s\": "),
                400,
            ),
            1 => (
                "invalid field",
                http.post(format!("{url}/v1/jobs"))
                    .header("content-type", "application/json")
                    .body(r#"{"duration_s": -1}"#),
                422,
            ),
            2 => (
                "form post",
                http.post(format!("{url}/v1/jobs"))
                    .header("content-type", "application/x-www-form-urlencoded")
                    .body("duration_s=1"),
                415,
            ),
            3 => (
                "oversized sweep",
                http.post(format!("{url}/v1/sweeps"))
                    .header("content-type", "application/json")
                    .body(oversized.clone()),
                422,
            ),
            4 => ("bad query", http.get(format!("{url}/v1/jobs?limit=0")), 400),
            _ => (
                "no such job",
                http.get(format!("{url}/v1/jobs/{}", uuid::Uuid::new_v4())),
                404,
            ),
        };
        match req.send().await {
            Ok(r) => answer(&t, kind, r.status().as_u16(), &[want]),
            Err(e) => transport(&t, kind, e),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// `VmRSS` (bytes), threads and open descriptors of process `pid`.
fn resources(pid: u32) -> BenchResult<(u64, u64, u64)> {
    let status =
        std::fs::read_to_string(format!("/proc/{pid}/status")).map_err(|e| e.to_string())?;
    let field = |key: &str| -> BenchResult<u64> {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| format!("{key} in /proc/{pid}/status"))
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map_err(|e| e.to_string())?
        .count() as u64;
    Ok((field("VmRSS:")? * 1024, field("Threads:")?, fds))
}

/// Least-squares slope of `ys` against `xs`.
fn slope(xs: &[f64], ys: &[f64]) -> f64 {
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let cov: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let var: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    if var > 0.0 { cov / var } else { 0.0 }
}

fn summary(samples: &[(f64, u64, u64, u64)], warm_s: f64) -> Value {
    let after: Vec<&(f64, u64, u64, u64)> = samples.iter().filter(|s| s.0 >= warm_s).collect();
    let mib = |b: u64| (b as f64 / f64::from(1 << 20) * 10.0).round() / 10.0;
    let ts: Vec<f64> = after.iter().map(|s| s.0).collect();
    let rss: Vec<f64> = after
        .iter()
        .map(|s| s.1 as f64 / f64::from(1 << 20))
        .collect();
    let col = |f: fn(&(f64, u64, u64, u64)) -> u64| -> (u64, u64) {
        let v: Vec<u64> = after.iter().map(|s| f(s)).collect();
        (
            v.iter().copied().min().unwrap_or(0),
            v.iter().copied().max().unwrap_or(0),
        )
    };
    let (rss_min, rss_max) = col(|s| s.1);
    let (thr_min, thr_max) = col(|s| s.2);
    let (fd_min, fd_max) = col(|s| s.3);
    // The resident size at each tenth of the run, to show its shape.
    let end = samples.last().map_or(0.0, |s| s.0);
    let series: Vec<Value> = (0..=10)
        .filter_map(|k| {
            let at = end * f64::from(k) / 10.0;
            let s = samples
                .iter()
                .min_by(|a, b| (a.0 - at).abs().total_cmp(&(b.0 - at).abs()))?;
            Some(json!({"t_s": s.0.round(), "rss_mib": mib(s.1), "threads": s.2, "fds": s.3}))
        })
        .collect();
    json!({
        "series": series,
        "samples_after_warmup": after.len(),
        "rss_mib": {
            "at_warmup_end": after.first().map(|s| mib(s.1)),
            "at_end": after.last().map(|s| mib(s.1)),
            "min": mib(rss_min), "max": mib(rss_max),
            "slope_mib_per_hour": (slope(&ts, &rss) * 3600.0 * 10.0).round() / 10.0,
        },
        "threads": {"min": thr_min, "max": thr_max},
        "open_fds": {"min": fd_min, "max": fd_max},
    })
}

async fn run() -> BenchResult<(Value, bool)> {
    let soak_s: f64 = env_or("SEASIM_SOAK_S", 1800.0)?;
    let sample_s: f64 = env_or("SEASIM_SOAK_SAMPLE_S", 10.0)?;
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let data = dir.path().to_string_lossy().to_string();
    let server = Proc::start(&["--data-dir", &data, "--workers", "2", "--retain", "10m"])?;
    let pid = server.child.id();
    let url = server.url.clone();
    let t: Shared = Arc::default();
    let start = Instant::now();
    let until = start + Duration::from_secs_f64(soak_s);
    let mut tasks = tokio::task::JoinSet::new();
    for i in 0..2 {
        tasks.spawn(submitter(url.clone(), t.clone(), until, 0x9e37 + i));
    }
    tasks.spawn(sweeper(url.clone(), t.clone(), until));
    for i in 0..2 {
        tasks.spawn(trace_reader(url.clone(), t.clone(), until, 0x51ed + i));
    }
    for i in 0..2 {
        tasks.spawn(ws_client(url.clone(), t.clone(), until, 0xabcd + i));
    }
    tasks.spawn(canceller(url.clone(), t.clone(), until));
    tasks.spawn(purger(url.clone(), t.clone(), until, 0x7777));
    tasks.spawn(bad_requests(url.clone(), t.clone(), until));
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let watch = tokio::spawn(watcher(url.clone(), t.clone(), stop.clone()));

    let mut samples = Vec::new();
    while Instant::now() < until {
        let (rss, threads, fds) = resources(pid)?;
        samples.push((start.elapsed().as_secs_f64(), rss, threads, fds));
        tokio::time::sleep(Duration::from_secs_f64(sample_s)).await;
    }
    while let Some(r) = tasks.join_next().await {
        r.map_err(|e| e.to_string())?;
    }
    // Every accepted job must end: the longest are 60 s of simulated time.
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let drained = tokio::time::timeout(Duration::from_mins(10), watch)
        .await
        .is_ok();
    let (rss, threads, fds) = resources(pid)?;
    samples.push((start.elapsed().as_secs_f64(), rss, threads, fds));
    let tl = tally(&t);
    let not_ended: Vec<&String> = tl.accepted.difference(&tl.ended).take(20).collect();
    let answers: BTreeMap<String, u64> = tl
        .answers
        .iter()
        .map(|((k, s), n)| (format!("{k} {s}"), *n))
        .collect();
    let ok = drained && not_ended.is_empty() && tl.unexpected.is_empty() && tl.transport.is_empty();
    Ok((
        json!({
            "soak_s": soak_s,
            "accepted_jobs": tl.accepted.len(),
            "ended_jobs": tl.ended.len(),
            "not_ended": not_ended,
            "answers": answers,
            "unexpected": tl.unexpected,
            "transport_errors": tl.transport,
            "resources": summary(&samples, soak_s / 5.0),
            "ok": ok,
        }),
        ok,
    ))
}

fn main() -> ExitCode {
    common::main_with(
        "soak",
        {
            let mut b = tokio::runtime::Builder::new_multi_thread();
            b.worker_threads(2);
            b
        },
        run(),
    )
}
