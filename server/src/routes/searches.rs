//! What margin and design searches share over HTTP: finding a stored one, and `DELETE`, which
//! cancels a running search or purges an ended one.

use crate::error::AppError;
use crate::routes::jobs::stop;
use crate::state::AppState;
use crate::store::{
    DesignRecord, MarginRecord, SearchEnd, SearchKind, SearchStatus, StoreResult, now_ms,
};
use crate::{designs, margins};
use seasim_api::design::DesignView;
use seasim_api::margin::MarginView;
use uuid::Uuid;

/// A kind of stored search, as its routes see it.
pub(crate) trait Search: Sized + Send {
    /// Its kind in the store.
    const KIND: SearchKind;
    /// Its name in messages, e.g. `margin search`.
    const WHAT: &'static str;
    /// Its collection, e.g. `/v1/margins`.
    const PATH: &'static str;
    /// Its view on the wire.
    type View;
    /// Its id and status.
    fn head(&self) -> (Uuid, SearchStatus);
    /// The jobs of its runs.
    fn job_ids(&self) -> Vec<Uuid>;
    /// The stored search `id`.
    async fn get(state: &AppState, id: Uuid) -> StoreResult<Option<Self>>;
    /// Its view.
    async fn view(self, state: &AppState) -> Result<Self::View, AppError>;
}

impl Search for MarginRecord {
    const KIND: SearchKind = SearchKind::Margin;
    const WHAT: &'static str = "margin search";
    const PATH: &'static str = "/v1/margins";
    type View = MarginView;
    fn head(&self) -> (Uuid, SearchStatus) {
        (self.id, self.status)
    }
    fn job_ids(&self) -> Vec<Uuid> {
        self.runs.iter().map(|r| r.job_id).collect()
    }
    async fn get(state: &AppState, id: Uuid) -> StoreResult<Option<Self>> {
        state.store.get_margin(id).await
    }
    async fn view(self, state: &AppState) -> Result<MarginView, AppError> {
        margins::view(state, &self).await
    }
}

impl Search for DesignRecord {
    const KIND: SearchKind = SearchKind::Design;
    const WHAT: &'static str = "design search";
    const PATH: &'static str = "/v1/designs";
    type View = DesignView;
    fn head(&self) -> (Uuid, SearchStatus) {
        (self.id, self.status)
    }
    fn job_ids(&self) -> Vec<Uuid> {
        self.runs.iter().filter_map(|r| r.job_id).collect()
    }
    async fn get(state: &AppState, id: Uuid) -> StoreResult<Option<Self>> {
        state.store.get_design(id).await
    }
    async fn view(self, state: &AppState) -> Result<DesignView, AppError> {
        designs::view(state, self).await
    }
}

/// The stored search `id`, or 404.
pub(crate) async fn stored<S: Search>(state: &AppState, id: &str) -> Result<S, AppError> {
    super::stored(S::WHAT, id, async |id| S::get(state, id).await).await
}

/// `DELETE` of search `id`. With `purge`, it removes an ended search whose jobs have all ended,
/// with their traces and recordings, and answers its view from before (409 while it or a job of
/// it has not ended). Without, it ends a running search `cancelled`, stops the jobs of its runs
/// that have not ended, and answers its view from after (409 when it has already ended).
pub(crate) async fn remove<S: Search>(
    state: &AppState,
    id: &str,
    purge: bool,
) -> Result<S::View, AppError> {
    let search = stored::<S>(state, id).await?;
    let (id, status) = search.head();
    let (what, path) = (S::WHAT, S::PATH);
    if purge {
        let view = search.view(state).await?;
        let Some(jobs) = state.store.remove_search(S::KIND, id).await? else {
            return Err(AppError::Conflict(format!(
                "{what} {id} has not ended, or a job of it is still running; cancel it \
                 (DELETE {path}/{id}) or wait, then purge it (DELETE {path}/{id}?purge=true)"
            )));
        };
        crate::retention::remove_recordings(state, &jobs).await;
        return Ok(view);
    }
    let end = SearchEnd {
        kind: S::KIND,
        id,
        status: SearchStatus::Cancelled,
        error: Some("cancelled by a user"),
        ended_ms: now_ms(),
    };
    let cancelled = state.store.end_search(&end).await?;
    if !cancelled {
        return Err(AppError::Conflict(format!(
            "{what} {id} has already ended ({}): nothing to cancel; purge it with \
             DELETE {path}/{id}?purge=true",
            status.as_str()
        )));
    }
    // No run is added to an ended search, so the jobs to stop are among those stored now.
    let search = stored::<S>(state, &id.to_string()).await?;
    for job in state.store.get_jobs(&search.job_ids()).await? {
        if !job.status.is_final() {
            stop(state, job.id).await?;
        }
    }
    search.view(state).await
}
