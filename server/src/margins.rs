//! Margin searches on the server (`POST /v1/margins`): each run of the bisection is a job in the
//! queue like any other, and the search's state is nothing but its stored runs and their jobs.
//!
//! [`advance`] rebuilds a search from the store: it replays every ended run into a
//! [`MarginSearch`] in order and, once the last run has ended, either adds the next run (a new
//! job) or ends the search. Nothing about a search lives only in memory, so a restart, a killed
//! worker or a second process loses nothing: whichever process advances next reads the same runs
//! and makes the same decision. The store adds a run only if its position is still free, so two
//! processes advancing one search at once add its next run once.
//!
//! Every process advances the running searches ([`drive`]): at once when one of its workers ends
//! a job, and every reap period in case another process ended it.

use crate::error::AppError;
use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{
    JobStatus, MarginRecord, MarginRunRecord, NewJob, SearchEnd, SearchKind, SearchStatus,
    StoreResult,
};
use seasim_api::Limits;
use seasim_api::margin::{
    MarginLinks, MarginPending, MarginPlan, MarginReport, MarginView, parse_margin,
};
use sim_engine::margin::MarginSearch;
use uuid::Uuid;

/// Running searches advanced per pass.
const PASS_LIMIT: i64 = 500;

/// Advance the running margin and design searches whenever a job ends here
/// ([`crate::state::Inner::search_wake`]) and every reap period, until the process stops.
pub async fn drive(state: AppState) {
    let mut tick = tokio::time::interval(state.config.reap_period());
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = state.search_wake.notified() => {}
        }
        let pass = std::time::Instant::now();
        if let Err(e) = advance_running(&state).await {
            tracing::warn!(error = %e, "advancing margin searches failed");
        }
        if let Err(e) = crate::designs::advance_running(&state).await {
            tracing::warn!(error = %e, "advancing design searches failed");
        }
        state
            .stats
            .observe_phase(crate::stats::Phase::SearchPass, pass.elapsed());
    }
}

/// Advance every running search once.
pub async fn advance_running(state: &AppState) -> StoreResult<()> {
    for id in state
        .store
        .running_searches(SearchKind::Margin, PASS_LIMIT)
        .await?
    {
        advance(state, id).await?;
    }
    Ok(())
}

/// A search as far as its ended runs take it.
struct Replayed {
    plan: MarginPlan,
    search: MarginSearch,
    /// The run it waits for, with its job's status.
    pending: Option<(MarginRunRecord, JobStatus)>,
    /// A run that ended the search early: how, and why.
    stopped: Option<(SearchStatus, String)>,
}

/// Replay the ended runs of `m` into its search, in order, up to the first that has not ended
/// or that ends the search (a job that failed without a result, or was cancelled). The inner
/// error says why the stored search cannot go on at all; the outer one is the store's.
async fn replay(state: &AppState, m: &MarginRecord) -> StoreResult<Result<Replayed, String>> {
    let plan = match parse_margin(&m.spec).and_then(|r| r.checked()) {
        Ok(p) => p,
        Err(e) => return Ok(Err(format!("margin search {} is unreadable: {e}", m.id))),
    };
    let ids: Vec<Uuid> = m.runs.iter().map(|r| r.job_id).collect();
    let jobs = state.store.jobs_by_id(&ids).await?;
    let mut search = MarginSearch::new(plan.criterion);
    for run in &m.runs {
        let Some(job) = jobs.get(&run.job_id) else {
            return Ok(Err(format!(
                "margin search {} lost job {}",
                m.id, run.job_id
            )));
        };
        let result = job.run_result();
        let stopped = match (job.status, result) {
            (JobStatus::Queued | JobStatus::Running, _) => {
                return Ok(Ok(Replayed {
                    plan,
                    search,
                    pending: Some((run.clone(), job.status)),
                    stopped: None,
                }));
            }
            (JobStatus::Cancelled, _) => (
                SearchStatus::Cancelled,
                format!(
                    "the run at scale {} (job {}) was cancelled",
                    run.scale, job.id
                ),
            ),
            // A run that ended with a result passes or not by it; one that failed to finish
            // (a step or wall-time limit) does not pass.
            (JobStatus::Succeeded | JobStatus::Diverged | JobStatus::Failed, Some(r)) => {
                search.record_end(
                    run.scale,
                    r.status.as_str(),
                    r.metrics.tracking.max_abs_error_after_transient_rad,
                );
                continue;
            }
            (_, None) => (
                SearchStatus::Failed,
                format!(
                    "the run at scale {} (job {}) failed: {}",
                    run.scale,
                    job.id,
                    job.error.as_deref().unwrap_or("no result")
                ),
            ),
        };
        return Ok(Ok(Replayed {
            plan,
            search,
            pending: None,
            stopped: Some(stopped),
        }));
    }
    Ok(Ok(Replayed {
        plan,
        search,
        pending: None,
        stopped: None,
    }))
}

/// The job of the run at `scale` of search `id`, which runs under `limits` (the search's).
fn run_job(plan: &MarginPlan, id: Uuid, scale: f64, limits: Limits) -> Result<NewJob, AppError> {
    let label = plan.name.clone().unwrap_or_else(|| format!("margin {id}"));
    Ok(NewJob {
        id: Uuid::new_v4(),
        name: Some(format!("{label} scale {scale}")),
        scenario: serde_json::to_string(&plan.scenario_at(scale))
            .map_err(|e| AppError::Internal(e.to_string()))?,
        sweep_id: None,
        created_ms: now_ms(),
        limits,
    })
}

/// The first run of a new search (scale 0, [`MarginSearch`]'s first), accepted under `limits`.
pub fn first_run(
    plan: &MarginPlan,
    id: Uuid,
    limits: Limits,
) -> Result<(MarginRunRecord, NewJob), AppError> {
    let scale = MarginSearch::new(plan.criterion)
        .next()
        .ok_or_else(|| AppError::Internal("a new margin search has no first run".into()))?;
    let job = run_job(plan, id, scale, limits)?;
    Ok((
        MarginRunRecord {
            index: 0,
            scale,
            job_id: job.id,
        },
        job,
    ))
}

/// Take search `id` one step on if it can go on: add its next run once the last has ended, or end
/// it.
pub async fn advance(state: &AppState, id: Uuid) -> StoreResult<()> {
    let Some(m) = state.store.get_margin(id).await? else {
        return Ok(());
    };
    if m.status != SearchStatus::Running {
        return Ok(());
    }
    let end = async |status: SearchStatus, error: Option<&str>| {
        let end = SearchEnd {
            kind: SearchKind::Margin,
            id,
            status,
            error,
            ended_ms: now_ms(),
        };
        state.store.end_search(&end).await.map(|_| ())
    };
    let r = match replay(state, &m).await? {
        Ok(r) => r,
        Err(msg) => {
            tracing::error!(margin = %id, error = %msg, "a margin search cannot go on");
            return end(SearchStatus::Failed, Some(&msg)).await;
        }
    };
    if r.pending.is_some() {
        return Ok(());
    }
    if let Some((status, why)) = r.stopped {
        return end(status, Some(&why)).await;
    }
    let Some(scale) = r.search.next() else {
        end(SearchStatus::Succeeded, None).await?;
        tracing::info!(margin = %id, runs = m.runs.len(), "margin search ended");
        return Ok(());
    };
    let job = match run_job(&r.plan, id, scale, m.limits.unwrap_or(state.limits)) {
        Ok(j) => j,
        Err(e) => return end(SearchStatus::Failed, Some(&e.to_string())).await,
    };
    let run = MarginRunRecord {
        index: m.runs.len() as i64,
        scale,
        job_id: job.id,
    };
    // Its live channel opens before the insert, as a submitted job's does.
    state.hub.open(job.id);
    match state.store.add_margin_run(id, &run, &job).await {
        Ok(true) => {
            // The next run continues accepted work: counted, never refused for a full queue.
            state.queue.admit(1);
            state.queue.notify.notify_one();
            Ok(())
        }
        Ok(false) => {
            state.hub.close(job.id);
            Ok(())
        }
        Err(e) => {
            state.hub.close(job.id);
            Err(e)
        }
    }
}

/// The view of search `m` as its stored runs have it.
pub async fn view(state: &AppState, m: &MarginRecord) -> Result<MarginView, AppError> {
    let r = replay(state, m).await?.map_err(AppError::Internal)?;
    let mut report = MarginReport::from(&r.search.result());
    for (run, rep) in m.runs.iter().zip(&mut report.runs) {
        rep.job_id = Some(run.job_id);
    }
    Ok(MarginView {
        id: m.id,
        name: m.name.clone(),
        status: m.status,
        criterion: r.plan.criterion.into(),
        margin: report.margin,
        bracket: report.bracket,
        runs: report.runs,
        pending: r
            .pending
            .filter(|_| m.status == SearchStatus::Running)
            .map(|(run, status)| MarginPending {
                scale: run.scale,
                job_id: run.job_id,
                status,
            }),
        error: m.error.clone(),
        created_ms: m.created_ms,
        ended_ms: m.ended_ms,
        links: MarginLinks::new(m.id),
    })
}
