//! Workers: claim queued jobs from the store and run them off the async runtime.
//!
//! Each worker is an async task with a simulation thread of its own ([`SimThread`]): the task
//! claims jobs and stores their ends, the thread simulates, so the runtime's threads stay free for
//! HTTP. A panic inside a simulation is caught on its thread and fails that job only. Storing a
//! job's end overlaps with simulating the next one, and the next job is claimed before that end is
//! written, so the thread does not idle on the database.

use crate::live::{LiveJob, LiveMsg, StopReason};
use crate::sim_thread::{SimError, SimThread};
use crate::state::{AppState, now_ms};
use crate::store::{Completion, JobRecord, JobStatus};
use crate::trace;
use seasim_api::{RunResult, RunStatus, parse_scenario};
use sim_engine::{Observer, Progress, Sample};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tokio::task::JoinHandle;

/// Start `n` workers, each with its simulation thread at the configured priority.
pub fn spawn_workers(state: &AppState, n: usize) -> Result<Vec<JoinHandle<()>>, String> {
    (0..n)
        .map(|i| {
            let sim = SimThread::spawn(i, state.config.worker_priority())
                .map_err(|e| format!("starting simulation thread {i}: {e}"))?;
            let st = state.clone();
            Ok(tokio::spawn(async move { worker(st, i, sim).await }))
        })
        .collect()
}

async fn worker(state: AppState, index: usize, sim: SimThread) {
    let mut shutdown = state.shutdown_tx.subscribe();
    // The last job's end, not yet handed over to be stored. It is handed over after the next
    // claim (or before the worker waits or exits), so that the claim does not queue behind the
    // store's write of that end and the simulation thread gets its next job sooner.
    let mut ended: Option<Ran> = None;
    // The end being stored while the next job runs; awaited before the next end is handed over,
    // and before the worker exits, so at most one is in flight and none is lost at shutdown.
    let mut storing: Option<JoinHandle<()>> = None;
    loop {
        if state.is_shutting_down() {
            break;
        }
        let claimed = state.store.claim_next(now_ms()).await;
        if !matches!(claimed, Ok(Some(_))) {
            // Nothing to run next: the last end is stored before the worker waits.
            hand_over(&state, &mut storing, ended.take()).await;
        }
        match claimed {
            Ok(Some(job)) => {
                state.queue.release(1);
                // More may be waiting: pass the wake-up on to another idle worker.
                state.queue.notify.notify_one();
                hand_over(&state, &mut storing, ended.take()).await;
                ended = Some(run_job(&state, &sim, job).await);
            }
            Ok(None) => {
                tokio::select! {
                    _ = state.queue.notify.notified() => {}
                    _ = tokio::time::sleep(Duration::from_millis(500)) => {}
                    _ = shutdown.changed() => {}
                }
            }
            Err(e) => {
                tracing::error!(worker = index, error = %e, "claiming a job failed");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
    hand_over(&state, &mut storing, ended.take()).await;
    if let Some(prev) = storing.take() {
        let _ = prev.await;
    }
}

/// Hand a job's end over to be stored in the background, once the end before it is stored.
async fn hand_over(state: &AppState, storing: &mut Option<JoinHandle<()>>, ran: Option<Ran>) {
    let Some(ran) = ran else { return };
    if let Some(prev) = storing.take() {
        let _ = prev.await;
    }
    *storing = Some(tokio::spawn(store_end(state.clone(), ran)));
}

/// Why a job stopped early, besides the engine's own statuses.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Interrupt {
    Stop(StopReason),
    WallLimit,
}

/// The engine's observer for a server job: keeps the trace, feeds the live stream, answers
/// cancellation (user, shutdown, wall-time limit).
struct JobObserver {
    live: Arc<LiveJob>,
    viz: crate::viz::JobViz,
    trace: Vec<u8>,
    started: Instant,
    max_wall: Duration,
    interrupt: Option<Interrupt>,
}

impl Observer for JobObserver {
    fn sample(&mut self, s: &Sample) {
        trace::push(&mut self.trace, s);
        self.live.sample(s);
        self.viz.sample(s);
    }

    fn progress(&mut self, p: &Progress) {
        self.live.progress(p.t_s, p.fraction, p.steps);
    }

    fn cancelled(&mut self) -> bool {
        match self.live.stop_reason() {
            StopReason::None => {}
            r => {
                self.interrupt = Some(Interrupt::Stop(r));
                return true;
            }
        }
        if self.started.elapsed() > self.max_wall {
            self.interrupt = Some(Interrupt::WallLimit);
            return true;
        }
        false
    }
}

/// What became of one attempt.
struct Ending {
    status: JobStatus,
    result: Option<RunResult>,
    error: Option<String>,
    trace: Option<Vec<u8>>,
}

/// A finished attempt, to be stored.
struct Ran {
    job: JobRecord,
    live: Arc<LiveJob>,
    started: Instant,
    /// `None`: interrupted by shutdown, to be re-queued.
    ending: Option<Ending>,
}

async fn run_job(state: &AppState, sim: &SimThread, job: JobRecord) -> Ran {
    let live = state.hub.open(job.id);
    live.status(JobStatus::Running);
    let started = Instant::now();
    state.stats.busy_workers.fetch_add(1, Ordering::Relaxed);
    let ending = attempt(state, sim, &job, live.clone(), started).await;
    state.stats.busy_workers.fetch_sub(1, Ordering::Relaxed);
    Ran {
        job,
        live,
        started,
        ending,
    }
}

/// Store a job's end, then tell its watchers: a client that sees the final message finds the
/// result already stored.
async fn store_end(state: AppState, ran: Ran) {
    let Ran {
        job,
        live,
        started,
        ending,
    } = ran;
    let Some(ending) = ending else {
        // Shutdown: back in the queue for the next start; nothing is lost.
        if let Err(e) = state.store.requeue(job.id).await {
            tracing::error!(job = %job.id, error = %e, "requeue at shutdown failed");
        }
        live.status(JobStatus::Queued);
        return;
    };
    let result_json = ending
        .result
        .as_ref()
        .and_then(|r| serde_json::to_string(r).ok());
    let completion = Completion {
        status: ending.status,
        result: result_json.as_deref(),
        error: ending.error.as_deref(),
        trace: ending.trace.as_deref(),
        finished_ms: now_ms(),
    };
    if let Err(e) = state.store.complete(job.id, &completion).await {
        // The job stays `running` in the store and is run again after a restart.
        tracing::error!(job = %job.id, error = %e, "storing a job's result failed");
        return;
    }
    tracing::info!(job = %job.id, status = ending.status.as_str(), wall_s = started.elapsed().as_secs_f64(), "job ended");
    live.finish(LiveMsg::Final {
        status: ending.status,
        result: ending.result.and_then(|r| serde_json::to_value(r).ok()),
        error: ending.error,
    });
    state.hub.close(job.id);
}

/// Run one attempt; `None` means it was interrupted by shutdown and must be re-queued.
async fn attempt(
    state: &AppState,
    sim: &SimThread,
    job: &JobRecord,
    live: Arc<LiveJob>,
    started: Instant,
) -> Option<Ending> {
    let failed = |error: String| Ending {
        status: JobStatus::Failed,
        result: None,
        error: Some(error),
        trace: None,
    };
    let compiled = match parse_scenario(&job.scenario).and_then(|s| s.compile_with(&state.limits)) {
        Ok(c) => c,
        Err(e) => return Some(failed(format!("invalid scenario: {e}"))),
    };
    let samples = (compiled.scenario.duration_s * compiled.scenario.telemetry_hz) as usize + 2;
    let runner = state.runner.clone();
    let max_wall = Duration::from_secs_f64(state.config.max_wall_s);
    let name = job
        .name
        .clone()
        .unwrap_or_else(|| format!("job {}", job.id));
    let viz = state.viz.job(
        &job.id.to_string(),
        &name,
        &job.scenario,
        sim_engine::Geometry::new(compiled.scenario.plant),
        compiled.scenario.telemetry_hz,
    );
    let ran = sim.run(move || {
        let mut obs = JobObserver {
            live,
            viz,
            trace: Vec::with_capacity(samples * 80),
            started,
            max_wall,
            interrupt: None,
        };
        let out = runner(&compiled.scenario, &mut obs);
        let JobObserver {
            viz,
            trace,
            interrupt,
            ..
        } = obs;
        let viewer = viz.finish();
        (out, trace, interrupt, compiled.fit, viewer)
    });
    let (out, trace, interrupt, fit, viewer) = match ran.await {
        Ok(v) => v,
        Err(SimError::Panicked(msg)) => {
            tracing::error!(job = %job.id, panic = %msg, "a simulation panicked");
            return Some(failed(format!(
                "internal error: the simulation panicked: {msg}"
            )));
        }
        Err(e) => return Some(failed(format!("internal error: {e}"))),
    };
    let outcome = match out {
        Ok(o) => o,
        Err(e) => return Some(failed(format!("invalid scenario: {e}"))),
    };
    state
        .stats
        .observe_run(outcome.stats.steps, started.elapsed().as_nanos() as u64);
    let mut result = RunResult::from_outcome(&outcome, fit.as_ref());
    if let Some(v) = &viewer {
        state
            .stats
            .telemetry_dropped
            .fetch_add(v.samples_dropped, Ordering::Relaxed);
    }
    result.viewer = viewer;
    let status = match interrupt {
        Some(Interrupt::Stop(StopReason::Shutdown)) => return None,
        Some(Interrupt::WallLimit) => {
            let msg = format!(
                "wall-time limit of {} s reached at t = {:.6} s",
                state.config.max_wall_s, outcome.end_time_s
            );
            result.status = RunStatus::Failed;
            result.message = Some(msg.clone());
            return Some(Ending {
                status: JobStatus::Failed,
                result: Some(result),
                error: Some(msg),
                trace: Some(trace),
            });
        }
        _ => match result.status {
            RunStatus::Succeeded => JobStatus::Succeeded,
            RunStatus::Diverged => JobStatus::Diverged,
            RunStatus::Cancelled => JobStatus::Cancelled,
            RunStatus::Failed => JobStatus::Failed,
        },
    };
    Some(Ending {
        status,
        error: (status == JobStatus::Failed)
            .then(|| result.message.clone())
            .flatten(),
        result: Some(result),
        trace: Some(trace),
    })
}
