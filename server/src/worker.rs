//! Workers: claim queued jobs from the store and run them off the async runtime.
//!
//! Each worker is an async task with a simulation thread of its own ([`SimThread`]): the task
//! claims jobs and stores their ends, the thread simulates, so the runtime's threads stay free for
//! HTTP. A panic inside a simulation is caught on its thread and fails that job only. Storing a
//! job's end overlaps with simulating the next one, and the next job is claimed before that end is
//! written, so the thread does not idle on the database.
//!
//! A claimed job is held under a lease ([`crate::store::Lease`]); while it runs, a heartbeat task
//! renews the lease, records progress and reads cancellation requests made through any API
//! process. An attempt whose lease was lost (the worker stalled past it and the job was given to
//! another) stops, and its end is never stored.

use crate::live::{LiveJob, LiveMsg, StopReason};
use crate::relay::{RELAY_HZ, Relay};
use crate::sim_thread::{SimError, SimThread};
use crate::state::AppState;
use crate::stats::Phase;
use crate::store::now_ms;
use crate::store::{Completion, JobRecord, JobStatus, Lease};
use crate::trace;
use seasim_api::RunResult;
use sim_engine::{Observer, Progress, Sample};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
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

/// How long an idle worker waits before it looks at the queue again, even without a wake-up: with
/// a shared store, jobs are woken for through `LISTEN/NOTIFY`, and this slow poll covers a lost
/// notification.
fn idle_poll(state: &AppState) -> Duration {
    if state.store.shared() {
        Duration::from_secs(2)
    } else {
        Duration::from_millis(500)
    }
}

async fn worker(state: AppState, index: usize, sim: SimThread) {
    let worker_id = format!("{}/{index}", state.process_id);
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
        let asked = Instant::now();
        let claimed = state
            .store
            .claim_next(&worker_id, state.config.lease_ms())
            .await;
        if !matches!(claimed, Ok(Some(_))) {
            // Nothing to run next: the last end is stored before the worker waits.
            hand_over(&state, &mut storing, ended.take()).await;
        }
        match claimed {
            Ok(Some(claimed)) => {
                state.stats.observe_phase(Phase::Claim, asked.elapsed());
                state.queue.release(1);
                // More may be waiting: pass the wake-up on to another idle worker.
                state.queue.notify.notify_one();
                hand_over(&state, &mut storing, ended.take()).await;
                ended = Some(run_job(&state, &sim, claimed.job, claimed.lease).await);
            }
            Ok(None) => {
                let idle = Instant::now();
                tokio::select! {
                    () = state.queue.notify.notified() => {}
                    () = tokio::time::sleep(idle_poll(&state)) => {}
                    _ = shutdown.changed() => {}
                }
                state.stats.observe_phase(Phase::Idle, idle.elapsed());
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
        let waited = Instant::now();
        let _ = prev.await;
        state.stats.observe_phase(Phase::EndWait, waited.elapsed());
    }
    *storing = Some(tokio::spawn(store_end(state.clone(), ran)));
}

/// Why a job stopped early, besides the engine's own statuses.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Interrupt {
    Stop(StopReason),
    WallLimit,
    LeaseLost,
}

/// Relays a running job's messages to other processes, decimated to [`RELAY_HZ`] of simulated
/// time.
struct RelayTap {
    relay: Relay,
    state: AppState,
    job: uuid::Uuid,
    next_sample_t: f64,
    next_progress_t: f64,
}

impl RelayTap {
    fn send(&self, msg: LiveMsg) {
        self.relay.send(&self.state.stats, self.job, msg);
    }
}

/// The engine's observer for a server job: keeps the trace, feeds the live stream (and the relay),
/// answers cancellation (user, shutdown, wall-time limit, lost lease).
struct JobObserver {
    live: Arc<LiveJob>,
    viz: crate::viz::JobViz,
    relay: Option<RelayTap>,
    trace: Vec<u8>,
    layout: trace::Layout,
    started: Instant,
    max_wall: Duration,
    lease_lost: Arc<AtomicBool>,
    interrupt: Option<Interrupt>,
}

impl Observer for JobObserver {
    fn sample(&mut self, s: &Sample) {
        trace::push(&mut self.trace, self.layout, s);
        self.live.sample(s);
        self.viz.sample(s);
        if let Some(tap) = &mut self.relay
            && s.t + 1e-12 >= tap.next_sample_t
        {
            tap.next_sample_t = s.t + 1.0 / RELAY_HZ;
            tap.send(LiveMsg::Sample(*s));
        }
    }

    fn progress(&mut self, p: &Progress) {
        self.live.progress(p.t_s, p.fraction, p.steps);
        if let Some(tap) = &mut self.relay
            && p.t_s >= tap.next_progress_t
        {
            tap.next_progress_t = p.t_s + 1.0 / RELAY_HZ;
            tap.send(LiveMsg::Progress {
                t_s: p.t_s,
                fraction: p.fraction,
                steps: p.steps,
            });
        }
    }

    fn cancelled(&mut self) -> bool {
        if self.lease_lost.load(Ordering::Acquire) {
            self.interrupt = Some(Interrupt::LeaseLost);
            return true;
        }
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
    /// The fraction of the duration simulated: 1 for a run that succeeded, where it stopped for
    /// one that diverged, failed or was cancelled.
    progress: f64,
    result: Option<RunResult>,
    error: Option<String>,
    trace: Option<Vec<u8>>,
    layout: trace::Layout,
}

/// How an attempt came out.
enum Fate {
    /// It ran to an end (of any status) that is to be stored.
    Ended(Box<Ending>),
    /// Interrupted by shutdown: the job goes back in the queue.
    Shutdown,
    /// Its lease was lost: the job belongs to another attempt, and nothing is stored.
    LeaseLost,
}

/// A finished attempt, to be stored.
struct Ran {
    job: JobRecord,
    lease: Lease,
    live: Arc<LiveJob>,
    started: Instant,
    fate: Fate,
}

async fn run_job(state: &AppState, sim: &SimThread, job: JobRecord, lease: Lease) -> Ran {
    let begun = Instant::now();
    let live = state.hub.open(job.id);
    live.set_local(true);
    live.status(JobStatus::Running);
    if let Some(relay) = &state.relay {
        relay.send(
            &state.stats,
            job.id,
            LiveMsg::Status {
                status: JobStatus::Running,
            },
        );
    }
    let started = Instant::now();
    state.stats.busy_workers.inc();
    let lease_lost = Arc::new(AtomicBool::new(false));
    let heartbeat = tokio::spawn(heartbeat(
        state.clone(),
        lease.clone(),
        live.clone(),
        lease_lost.clone(),
    ));
    state.stats.observe_phase(Phase::Start, begun.elapsed());
    let fate = attempt(state, sim, &job, live.clone(), started, lease_lost).await;
    heartbeat.abort();
    live.set_local(false);
    state.stats.busy_workers.dec();
    Ran {
        job,
        lease,
        live,
        started,
        fate,
    }
}

/// Renew the attempt's lease and record its progress every heartbeat period; pass on cancellation
/// requests, and raise `lease_lost` (which stops the simulation) if the job was taken from it.
async fn heartbeat(state: AppState, lease: Lease, live: Arc<LiveJob>, lease_lost: Arc<AtomicBool>) {
    let period = state.config.heartbeat_period();
    loop {
        tokio::time::sleep(period).await;
        match state
            .store
            .heartbeat(&lease, state.config.lease_ms(), live.fraction())
            .await
        {
            Ok(beat) if !beat.held => {
                tracing::warn!(job = %lease.job_id, attempt = lease.attempt, "the attempt lost its lease; stopping it");
                lease_lost.store(true, Ordering::Release);
                return;
            }
            Ok(beat) => {
                if beat.cancel_requested {
                    live.request_stop(StopReason::Cancelled);
                }
            }
            // The lease lives on until it expires: the next beat may get through.
            Err(e) => tracing::warn!(job = %lease.job_id, error = %e, "a heartbeat failed"),
        }
    }
}

/// Store a job's end, then tell its watchers: a client that sees the final message finds the
/// result already stored.
async fn store_end(state: AppState, ran: Ran) {
    let Ran {
        job,
        lease,
        live,
        started,
        fate,
    } = ran;
    let ending = match fate {
        Fate::Ended(ending) => *ending,
        Fate::Shutdown => {
            // Back in the queue for the next start (or another worker); nothing is lost.
            match state.store.release(&lease).await {
                Ok(true) => live.status(JobStatus::Queued),
                Ok(false) => superseded(&state, &lease).await,
                Err(e) => {
                    tracing::error!(job = %job.id, error = %e, "giving a job back at shutdown failed");
                }
            }
            return;
        }
        Fate::LeaseLost => {
            superseded(&state, &lease).await;
            return;
        }
    };
    let result_json = ending
        .result
        .as_ref()
        .and_then(|r| serde_json::to_string(r).ok());
    let completion = Completion {
        status: ending.status,
        progress: ending.progress,
        result: result_json.as_deref(),
        error: ending.error.as_deref(),
        trace: ending.trace.as_deref(),
        layout: ending.layout,
        finished_ms: now_ms(),
    };
    let storing = Instant::now();
    let stored = complete_retrying(&state, &lease, &completion).await;
    state
        .stats
        .observe_phase(Phase::StoreEnd, storing.elapsed());
    let (status, result, error) = match stored {
        Ok(true) => (
            ending.status,
            ending.result.and_then(|r| serde_json::to_value(r).ok()),
            ending.error,
        ),
        Ok(false) => {
            superseded(&state, &lease).await;
            return;
        }
        Err(e) => {
            // The end could not be stored as it is (a trace the database refuses, say): store
            // the job as failed, with the reason and without the trace, so that it neither stays
            // `running` nor runs again to the same fate.
            tracing::error!(job = %job.id, error = %e, "storing a job's end failed; failing the job");
            let msg = format!("internal error: storing the job's end failed: {e}");
            let failed = Completion {
                status: JobStatus::Failed,
                progress: ending.progress,
                result: None,
                error: Some(&msg),
                trace: None,
                layout: ending.layout,
                finished_ms: now_ms(),
            };
            match complete_retrying(&state, &lease, &failed).await {
                Ok(true) => (JobStatus::Failed, None, Some(msg)),
                Ok(false) => {
                    superseded(&state, &lease).await;
                    return;
                }
                Err(e) => {
                    // The store takes nothing: the job stays `running` until its lease expires
                    // and then runs again; its watchers here are told now.
                    tracing::error!(job = %job.id, error = %e, "the store refuses every write; the job runs again when its lease expires");
                    live.finish(LiveMsg::Final {
                        status: JobStatus::Failed,
                        result: None,
                        error: Some(format!("{msg}; the store is unavailable: {e}")),
                    });
                    state.hub.close(job.id);
                    return;
                }
            }
        }
    };
    tracing::info!(job = %job.id, status = status.as_str(), wall_s = started.elapsed().as_secs_f64(), "job ended");
    let finishing = Instant::now();
    live.finish(LiveMsg::Final {
        status,
        result,
        error,
    });
    state.hub.close(job.id);
    // A sweep's job belongs to no search: the search driver has nothing to do for it.
    if job.sweep_id.is_none() {
        state.search_wake.notify_one();
    }
    state
        .stats
        .observe_phase(Phase::Finish, finishing.elapsed());
}

/// Pauses between tries of storing a job's end.
const END_RETRIES: [Duration; 3] = [
    Duration::from_millis(50),
    Duration::from_millis(250),
    Duration::from_secs(1),
];

/// [`crate::store::Store::complete`], tried again after each of [`END_RETRIES`] if it fails.
async fn complete_retrying(
    state: &AppState,
    lease: &Lease,
    c: &Completion<'_>,
) -> crate::store::StoreResult<bool> {
    let mut last = state.store.complete(lease, c).await;
    for pause in END_RETRIES {
        let Err(e) = &last else { break };
        tracing::warn!(job = %lease.job_id, error = %e, "storing a job's end failed; trying again");
        tokio::time::sleep(pause).await;
        last = state.store.complete(lease, c).await;
    }
    last
}

/// An attempt whose job was taken from it: its end is discarded. Its watchers here get the job's
/// final message if the attempt that replaced it has already ended.
async fn superseded(state: &AppState, lease: &Lease) {
    tracing::warn!(job = %lease.job_id, attempt = lease.attempt, worker = %lease.worker,
        "the attempt no longer holds its job; its end is discarded");
    state.stats.attempts_superseded.inc();
    crate::relay::finish_if_ended(state, lease.job_id).await;
}

/// Run one attempt.
async fn attempt(
    state: &AppState,
    sim: &SimThread,
    job: &JobRecord,
    live: Arc<LiveJob>,
    started: Instant,
    lease_lost: Arc<AtomicBool>,
) -> Fate {
    let failed = |error: String| {
        Fate::Ended(Box::new(Ending {
            status: JobStatus::Failed,
            progress: 0.0,
            result: None,
            error: Some(error),
            trace: None,
            layout: trace::Layout::default(),
        }))
    };
    let compiling = Instant::now();
    let compiled = match job.compiled_scenario(&state.limits, &state.memo) {
        Ok(c) => c,
        Err(e) => return failed(format!("invalid scenario: {e}")),
    };
    state
        .stats
        .observe_phase(Phase::Compile, compiling.elapsed());
    let duration_s = compiled.scenario.duration_s;
    let samples = (duration_s * compiled.scenario.telemetry_hz) as usize + 2;
    let layout = trace::Layout::of(&compiled.scenario);
    let runner = state.runner.clone();
    // The run's thread shares the server's memo through the state.
    let shared = state.clone();
    let max_wall = Duration::from_secs_f64(state.config.max_wall_s);
    let viz = state.viz.job(
        &job.id.to_string(),
        job.name.as_deref(),
        &job.scenario,
        &compiled.scenario,
    );
    let relay = state.relay.clone().map(|relay| RelayTap {
        relay,
        state: state.clone(),
        job: job.id,
        next_sample_t: 0.0,
        next_progress_t: 0.0,
    });
    let handed = Instant::now();
    let ran = sim.run(move || {
        let mut obs = JobObserver {
            live,
            viz,
            relay,
            trace: Vec::with_capacity(samples * layout.row_bytes()),
            layout,
            started,
            max_wall,
            lease_lost,
            interrupt: None,
        };
        // The result is made here so that the live recording ends with it.
        let simulating = Instant::now();
        let out = runner(&compiled.scenario, &mut obs, &shared.memo);
        let simulated = simulating.elapsed();
        let out = out.map(|o| {
            let r = RunResult::from_outcome(&o, compiled.fit.as_ref());
            (o, r)
        });
        let JobObserver {
            viz,
            trace,
            interrupt,
            ..
        } = obs;
        let viewer = viz.finish(out.as_ref().ok().map(|(_, r)| r));
        (out, trace, interrupt, viewer, simulated)
    });
    let (out, trace, interrupt, viewer) = match ran.await {
        Ok((out, trace, interrupt, viewer, simulated)) => {
            state.stats.observe_phase(Phase::Simulate, simulated);
            state
                .stats
                .observe_phase(Phase::Thread, handed.elapsed().saturating_sub(simulated));
            (out, trace, interrupt, viewer)
        }
        Err(SimError::Panicked(msg)) => {
            tracing::error!(job = %job.id, panic = %msg, "a simulation panicked");
            return failed(format!("internal error: the simulation panicked: {msg}"));
        }
        Err(e) => return failed(format!("internal error: {e}")),
    };
    let (outcome, mut result) = match out {
        Ok(v) => v,
        Err(e) => {
            return failed(format!(
                "invalid scenario: {}",
                seasim_api::FieldError::from(e)
            ));
        }
    };
    state
        .stats
        .observe_run(outcome.stats.steps, started.elapsed().as_secs_f64());
    if let Some(v) = &viewer {
        state.stats.telemetry_dropped.inc_by(v.samples_dropped);
    }
    result.viewer = viewer;
    let progress = if result.status == JobStatus::Succeeded {
        1.0
    } else {
        (outcome.end_time_s / duration_s).clamp(0.0, 1.0)
    };
    let status = match interrupt {
        Some(Interrupt::Stop(StopReason::Shutdown)) => return Fate::Shutdown,
        Some(Interrupt::LeaseLost) => return Fate::LeaseLost,
        Some(Interrupt::WallLimit) => {
            let msg = format!(
                "wall-time limit of {} s reached at t = {:.6} s",
                state.config.max_wall_s, outcome.end_time_s
            );
            result.status = JobStatus::Failed;
            result.message = Some(msg.clone());
            return Fate::Ended(Box::new(Ending {
                status: JobStatus::Failed,
                progress,
                result: Some(result),
                error: Some(msg),
                trace: Some(trace),
                layout,
            }));
        }
        _ => result.status,
    };
    Fate::Ended(Box::new(Ending {
        status,
        progress,
        error: (status == JobStatus::Failed)
            .then(|| result.message.clone())
            .flatten(),
        result: Some(result),
        trace: Some(trace),
        layout,
    }))
}
