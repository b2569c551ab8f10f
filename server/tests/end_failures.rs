//! A job whose end cannot be stored ends `failed`, visibly, instead of staying `running`: the
//! store here refuses every end that carries a trace (as a database refuses a value too large
//! for it), and everything else goes to the embedded store.

mod common;

use async_trait::async_trait;
use futures_util::StreamExt;
use seasim_server::store::sqlite::SqliteStore;
use seasim_server::store::*;
use seasim_server::{Config, engine_runner, start_with_store};
use serde_json::Value;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use uuid::Uuid;

struct RefusesTraces {
    inner: SqliteStore,
    refused: AtomicU64,
}

#[async_trait]
impl Store for RefusesTraces {
    fn shared(&self) -> bool {
        self.inner.shared()
    }
    async fn insert_jobs(&self, jobs: &[NewJob]) -> StoreResult<()> {
        self.inner.insert_jobs(jobs).await
    }
    async fn insert_sweep(
        &self,
        s: &NewSweep,
        p: &[SweepPointRecord],
        j: &[NewJob],
    ) -> StoreResult<()> {
        self.inner.insert_sweep(s, p, j).await
    }
    async fn get_job(&self, id: Uuid) -> StoreResult<Option<JobRecord>> {
        self.inner.get_job(id).await
    }
    async fn get_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<JobRecord>> {
        self.inner.get_jobs(ids).await
    }
    async fn list_jobs(&self, f: &ListFilter) -> StoreResult<(Vec<JobRecord>, i64)> {
        self.inner.list_jobs(f).await
    }
    async fn claim_next(&self, w: &str, lease_ms: i64) -> StoreResult<Option<Claimed>> {
        self.inner.claim_next(w, lease_ms).await
    }
    async fn heartbeat(&self, l: &Lease, lease_ms: i64, p: f64) -> StoreResult<Beat> {
        self.inner.heartbeat(l, lease_ms, p).await
    }
    async fn complete(&self, l: &Lease, c: &Completion<'_>) -> StoreResult<bool> {
        if c.trace.is_some() {
            self.refused.fetch_add(1, Ordering::Relaxed);
            return Err(StoreError("value too large".into()));
        }
        self.inner.complete(l, c).await
    }
    async fn release(&self, l: &Lease) -> StoreResult<bool> {
        self.inner.release(l).await
    }
    async fn requeue_running(&self) -> StoreResult<u64> {
        self.inner.requeue_running().await
    }
    async fn reap_expired(&self) -> StoreResult<Reaped> {
        self.inner.reap_expired().await
    }
    async fn cancel_queued(&self, id: Uuid, now_ms: i64) -> StoreResult<bool> {
        self.inner.cancel_queued(id, now_ms).await
    }
    async fn request_cancel(&self, id: Uuid) -> StoreResult<bool> {
        self.inner.request_cancel(id).await
    }
    async fn attempts(&self, id: Uuid) -> StoreResult<Vec<AttemptRecord>> {
        self.inner.attempts(id).await
    }
    async fn trace_shape(&self, id: Uuid) -> StoreResult<Option<TraceShape>> {
        self.inner.trace_shape(id).await
    }
    async fn trace_rows(&self, id: Uuid, from: u64, n: u64) -> StoreResult<Option<Vec<u8>>> {
        self.inner.trace_rows(id, from, n).await
    }
    async fn count_by_status(&self) -> StoreResult<Vec<(JobStatus, i64)>> {
        self.inner.count_by_status().await
    }
    async fn get_sweep(&self, id: Uuid) -> StoreResult<Option<SweepRecord>> {
        self.inner.get_sweep(id).await
    }
    async fn list_sweeps(&self, limit: i64) -> StoreResult<Vec<SweepSummary>> {
        self.inner.list_sweeps(limit).await
    }
    async fn sweep_counts(&self, id: Uuid) -> StoreResult<Option<SweepCounts>> {
        self.inner.sweep_counts(id).await
    }
    async fn ping(&self) -> StoreResult<()> {
        self.inner.ping().await
    }
    async fn expired(&self, cutoff_ms: i64, limit: i64) -> StoreResult<Expired> {
        self.inner.expired(cutoff_ms, limit).await
    }
    async fn remove_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<Uuid>> {
        self.inner.remove_jobs(ids).await
    }
    async fn remove_sweep(&self, id: Uuid) -> StoreResult<Option<Vec<Uuid>>> {
        self.inner.remove_sweep(id).await
    }
    async fn insert_margin(
        &self,
        m: &NewMargin,
        r: &MarginRunRecord,
        j: &NewJob,
    ) -> StoreResult<()> {
        self.inner.insert_margin(m, r, j).await
    }
    async fn add_margin_run(&self, m: Uuid, r: &MarginRunRecord, j: &NewJob) -> StoreResult<bool> {
        self.inner.add_margin_run(m, r, j).await
    }
    async fn end_margin(
        &self,
        id: Uuid,
        s: SearchStatus,
        e: Option<&str>,
        at: i64,
    ) -> StoreResult<bool> {
        self.inner.end_margin(id, s, e, at).await
    }
    async fn get_margin(&self, id: Uuid) -> StoreResult<Option<MarginRecord>> {
        self.inner.get_margin(id).await
    }
    async fn margin_of_job(&self, job: Uuid) -> StoreResult<Option<Uuid>> {
        self.inner.margin_of_job(job).await
    }
    async fn running_margins(&self, limit: i64) -> StoreResult<Vec<Uuid>> {
        self.inner.running_margins(limit).await
    }
    async fn remove_margin(&self, id: Uuid) -> StoreResult<Option<Vec<Uuid>>> {
        self.inner.remove_margin(id).await
    }
    async fn insert_design(
        &self,
        d: &NewDesign,
        r: &[DesignRunRecord],
        j: &[NewJob],
    ) -> StoreResult<()> {
        self.inner.insert_design(d, r, j).await
    }
    async fn add_design_runs(
        &self,
        d: Uuid,
        r: &[DesignRunRecord],
        j: &[NewJob],
    ) -> StoreResult<bool> {
        self.inner.add_design_runs(d, r, j).await
    }
    async fn end_design(
        &self,
        id: Uuid,
        s: SearchStatus,
        e: Option<&str>,
        at: i64,
    ) -> StoreResult<bool> {
        self.inner.end_design(id, s, e, at).await
    }
    async fn get_design(&self, id: Uuid) -> StoreResult<Option<DesignRecord>> {
        self.inner.get_design(id).await
    }
    async fn design_of_job(&self, job: Uuid) -> StoreResult<Option<Uuid>> {
        self.inner.design_of_job(job).await
    }
    async fn running_designs(&self, limit: i64) -> StoreResult<Vec<Uuid>> {
        self.inner.running_designs(limit).await
    }
    async fn remove_design(&self, id: Uuid) -> StoreResult<Option<Vec<Uuid>>> {
        self.inner.remove_design(id).await
    }
    async fn recent_searches(
        &self,
        kind: SearchKind,
        limit: i64,
    ) -> StoreResult<Vec<SearchRecord<()>>> {
        self.inner.recent_searches(kind, limit).await
    }
    async fn disk_bytes(&self) -> StoreResult<u64> {
        self.inner.disk_bytes().await
    }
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
    let mut cfg = Config::local(dir.path().to_path_buf());
    cfg.workers = Some(1);
    let server = start_with_store(cfg, engine_runner(), store.clone())
        .await
        .expect("server");
    let url = server.url();
    let http = reqwest::Client::new();
    let accepted: Value = http
        .post(format!("{url}/v1/jobs"))
        .header("content-type", "application/json")
        .body(r#"{"duration_s": 2, "solver": {"kind": "rk4"}}"#)
        .send()
        .await
        .expect("submit")
        .json()
        .await
        .expect("json");
    let id = accepted["id"].as_str().expect("id");
    let ws = format!("{}/v1/jobs/{id}/stream", url.replace("http", "ws"));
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
    tokio::time::timeout(std::time::Duration::from_secs(60), read)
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
    let job: Value = http
        .get(format!("{url}/v1/jobs/{id}"))
        .send()
        .await
        .expect("get")
        .json()
        .await
        .expect("json");
    assert_eq!(job["status"], "failed");
    assert_eq!(job["error"].as_str(), Some(msg));
    // The first write and each retry were tried before the job was failed.
    assert_eq!(store.refused.load(Ordering::Relaxed), 4);
    server.shutdown().await;
}
