//! Retention: ended jobs, their traces, attempts and recordings are removed once they are older
//! than `--retain`, in the background; `DELETE /v1/jobs/{id}?purge=true` and
//! `DELETE /v1/sweeps/{id}?purge=true` remove one now. A sweep's jobs are never removed on their
//! own: a sweep goes whole, once every job of it ended longer ago than `--retain`, so a sweep
//! table never has holes. A margin or design search likewise goes whole (`DELETE
//! /v1/margins/{id}?purge=true`, `DELETE /v1/designs/{id}?purge=true`), once it and every job of
//! it ended longer ago than `--retain`.
//!
//! Recordings (`<data dir>/<job id>.rrd`) belong to the API process that rendered them, while
//! rows may be removed by any process sharing the store. Each pass therefore also removes the
//! recordings in this process's data directory whose job no longer exists.

use crate::state::AppState;
use crate::store::now_ms;
use crate::store::{SearchKind, StoreResult};
use std::path::{Path, PathBuf};
use std::time::Duration;
use uuid::Uuid;

/// Jobs (and sweeps) removed per store call: each call is one short write transaction.
const BATCH: i64 = 500;

/// How often retention runs: a tenth of `--retain`, between once a second and once a minute.
fn period(retain: Duration) -> Duration {
    (retain / 10).clamp(Duration::from_secs(1), Duration::from_mins(1))
}

/// Run retention passes until the process stops (nothing to do without `--retain`).
pub async fn run(state: AppState) {
    let Some(retain) = state.config.retain.map(Duration::from) else {
        return;
    };
    let mut tick = tokio::time::interval(period(retain));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let cutoff = now_ms() - retain.as_millis() as i64;
        match pass(&state, cutoff).await {
            Ok((0, 0)) => {}
            Ok((jobs, sweeps)) => tracing::info!(jobs, sweeps, "retention removed ended work"),
            Err(e) => tracing::warn!(error = %e, "retention pass failed"),
        }
    }
}

/// Remove what ended before `cutoff_ms`, then recordings whose job is gone; returns the numbers
/// of jobs and sweeps removed.
pub async fn pass(state: &AppState, cutoff_ms: i64) -> StoreResult<(u64, u64)> {
    let (mut jobs, mut sweeps) = (0, 0);
    loop {
        let due = state.store.expired(cutoff_ms, BATCH).await?;
        if due.is_empty() {
            break;
        }
        let removed = state.store.remove_jobs(&due.jobs).await?;
        jobs += removed.len() as u64;
        remove_recordings(state, &removed).await;
        for sweep in &due.sweeps {
            if let Some(ids) = state.store.remove_sweep(*sweep).await? {
                sweeps += 1;
                jobs += ids.len() as u64;
                remove_recordings(state, &ids).await;
            }
        }
        for margin in &due.margins {
            if let Some(ids) = state
                .store
                .remove_search(SearchKind::Margin, *margin)
                .await?
            {
                jobs += ids.len() as u64;
                remove_recordings(state, &ids).await;
            }
        }
        for design in &due.designs {
            if let Some(ids) = state
                .store
                .remove_search(SearchKind::Design, *design)
                .await?
            {
                jobs += ids.len() as u64;
                remove_recordings(state, &ids).await;
            }
        }
        if due.lens().iter().all(|n| (*n as i64) < BATCH) {
            break;
        }
    }
    let orphans = remove_orphan_recordings(state).await;
    // Counted once the pass is over, so that a counter that moved means the pass has ended.
    state.stats.jobs_removed.inc_by(jobs);
    state.stats.sweeps_removed.inc_by(sweeps);
    orphans.map(|()| (jobs, sweeps))
}

/// Remove the recordings of `ids` from this process's data directory (those that exist).
pub async fn remove_recordings(state: &AppState, ids: &[Uuid]) {
    for id in ids {
        let path = state.config.recording_path(*id);
        match tokio::fs::remove_file(&path).await {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => tracing::warn!(path = %path.display(), error = %e, "removing a recording"),
        }
    }
}

/// The recordings in `dir`: job id, path and size.
pub fn recordings(dir: &Path) -> Vec<(Uuid, PathBuf, u64)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let path = e.path();
            let id = path
                .file_name()?
                .to_str()?
                .strip_suffix(".rrd")
                .and_then(|stem| Uuid::parse_str(stem).ok())?;
            let len = e.metadata().ok().filter(std::fs::Metadata::is_file)?.len();
            Some((id, path, len))
        })
        .collect()
}

/// Remove the recordings of jobs that no longer exist (removed by another process, or left by a
/// job removed while its recording was being rendered).
async fn remove_orphan_recordings(state: &AppState) -> StoreResult<()> {
    let dir = state.config.data_dir.clone();
    let found = tokio::task::spawn_blocking(move || recordings(&dir))
        .await
        .unwrap_or_default();
    for chunk in found.chunks(BATCH as usize) {
        let ids: Vec<Uuid> = chunk.iter().map(|(id, _, _)| *id).collect();
        let alive: std::collections::HashSet<Uuid> = state
            .store
            .get_jobs(&ids)
            .await?
            .into_iter()
            .map(|j| j.id)
            .collect();
        let orphans: Vec<Uuid> = ids.into_iter().filter(|id| !alive.contains(id)).collect();
        remove_recordings(state, &orphans).await;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_run_a_tenth_of_the_retention_apart_within_bounds() {
        assert_eq!(period(Duration::from_secs(2)), Duration::from_secs(1));
        assert_eq!(period(Duration::from_mins(5)), Duration::from_secs(30));
        assert_eq!(period(Duration::from_hours(720)), Duration::from_mins(1));
    }

    #[test]
    fn recordings_are_the_rrd_files_named_by_a_job_id() {
        let dir = tempfile::tempdir().expect("dir");
        let id = Uuid::new_v4();
        std::fs::write(dir.path().join(format!("{id}.rrd")), b"abc").expect("write");
        for other in ["seasim.db", "notanid.rrd", &format!("{id}.rrd.x.tmp")] {
            std::fs::write(dir.path().join(other), b"x").expect("write");
        }
        let found: Vec<(Uuid, u64)> = recordings(dir.path())
            .into_iter()
            .map(|(id, _, len)| (id, len))
            .collect();
        assert_eq!(found, vec![(id, 3)]);
    }
}
