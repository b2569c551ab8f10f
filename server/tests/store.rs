//! The SQLite store's group commit: concurrent submissions all land, and a request whose rows
//! cannot be stored fails alone, leaving nothing of itself behind.

use seasim_server::store::sqlite::SqliteStore;
use seasim_server::store::{ListFilter, NewJob, Store};
use std::sync::Arc;
use uuid::Uuid;

fn job(id: Uuid) -> NewJob {
    NewJob {
        id,
        name: None,
        scenario: "{}".into(),
        sweep_id: None,
        created_ms: 0,
        limits: seasim_api::Limits::default(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_inserts_commit_and_a_bad_request_fails_alone() {
    let dir = tempfile::tempdir().expect("dir");
    let store = Arc::new(
        SqliteStore::open(&dir.path().join("s.db"))
            .await
            .expect("store"),
    );
    let taken = Uuid::new_v4();
    store
        .insert_jobs(&[job(taken)])
        .await
        .expect("first insert");

    let mut set = tokio::task::JoinSet::new();
    for i in 0..64 {
        let s = store.clone();
        set.spawn(async move {
            // Request 32 holds a fresh job and one whose id is taken: all of it must be refused.
            let jobs = if i == 32 {
                vec![job(Uuid::new_v4()), job(taken)]
            } else {
                vec![job(Uuid::new_v4()), job(Uuid::new_v4())]
            };
            (i, s.insert_jobs(&jobs).await.is_ok())
        });
    }
    let mut failed = Vec::new();
    while let Some(r) = set.join_next().await {
        let (i, ok) = r.expect("task");
        if !ok {
            failed.push(i);
        }
    }
    assert_eq!(failed, vec![32]);
    let all = ListFilter {
        status: None,
        limit: 1,
        offset: 0,
    };
    let (_, total) = store.list_jobs(&all).await.expect("list");
    assert_eq!(total, 1 + 63 * 2);
}

/// More rows than one `INSERT` statement takes: all of them land in order with every field, or,
/// when the last one cannot be stored, none of them does.
#[tokio::test]
async fn a_large_insert_is_all_or_nothing_and_keeps_every_field() {
    let dir = tempfile::tempdir().expect("dir");
    let store = SqliteStore::open(&dir.path().join("s.db"))
        .await
        .expect("store");
    let jobs: Vec<NewJob> = (0..1203)
        .map(|i| NewJob {
            id: Uuid::new_v4(),
            name: (i % 2 == 0).then(|| format!("job {i}")),
            scenario: format!("{{\"duration_s\":{}}}", i + 1),
            sweep_id: (i % 3 == 0).then(Uuid::new_v4),
            created_ms: 1000 + i,
            limits: seasim_api::Limits::default(),
        })
        .collect();

    let mut with_duplicate = jobs.clone();
    with_duplicate.push(job(jobs[0].id));
    assert!(store.insert_jobs(&with_duplicate).await.is_err());
    let all = ListFilter {
        status: None,
        limit: 1,
        offset: 0,
    };
    assert_eq!(store.list_jobs(&all).await.expect("list").1, 0);

    store.insert_jobs(&jobs).await.expect("insert");
    assert_eq!(store.list_jobs(&all).await.expect("list").1, 1203);
    for (i, want) in jobs.iter().enumerate() {
        let claimed = store
            .claim_next("w", 60_000)
            .await
            .expect("claim")
            .expect("a queued job");
        let got = claimed.job;
        assert_eq!(got.id, want.id, "claim {i} in submission order");
        assert_eq!(got.name, want.name);
        assert_eq!(got.scenario, want.scenario);
        assert_eq!(got.sweep_id, want.sweep_id);
        assert_eq!(got.created_ms, want.created_ms);
        assert!(got.started_ms.is_some());
        assert_eq!((claimed.lease.attempt, got.attempts), (1, 1));
        assert_eq!(got.worker.as_deref(), Some("w"));
    }
    assert!(
        store
            .claim_next("w", 60_000)
            .await
            .expect("claim")
            .is_none()
    );
}
