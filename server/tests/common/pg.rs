//! PostgreSQL for tests: a database of its own per test, created on the server named by
//! `SEASIM_TEST_DATABASE_URL` (`.ci/run` sets it) and dropped when the test ends.

use seasim_server::store::Store;
use seasim_server::store::postgres::PgStore;
use sqlx::Connection;
use std::future::Future;
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use super::server_process::Proc;

/// Leases short enough for a test: a dead worker's job is back in the queue within 2.5 s.
pub const LEASE_S: &str = "2";

/// How long a stopped process's last statements are given to land in the store before the store is
/// read: a commit it sent just before `SIGSTOP` is applied by the database server, not by it.
const SETTLE: Duration = Duration::from_millis(250);

/// A database made for one test; dropped with it.
pub struct TestDb {
    /// `postgres://.../<name>`.
    pub url: String,
    admin: String,
    name: String,
}

/// The admin URL, or `None` (with a note on stderr) when PostgreSQL tests are not enabled here.
/// Under CI they always are: a missing URL fails the test.
pub fn admin_url(test: &str) -> Option<String> {
    match std::env::var("SEASIM_TEST_DATABASE_URL") {
        Ok(u) if !u.is_empty() => Some(u),
        _ if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") => {
            panic!("CI must set SEASIM_TEST_DATABASE_URL (see .ci/run)")
        }
        _ => {
            eprintln!(
                "{test}: skipped (set SEASIM_TEST_DATABASE_URL=postgres://... to run the PostgreSQL tests)"
            );
            None
        }
    }
}

impl TestDb {
    /// Create a fresh database, or `None` when PostgreSQL tests are not enabled.
    pub async fn create(test: &str) -> Option<Self> {
        let admin = admin_url(test)?;
        let name = format!("seasim_test_{}", uuid::Uuid::new_v4().simple());
        let mut conn = sqlx::PgConnection::connect(&admin)
            .await
            .expect("connect to the admin database");
        sqlx::query(&format!("CREATE DATABASE {name}"))
            .execute(&mut conn)
            .await
            .expect("create the test database");
        let base = admin
            .rsplit_once('/')
            .map_or(admin.as_str(), |(b, _)| b)
            .to_string();
        Some(Self {
            url: format!("{base}/{name}"),
            admin,
            name,
        })
    }

    /// A connection pool on the test database.
    pub async fn pool(&self) -> sqlx::PgPool {
        sqlx::PgPool::connect(&self.url).await.expect("connect")
    }

    /// A `--role api` process on this database, with leases of [`LEASE_S`].
    pub fn api(&self) -> Proc {
        Proc::start(&[
            "--role",
            "api",
            "--database-url",
            &self.url,
            "--lease-s",
            LEASE_S,
        ])
        .expect("server starts")
    }

    /// A `--role worker` process of `workers` workers on this database, with leases of
    /// [`LEASE_S`].
    pub fn worker(&self, workers: &str) -> Proc {
        Proc::start(&[
            "--role",
            "worker",
            "--workers",
            workers,
            "--database-url",
            &self.url,
            "--lease-s",
            LEASE_S,
        ])
        .expect("server starts")
    }
}

/// Run `check` on a PostgreSQL store in a database of its own for `test`, dropped after it; a
/// no-op (with a note) when PostgreSQL tests are not enabled.
pub async fn with_pg_store<F: Future<Output = ()>>(
    test: &str,
    check: impl FnOnce(Arc<dyn Store>) -> F,
) {
    let Some(db) = TestDb::create(test).await else {
        return;
    };
    let store = PgStore::connect(&db.url).await.expect("store");
    check(Arc::new(store)).await;
}

/// Stop the worker process `worker` at a moment when `count_sql`, a `SELECT count(*)` over the
/// database `db` whose `$1` is bound to the worker's id prefix, gives `n`; then `SIGKILL` it.
/// What the count names (its jobs running, say) provably dies in the middle of its run.
pub async fn kill_worker_when_count(worker: &Proc, db: &TestDb, count_sql: &str, n: i64) {
    let pool = db.pool().await;
    let prefix = worker.worker_prefix();
    worker
        .stop_when_count(n, || {
            sqlx::query_scalar::<_, i64>(count_sql)
                .bind(&prefix)
                .fetch_one(&pool)
        })
        .await;
    pool.close().await;
    worker.signal("KILL");
}

impl Drop for TestDb {
    fn drop(&mut self) {
        let (admin, name) = (self.admin.clone(), self.name.clone());
        // Drop runs inside the test's runtime: do the async work on a thread of its own.
        let _ = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .expect("runtime");
            rt.block_on(async {
                if let Ok(mut c) = sqlx::PgConnection::connect(&admin).await {
                    let _ = sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
                        .execute(&mut c)
                        .await;
                }
            });
        })
        .join();
    }
}

/// A read-only pool on the embedded store's database file of a running (or stopped) server, for
/// tests that check its state from outside. Reads give up after a second, so that a file a
/// stopped process left locked answers "not now" instead of hanging.
pub async fn sqlite_reader(db: &std::path::Path) -> sqlx::SqlitePool {
    let opts = sqlx::sqlite::SqliteConnectOptions::new()
        .filename(db)
        .read_only(true)
        .busy_timeout(Duration::from_secs(1));
    sqlx::SqlitePool::connect_with(opts)
        .await
        .expect("open the database read-only")
}

/// A temporary data directory for `seasim-server` processes on the embedded store, started on it
/// one after another: a test kills one and starts the next on the same data.
pub struct DataDir {
    pub dir: tempfile::TempDir,
    workers: String,
}

impl DataDir {
    /// A fresh data directory for processes of `workers` workers.
    pub fn new(workers: &str) -> Self {
        Self {
            dir: tempfile::tempdir().expect("dir"),
            workers: workers.to_string(),
        }
    }

    /// Start a process on it (`--workers N --data-dir DIR`).
    pub fn start(&self) -> Proc {
        let data = self.dir.path().to_str().expect("utf-8 path");
        Proc::start(&["--workers", &self.workers, "--data-dir", data]).expect("server starts")
    }

    /// Stop `server`, a process on this directory, at a moment when `count_sql`, a
    /// `SELECT count(*)` over its database file, gives `n`; then `SIGKILL` it and reap it. What
    /// the count names (jobs running, say) provably dies in the middle of its run.
    pub async fn kill_when_count(&self, server: Proc, count_sql: &str, n: i64) {
        let pool = sqlite_reader(&self.dir.path().join("seasim.db")).await;
        server
            .stop_when_count(n, || {
                sqlx::query_scalar::<_, i64>(count_sql).fetch_one(&pool)
            })
            .await;
        pool.close().await;
        server.signal("KILL");
        server.wait();
    }
}

/// What the tests do with a running server process: signal it, stop it in a state they need, ask
/// after it.
impl Proc {
    /// Send a signal (`TERM`, `KILL`, `STOP`, `CONT`).
    pub fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([format!("-{sig}"), self.child.id().to_string()])
            .status()
            .expect("kill runs")
            .success();
        assert!(ok, "kill -{sig}");
    }

    /// Stop the process (`SIGSTOP`) at a moment when `held`, reading the store from outside,
    /// finds the state the test needs, and return what `held` found; the process stays stopped.
    ///
    /// A stopped process writes nothing, so what the test does next (typically `SIGKILL`) hits
    /// exactly the state `held` read: a job it holds is provably unfinished. Reading first and
    /// signalling after would race the process, which may end the job in between. Where `held`
    /// finds nothing, the process runs on (`SIGCONT`) for a moment and is stopped again.
    pub async fn stop_when<T, Fut>(&self, mut held: impl FnMut() -> Fut) -> T
    where
        Fut: Future<Output = Option<T>>,
    {
        let t = Instant::now();
        loop {
            self.signal("STOP");
            tokio::time::sleep(SETTLE).await;
            if let Some(found) = held().await {
                return found;
            }
            self.signal("CONT");
            assert!(
                t.elapsed() < Duration::from_mins(2),
                "the process never stopped in the state the test needs"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Stop the process as [`Proc::stop_when`] does, at a moment when `count`, a count read from
    /// the store, gives `n` (a failed read finds nothing).
    pub async fn stop_when_count<Fut>(&self, n: i64, mut count: impl FnMut() -> Fut)
    where
        Fut: Future<Output = sqlx::Result<i64>>,
    {
        self.stop_when(|| {
            let read = count();
            async move { read.await.ok().filter(|&c| c == n) }
        })
        .await;
    }

    /// Panic, saying how it ended, if the process is no longer running.
    pub fn assert_running(&mut self) {
        if let Ok(Some(status)) = self.child.try_wait() {
            panic!("the process {} has ended: {status}", self.child.id());
        }
    }

    /// Its worker ids' prefix: `host/pid/`.
    pub fn worker_prefix(&self) -> String {
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .map(|h| h.trim().to_string())
            .unwrap_or_default();
        format!("{host}/{}/", self.child.id())
    }

    /// Wait for it to exit (after TERM).
    pub fn wait(mut self) {
        let _ = self.child.wait();
    }
}
