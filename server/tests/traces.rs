//! Traces read in parts, on both backends: any range of samples is what was stored, across the
//! SQLite store's pieces; an empty trace is not a missing one; a new end replaces a longer trace
//! whole. A database made before traces were stored in pieces keeps its traces. Over HTTP,
//! `from_s`, `to_s` and `every` select samples and bad values are refused naming the parameter.

mod common;

use common::pg::with_pg_store;
use common::{ended_job, ended_job_with, spawn_app_on_store, sqlite_store, with_sqlite_store};
use seasim_server::store::sqlite::SqliteStore;
use seasim_server::store::{Completion, JobStatus, NewJob, Store, TraceShape};
use seasim_server::trace::{CHUNK_ROWS, Layout, ROW_BYTES, rows};
use serde_json::Value;
use std::sync::Arc;
use uuid::Uuid;

/// An encoded trace of `n` samples of `layout`: sample `i` at `t = i / 1000` s, its other
/// values distinct.
fn synthetic_with(n: u64, layout: Layout) -> Vec<u8> {
    let mut buf = Vec::with_capacity(n as usize * layout.row_bytes());
    for i in 0..n {
        let x = i as f64;
        let values = [
            x / 1000.0,
            x.sin(),
            -x,
            x * 1e-9,
            1.0 / (x + 3.0),
            1e300,
            -0.0,
            x,
            2.5,
            x.cos(),
            -24.0 + x * 1e-3,
            x.sqrt(),
        ];
        for v in &values[..layout.width()] {
            buf.extend_from_slice(&f64::to_le_bytes(*v));
        }
    }
    buf
}

/// [`synthetic_with`] the ten columns of every sample.
fn synthetic(n: u64) -> Vec<u8> {
    synthetic_with(n, Layout::default())
}

async fn ranges(store: Arc<dyn Store>) {
    for layout in [Layout::default(), Layout { motor: true }] {
        let n = 2 * CHUNK_ROWS + 100;
        let trace = synthetic_with(n, layout);
        let id = ended_job_with(&*store, &trace, layout, 2).await;
        let shape = store.trace_shape(id).await.expect("len");
        assert_eq!(shape, Some(TraceShape { rows: n, layout }));
        let at = |r: u64| r as usize * layout.row_bytes();
        for (from, len) in [
            (0, n),
            (0, 1),
            (CHUNK_ROWS - 1, 2),
            (CHUNK_ROWS, CHUNK_ROWS),
            (5, 2 * CHUNK_ROWS),
            (n - 3, 10),
            (n, 5),
        ] {
            let got = store.trace_rows(id, from, len).await.expect("rows");
            let want = &trace[at(from.min(n))..at((from + len).min(n))];
            assert_eq!(
                got.as_deref(),
                Some(want),
                "{layout:?}: samples {from}..+{len}"
            );
        }
        assert_eq!(
            store.get_trace(id).await.expect("trace"),
            Some((TraceShape { rows: n, layout }, trace))
        );
    }

    let empty = ended_job(&*store, &[], 2).await;
    assert_eq!(
        store.trace_shape(empty).await.expect("len").map(|s| s.rows),
        Some(0)
    );
    assert_eq!(
        store.trace_rows(empty, 0, CHUNK_ROWS).await.expect("rows"),
        Some(vec![])
    );
    let none = Uuid::new_v4();
    assert_eq!(
        store.trace_shape(none).await.expect("len").map(|s| s.rows),
        None
    );
    assert_eq!(store.trace_rows(none, 0, 1).await.expect("rows"), None);
}

#[tokio::test]
async fn trace_ranges_on_sqlite() {
    with_sqlite_store(ranges).await;
}

#[tokio::test]
async fn trace_ranges_on_postgres() {
    with_pg_store("trace_ranges_on_postgres", ranges).await;
}

#[tokio::test]
async fn a_new_end_replaces_a_longer_trace_whole() {
    // An attempt that stored its trace and was interrupted before its job row leaves pieces
    // behind; the next end of the job must not keep any of them past its own trace's length.
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("s.db");
    let store = SqliteStore::open(&path).await.expect("store");
    let id = Uuid::new_v4();
    store
        .insert_jobs(&[NewJob {
            id,
            name: None,
            scenario: "{}".into(),
            sweep_id: None,
            created_ms: 1,
            limits: seasim_api::Limits::default(),
        }])
        .await
        .expect("insert");
    let end = |trace| Completion {
        status: JobStatus::Succeeded,
        progress: 1.0,
        result: Some("{}"),
        error: None,
        trace: Some(trace),
        layout: Layout::default(),
        finished_ms: 2,
    };
    let long = synthetic(3 * CHUNK_ROWS);
    let short = synthetic(CHUNK_ROWS / 2);
    let first = store
        .claim_next("a", 60_000)
        .await
        .expect("claim")
        .expect("job");
    assert!(store.release(&first.lease).await.expect("release"));
    let second = store
        .claim_next("b", 60_000)
        .await
        .expect("claim")
        .expect("job");
    // The first attempt's end is refused (fenced) and stores nothing.
    assert!(
        !store
            .complete(&first.lease, &end(&long))
            .await
            .expect("end")
    );
    assert_eq!(
        store.trace_shape(id).await.expect("len").map(|s| s.rows),
        None
    );
    {
        use sqlx::{ConnectOptions, Connection};
        let mut conn = sqlx::sqlite::SqliteConnectOptions::new()
            .filename(&path)
            .connect()
            .await
            .expect("open");
        for (idx, piece) in long.chunks(CHUNK_ROWS as usize * ROW_BYTES).enumerate() {
            sqlx::query("INSERT INTO trace_chunks (job_id, idx, samples) VALUES (?, ?, ?)")
                .bind(id.to_string())
                .bind(idx as i64)
                .bind(piece)
                .execute(&mut conn)
                .await
                .expect("leftover piece");
        }
        conn.close().await.expect("close");
    }
    assert_eq!(
        store.trace_shape(id).await.expect("len").map(|s| s.rows),
        Some(3 * CHUNK_ROWS)
    );
    assert!(
        store
            .complete(&second.lease, &end(&short))
            .await
            .expect("end")
    );
    assert_eq!(
        store.get_trace(id).await.expect("trace").map(|(_, t)| t),
        Some(short)
    );
}

#[tokio::test]
async fn a_database_from_before_pieces_keeps_its_traces() {
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("old.db");
    // The schema as migrations 0001 and 0002 left it, with two traces in the old table.
    let old = tempfile::tempdir().expect("dir");
    for (name, sql) in [
        (
            "0001_init.sql",
            include_str!("../migrations/sqlite/0001_init.sql"),
        ),
        (
            "0002_leases.sql",
            include_str!("../migrations/sqlite/0002_leases.sql"),
        ),
    ] {
        std::fs::write(old.path().join(name), sql).expect("write migration");
    }
    let long = synthetic(CHUNK_ROWS * 2 + 7);
    {
        use sqlx::ConnectOptions;
        let mut conn = sqlx::sqlite::SqliteConnectOptions::new()
            .filename(&path)
            .create_if_missing(true)
            .connect()
            .await
            .expect("open");
        sqlx::migrate::Migrator::new(old.path())
            .await
            .expect("migrator")
            .run(&mut conn)
            .await
            .expect("old schema");
        for (id, samples) in [("a", long.as_slice()), ("b", &[][..])] {
            sqlx::query("INSERT INTO traces (job_id, samples) VALUES (?, ?)")
                .bind(Uuid::from_u128(id.as_bytes()[0].into()).to_string())
                .bind(samples)
                .execute(&mut conn)
                .await
                .expect("old trace");
        }
    }
    let store = SqliteStore::open(&path).await.expect("migrated");
    let a = Uuid::from_u128(b'a'.into());
    let b = Uuid::from_u128(b'b'.into());
    assert_eq!(
        store.get_trace(a).await.expect("trace").map(|(_, t)| t),
        Some(long)
    );
    assert_eq!(
        store.trace_shape(b).await.expect("len").map(|s| s.rows),
        Some(0)
    );
}

#[tokio::test]
async fn trace_query_selects_samples_and_names_bad_parameters() {
    let (dir, store) = sqlite_store("s.db").await;
    let n = CHUNK_ROWS + 500;
    let trace = synthetic(n);
    let id = ended_job(&*store, &trace, 2).await;
    let app = spawn_app_on_store(dir, store, |c| c.workers = Some(1)).await;
    let (url, http) = (&app.url, &app.http);
    let get = |q: String| {
        let http = http.clone();
        let url = format!("{url}/v1/jobs/{id}/trace{q}");
        async move {
            let r = http.get(url).send().await.expect("request");
            let status = r.status().as_u16();
            (status, r.text().await.expect("body"))
        }
    };
    let all: Vec<[f64; 10]> = rows(&trace, Layout::default())
        .map(|r| r[..10].try_into().expect("ten"))
        .collect();

    // 2.0 s .. 8.5 s (samples 2000 ..= 8500), every 7th: across a piece boundary (8192).
    let (code, body) = get("?from_s=2&to_s=8.5&every=7".into()).await;
    assert_eq!(code, 200, "{body}");
    let v: Value = serde_json::from_str(&body).expect("json");
    let want: Vec<&[f64; 10]> = all[2000..=8500].iter().step_by(7).collect();
    for (c, name) in seasim_server::trace::COLUMNS.iter().enumerate() {
        let col: Vec<f64> = v[name]
            .as_array()
            .expect("column")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect();
        let exp: Vec<f64> = want.iter().map(|r| r[c]).collect();
        assert_eq!(col, exp, "column {name}");
    }

    let (code, csv) = get("?format=csv&from_s=8&every=100".into()).await;
    assert_eq!(code, 200);
    let lines: Vec<&str> = csv.lines().collect();
    let want: Vec<&[f64; 10]> = all[8000..].iter().step_by(100).collect();
    assert_eq!(lines.len(), 1 + want.len());
    for (line, r) in lines[1..].iter().zip(want) {
        let got: Vec<f64> = line.split(',').map(|x| x.parse().expect("f64")).collect();
        assert_eq!(
            got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            r.map(f64::to_bits)
        );
    }

    // Compressed (as browsers, curl --compressed and httpx ask for it): the whole trace arrives.
    for format in ["json", "csv"] {
        let r = http
            .get(format!("{url}/v1/jobs/{id}/trace?format={format}"))
            .header("accept-encoding", "gzip")
            .send()
            .await
            .expect("request");
        assert_eq!(r.status().as_u16(), 200);
        assert_eq!(r.headers()["content-encoding"], "gzip");
        let gz = r.bytes().await.expect("the whole compressed body");
        let mut text = String::new();
        std::io::Read::read_to_string(&mut flate2::read::GzDecoder::new(&gz[..]), &mut text)
            .expect("gzip");
        let (_, plain) = get(format!("?format={format}")).await;
        assert_eq!(text, plain, "{format}");
    }

    // A range with nothing in it is an empty trace, not an error.
    let (code, body) = get("?from_s=100".into()).await;
    assert_eq!(code, 200);
    let v: Value = serde_json::from_str(&body).expect("json");
    assert_eq!(v["t"].as_array().map(Vec::len), Some(0));

    for (q, field) in [
        ("?every=0", "every"),
        ("?every=-1", "every"),
        ("?from_s=abc", "from_s"),
        ("?to_s=inf", "to_s"),
        ("?from_s=3&to_s=2", "to_s"),
    ] {
        let (code, body) = get(q.into()).await;
        assert_eq!(code, 400, "{q}: {body}");
        let v: Value = serde_json::from_str(&body).expect("json error");
        assert_eq!(v["field"], field, "{q}: {body}");
    }
    app.stop().await;
}
