//! Design searches on the server (`POST /v1/designs`): each case of each candidate is a job in
//! the queue like any other, and the search's state is nothing but its stored runs and their
//! jobs.
//!
//! [`advance`] rebuilds a search from the store: it validates the stored request again into a
//! [`Design`], replays the outcomes of every evaluation whose jobs have all ended into a
//! [`DesignSearch`] in order and, once none of its jobs is pending, either adds the next
//! generation of candidates (one job per case each, all queued at once so that every worker of
//! every process shares them) or ends the search. The optimizer asks and is told exactly what it
//! would be locally, so the answer does not depend on which worker ran which job, and a restart,
//! a killed worker or a second process loses nothing. The store adds a generation only if its
//! first evaluation's position is still free, so two processes advancing one search at once add
//! it once.
//!
//! A search with a wall-time budget ends `succeeded` at the first generation boundary after
//! that time from its submission; its view then says `stopped: "wall time"`.
//!
//! Every process advances the running searches in [`crate::margins::drive`]'s loop: at once when
//! one of its workers ends a job, and every reap period in case another process ended it.

use crate::error::AppError;
use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{
    DesignRecord, DesignRunRecord, JobRecord, NewJob, SearchEnd, SearchKind, SearchStatus,
    StoreResult,
};
use seasim_api::design::{
    CaseOutcome, Design, DesignLinks, DesignSearch, DesignSpec, DesignView, WALL_TIME_STOP,
    parse_design, uncompiled,
};
use seasim_api::{FieldError, Limits};
use sim_engine::Memo;
use std::collections::HashMap;
use uuid::Uuid;

/// Running searches advanced per pass.
const PASS_LIMIT: i64 = 500;

/// Advance every running search once.
pub async fn advance_running(state: &AppState) -> StoreResult<()> {
    for id in state
        .store
        .running_searches(SearchKind::Design, PASS_LIMIT)
        .await?
    {
        advance(state, id).await?;
    }
    Ok(())
}

/// The design of a stored search: its request validated again under the limits it was accepted
/// under (for a search stored before searches kept them, under `server`, the server's).
pub fn rebuild(server: &Limits, d: &DesignRecord) -> Result<Design, String> {
    parse_design(&d.spec)
        .and_then(|spec| spec.design(d.limits.as_ref().unwrap_or(server)))
        .map_err(|e| format!("design search {} is unreadable: {e}", d.id))
}

/// A search as far as its ended evaluations take it.
#[derive(Debug)]
pub struct Replayed<'a> {
    /// The search, fed every evaluation up to the first with a job not ended.
    pub search: DesignSearch<'a>,
    /// The job of each case of each evaluation stored, in order (`None`: the case did not compile).
    pub jobs: Vec<Vec<Option<Uuid>>>,
    /// The stored jobs that have not ended.
    pub pending: Vec<Uuid>,
}

/// The outcome of one stored case run: its job's result, or why there is none.
fn outcome(run: &DesignRunRecord, jobs: &HashMap<Uuid, JobRecord>) -> Result<CaseOutcome, String> {
    let Some(id) = run.job_id else {
        return Ok(Err(run
            .error
            .clone()
            .unwrap_or_else(|| "the case has no job".into())));
    };
    let job = jobs.get(&id).ok_or_else(|| format!("job {id} is lost"))?;
    Ok(match job.run_result() {
        Some(r) => Ok(r),
        None => Err(format!(
            "job {id} ended {} without a result: {}",
            job.status.as_str(),
            job.error.as_deref().unwrap_or("no error recorded")
        )),
    })
}

/// Replay `runs` (ordered by evaluation, then case) into a new search of `design`, up to the
/// first evaluation with a job that has not ended. The error says why the stored search cannot
/// go on at all.
pub fn replay<'a>(
    design: &'a Design,
    runs: &[DesignRunRecord],
    jobs: &HashMap<Uuid, JobRecord>,
) -> Result<Replayed<'a>, String> {
    let n_cases = design.cases().len();
    let mut search = DesignSearch::new(design);
    let mut by_evaluation: Vec<Vec<Option<Uuid>>> = Vec::new();
    let mut pending = Vec::new();
    for (k, chunk) in runs.chunks(n_cases).enumerate() {
        if chunk.len() != n_cases
            || chunk
                .iter()
                .enumerate()
                .any(|(c, r)| r.evaluation != k as i64 || r.case != c as i64)
        {
            return Err(format!(
                "evaluation {k} does not have one run for each of the {n_cases} cases"
            ));
        }
        by_evaluation.push(chunk.iter().map(|r| r.job_id).collect());
        let waiting: Vec<Uuid> = chunk
            .iter()
            .filter_map(|r| r.job_id)
            .filter(|id| jobs.get(id).is_some_and(|j| !j.status.is_final()))
            .collect();
        if !pending.is_empty() || !waiting.is_empty() {
            pending.extend(waiting);
            continue;
        }
        let outcomes = chunk
            .iter()
            .map(|r| outcome(r, jobs))
            .collect::<Result<Vec<_>, _>>()?;
        if search.record(&outcomes).is_none() {
            return Err(format!(
                "evaluation {k} is stored, but the search had ended before it"
            ));
        }
    }
    Ok(Replayed {
        search,
        jobs: by_evaluation,
        pending,
    })
}

/// The runs and jobs that evaluate `candidates` as evaluations `first, first + 1, ...` of search
/// `id`: one job per case whose scenario compiles, the case's error for one that does not.
pub fn generation(
    design: &Design,
    id: Uuid,
    first: usize,
    candidates: &[Vec<f64>],
    memo: &Memo,
) -> (Vec<DesignRunRecord>, Vec<NewJob>) {
    let label = design
        .name()
        .map_or_else(|| format!("design {id}"), str::to_string);
    let created_ms = now_ms();
    let mut runs = Vec::with_capacity(candidates.len() * design.cases().len());
    let mut jobs = Vec::with_capacity(runs.capacity());
    for (k, values) in candidates.iter().enumerate() {
        let evaluation = (first + k) as i64;
        for (c, (case, scenario)) in design.case_scenarios(values, memo).into_iter().enumerate() {
            let (job_id, error) = match scenario {
                Ok(text) => {
                    let job = NewJob {
                        id: Uuid::new_v4(),
                        name: Some(format!("{label} #{evaluation} {case}")),
                        scenario: text,
                        sweep_id: None,
                        created_ms,
                        limits: *design.limits(),
                    };
                    let id = job.id;
                    jobs.push(job);
                    (Some(id), None)
                }
                Err(e) => (None, Some(uncompiled(&e))),
            };
            runs.push(DesignRunRecord {
                evaluation,
                case: c as i64,
                job_id,
                error,
            });
        }
    }
    (runs, jobs)
}

/// Whether search `d`'s wall-time budget, counted from its submission, has run out at `now_ms`.
fn out_of_time(design: &Design, d: &DesignRecord, now_ms: i64) -> bool {
    design
        .wall_time()
        .is_some_and(|t| now_ms.saturating_sub(d.created_ms) >= t.as_millis() as i64)
}

/// What a pass over one search decided.
enum Step {
    /// A job of the search has not ended.
    Wait,
    /// End it.
    End(SearchStatus, Option<String>),
    /// Add the next generation.
    Add(Vec<DesignRunRecord>, Vec<NewJob>),
}

fn next_step(
    limits: &Limits,
    memo: &Memo,
    d: &DesignRecord,
    jobs: &HashMap<Uuid, JobRecord>,
) -> Step {
    let design = match rebuild(limits, d) {
        Ok(design) => design,
        Err(msg) => return Step::End(SearchStatus::Failed, Some(msg)),
    };
    let mut r = match replay(&design, &d.runs, jobs) {
        Ok(r) => r,
        Err(msg) => {
            return Step::End(
                SearchStatus::Failed,
                Some(format!("design search {}: {msg}", d.id)),
            );
        }
    };
    if !r.pending.is_empty() {
        return Step::Wait;
    }
    let candidates = r.search.pending();
    if candidates.is_empty() || out_of_time(&design, d, now_ms()) {
        return Step::End(SearchStatus::Succeeded, None);
    }
    let first = r.search.history().len();
    let (runs, jobs) = generation(&design, d.id, first, &candidates, memo);
    Step::Add(runs, jobs)
}

/// Take search `id` on as far as it can go now: add its next generation once every job of the
/// last has ended, or end it.
pub async fn advance(state: &AppState, id: Uuid) -> StoreResult<()> {
    loop {
        let Some(d) = state.store.get_design(id).await? else {
            return Ok(());
        };
        if d.status != SearchStatus::Running {
            return Ok(());
        }
        let ids: Vec<Uuid> = d.runs.iter().filter_map(|r| r.job_id).collect();
        let jobs = state.store.jobs_by_id(&ids).await?;
        let st = state.clone();
        let step = tokio::task::spawn_blocking(move || next_step(&st.limits, &st.memo, &d, &jobs))
            .await
            .map_err(|e| crate::store::StoreError(format!("advancing design {id}: {e}")))?;
        let (runs, jobs) = match step {
            Step::Wait => return Ok(()),
            Step::End(status, error) => {
                if let Some(e) = &error {
                    tracing::error!(design = %id, error = %e, "a design search cannot go on");
                }
                let end = SearchEnd {
                    kind: SearchKind::Design,
                    id,
                    status,
                    error: error.as_deref(),
                    ended_ms: now_ms(),
                };
                state.store.end_search(&end).await?;
                tracing::info!(design = %id, status = status.as_str(), "design search ended");
                return Ok(());
            }
            Step::Add(runs, jobs) => (runs, jobs),
        };
        // Their live channels open before the insert, as a submitted job's do.
        for j in &jobs {
            state.hub.open(j.id);
        }
        let added = state.store.add_design_runs(id, &runs, &jobs).await;
        if !matches!(added, Ok(true)) {
            for j in &jobs {
                state.hub.close(j.id);
            }
            return added.map(|_| ());
        }
        if jobs.is_empty() {
            // No case of the generation compiled: it is evaluated already.
            continue;
        }
        // The next generation continues accepted work: counted, never refused for a full queue.
        state.queue.admit(jobs.len());
        state.queue.notify.notify_one();
        return Ok(());
    }
}

/// The view of search `d` as its stored runs have it.
pub async fn view(state: &AppState, d: DesignRecord) -> Result<DesignView, AppError> {
    let ids: Vec<Uuid> = d.runs.iter().filter_map(|r| r.job_id).collect();
    let jobs = state.store.jobs_by_id(&ids).await?;
    let limits = state.limits;
    tokio::task::spawn_blocking(move || -> Result<DesignView, String> {
        let design = rebuild(&limits, &d)?;
        let mut r = replay(&design, &d.runs, &jobs)?;
        if r.pending.is_empty() {
            // Learn whether the search has ended (the next generation asked, or a reason to stop).
            r.search.pending();
            if d.status == SearchStatus::Succeeded && r.search.stopped().is_none() {
                // It had more to ask: the only other way a search ends `succeeded`.
                r.search.stop(WALL_TIME_STOP);
            }
        }
        let mut report = r.search.report();
        for (entry, ids) in report.history.iter_mut().zip(&r.jobs) {
            entry.job_ids.clone_from(ids);
        }
        Ok(DesignView {
            id: d.id,
            name: d.name.clone(),
            status: d.status,
            parameters: report.parameters,
            cases: design.cases().iter().map(|c| c.name.clone()).collect(),
            budget: design.budget(),
            evaluations: report.evaluations,
            stopped: report.stopped,
            best: (report.evaluations > 0).then_some(report.best),
            history: report.history,
            pending: r.pending,
            error: d.error.clone(),
            created_ms: d.created_ms,
            ended_ms: d.ended_ms,
            links: DesignLinks::new(d.id),
        })
    })
    .await
    .map_err(|e| AppError::Internal(e.to_string()))?
    .map_err(AppError::Internal)
}

/// The first generation of a new search `id` (its start point), validated from `spec` under
/// `limits`: the design, its runs and their jobs.
pub fn first_generation(
    spec: &DesignSpec,
    limits: &Limits,
    memo: &Memo,
    id: Uuid,
) -> Result<(Design, Vec<DesignRunRecord>, Vec<NewJob>), FieldError> {
    let design = spec.design(limits)?;
    let candidates = DesignSearch::new(&design).pending();
    let (runs, jobs) = generation(&design, id, 0, &candidates, memo);
    Ok((design, runs, jobs))
}
