//! The bookkeeping of searches, written once for both backends (`store/shared.rs`), behaves the
//! same on each: a design search's runs are added once and only while it runs, a refused run
//! leaves no job behind, a run's job names its search, and running and recent searches are
//! listed in order.

mod common;

use common::pg::with_pg_store;
use common::with_sqlite_store;
use seasim_server::store::{
    DesignRunRecord, NewJob, NewSearch, SearchEnd, SearchKind, SearchStatus, Store,
};
use std::sync::Arc;
use uuid::Uuid;

fn job() -> NewJob {
    NewJob {
        id: Uuid::new_v4(),
        name: None,
        scenario: r#"{"duration_s": 0.1}"#.into(),
        sweep_id: None,
        created_ms: 1,
        limits: seasim_api::Limits::default(),
    }
}

fn search(created_ms: i64) -> NewSearch {
    NewSearch {
        id: Uuid::new_v4(),
        name: Some(format!("made at {created_ms}")),
        spec: "{}".into(),
        created_ms,
        limits: seasim_api::Limits::default(),
    }
}

fn run(evaluation: i64, job: &NewJob) -> DesignRunRecord {
    DesignRunRecord {
        evaluation,
        case: 0,
        job_id: Some(job.id),
        error: None,
    }
}

async fn design_bookkeeping(store: Arc<dyn Store>) {
    let s = &*store;
    let (older, newer) = (search(100), search(200));
    let (j0, j1) = (job(), job());
    s.insert_design(&older, &[run(0, &j0)], std::slice::from_ref(&j0))
        .await
        .expect("insert");
    s.insert_design(&newer, &[], &[]).await.expect("insert");

    assert!(
        s.add_design_runs(older.id, &[run(1, &j1)], std::slice::from_ref(&j1))
            .await
            .expect("add")
    );
    let twin = job();
    assert!(
        !s.add_design_runs(older.id, &[run(1, &twin)], std::slice::from_ref(&twin))
            .await
            .expect("add"),
        "evaluation 1 is taken"
    );
    assert_eq!(s.get_job(twin.id).await.expect("get"), None);
    assert!(!s.add_design_runs(older.id, &[], &[]).await.expect("add"));

    let got = s.get_design(older.id).await.expect("get").expect("stored");
    assert_eq!(got.runs, vec![run(0, &j0), run(1, &j1)]);
    assert_eq!(got.name.as_deref(), Some("made at 100"));
    assert_eq!(got.status, SearchStatus::Running);
    assert_eq!(got.limits, Some(seasim_api::Limits::default()));
    assert_eq!(
        s.search_of_job(SearchKind::Design, j1.id)
            .await
            .expect("of"),
        Some(older.id)
    );
    assert_eq!(
        s.search_of_job(SearchKind::Margin, j1.id)
            .await
            .expect("of"),
        None
    );
    assert_eq!(
        s.running_searches(SearchKind::Design, 10)
            .await
            .expect("running"),
        vec![older.id, newer.id],
        "oldest first"
    );
    let recent = s
        .recent_searches(SearchKind::Design, 1)
        .await
        .expect("recent");
    assert_eq!(
        recent.iter().map(|r| r.id).collect::<Vec<_>>(),
        vec![newer.id],
        "newest first"
    );

    let error = Some("stopped by the test");
    assert!(
        s.end_search(&SearchEnd {
            kind: SearchKind::Design,
            id: older.id,
            status: SearchStatus::Failed,
            error,
            ended_ms: 300,
        })
        .await
        .expect("end")
    );
    assert!(
        !s.end_search(&SearchEnd {
            kind: SearchKind::Design,
            id: older.id,
            status: SearchStatus::Succeeded,
            error: None,
            ended_ms: 400,
        })
        .await
        .expect("end"),
        "an ended search ends once"
    );
    let late = job();
    assert!(
        !s.add_design_runs(older.id, &[run(2, &late)], std::slice::from_ref(&late))
            .await
            .expect("add"),
        "an ended search takes no runs"
    );
    assert_eq!(s.get_job(late.id).await.expect("get"), None);
    let got = s.get_design(older.id).await.expect("get").expect("stored");
    assert_eq!(
        (got.status, got.error.as_deref(), got.ended_ms),
        (SearchStatus::Failed, error, Some(300))
    );
    assert_eq!(
        s.running_searches(SearchKind::Design, 10)
            .await
            .expect("running"),
        vec![newer.id]
    );
    assert_eq!(s.get_design(Uuid::new_v4()).await.expect("get"), None);
}

#[tokio::test]
async fn design_bookkeeping_on_sqlite() {
    with_sqlite_store(design_bookkeeping).await;
}

#[tokio::test]
async fn design_bookkeeping_on_postgres() {
    with_pg_store("design_bookkeeping_on_postgres", design_bookkeeping).await;
}
