//! The lease contract, on both backends: an attempt's writes are fenced by its attempt number, an
//! expired lease is reaped, a cancellation request reaches the attempt's heartbeat, and every
//! attempt leaves its row in `job_attempts`.

mod common;

use common::pg::TestDb;
use seasim_server::store::postgres::PgStore;
use seasim_server::store::{Completion, JobStatus, Lease, NewJob, Reaped, Store};
use std::sync::Arc;
use std::time::Duration;
use uuid::Uuid;

fn job() -> NewJob {
    NewJob {
        id: Uuid::new_v4(),
        name: None,
        scenario: "{}".into(),
        sweep_id: None,
        created_ms: 1,
        limits: seasim_api::Limits::default(),
    }
}

fn end<'a>(result: &'a str, trace: &'a [u8]) -> Completion<'a> {
    Completion {
        status: JobStatus::Succeeded,
        progress: 1.0,
        result: Some(result),
        error: None,
        trace: Some(trace),
        layout: seasim_server::store::Layout::default(),
        finished_ms: 2,
    }
}

/// Let a lease of 1 ms run out, then reap it.
async fn expire(store: &dyn Store) -> Reaped {
    tokio::time::sleep(Duration::from_millis(20)).await;
    store.reap_expired().await.expect("reap")
}

async fn contract(store: Arc<dyn Store>) {
    // A late attempt cannot overwrite the attempt that replaced it.
    let j = job();
    store
        .insert_jobs(std::slice::from_ref(&j))
        .await
        .expect("insert");
    let a = store.claim_next("a", 1).await.expect("claim").expect("job");
    assert_eq!((a.lease.attempt, a.job.status), (1, JobStatus::Running));
    assert_eq!(
        expire(&*store).await,
        Reaped {
            requeued: 1,
            cancelled: 0
        }
    );
    let beat = store.heartbeat(&a.lease, 60_000, 0.5).await.expect("beat");
    assert!(
        !beat.held,
        "an expired attempt's heartbeat must not revive it"
    );
    let b = store
        .claim_next("b", 60_000)
        .await
        .expect("claim")
        .expect("job");
    assert_eq!((b.job.id, b.lease.attempt), (j.id, 2));
    assert!(
        !store
            .complete(&a.lease, &end("from a", &[1; 80]))
            .await
            .expect("complete")
    );
    // The right attempt number from another worker (a claim the database lost and gave again).
    let forged = Lease {
        worker: "x".into(),
        ..b.lease.clone()
    };
    assert!(
        !store
            .heartbeat(&forged, 60_000, 0.5)
            .await
            .expect("beat")
            .held
    );
    assert!(
        !store
            .complete(&forged, &end("from x", &[3; 80]))
            .await
            .expect("complete")
    );
    assert!(!store.release(&forged).await.expect("release"));
    let rec = store.get_job(j.id).await.expect("get").expect("job");
    assert_eq!(
        (rec.status, rec.result.as_deref()),
        (JobStatus::Running, None)
    );
    assert_eq!(
        store.get_trace(j.id).await.expect("trace").map(|(_, t)| t),
        None
    );
    let beat = store.heartbeat(&b.lease, 60_000, 0.25).await.expect("beat");
    assert!(beat.held && !beat.cancel_requested);
    assert_eq!(
        store
            .get_job(j.id)
            .await
            .expect("get")
            .expect("job")
            .progress,
        0.25
    );
    assert!(
        store
            .complete(&b.lease, &end("from b", &[2; 80]))
            .await
            .expect("complete")
    );
    assert!(
        !store
            .complete(&a.lease, &end("from a", &[1; 80]))
            .await
            .expect("complete")
    );
    assert!(!store.release(&a.lease).await.expect("release"));
    assert!(!store.release(&b.lease).await.expect("release"));
    let rec = store.get_job(j.id).await.expect("get").expect("job");
    assert_eq!(rec.status, JobStatus::Succeeded);
    assert_eq!(rec.result.as_deref(), Some("from b"));
    assert_eq!((rec.attempts, rec.worker, rec.progress), (2, None, 1.0));
    assert_eq!(
        store.get_trace(j.id).await.expect("trace").map(|(_, t)| t),
        Some(vec![2; 80])
    );
    let att = store.attempts(j.id).await.expect("attempts");
    let rows: Vec<(i64, &str, &str)> = att
        .iter()
        .map(|r| (r.attempt, r.worker.as_str(), r.outcome.as_str()))
        .collect();
    assert_eq!(rows, [(1, "a", "expired"), (2, "b", "ended")]);
    assert!(att.iter().all(|r| r.ended_ms.is_some()));

    // Cancelling a running job: the heartbeat reads the request; a dead worker's cancelled job
    // ends `cancelled` when its lease is reaped.
    let k = job();
    store
        .insert_jobs(std::slice::from_ref(&k))
        .await
        .expect("insert");
    assert!(!store.request_cancel(k.id).await.expect("cancel"), "queued");
    let c = store.claim_next("c", 1).await.expect("claim").expect("job");
    assert!(
        !store.cancel_queued(k.id, 3).await.expect("cancel"),
        "running"
    );
    assert!(store.request_cancel(k.id).await.expect("cancel"));
    assert_eq!(
        expire(&*store).await,
        Reaped {
            requeued: 0,
            cancelled: 1
        }
    );
    let rec = store.get_job(k.id).await.expect("get").expect("job");
    assert_eq!(rec.status, JobStatus::Cancelled);
    assert!(
        !store
            .complete(&c.lease, &end("late", &[]))
            .await
            .expect("complete")
    );
    let outcomes: Vec<String> = store
        .attempts(k.id)
        .await
        .expect("attempts")
        .into_iter()
        .map(|r| r.outcome)
        .collect();
    assert_eq!(outcomes, ["expired"]);

    let m = job();
    store
        .insert_jobs(std::slice::from_ref(&m))
        .await
        .expect("insert");
    let d = store
        .claim_next("d", 60_000)
        .await
        .expect("claim")
        .expect("job");
    assert!(store.request_cancel(m.id).await.expect("cancel"));
    let beat = store.heartbeat(&d.lease, 60_000, 0.1).await.expect("beat");
    assert!(beat.held && beat.cancel_requested);

    // Shutdown gives a job back; the next claim is a new attempt with a clean cancel flag.
    let n = job();
    store
        .insert_jobs(std::slice::from_ref(&n))
        .await
        .expect("insert");
    let e = store
        .claim_next("e", 60_000)
        .await
        .expect("claim")
        .expect("job");
    assert_eq!(e.job.id, n.id);
    assert!(store.release(&e.lease).await.expect("release"));
    assert_eq!(
        store.get_job(n.id).await.expect("get").expect("job").status,
        JobStatus::Queued
    );
    let f = store
        .claim_next("f", 60_000)
        .await
        .expect("claim")
        .expect("job");
    assert_eq!((f.job.id, f.lease.attempt), (n.id, 2));
    let outcomes: Vec<(String, String)> = store
        .attempts(n.id)
        .await
        .expect("attempts")
        .into_iter()
        .map(|r| (r.worker, r.outcome))
        .collect();
    assert_eq!(
        outcomes,
        [
            ("e".to_string(), "released".to_string()),
            ("f".to_string(), "running".to_string())
        ]
    );
    assert!(
        store
            .claim_next("g", 60_000)
            .await
            .expect("claim")
            .is_none()
    );
}

#[tokio::test]
async fn the_embedded_store_keeps_the_lease_contract() {
    common::with_sqlite_store(contract).await;
}

#[tokio::test]
async fn the_postgres_store_keeps_the_lease_contract() {
    common::pg::with_pg_store("the_postgres_store_keeps_the_lease_contract", contract).await;
}

#[tokio::test]
async fn two_postgres_workers_never_claim_the_same_job() {
    let Some(db) = TestDb::create("two_postgres_workers_never_claim_the_same_job").await else {
        return;
    };
    let store: Arc<dyn Store> = Arc::new(PgStore::connect(&db.url).await.expect("store"));
    let jobs: Vec<NewJob> = (0..400).map(|_| job()).collect();
    store.insert_jobs(&jobs).await.expect("insert");
    let claimers = (0..8).map(|w| {
        let store = store.clone();
        tokio::spawn(async move {
            let mut got = Vec::new();
            while let Some(c) = store
                .claim_next(&format!("w{w}"), 60_000)
                .await
                .expect("claim")
            {
                got.push(c.job.id);
            }
            got
        })
    });
    let mut all = Vec::new();
    for c in claimers {
        all.extend(c.await.expect("claimer"));
    }
    assert_eq!(all.len(), 400);
    all.sort();
    all.dedup();
    assert_eq!(all.len(), 400, "a job was claimed twice");
}
