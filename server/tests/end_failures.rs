//! A job whose end cannot be stored ends `failed`, visibly, instead of staying `running`: the
//! store here refuses every end that carries a trace (as a database refuses a value too large
//! for it), and everything else goes to the embedded store.

mod common;

use async_trait::async_trait;
use futures_util::StreamExt;
use seasim_server::store::sqlite::SqliteStore;
use seasim_server::store::*;
use serde_json::Value;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use uuid::Uuid;

struct RefusesTraces {
    inner: SqliteStore,
    refused: AtomicU64,
}

/// `impl Store for RefusesTraces`: the items given in braces as written, then each listed method
/// handing its call to the embedded store unchanged.
macro_rules! store_forwarding_to_inner {
    ({ $($own:tt)* } $(fn $name:ident($($arg:ident: $ty:ty),*) -> $ret:ty;)*) => {
        #[async_trait]
        impl Store for RefusesTraces {
            $($own)*
            $(
                async fn $name(&self, $($arg: $ty),*) -> StoreResult<$ret> {
                    self.inner.$name($($arg),*).await
                }
            )*
        }
    };
}

store_forwarding_to_inner! {
    {
        fn shared(&self) -> bool {
            self.inner.shared()
        }
        fn pools(&self) -> Pools<'_> {
            self.inner.pools()
        }
        async fn complete(&self, l: &Lease, c: &Completion<'_>) -> StoreResult<bool> {
            if c.trace.is_some() {
                self.refused.fetch_add(1, Ordering::Relaxed);
                return Err(StoreError("value too large".into()));
            }
            self.inner.complete(l, c).await
        }
    }
    fn insert_jobs(jobs: &[NewJob]) -> ();
    fn insert_sweep(s: &NewSweep, p: &[SweepPointRecord], j: &[NewJob]) -> ();
    fn get_job(id: Uuid) -> Option<JobRecord>;
    fn get_jobs(ids: &[Uuid]) -> Vec<JobRecord>;
    fn list_jobs(f: &ListFilter) -> (Vec<JobRecord>, i64);
    fn claim_next(w: &str, lease_ms: i64) -> Option<Claimed>;
    fn heartbeat(l: &Lease, lease_ms: i64, p: f64) -> Beat;
    fn release(l: &Lease) -> bool;
    fn requeue_running() -> u64;
    fn reap_expired() -> Reaped;
    fn cancel_queued(id: Uuid, now_ms: i64) -> bool;
    fn request_cancel(id: Uuid) -> bool;
    fn attempts(id: Uuid) -> Vec<AttemptRecord>;
    fn trace_shape(id: Uuid) -> Option<TraceShape>;
    fn trace_rows(id: Uuid, from: u64, n: u64) -> Option<Vec<u8>>;
    fn count_by_status() -> Vec<(JobStatus, i64)>;
    fn get_sweep(id: Uuid) -> Option<SweepRecord>;
    fn list_sweeps(limit: i64) -> Vec<SweepSummary>;
    fn sweep_counts(id: Uuid) -> Option<SweepCounts>;
    fn ping() -> ();
    fn expired(cutoff_ms: i64, limit: i64) -> Expired;
    fn remove_jobs(ids: &[Uuid]) -> Vec<Uuid>;
    fn remove_sweep(id: Uuid) -> Option<Vec<Uuid>>;
    fn insert_margin(m: &NewSearch, r: &MarginRunRecord, j: &NewJob) -> ();
    fn add_margin_run(m: Uuid, r: &MarginRunRecord, j: &NewJob) -> bool;
    fn get_margin(id: Uuid) -> Option<MarginRecord>;
    fn insert_design(d: &NewSearch, r: &[DesignRunRecord], j: &[NewJob]) -> ();
    fn add_design_runs(d: Uuid, r: &[DesignRunRecord], j: &[NewJob]) -> bool;
    fn get_design(id: Uuid) -> Option<DesignRecord>;
    fn end_search(end: &SearchEnd<'_>) -> bool;
    fn search_of_job(k: SearchKind, job: Uuid) -> Option<Uuid>;
    fn running_searches(k: SearchKind, limit: i64) -> Vec<Uuid>;
    fn remove_search(k: SearchKind, id: Uuid) -> Option<Vec<Uuid>>;
    fn recent_searches(kind: SearchKind, limit: i64) -> Vec<SearchRecord<()>>;
    fn disk_bytes() -> u64;
}

#[tokio::test]
async fn a_job_whose_end_cannot_be_stored_ends_failed_and_its_stream_gets_final() {
    let dir = tempfile::tempdir().expect("dir");
    let store = Arc::new(RefusesTraces {
        inner: SqliteStore::open(&dir.path().join("s.db"))
            .await
            .expect("store"),
        refused: AtomicU64::new(0),
    });
    let app = common::spawn_app_on_store(dir, store.clone(), |c| c.workers = Some(1)).await;
    let id = app
        .submit(r#"{"duration_s": 2, "solver": {"kind": "rk4"}}"#)
        .await;
    let ws = format!("{}/v1/jobs/{id}/stream", app.url.replace("http", "ws"));
    let (mut ws, _) = tokio_tungstenite::connect_async(&ws).await.expect("ws");
    let mut last = None;
    let read = async {
        while let Some(m) = ws.next().await {
            let m = m.expect("message");
            if m.is_text() {
                last =
                    Some(serde_json::from_str::<Value>(m.to_text().expect("text")).expect("json"));
            }
        }
    };
    tokio::time::timeout(std::time::Duration::from_mins(1), read)
        .await
        .expect("the stream ended (a job left running would keep it open)");
    let fin = last.expect("a last message");
    assert_eq!(fin["type"], "final");
    assert_eq!(fin["status"], "failed");
    let msg = fin["error"].as_str().expect("error");
    assert!(
        msg.contains("storing the job's end failed: store: value too large"),
        "{msg}"
    );
    let (_, job) = app.get_json(&format!("/v1/jobs/{id}")).await;
    assert_eq!(job["status"], "failed");
    assert_eq!(job["error"].as_str(), Some(msg));
    // The first write and each retry were tried before the job was failed.
    assert_eq!(store.refused.load(Ordering::Relaxed), 4);
    app.stop().await;
}
