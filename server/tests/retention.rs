//! Retention and purging remove exactly what they should: ended jobs by age with their traces,
//! attempts and recordings; a sweep whole, once all its jobs ended long enough ago; nothing that
//! has not ended, nothing recent, nothing else in the data directory.

mod common;

use common::pg::with_pg_store;
use common::{
    ended_job, slow_scenario, spawn_app, spawn_app_on_store, spawn_app_with, sqlite_store,
    with_sqlite_store,
};
use seasim_server::engine_runner;
use seasim_server::store::{
    Completion, DesignRunRecord, Expired, JobStatus, MarginRunRecord, NewJob, NewSearch, NewSweep,
    SearchEnd, SearchKind, SearchStatus, Store, SweepPointRecord,
};
use serde_json::Value;
use std::sync::Arc;
use std::time::Duration;
use uuid::Uuid;

fn new_job(sweep_id: Option<Uuid>) -> NewJob {
    NewJob {
        id: Uuid::new_v4(),
        name: None,
        scenario: r#"{"duration_s": 0.1}"#.into(),
        sweep_id,
        created_ms: 1,
        limits: seasim_api::Limits::default(),
    }
}

/// Claim the oldest queued job and end it at `finished_ms` with a one-sample trace.
async fn end_next(store: &dyn Store, finished_ms: i64) -> Uuid {
    let c = store
        .claim_next("w", 60_000)
        .await
        .expect("claim")
        .expect("job");
    let end = Completion {
        status: JobStatus::Succeeded,
        progress: 1.0,
        result: Some("{}"),
        error: None,
        trace: Some(&[0; 80]),
        layout: seasim_server::store::Layout::default(),
        finished_ms,
    };
    assert!(store.complete(&c.lease, &end).await.expect("complete"));
    c.job.id
}

/// A sweep of `n` jobs made at `created_ms`.
async fn sweep(store: &dyn Store, n: usize, created_ms: i64) -> (Uuid, Vec<Uuid>) {
    let id = Uuid::new_v4();
    let jobs: Vec<NewJob> = (0..n).map(|_| new_job(Some(id))).collect();
    let points: Vec<SweepPointRecord> = jobs
        .iter()
        .enumerate()
        .map(|(i, j)| SweepPointRecord {
            index: i as i64,
            values: vec![i as f64],
            job_id: j.id,
        })
        .collect();
    let s = NewSweep {
        id,
        name: None,
        spec: "{}".into(),
        axes: vec!["gains.k1".into()],
        created_ms,
    };
    store.insert_sweep(&s, &points, &jobs).await.expect("sweep");
    (id, jobs.iter().map(|j| j.id).collect())
}

const OLD: i64 = 1_000;
const CUTOFF: i64 = 10_000;
const FRESH: i64 = 20_000;

/// End the search `id` of `kind` as succeeded at [`OLD`]: whether the store ended it.
async fn end_succeeded(store: &dyn Store, kind: SearchKind, id: Uuid) -> bool {
    let end = SearchEnd {
        kind,
        id,
        status: SearchStatus::Succeeded,
        error: None,
        ended_ms: OLD,
    };
    store.end_search(&end).await.expect("end")
}

async fn removal(store: Arc<dyn Store>) {
    let s = &*store;
    let old = ended_job(s, &[0; 80], OLD).await;
    let fresh = ended_job(s, &[0; 80], FRESH).await;
    let (done_sweep, done_jobs) = sweep(s, 2, 500).await;
    end_next(s, OLD).await;
    end_next(s, OLD).await;
    let (recent_sweep, _) = sweep(s, 2, 500).await;
    end_next(s, OLD).await;
    end_next(s, FRESH).await;
    let (open_sweep, open_jobs) = sweep(s, 2, 500).await;
    end_next(s, OLD).await;
    let running = s
        .claim_next("w", 60_000)
        .await
        .expect("claim")
        .expect("job");
    assert_eq!(running.job.id, open_jobs[1]);
    let queued = new_job(None);
    s.insert_jobs(std::slice::from_ref(&queued))
        .await
        .expect("insert");

    assert_eq!(
        s.expired(CUTOFF, 100).await.expect("expired"),
        Expired {
            jobs: vec![old],
            sweeps: vec![done_sweep],
            ..Expired::default()
        }
    );
    // Removal takes ended jobs of no sweep only, whatever their age (purge asks for one now).
    let mut removed = s
        .remove_jobs(&[old, fresh, queued.id, running.job.id, open_jobs[0]])
        .await
        .expect("remove");
    removed.sort();
    let mut want = vec![old, fresh];
    want.sort();
    assert_eq!(removed, want);
    for id in [old, fresh] {
        assert_eq!(s.get_job(id).await.expect("get"), None);
        assert_eq!(
            s.trace_shape(id).await.expect("trace").map(|s| s.rows),
            None
        );
        assert_eq!(s.attempts(id).await.expect("attempts"), vec![]);
    }
    for id in [queued.id, running.job.id, open_jobs[0]] {
        assert!(s.get_job(id).await.expect("get").is_some(), "{id} kept");
    }
    assert_eq!(
        s.trace_shape(open_jobs[0])
            .await
            .expect("trace")
            .map(|s| s.rows),
        Some(1)
    );

    assert_eq!(s.remove_sweep(open_sweep).await.expect("remove"), None);
    assert_eq!(s.remove_sweep(Uuid::new_v4()).await.expect("remove"), None);
    let mut gone = s
        .remove_sweep(done_sweep)
        .await
        .expect("remove")
        .expect("removed");
    gone.sort();
    let mut want = done_jobs.clone();
    want.sort();
    assert_eq!(gone, want);
    assert_eq!(s.get_sweep(done_sweep).await.expect("get"), None);
    for id in done_jobs {
        assert_eq!(s.get_job(id).await.expect("get"), None);
        assert_eq!(
            s.trace_shape(id).await.expect("trace").map(|s| s.rows),
            None
        );
        assert_eq!(s.attempts(id).await.expect("attempts"), vec![]);
    }
    for id in [recent_sweep, open_sweep] {
        assert_eq!(
            s.get_sweep(id)
                .await
                .expect("get")
                .map(|sw| sw.points.len()),
            Some(2)
        );
    }
    assert_eq!(
        s.expired(CUTOFF, 100).await.expect("expired"),
        Expired::default()
    );
    assert!(s.disk_bytes().await.expect("disk") > 0);
}

/// A margin search's jobs go with the search, once it has ended; its runs are added once, and
/// never to an ended search.
async fn margin_removal(store: Arc<dyn Store>) {
    let s = &*store;
    let search = |j: &NewJob| {
        let m = NewSearch {
            id: Uuid::new_v4(),
            name: None,
            spec: "{}".into(),
            created_ms: 500,
            limits: seasim_api::Limits::default(),
        };
        let run = MarginRunRecord {
            index: 0,
            scale: 0.0,
            job_id: j.id,
        };
        (m, run)
    };
    let (j1, j2) = (new_job(None), new_job(None));
    let (done, r1) = search(&j1);
    s.insert_margin(&done, &r1, &j1).await.expect("insert");
    assert_eq!(end_next(s, OLD).await, j1.id);
    let (open, r2) = search(&j2);
    s.insert_margin(&open, &r2, &j2).await.expect("insert");
    assert_eq!(end_next(s, OLD).await, j2.id);

    let j3 = new_job(None);
    let r3 = MarginRunRecord {
        index: 1,
        scale: 1.0,
        job_id: j3.id,
    };
    assert!(s.add_margin_run(open.id, &r3, &j3).await.expect("add"));
    // The same place again: refused, and its job is not stored.
    let twin = new_job(None);
    let r3b = MarginRunRecord {
        job_id: twin.id,
        ..r3.clone()
    };
    assert!(!s.add_margin_run(open.id, &r3b, &twin).await.expect("add"));
    assert_eq!(s.get_job(twin.id).await.expect("get"), None);
    assert_eq!(end_next(s, OLD).await, j3.id);

    assert!(end_succeeded(s, SearchKind::Margin, done.id).await);
    assert!(
        !s.end_search(&SearchEnd {
            kind: SearchKind::Margin,
            id: done.id,
            status: SearchStatus::Failed,
            error: Some("late"),
            ended_ms: OLD,
        })
        .await
        .expect("end"),
        "an ended search stays as it ended"
    );
    let late = new_job(None);
    let r = MarginRunRecord {
        index: 1,
        scale: 1.0,
        job_id: late.id,
    };
    assert!(!s.add_margin_run(done.id, &r, &late).await.expect("add"));
    assert_eq!(s.get_job(late.id).await.expect("get"), None);
    assert_eq!(
        s.running_searches(SearchKind::Margin, 10)
            .await
            .expect("running"),
        vec![open.id]
    );

    assert_eq!(
        s.expired(CUTOFF, 100).await.expect("expired"),
        Expired {
            margins: vec![done.id],
            ..Expired::default()
        }
    );
    assert_eq!(
        s.remove_jobs(&[j1.id, j2.id, j3.id]).await.expect("remove"),
        Vec::<Uuid>::new(),
        "a search's jobs are not removed on their own"
    );
    assert_eq!(
        s.remove_search(SearchKind::Margin, open.id)
            .await
            .expect("remove"),
        None
    );
    assert_eq!(
        s.remove_search(SearchKind::Margin, done.id)
            .await
            .expect("remove"),
        Some(vec![j1.id])
    );
    assert_eq!(s.get_margin(done.id).await.expect("get"), None);
    assert_eq!(s.get_job(j1.id).await.expect("get"), None);
    assert_eq!(s.attempts(j1.id).await.expect("attempts"), vec![]);
    assert_eq!(
        s.trace_shape(j1.id).await.expect("trace").map(|s| s.rows),
        None
    );
    let kept = s.get_margin(open.id).await.expect("get").expect("kept");
    assert_eq!(kept.status, SearchStatus::Running);
    assert_eq!(
        kept.runs.iter().map(|r| r.job_id).collect::<Vec<_>>(),
        vec![j2.id, j3.id]
    );
    assert_eq!(kept.runs[1], r3);
}

/// A design search's jobs go with the search once it and they have ended, and not before; a case
/// without a job (its scenario did not compile) does not hold the search back.
async fn design_removal(store: Arc<dyn Store>) {
    let s = &*store;
    let search = |jobs: &[&NewJob]| {
        let d = NewSearch {
            id: Uuid::new_v4(),
            name: None,
            spec: "{}".into(),
            created_ms: 500,
            limits: seasim_api::Limits::default(),
        };
        let mut runs: Vec<DesignRunRecord> = jobs
            .iter()
            .enumerate()
            .map(|(c, j)| DesignRunRecord {
                evaluation: 0,
                case: c as i64,
                job_id: Some(j.id),
                error: None,
            })
            .collect();
        runs.push(DesignRunRecord {
            evaluation: 0,
            case: jobs.len() as i64,
            job_id: None,
            error: Some("does not compile".into()),
        });
        (d, runs)
    };
    let (a, b, c) = (new_job(None), new_job(None), new_job(None));
    let (done, runs) = search(&[&a, &b]);
    s.insert_design(&done, &runs, &[a.clone(), b.clone()])
        .await
        .expect("insert");
    let (open, runs) = search(&[&c]);
    s.insert_design(&open, &runs, std::slice::from_ref(&c))
        .await
        .expect("insert");
    for _ in 0..3 {
        end_next(s, OLD).await;
    }
    assert!(end_succeeded(s, SearchKind::Design, done.id).await);
    assert_eq!(
        s.expired(CUTOFF, 100).await.expect("expired"),
        Expired {
            designs: vec![done.id],
            ..Expired::default()
        },
        "the running search is kept, and the ended search's jobs are not listed on their own"
    );
    assert_eq!(
        s.remove_search(SearchKind::Design, open.id)
            .await
            .expect("remove"),
        None
    );
    let mut removed = s
        .remove_search(SearchKind::Design, done.id)
        .await
        .expect("remove")
        .expect("ended");
    removed.sort();
    let mut expected = vec![a.id, b.id];
    expected.sort();
    assert_eq!(removed, expected);
    assert_eq!(s.get_design(done.id).await.expect("get"), None);
    assert_eq!(s.get_job(a.id).await.expect("get"), None);
    assert!(s.get_design(open.id).await.expect("get").is_some());
    assert!(s.get_job(c.id).await.expect("get").is_some());
}

#[tokio::test]
async fn design_removal_on_sqlite() {
    with_sqlite_store(design_removal).await;
}

#[tokio::test]
async fn design_removal_on_postgres() {
    with_pg_store("design_removal_on_postgres", design_removal).await;
}

#[tokio::test]
async fn margin_removal_on_sqlite() {
    with_sqlite_store(margin_removal).await;
}

#[tokio::test]
async fn margin_removal_on_postgres() {
    with_pg_store("margin_removal_on_postgres", margin_removal).await;
}

#[tokio::test]
async fn removal_on_sqlite() {
    with_sqlite_store(removal).await;
}

#[tokio::test]
async fn removal_on_postgres() {
    with_pg_store("removal_on_postgres", removal).await;
}

/// A metric's value from `/metrics`.
fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("{name} in /metrics"))
}

#[tokio::test]
async fn retain_removes_old_ended_jobs_their_files_and_nothing_else() {
    let (dir, store) = sqlite_store("seasim.db").await;
    let data = dir.path().to_path_buf();
    let now = seasim_server::store::now_ms();
    let day = 86_400_000;
    let s = &*store;
    let old = ended_job(s, &[0; 80], now - 2 * day).await;
    let fresh = ended_job(s, &[0; 80], now).await;
    let (old_sweep, old_sweep_jobs) = sweep(s, 2, now - 3 * day).await;
    end_next(s, now - 2 * day).await;
    end_next(s, now - 2 * day).await;
    let orphan = Uuid::new_v4();
    let file = |id: Uuid| data.join(format!("{id}.rrd"));
    for id in [old, fresh, orphan, old_sweep_jobs[0], old_sweep_jobs[1]] {
        std::fs::write(file(id), b"rrd").expect("recording");
    }
    std::fs::write(data.join("notes.txt"), b"kept").expect("file");

    let app = spawn_app_on_store(dir, store.clone(), |c| {
        c.workers = Some(1);
        c.retain = Some("1day".parse().expect("duration"));
    })
    .await;
    let status = |path: String| {
        let app = &app;
        async move { app.get_bytes(&path).await.0 }
    };
    // The first pass runs at start.
    let mut waited = 0;
    while status(format!("/v1/jobs/{old}")).await != 404 {
        assert!(waited < 200, "the old job was not removed in 10 s");
        tokio::time::sleep(Duration::from_millis(50)).await;
        waited += 1;
    }
    let metrics = loop {
        let text = app.get_text("/metrics").await;
        if metric(&text, "seasim_retention_sweeps_removed_total") == 1.0 {
            break text;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(metric(&metrics, "seasim_retention_jobs_removed_total"), 3.0);
    assert_eq!(
        metric(&metrics, "seasim_disk_bytes{part=\"recordings\"}"),
        3.0
    );
    assert!(metric(&metrics, "seasim_disk_bytes{part=\"store\"}") > 0.0);
    assert_eq!(status(format!("/v1/sweeps/{old_sweep}")).await, 404);
    for id in &old_sweep_jobs {
        assert_eq!(status(format!("/v1/jobs/{id}")).await, 404);
    }
    for id in [old, orphan, old_sweep_jobs[0], old_sweep_jobs[1]] {
        assert!(!file(id).exists(), "recording of {id} removed");
    }
    assert_eq!(status(format!("/v1/jobs/{fresh}")).await, 200);
    assert_eq!(status(format!("/v1/jobs/{fresh}/trace")).await, 200);
    assert!(file(fresh).exists(), "the fresh job's recording is kept");
    assert!(data.join("notes.txt").exists());
    assert!(data.join("seasim.db").exists());
    app.stop().await;
}

#[tokio::test]
async fn purge_removes_one_ended_job_or_sweep_now() {
    let app = spawn_app().await;
    let id = app.submit(r#"{"duration_s": 0.2}"#).await;
    app.wait(&id).await;
    let file = app.dir.path().join(format!("{id}.rrd"));
    std::fs::write(&file, b"rrd").expect("recording");
    let (code, v) = app.delete(&format!("/v1/jobs/{id}?purge=maybe")).await;
    assert_eq!((code, v["field"].as_str()), (400, Some("purge")), "{v}");
    let (code, v) = app.delete(&format!("/v1/jobs/{id}?purge=true")).await;
    assert_eq!((code, v["status"].as_str()), (200, Some("purged")), "{v}");
    assert_eq!(app.get_bytes(&format!("/v1/jobs/{id}")).await.0, 404);
    assert_eq!(app.get_bytes(&format!("/v1/jobs/{id}/trace")).await.0, 404);
    assert!(!file.exists(), "its recording is removed");
    assert_eq!(
        app.delete(&format!("/v1/jobs/{id}?purge=true")).await.0,
        404
    );

    let r = app
        .post(
            "/v1/sweeps",
            r#"{"base": {"duration_s": 0.2}, "axes": [{"path": "gains.k1", "values": [1, 2]}]}"#,
        )
        .await;
    assert_eq!(r.status().as_u16(), 202);
    let sweep: Value = r.json().await.expect("json");
    let sid = sweep["id"].as_str().expect("id").to_string();
    let (_, table) = app.get_json(&format!("/v1/sweeps/{sid}")).await;
    let jobs: Vec<String> = table["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .map(|r| r["job_id"].as_str().expect("job").to_string())
        .collect();
    for j in &jobs {
        app.wait(j).await;
    }
    let (code, v) = app
        .delete(&format!("/v1/jobs/{}?purge=true", jobs[0]))
        .await;
    assert_eq!(code, 409, "{v}");
    assert!(
        v["message"].as_str().expect("message").contains(&sid),
        "{v}"
    );
    let (code, v) = app.delete(&format!("/v1/sweeps/{sid}")).await;
    assert_eq!((code, v["field"].as_str()), (400, Some("purge")), "{v}");
    let (code, v) = app.delete(&format!("/v1/sweeps/{sid}?purge=true")).await;
    assert_eq!((code, v["jobs"].as_u64()), (200, Some(2)), "{v}");
    assert_eq!(app.get_bytes(&format!("/v1/sweeps/{sid}")).await.0, 404);
    for j in &jobs {
        assert_eq!(app.get_bytes(&format!("/v1/jobs/{j}")).await.0, 404);
    }
    app.stop().await;
}

#[tokio::test]
async fn a_job_not_ended_is_not_purged() {
    let app = spawn_app_with(|c| c.workers = Some(1), engine_runner()).await;
    // Long enough to be running when it is asked for.
    let id = app.submit(&slow_scenario(1000)).await;
    let (code, v) = app.delete(&format!("/v1/jobs/{id}?purge=true")).await;
    assert_eq!(code, 409, "{v}");
    assert!(
        v["message"]
            .as_str()
            .expect("message")
            .contains(&format!("cancel it (DELETE /v1/jobs/{id})")),
        "{v}"
    );
    let (code, v) = app.delete(&format!("/v1/jobs/{id}")).await;
    assert!(matches!(code, 200 | 202), "{v}");
    app.wait(&id).await;
    app.stop().await;
}
