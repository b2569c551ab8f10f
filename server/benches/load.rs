//! Load benchmark of the job service (not a timed test; `harness = false`).
//!
//! `cargo bench -p seasim-server --bench load`
//!
//! Every job is the paper's scenario, `SEASIM_LOAD_DURATION_S` long, by the solver
//! `SEASIM_LOAD_SOLVER` names (default `auto`, the service's default; `rk4` runs RK4 at its
//! automatic step, a known cost per job).
//!
//! 1. Engine alone (before): the same N compiled scenarios run with `sim_engine::simulate_in` (one
//!    memo shared, as the workers share the server's)
//!    on as many threads as the server has workers, each thread taking the next job.
//! 2. Server: an in-process server on 127.0.0.1 port 0 (temporary data directory, workers = cores,
//!    queue large enough for every job) takes N submissions from concurrent client tasks; each
//!    submission's latency (request sent -> 202 received, body read) is recorded, then the
//!    queued/running totals are polled every 50 ms until every job has ended. Server wall time runs
//!    from the first submission to the last job's `finished_ms`.
//! 3. Engine alone (after), as in 1. The engine figure is the mean of both runs, since the machine's
//!    speed may drift; their spread and the CPU other processes took during each phase are reported
//!    so that a noisy run can be told from a slow server.
//!
//! The server runs on its own multi-threaded Tokio runtime (as in the binary); the clients and the
//! poller run on a separate current-thread runtime on the main thread, like an external client.
//!
//! Environment: `SEASIM_LOAD_JOBS` (default 1000), `SEASIM_LOAD_DURATION_S` (simulated time per job,
//! default 1.0), `SEASIM_LOAD_CLIENTS` (default 32), `SEASIM_LOAD_POLICY` and `SEASIM_LOAD_NICE`
//! (the simulation threads' scheduling, default the server's: `normal` at nice 10; or `idle`),
//! `SEASIM_LOAD_DIAG=1` (also break the per-job
//! cost down: parse + compile, one thread alone, and the engine doing the worker's per-job observer
//! and recording work without HTTP or the store; adds about one engine phase).
//!
//! Prints one JSON report on stdout. Targets (p99 submit < 10 ms, throughput fraction >= 0.90) are
//! reported, not enforced; the exit status is non-zero only if a job did not succeed or the run
//! itself broke.

use seasim_server::live::{Hub, LiveJob, StopReason};
use seasim_server::viz::{JobViz, Viz};
use seasim_server::{Config, engine_runner, start};
use serde_json::{Value, json};
use sim_engine::{Observer, Progress, Sample};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use uuid::Uuid;

mod common;

use common::{BenchResult, env_or};

const P99_TARGET_MS: f64 = 10.0;
const FRACTION_TARGET: f64 = 0.90;
const POLL_EVERY: Duration = Duration::from_millis(50);
/// Give up waiting for the jobs after this long.
const WAIT_LIMIT: Duration = Duration::from_mins(10);
/// Kernel clock ticks per second of `/proc/*/stat` (USER_HZ; 100 on Linux).
const TICKS_PER_S: f64 = 100.0;

fn epoch_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (p * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

// ---------------------------------------------------------------------------------------------
// CPU accounting (Linux /proc; every figure is None elsewhere).

/// Machine-wide and own CPU time at one instant.
#[derive(Debug, Clone, Copy)]
struct Cpu {
    at: Instant,
    /// Busy ticks of all CPUs (`/proc/stat`, everything but idle and iowait).
    machine_busy: Option<u64>,
    /// This process's user + system ticks, dead threads included (`/proc/self/stat`).
    process: Option<u64>,
}

impl Cpu {
    fn now() -> Self {
        let machine_busy = std::fs::read_to_string("/proc/stat").ok().and_then(|s| {
            let line = s.lines().next()?;
            let v: Vec<u64> = line
                .split_whitespace()
                .skip(1)
                .filter_map(|x| x.parse().ok())
                .collect();
            // user nice system idle iowait irq softirq steal ...
            let total: u64 = v.iter().take(8).sum();
            Some(total - v.get(3)? - v.get(4)?)
        });
        let process = std::fs::read_to_string("/proc/self/stat")
            .ok()
            .and_then(|s| {
                // Fields after the command (which may hold spaces) start at `state` (field 3).
                let rest = &s[s.rfind(')')? + 2..];
                let f: Vec<&str> = rest.split_whitespace().collect();
                Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
            });
        Self {
            at: Instant::now(),
            machine_busy,
            process,
        }
    }

    /// Since `earlier`: (this process's CPU in cores, other processes' CPU in cores).
    fn since(&self, earlier: &Cpu) -> (Option<f64>, Option<f64>) {
        let wall = (self.at - earlier.at).as_secs_f64().max(1e-9);
        let own = match (self.process, earlier.process) {
            (Some(a), Some(b)) => Some(a.saturating_sub(b) as f64 / TICKS_PER_S),
            _ => None,
        };
        let machine = match (self.machine_busy, earlier.machine_busy) {
            (Some(a), Some(b)) => Some(a.saturating_sub(b) as f64 / TICKS_PER_S),
            _ => None,
        };
        let others = match (machine, own) {
            (Some(m), Some(o)) => Some(((m - o) / wall).max(0.0)),
            _ => None,
        };
        (own.map(|o| o / wall), others)
    }
}

/// Per-thread scheduler figures: name, ns on a CPU, ns waiting on a run queue.
fn threads() -> HashMap<u64, (String, u64, u64)> {
    let mut out = HashMap::new();
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return out;
    };
    for e in dir.flatten() {
        let Some(tid) = e.file_name().to_str().and_then(|s| s.parse::<u64>().ok()) else {
            continue;
        };
        let p = e.path();
        let name = std::fs::read_to_string(p.join("comm")).unwrap_or_default();
        let Ok(sched) = std::fs::read_to_string(p.join("schedstat")) else {
            continue;
        };
        let v: Vec<u64> = sched
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        if let (Some(run), Some(wait)) = (v.first(), v.get(1)) {
            out.insert(tid, (name.trim().to_string(), *run, *wait));
        }
    }
    out
}

/// Thread groups' CPU and run-queue wait between two [`threads`] snapshots, in seconds, grouped by
/// thread name without trailing digits. Threads that ended in between are missing (see the
/// process total).
fn thread_groups(
    before: &HashMap<u64, (String, u64, u64)>,
    after: &HashMap<u64, (String, u64, u64)>,
) -> BTreeMap<String, Value> {
    let mut groups: BTreeMap<String, (usize, u64, u64)> = BTreeMap::new();
    for (tid, (name, run, wait)) in after {
        let (r0, w0) = before.get(tid).map_or((0, 0), |(_, r, w)| (*r, *w));
        let key = name
            .trim_end_matches(|c: char| c.is_ascii_digit())
            .to_string();
        let g = groups.entry(key).or_default();
        g.0 += 1;
        g.1 += run.saturating_sub(r0);
        g.2 += wait.saturating_sub(w0);
    }
    groups
        .into_iter()
        .filter(|(_, (_, run, wait))| run + wait > 1_000_000)
        .map(|(k, (n, run, wait))| {
            (
                k,
                json!({
                    "threads": n,
                    "cpu_s": round3(run as f64 / 1e9),
                    "runqueue_wait_s": round3(wait as f64 / 1e9),
                }),
            )
        })
        .collect()
}

/// The `n` threads that used the most CPU between two [`threads`] snapshots: `name/tid: cpu s`.
fn top_threads(
    before: &HashMap<u64, (String, u64, u64)>,
    after: &HashMap<u64, (String, u64, u64)>,
    n: usize,
) -> Vec<String> {
    let mut v: Vec<(u64, String)> = after
        .iter()
        .map(|(tid, (name, run, _))| {
            let r0 = before.get(tid).map_or(0, |(_, r, _)| *r);
            (run.saturating_sub(r0), format!("{name}/{tid}"))
        })
        .collect();
    v.sort_by_key(|x| std::cmp::Reverse(x.0));
    v.into_iter()
        .take(n)
        .map(|(run, name)| format!("{name}: {:.3} s", run as f64 / 1e9))
        .collect()
}

fn dir_mb(dir: &Path) -> f64 {
    std::fs::read_dir(dir).map_or(0.0, |d| {
        d.flatten()
            .filter_map(|e| e.metadata().ok())
            .map(|m| m.len() as f64)
            .sum::<f64>()
            / 1e6
    })
}

// ---------------------------------------------------------------------------------------------
// Engine alone.

/// What one engine run measured.
struct EngineRun {
    wall_s: f64,
    steps: u64,
    /// Own CPU (cores) and other processes' CPU (cores) over the run.
    own_cores: Option<f64>,
    others_cores: Option<f64>,
}

impl EngineRun {
    fn json(&self) -> Value {
        json!({
            "wall_s": round3(self.wall_s),
            "own_cpu_cores": self.own_cores.map(round3),
            "other_processes_cpu_cores": self.others_cores.map(round3),
        })
    }
}

/// What the server's worker does per job besides simulating: the job observer (encoded trace, live
/// channel, Rerun live push) and ending the Rerun live stream. (Recordings are rendered on demand,
/// not per job.)
struct WorkerWork<'a> {
    hub: &'a Hub,
    viz: &'a Viz,
}

/// An observer doing what the server's job observer does per sample and per progress report.
struct ServerLikeObserver {
    live: Arc<LiveJob>,
    viz: JobViz,
    trace: Vec<u8>,
}

impl Observer for ServerLikeObserver {
    fn sample(&mut self, s: &Sample) {
        seasim_server::trace::push(&mut self.trace, seasim_server::trace::Layout::default(), s);
        self.live.sample(s);
        self.viz.sample(s);
    }

    fn progress(&mut self, p: &Progress) {
        self.live.progress(p.t_s, p.fraction, p.steps);
    }

    fn cancelled(&mut self) -> bool {
        !matches!(self.live.stop_reason(), StopReason::None)
    }
}

fn simulate_one(
    sc: &sim_engine::Scenario,
    work: Option<&WorkerWork<'_>>,
    memo: &sim_engine::Memo,
) -> Result<sim_engine::Outcome, sim_engine::EngineError> {
    let Some(w) = work else {
        return sim_engine::simulate_in(sc, &mut (), memo);
    };
    let id = Uuid::new_v4();
    let samples = (sc.duration_s * sc.telemetry_hz) as usize + 2;
    let mut obs = ServerLikeObserver {
        live: w.hub.open(id),
        viz: w.viz.job(&id.to_string(), Some("load"), "{}", sc),
        trace: Vec::with_capacity(samples * 80),
    };
    let out = sim_engine::simulate_in(sc, &mut obs, memo);
    let ServerLikeObserver { viz, trace, .. } = obs;
    let _ = viz.finish(None);
    drop(trace);
    w.hub.close(id);
    out
}

/// Run every scenario once on `threads` threads, each taking the next job until none is left,
/// observed by `()` or (with `work`) doing the worker's per-job work too.
fn engine_run(
    scenarios: &[sim_engine::Scenario],
    threads: usize,
    work: Option<&WorkerWork<'_>>,
) -> BenchResult<EngineRun> {
    let next = AtomicUsize::new(0);
    // One memo for every thread, as a server's workers share one.
    let memo = sim_engine::Memo::new();
    let cpu0 = Cpu::now();
    let per_thread: Vec<BenchResult<u64>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut steps = 0u64;
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(sc) = scenarios.get(i) else {
                            break;
                        };
                        let out = simulate_one(sc, work, &memo)
                            .map_err(|e| format!("engine run {i}: {e}"))?;
                        if !matches!(out.status, sim_engine::Status::Succeeded) {
                            return Err(format!(
                                "engine run {i} did not succeed: {:?}",
                                out.status
                            ));
                        }
                        steps += out.stats.steps;
                    }
                    Ok(steps)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err("an engine thread panicked".to_string()))
            })
            .collect()
    });
    let cpu1 = Cpu::now();
    let (own_cores, others_cores) = cpu1.since(&cpu0);
    let mut steps = 0;
    for r in per_thread {
        steps += r?;
    }
    Ok(EngineRun {
        wall_s: (cpu1.at - cpu0.at).as_secs_f64(),
        steps,
        own_cores,
        others_cores,
    })
}

// ---------------------------------------------------------------------------------------------
// Server phase.

/// What the server phase measured.
struct ServerRun {
    latencies_ms: Vec<f64>,
    /// First submission sent -> last job finished (from the jobs' `finished_ms`).
    wall_s: f64,
    /// First submission sent -> the poller saw no job queued or running.
    observed_wall_s: f64,
    /// First submission sent -> last 202 received.
    submit_phase_s: f64,
    steps: u64,
    succeeded: usize,
    not_succeeded: Vec<String>,
    rejected: usize,
    /// Mean of the jobs' `started_ms -> finished_ms` (ms resolution).
    mean_job_wall_ms: f64,
    /// Mean created -> started (queueing) time.
    mean_queue_wait_s: f64,
    polls: usize,
    /// Mean of `POST /v1/jobs` -> 202 as the server timed it (its `/metrics`).
    server_side_submit_mean_ms: f64,
    /// Fraction of those the server answered within 10 ms (its histogram bucket `le="0.01"`).
    server_side_submit_within_10ms: f64,
}

/// The server's own view of `POST /v1/jobs` -> 202: (mean ms, fraction within 10 ms).
fn submit_stats_from_metrics(text: &str) -> (f64, f64) {
    let labels = "method=\"POST\",route=\"/v1/jobs\",status=\"202\"";
    let value = |prefix: &str, extra: &str| {
        text.lines()
            .find(|l| l.starts_with(prefix) && l.contains(labels) && l.contains(extra))
            .and_then(|l| l.rsplit(' ').next())
            .and_then(|v| v.parse::<f64>().ok())
    };
    let sum = value("seasim_http_request_duration_seconds_sum{", "");
    let count = value("seasim_http_request_duration_seconds_count{", "");
    let within = value(
        "seasim_http_request_duration_seconds_bucket{",
        "le=\"0.01\"",
    );
    match (sum, count) {
        (Some(s), Some(c)) if c > 0.0 => (s / c * 1000.0, within.map_or(f64::NAN, |w| w / c)),
        _ => (f64::NAN, f64::NAN),
    }
}

/// Accepted ids, sorted latencies, rejections, and when the first submission was sent (instant
/// and epoch ms) and the last answer received.
type Submitted = (Vec<String>, Vec<f64>, usize, Instant, i64, Instant);

async fn submit_all(url: &str, body: &str, jobs: usize, clients: usize) -> BenchResult<Submitted> {
    let next = Arc::new(AtomicUsize::new(0));
    let t0 = Instant::now();
    let t0_ms = epoch_ms();
    let mut tasks = tokio::task::JoinSet::new();
    for _ in 0..clients {
        let next = next.clone();
        let endpoint = format!("{url}/v1/jobs");
        let body = body.to_string();
        tasks.spawn(async move {
            let http = reqwest::Client::new();
            let mut ids = Vec::new();
            let mut lat = Vec::new();
            let mut rejected = 0usize;
            while next.fetch_add(1, Ordering::Relaxed) < jobs {
                let t = Instant::now();
                let r = http
                    .post(&endpoint)
                    .header("content-type", "application/json")
                    .body(body.clone())
                    .send()
                    .await
                    .map_err(|e| format!("submit: {e}"))?;
                let status = r.status().as_u16();
                let bytes = r.bytes().await.map_err(|e| format!("submit body: {e}"))?;
                let ms = t.elapsed().as_secs_f64() * 1000.0;
                if status != 202 {
                    rejected += 1;
                    eprintln!(
                        "submission answered {status}: {}",
                        String::from_utf8_lossy(&bytes)
                    );
                    continue;
                }
                lat.push(ms);
                let v: Value =
                    serde_json::from_slice(&bytes).map_err(|e| format!("202 body: {e}"))?;
                let id = v["id"].as_str().ok_or("202 body without an id")?;
                ids.push(id.to_string());
            }
            Ok::<_, String>((ids, lat, rejected))
        });
    }
    let mut ids = Vec::with_capacity(jobs);
    let mut lat = Vec::with_capacity(jobs);
    let mut rejected = 0;
    while let Some(r) = tasks.join_next().await {
        let (i, l, rj) = r.map_err(|e| format!("client task: {e}"))??;
        ids.extend(i);
        lat.extend(l);
        rejected += rj;
    }
    lat.sort_by(f64::total_cmp);
    Ok((ids, lat, rejected, t0, t0_ms, Instant::now()))
}

async fn get_json(http: &reqwest::Client, url: &str) -> BenchResult<Value> {
    let r = http
        .get(url)
        .send()
        .await
        .map_err(|e| format!("GET {url}: {e}"))?;
    let code = r.status().as_u16();
    if code != 200 {
        return Err(format!("GET {url}: {code}"));
    }
    r.json().await.map_err(|e| format!("GET {url}: {e}"))
}

async fn total(http: &reqwest::Client, url: &str, status: &str) -> BenchResult<i64> {
    let v = get_json(http, &format!("{url}/v1/jobs?status={status}&limit=1")).await?;
    v["total"]
        .as_i64()
        .ok_or_else(|| format!("listing of {status} jobs without a total"))
}

async fn server_phase(
    url: &str,
    body: &str,
    jobs: usize,
    clients: usize,
) -> BenchResult<ServerRun> {
    let (ids, latencies_ms, rejected, t0, t0_ms, submitted) =
        submit_all(url, body, jobs, clients).await?;
    let submit_phase_s = (submitted - t0).as_secs_f64();

    // Every accepted job is in the store now: queued = 0 then running = 0 means all have ended
    // (a job never goes back to the queue while the server runs).
    let http = reqwest::Client::new();
    let mut polls = 0;
    loop {
        polls += 1;
        if total(&http, url, "queued").await? == 0 && total(&http, url, "running").await? == 0 {
            break;
        }
        if t0.elapsed() > WAIT_LIMIT {
            return Err(format!("jobs still pending after {WAIT_LIMIT:?}"));
        }
        tokio::time::sleep(POLL_EVERY).await;
    }
    let observed_wall_s = t0.elapsed().as_secs_f64();

    // Read every job back, 1000 a page.
    let mut views: HashMap<String, Value> = HashMap::with_capacity(ids.len());
    let mut offset = 0i64;
    loop {
        let page = get_json(&http, &format!("{url}/v1/jobs?limit=1000&offset={offset}")).await?;
        for j in page["jobs"].as_array().ok_or("page without jobs")? {
            if let Some(id) = j["id"].as_str() {
                views.insert(id.to_string(), j.clone());
            }
        }
        match page["next_offset"].as_i64() {
            Some(o) => offset = o,
            None => break,
        }
    }

    let mut steps = 0u64;
    let mut succeeded = 0;
    let mut not_succeeded = Vec::new();
    let mut last_finished_ms = t0_ms;
    let (mut job_ms_sum, mut wait_ms_sum, mut timed) = (0i64, 0i64, 0i64);
    for id in &ids {
        let Some(v) = views.get(id) else {
            not_succeeded.push(format!("{id}: missing from the listing"));
            continue;
        };
        let status = v["status"].as_str().unwrap_or("?");
        if status != "succeeded" {
            not_succeeded.push(format!("{id}: {status} {}", v["error"]));
            continue;
        }
        succeeded += 1;
        steps += v["result"]["metrics"]["steps"].as_u64().unwrap_or(0);
        if let (Some(c), Some(s), Some(f)) = (
            v["created_ms"].as_i64(),
            v["started_ms"].as_i64(),
            v["finished_ms"].as_i64(),
        ) {
            last_finished_ms = last_finished_ms.max(f);
            job_ms_sum += f - s;
            wait_ms_sum += s - c;
            timed += 1;
        }
    }
    let metrics = http
        .get(format!("{url}/metrics"))
        .send()
        .await
        .map_err(|e| format!("GET /metrics: {e}"))?
        .text()
        .await
        .map_err(|e| format!("GET /metrics: {e}"))?;
    let (server_side_submit_mean_ms, server_side_submit_within_10ms) =
        submit_stats_from_metrics(&metrics);
    let timed = timed.max(1) as f64;
    Ok(ServerRun {
        latencies_ms,
        wall_s: ((last_finished_ms - t0_ms) as f64 / 1000.0).max(1e-3),
        observed_wall_s,
        submit_phase_s,
        steps,
        succeeded,
        not_succeeded,
        rejected,
        mean_job_wall_ms: job_ms_sum as f64 / timed,
        mean_queue_wait_s: wait_ms_sum as f64 / timed / 1000.0,
        polls,
        server_side_submit_mean_ms,
        server_side_submit_within_10ms,
    })
}

// ---------------------------------------------------------------------------------------------
// Diagnostics.

/// Submission latency with the CPUs free: a server whose runner holds every claimed job without
/// using CPU until the submissions are done, then fails it at once. Returns sorted latencies (ms)
/// and the submission rate (jobs/s).
fn submit_only(body: &str, jobs: usize, clients: usize) -> BenchResult<(Vec<f64>, f64)> {
    let dir = tempfile::tempdir().map_err(|e| format!("temp dir: {e}"))?;
    let mut cfg = Config::local(dir.path().to_path_buf());
    cfg.queue_size = cfg.queue_size.max(jobs);
    let gate = Arc::new((std::sync::Mutex::new(false), std::sync::Condvar::new()));
    let g = gate.clone();
    let runner: seasim_server::Runner = Arc::new(move |_sc, _obs, _memo| {
        let (open, cv) = &*g;
        let mut o = open
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        while !*o {
            o = cv
                .wait(o)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
        Err(sim_engine::EngineError::new(
            sim_engine::Refusal::SolverNotApplicable,
            "the diagnostic runner runs nothing",
        ))
    });
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("server runtime: {e}"))?;
    let client_rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("client runtime: {e}"))?;
    let server = server_rt.block_on(start(cfg, runner))?;
    let submitted = client_rt.block_on(submit_all(&server.url(), body, jobs, clients));
    {
        let (open, cv) = &*gate;
        *open
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = true;
        cv.notify_all();
    }
    server_rt.block_on(server.shutdown());
    let (_, lat, rejected, t0, _, t1) = submitted?;
    if rejected > 0 {
        return Err(format!("{rejected} diagnostic submissions refused"));
    }
    let rate = lat.len() as f64 / (t1 - t0).as_secs_f64().max(1e-9);
    Ok((lat, rate))
}

fn latency_json(lat: &[f64], rate: f64) -> Value {
    json!({
        "p50": round3(percentile(lat, 0.50)),
        "p90": round3(percentile(lat, 0.90)),
        "p99": round3(percentile(lat, 0.99)),
        "max": round3(lat.last().copied().unwrap_or(f64::NAN)),
        "submits_per_s": round3(rate),
    })
}

/// Where a job's time goes outside HTTP and the store: parse + compile, one thread alone, and the
/// engine doing the worker's per-job observer work.
fn diagnose(
    body: &str,
    scenarios: &[sim_engine::Scenario],
    workers: usize,
    clients: usize,
) -> BenchResult<Value> {
    eprintln!("load: diag: submissions with idle CPUs...");
    let (lat_many, rate_many) = submit_only(body, scenarios.len(), clients)?;
    let (lat_one, rate_one) = submit_only(body, scenarios.len().min(200), 1)?;
    // Validation: the same scenario again and again (the engine's memos hit), then scenarios that
    // are all new in their gains (the stability step is computed), then also in their reference
    // (its range and `max |g|` too).
    let reps = 2000;
    let same = vec![body.to_string(); reps];
    let gains: Vec<String> = (0..reps)
        .map(|i| json!({ "gains": { "c": 10.0 + 1e-3 * i as f64 } }).to_string())
        .collect();
    let gains_and_gait: Vec<String> = (0..reps)
        .map(|i| {
            json!({
                "gains": { "c": 10.0 + 1e-3 * i as f64 },
                "reference": { "kind": "gait", "period_s": 1.0 + 1e-6 * i as f64 },
            })
            .to_string()
        })
        .collect();
    let compile_us = |bodies: &[String]| -> BenchResult<f64> {
        let t = Instant::now();
        for b in bodies {
            let spec = seasim_api::parse_scenario(b).map_err(|e| format!("scenario: {e}"))?;
            std::hint::black_box(spec.compile().map_err(|e| format!("scenario: {e}"))?);
        }
        Ok(t.elapsed().as_secs_f64() * 1e6 / bodies.len() as f64)
    };
    let (same_us, gains_us, gait_us) = (
        compile_us(&same)?,
        compile_us(&gains)?,
        compile_us(&gains_and_gait)?,
    );

    let few = &scenarios[..scenarios.len().min(20)];
    eprintln!("load: diag: engine on one thread ({} jobs)...", few.len());
    let one = engine_run(few, 1, None)?;
    let one_work = {
        let (hub, viz) = (Hub::default(), Viz::default());
        let work = WorkerWork {
            hub: &hub,
            viz: &viz,
        };
        engine_run(few, 1, Some(&work))?
    };
    eprintln!("load: diag: engine doing the worker's per-job work...");
    let (hub, viz) = (Hub::default(), Viz::default());
    let work = WorkerWork {
        hub: &hub,
        viz: &viz,
    };
    let threads_before = threads().len();
    let observed = engine_run(scenarios, workers, Some(&work))?;
    std::thread::sleep(Duration::from_secs(1));
    let threads_after = threads().len();
    let n = scenarios.len() as f64;
    Ok(json!({
        "idle_cpu_submit_latency_ms": latency_json(&lat_many, rate_many),
        "idle_cpu_one_client_submit_latency_ms": latency_json(&lat_one, rate_one),
        "parse_compile_us": round3(same_us),
        "parse_compile_new_gains_us": round3(gains_us),
        "parse_compile_new_gains_and_gait_us": round3(gait_us),
        "engine_1thread_job_ms": round3(one.wall_s * 1000.0 / few.len() as f64),
        "worker_work_1thread_job_ms": round3(one_work.wall_s * 1000.0 / few.len() as f64),
        "worker_work": observed.json(),
        "worker_work_jobs_per_s": round3(n / observed.wall_s),
        "worker_work_process_threads": { "before": threads_before, "after_1s": threads_after },
    }))
}

// ---------------------------------------------------------------------------------------------

fn run() -> BenchResult<bool> {
    let jobs: usize = env_or("SEASIM_LOAD_JOBS", 1000)?;
    let duration_s: f64 = env_or("SEASIM_LOAD_DURATION_S", 1.0)?;
    let clients: usize = env_or::<usize>("SEASIM_LOAD_CLIENTS", 32)?.max(1);
    let diag_on = env_or("SEASIM_LOAD_DIAG", 0u8)? != 0;
    if jobs == 0 {
        return Err("SEASIM_LOAD_JOBS must be at least 1".into());
    }
    let solver: String = env_or("SEASIM_LOAD_SOLVER", "auto".to_string())?;
    let body = json!({ "duration_s": duration_s, "solver": {"kind": solver} }).to_string();

    let dir = tempfile::tempdir().map_err(|e| format!("temp dir: {e}"))?;
    let mut cfg = Config::local(dir.path().to_path_buf());
    cfg.workers = None; // the number of cores
    cfg.queue_size = cfg.queue_size.max(jobs);
    cfg.worker_nice = env_or("SEASIM_LOAD_NICE", cfg.worker_nice)?;
    if let Ok(p) = std::env::var("SEASIM_LOAD_POLICY") {
        cfg.worker_policy = clap::ValueEnum::from_str(p.trim(), true)
            .map_err(|e| format!("SEASIM_LOAD_POLICY={p}: {e}"))?;
    }
    let workers = cfg.worker_count();

    // The same scenario the server runs, compiled once per job outside the timed part.
    let spec = seasim_api::parse_scenario(&body).map_err(|e| format!("scenario: {e}"))?;
    let compiled = spec.compile().map_err(|e| format!("scenario: {e}"))?;
    let scenarios = vec![compiled.scenario; jobs];

    eprintln!("load: {jobs} jobs of {duration_s} s, {clients} clients, {workers} workers");
    eprintln!("load: engine alone (before)...");
    let before = engine_run(&scenarios, workers, None)?;
    eprintln!("load: engine alone (before): {:.3} s", before.wall_s);

    // Name the server's threads: the runtime starts its workers first, then blocking threads.
    let spawned = Arc::new(AtomicUsize::new(0));
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name_fn(move || {
            let i = spawned.fetch_add(1, Ordering::Relaxed);
            if i < workers {
                format!("srv-runtime-{i}")
            } else {
                format!("srv-blocking-{i}")
            }
        })
        .build()
        .map_err(|e| format!("server runtime: {e}"))?;
    let client_rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .thread_name("clients-blocking")
        .build()
        .map_err(|e| format!("client runtime: {e}"))?;
    let threads_at_start = threads().len();
    let server = server_rt.block_on(start(cfg, engine_runner()))?;
    let url = server.url();
    eprintln!("load: server at {url}, submitting...");
    let (cpu0, threads0) = (Cpu::now(), threads());
    let phase = client_rt.block_on(server_phase(&url, &body, jobs, clients));
    let (cpu1, threads1) = (Cpu::now(), threads());
    let sim_busy_ns = (server.state.stats.sim_busy_s.get() * 1e9) as u64;
    // Every job has ended: nothing should be left live or counted as queued.
    let hub_left = server.state.hub.all().len();
    let queue_left = server.state.queue.depth();
    server_rt.block_on(server.shutdown());
    drop(server_rt);
    std::thread::sleep(Duration::from_secs(1));
    let threads_after_shutdown = threads().len();
    let srv = phase?;
    let data_mb = dir_mb(dir.path());
    let (srv_own, srv_others) = cpu1.since(&cpu0);
    let groups = thread_groups(&threads0, &threads1);
    let top = top_threads(&threads0, &threads1, 6);
    let phase_s = (cpu1.at - cpu0.at).as_secs_f64();
    let live_threads_cpu_s: f64 = groups.values().filter_map(|g| g["cpu_s"].as_f64()).sum();
    let exited_threads_cpu_s = srv_own.map(|o| (o * phase_s - live_threads_cpu_s).max(0.0));
    eprintln!("load: server: {:.3} s", srv.wall_s);

    eprintln!("load: engine alone (after)...");
    let after = engine_run(&scenarios, workers, None)?;
    eprintln!("load: engine alone (after): {:.3} s", after.wall_s);

    let diag = if diag_on {
        Some(diagnose(&body, &scenarios, workers, clients)?)
    } else {
        None
    };

    let engine_wall_s = f64::midpoint(before.wall_s, after.wall_s);
    let spread = (before.wall_s - after.wall_s).abs() / engine_wall_s;
    let engine_steps = before.steps; // identical runs
    let engine_steps_per_s = engine_steps as f64 / engine_wall_s;
    let server_steps_per_s = srv.steps as f64 / srv.wall_s;
    let fraction = server_steps_per_s / engine_steps_per_s;
    let lat = &srv.latencies_ms;
    let p99 = percentile(lat, 0.99);
    let all_ok = srv.succeeded == jobs && srv.rejected == 0 && srv.not_succeeded.is_empty();
    let steps_match = srv.steps == engine_steps;
    let mut report = json!({
        "jobs": jobs,
        "clients": clients,
        "workers": workers,
        "duration_s": duration_s,
        "solver": solver,
        "rerun_feature": cfg!(feature = "rerun"),
        "engine_order": "before and after the server phase; mean used",
        "submit_latency_ms": {
            "p50": round3(percentile(lat, 0.50)),
            "p90": round3(percentile(lat, 0.90)),
            "p99": round3(p99),
            "max": round3(lat.last().copied().unwrap_or(f64::NAN)),
            "mean": round3(lat.iter().sum::<f64>() / lat.len().max(1) as f64),
        },
        "submit_phase_s": round3(srv.submit_phase_s),
        "server_side_submit_mean_ms": round3(srv.server_side_submit_mean_ms),
        "server_side_submit_within_10ms": round3(srv.server_side_submit_within_10ms),
    });
    let server_part = json!({
        "succeeded": srv.succeeded,
        "rejected": srv.rejected,
        "not_succeeded": srv.not_succeeded.len(),
        "server_wall_s": round3(srv.wall_s),
        "server_observed_wall_s": round3(srv.observed_wall_s),
        "server_jobs_per_s": round3(srv.succeeded as f64 / srv.wall_s),
        "server_steps": srv.steps,
        "server_steps_per_s": server_steps_per_s.round(),
        "server_mean_job_wall_ms": round3(srv.mean_job_wall_ms),
        "server_mean_attempt_ms": round3(sim_busy_ns as f64 / 1e6 / jobs as f64),
        "server_mean_queue_wait_s": round3(srv.mean_queue_wait_s),
        "server_polls": srv.polls,
        "server_data_dir_mb": round3(data_mb),
        "server_own_cpu_cores": srv_own.map(round3),
        "server_other_processes_cpu_cores": srv_others.map(round3),
        "server_threads": groups,
        "server_top_threads": top,
        "server_exited_threads_cpu_s": exited_threads_cpu_s.map(round3),
        "process_threads": {
            "before_server": threads_at_start,
            "all_jobs_ended": threads1.len(),
            "after_shutdown_1s": threads_after_shutdown,
        },
        "live_jobs_left": hub_left,
        "queue_depth_left": queue_left,
    });
    let engine_part = json!({
        "engine_wall_s": round3(engine_wall_s),
        "engine_before": before.json(),
        "engine_after": after.json(),
        "engine_before_after_spread": round3(spread),
        "engine_jobs_per_s": round3(jobs as f64 / engine_wall_s),
        "engine_steps": engine_steps,
        "engine_steps_per_s": engine_steps_per_s.round(),
        "engine_mean_job_ms": round3(engine_wall_s * 1000.0 * workers as f64 / jobs as f64),
        "steps_match": steps_match,
        "throughput_fraction": round3(fraction),
        "diagnostics": diag,
        "targets": {
            "p99_submit_lt_10ms": p99 < P99_TARGET_MS,
            "throughput_fraction_ge_0_90": fraction >= FRACTION_TARGET,
        },
    });
    for part in [server_part, engine_part] {
        if let (Some(r), Value::Object(m)) = (report.as_object_mut(), part) {
            r.extend(m);
        }
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&report).map_err(|e| format!("report: {e}"))?
    );
    let noisy = [before.others_cores, srv_others, after.others_cores]
        .into_iter()
        .flatten()
        .any(|c| c > 0.1);
    if spread > 0.10 || noisy {
        eprintln!(
            "load: warning: the machine was not quiet (engine runs {:.0}% apart, or other \
             processes took over 0.1 core in a phase)",
            spread * 100.0
        );
    }
    if hub_left != 0 || queue_left != 0 {
        eprintln!(
            "load: warning: after every job ended, {hub_left} live jobs and a queue depth of \
             {queue_left} remain"
        );
    }
    if !steps_match && all_ok {
        eprintln!(
            "load: warning: server steps {} != engine steps {engine_steps}",
            srv.steps
        );
    }
    for m in srv.not_succeeded.iter().take(10) {
        eprintln!("load: job did not succeed: {m}");
    }
    Ok(all_ok)
}

fn main() -> ExitCode {
    // `cargo bench` passes `--bench`; nothing to parse.
    match run() {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => {
            eprintln!("load: FAILED: not every job succeeded");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("load: error: {e}");
            ExitCode::FAILURE
        }
    }
}
