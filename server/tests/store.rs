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
