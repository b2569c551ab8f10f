//! Team deployment benchmark (not a timed test; `harness = false`):
//!
//! `cargo bench -p seasim-server --bench team`
//!
//! Runs one sweep of N points (by the solver `SEASIM_TEAM_SOLVER` names: default `auto`, the
//! service's default; `rk4` runs RK4 at its automatic step, a known cost per point) through real
//! `seasim-server` processes on loopback, four ways:
//! 1. embedded: one `--role all --workers 1` process on its SQLite file;
//! 2. embedded with the default settings (a worker per core);
//! 3. PostgreSQL, one worker: an `--role api` process and one `--role worker --workers 1`;
//! 4. PostgreSQL, two workers: the same with two worker processes.
//!
//! The engine alone, on one and on two threads in this process, gives the simulations' own cost
//! and the speedup two simulations get from this machine's cores at all.
//!
//! A run's wall time is from the sweep's `created_ms` to the last job's `finished_ms` (both read
//! back through the API), so the sparse polling that waits for the end does not count.
//! Reported: per-job wall time of each run, the PostgreSQL path's per-job overhead against the
//! embedded one (run 2 - run 1; target < 5 ms), the two-worker speedup (run 2 / run 3;
//! target >= 1.8), and each run's fraction of the engine alone on as many threads as it has
//! workers. Targets are reported, not enforced. For each run, the breakdown of a job's wall time
//! through the workers, from the processes' `seasim_job_phase_seconds` (summed over the processes,
//! per job: see `crate::stats::Phase`), and the API process's request time per job.
//!
//! Environment: `SEASIM_TEAM_JOBS` (default 400), `SEASIM_TEAM_DURATION_S` (simulated time per
//! point, default 0.5), `SEASIM_TEAM_SOLVER` (default `auto`), `SEASIM_BENCH_DATABASE_URL` (an admin URL; default
//! `postgres://postgres@127.0.0.1:5432/test`; the benchmark creates and drops its own databases).

use serde_json::{Value, json};
use sqlx::Connection;
use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::{Duration, Instant};

mod common;

use common::{BenchResult, Proc, env_or};

const OVERHEAD_TARGET_MS: f64 = 5.0;
const SPEEDUP_TARGET: f64 = 1.8;

fn sweep_spec(jobs: usize, duration_s: f64, solver: &str) -> Value {
    json!({
        "base": {"duration_s": duration_s, "solver": {"kind": solver}},
        "axes": [{"path": "gains.k2", "range": {"start": 1, "stop": 30, "num": jobs}}]
    })
}

/// Submit the sweep to `api`, wait for it, and return its wall time (s): sweep creation to the
/// last job's end.
async fn run_sweep(
    http: &reqwest::Client,
    api: &str,
    spec: &Value,
    jobs: usize,
) -> BenchResult<f64> {
    let err = |e: reqwest::Error| e.to_string();
    let acc: Value = http
        .post(format!("{api}/v1/sweeps"))
        .header("content-type", "application/json")
        .body(spec.to_string())
        .send()
        .await
        .map_err(err)?
        .json()
        .await
        .map_err(err)?;
    let id = acc["id"]
        .as_str()
        .ok_or_else(|| format!("sweep refused: {acc}"))?;
    let get = |url: String| async move {
        http.get(url)
            .send()
            .await
            .map_err(err)?
            .json::<Value>()
            .await
            .map_err(err)
    };
    let t = Instant::now();
    loop {
        // The counts alone, as the clients poll them.
        let v = get(format!("{api}/v1/sweeps/{id}?rows=false")).await?;
        if v["done"] == v["points"] {
            if v["by_status"]["succeeded"].as_u64() != Some(jobs as u64) {
                return Err(format!("not every point succeeded: {}", v["by_status"]));
            }
            break;
        }
        if t.elapsed() > Duration::from_mins(15) {
            return Err("the sweep did not finish in 900 s".into());
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    let (mut first, mut last) = (None::<i64>, None::<i64>);
    for offset in (0..jobs).step_by(1000) {
        let page = get(format!("{api}/v1/jobs?limit=1000&offset={offset}")).await?;
        let views = page["jobs"].as_array().ok_or("no jobs")?;
        let times = |key: &'static str| views.iter().filter_map(move |j| j[key].as_i64());
        first = times("created_ms").chain(first).min();
        last = times("finished_ms").chain(last).max();
    }
    match (first, last) {
        (Some(a), Some(b)) => Ok((b - a) as f64 / 1000.0),
        _ => Err("no job times".into()),
    }
}

/// A fresh database on the admin server; returns its URL and name.
async fn create_db(admin: &str) -> BenchResult<(String, String)> {
    let name = format!("seasim_bench_{}", uuid::Uuid::new_v4().simple());
    let mut c = sqlx::PgConnection::connect(admin)
        .await
        .map_err(|e| format!("{admin}: {e}"))?;
    sqlx::query(&format!("CREATE DATABASE {name}"))
        .execute(&mut c)
        .await
        .map_err(|e| e.to_string())?;
    let base = admin.rsplit_once('/').map_or(admin, |(b, _)| b);
    Ok((format!("{base}/{name}"), name))
}

async fn drop_db(admin: &str, name: &str) {
    if let Ok(mut c) = sqlx::PgConnection::connect(admin).await {
        let _ = sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
            .execute(&mut c)
            .await;
    }
}

/// The sums (s) and counts of every histogram of `families` on the `/metrics` of `procs`, added
/// over the processes: `family{label} -> (sum, count)`, the label as the scrape writes it.
async fn histograms(
    http: &reqwest::Client,
    procs: &[&Proc],
    families: &[&str],
) -> BenchResult<BTreeMap<String, (f64, f64)>> {
    let mut out: BTreeMap<String, (f64, f64)> = BTreeMap::new();
    for p in procs {
        let text = http
            .get(format!("{}/metrics", p.url))
            .send()
            .await
            .map_err(|e| e.to_string())?
            .text()
            .await
            .map_err(|e| e.to_string())?;
        for line in text.lines() {
            for family in families {
                for (suffix, sum) in [("_sum", true), ("_count", false)] {
                    let Some(rest) = line.strip_prefix(&format!("{family}{suffix}")) else {
                        continue;
                    };
                    let Some((labels, value)) = rest.rsplit_once(' ') else {
                        continue;
                    };
                    let v: f64 = value.parse().map_err(|_| format!("bad line {line}"))?;
                    let e = out.entry(format!("{family}{labels}")).or_default();
                    if sum {
                        e.0 += v;
                    } else {
                        e.1 += v;
                    }
                }
            }
        }
    }
    Ok(out)
}

/// One run's wall time (s) and the breakdown of its jobs' time: every job phase of the worker
/// processes, and the API's requests, in ms per job (with how many times each was timed).
struct Run {
    wall_s: f64,
    breakdown: Value,
}

/// Sweep `spec` through `api`, then read the breakdown off `workers` (the processes that run
/// workers) and `api`.
async fn measured(api: &Proc, workers: &[&Proc], spec: &Value, jobs: usize) -> BenchResult<Run> {
    let http = reqwest::Client::new();
    let wall_s = run_sweep(&http, &api.url, spec, jobs).await?;
    let per_job =
        |(sum, count): (f64, f64)| json!({"ms_per_job": sum * 1e3 / jobs as f64, "count": count});
    let mut breakdown = serde_json::Map::new();
    for (k, v) in histograms(&http, workers, &["seasim_job_phase_seconds"]).await? {
        breakdown.insert(k.replace("seasim_job_phase_seconds", "phase"), per_job(v));
    }
    let requests = histograms(&http, &[api], &["seasim_http_request_duration_seconds"]).await?;
    let (sum, count) = requests
        .values()
        .fold((0.0, 0.0), |(s, c), (s1, c1)| (s + s1, c + c1));
    breakdown.insert("api_requests".into(), per_job((sum, count)));
    Ok(Run {
        wall_s,
        breakdown: Value::Object(breakdown),
    })
}

async fn pg_run(admin: &str, workers: usize, spec: &Value, jobs: usize) -> BenchResult<Run> {
    let (url, name) = create_db(admin).await?;
    let result = async {
        let api = Proc::start(&["--role", "api", "--database-url", &url])?;
        let ws = (0..workers)
            .map(|_| Proc::start(&["--role", "worker", "--workers", "1", "--database-url", &url]))
            .collect::<BenchResult<Vec<_>>>()?;
        let run = measured(&api, &ws.iter().collect::<Vec<_>>(), spec, jobs).await;
        drop(ws);
        run
    }
    .await;
    drop_db(admin, &name).await;
    result
}

async fn embedded_run(args: &[&str], spec: &Value, jobs: usize) -> BenchResult<Run> {
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let data = dir.path().to_string_lossy().into_owned();
    let mut all = vec!["--data-dir", data.as_str()];
    all.extend_from_slice(args);
    let p = Proc::start(&all)?;
    measured(&p, &[&p], spec, jobs).await
}

/// The same points run by the engine in this process on `threads` threads, each taking the next
/// point: the simulations' own cost, and (two threads against one) how far this machine's cores
/// let simulations scale at all.
fn engine_alone(jobs: usize, duration_s: f64, solver: &str, threads: usize) -> BenchResult<f64> {
    let scenarios = (0..jobs)
        .map(|k| {
            let k2 = 1.0 + 29.0 * k as f64 / (jobs.max(2) - 1) as f64;
            let text =
                json!({"duration_s": duration_s, "solver": {"kind": solver}, "gains": {"k2": k2}})
                    .to_string();
            seasim_api::parse_scenario(&text)
                .map_err(|e| e.to_string())?
                .compile()
                .map_err(|e| e.to_string())
        })
        .collect::<BenchResult<Vec<_>>>()?;
    let next = std::sync::atomic::AtomicUsize::new(0);
    // One memo for every thread, as a server's workers share one.
    let memo = sim_engine::Memo::new();
    let t = Instant::now();
    std::thread::scope(|s| {
        let runs: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| -> BenchResult<()> {
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(c) = scenarios.get(k) else {
                            return Ok(());
                        };
                        sim_engine::simulate_in(&c.scenario, &mut (), &memo)
                            .map_err(|e| e.to_string())?;
                    }
                })
            })
            .collect();
        runs.into_iter()
            .map(|r| {
                r.join()
                    .map_err(|_| "an engine thread panicked".to_string())?
            })
            .collect::<BenchResult<Vec<()>>>()
    })?;
    Ok(t.elapsed().as_secs_f64())
}

async fn run() -> BenchResult<Value> {
    let jobs: usize = env_or("SEASIM_TEAM_JOBS", 400)?;
    let duration_s: f64 = env_or("SEASIM_TEAM_DURATION_S", 0.5)?;
    let admin = std::env::var("SEASIM_BENCH_DATABASE_URL")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".into());
    let solver: String = env_or("SEASIM_TEAM_SOLVER", "auto".to_string())?;
    let spec = sweep_spec(jobs, duration_s, &solver);
    // Once before measuring: the first runs of a process fill the engine's caches.
    engine_alone(jobs, duration_s, &solver, 2)?;
    let engine = engine_alone(jobs, duration_s, &solver, 1)?;
    let engine2 = engine_alone(jobs, duration_s, &solver, 2)?;
    eprintln!("team: engine alone {engine:.2} s on one thread, {engine2:.2} s on two");

    let runs = [
        (
            "embedded_1_worker",
            embedded_run(&["--workers", "1"], &spec, jobs).await?,
        ),
        ("embedded_default", embedded_run(&[], &spec, jobs).await?),
        ("postgres_1_worker", pg_run(&admin, 1, &spec, jobs).await?),
        ("postgres_2_workers", pg_run(&admin, 2, &spec, jobs).await?),
    ];
    for (name, r) in &runs {
        eprintln!("team: {name} {:.2} s", r.wall_s);
    }
    let [embedded, embedded_default, pg1, pg2] = [0, 1, 2, 3].map(|i| runs[i].1.wall_s);

    let per_job = |s: f64| s * 1000.0 / jobs as f64;
    let overhead = per_job(pg1) - per_job(embedded);
    let speedup = pg1 / pg2;
    Ok(json!({
        "jobs": jobs,
        "duration_s": duration_s,
        "solver": solver,
        "per_job_ms": {
            "engine_alone": per_job(engine),
            "engine_alone_2_threads": per_job(engine2),
            "embedded_1_worker": per_job(embedded),
            "embedded_default": per_job(embedded_default),
            "postgres_1_worker": per_job(pg1),
            "postgres_2_workers": per_job(pg2),
        },
        // The engine alone on as many threads as the run has workers, over the run's wall time.
        "fraction_of_engine_alone": {
            "embedded_1_worker": engine / embedded,
            "embedded_default": engine2 / embedded_default,
            "postgres_1_worker": engine / pg1,
            "postgres_2_workers": engine2 / pg2,
        },
        "postgres_overhead_ms_per_job": overhead,
        "overhead_target_ms": OVERHEAD_TARGET_MS,
        "overhead_met": overhead < OVERHEAD_TARGET_MS,
        "speedup_2_workers": speedup,
        "speedup_engine_alone_2_threads": engine / engine2,
        "speedup_target": SPEEDUP_TARGET,
        "speedup_met": speedup >= SPEEDUP_TARGET,
        "breakdown": runs
            .iter()
            .map(|(name, r)| (name.to_string(), r.breakdown.clone()))
            .collect::<serde_json::Map<_, _>>(),
    }))
}

fn main() -> ExitCode {
    // Targets are reported, not enforced.
    common::main_with(
        "team",
        tokio::runtime::Builder::new_current_thread(),
        async { run().await.map(|report| (report, true)) },
    )
}
