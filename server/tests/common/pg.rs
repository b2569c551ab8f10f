//! PostgreSQL for tests: a database of its own per test, created on the server named by
//! `SEASIM_TEST_DATABASE_URL` (`.ci/run` sets it) and dropped when the test ends.

use sqlx::Connection;
use std::future::Future;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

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

/// Stop `server` (an embedded-store process) at a moment when `count_sql`, a `SELECT count(*)`
/// over its database file `db`, gives `n`; then `SIGKILL` it and reap it. What the count names
/// (jobs running, say) provably dies in the middle of its run.
pub async fn kill_when_count(server: Proc, db: &std::path::Path, count_sql: &str, n: i64) {
    let pool = sqlite_reader(db).await;
    server
        .stop_when(|| async {
            sqlx::query_scalar::<_, i64>(count_sql)
                .fetch_one(&pool)
                .await
                .ok()
                .filter(|&c| c == n)
        })
        .await;
    pool.close().await;
    server.signal("KILL");
    server.wait();
}

/// A `seasim-server` process, killed when dropped.
pub struct Proc {
    pub child: Child,
    /// Its base URL, from its first stdout line.
    pub url: String,
}

impl Proc {
    /// Start the server binary with `args` on loopback port 0.
    pub fn start(args: &[&str]) -> Self {
        use std::io::{BufRead, BufReader};
        let mut child = Command::new(env!("CARGO_BIN_EXE_seasim-server"))
            .args(["--addr", "127.0.0.1:0"])
            .args(args)
            .env("RUST_LOG", "error")
            .env_remove("DATABASE_URL")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("server starts");
        let stdout = child.stdout.take().expect("stdout");
        let mut out = BufReader::new(stdout);
        let mut line = String::new();
        out.read_line(&mut line).expect("address line");
        // Keep the pipe open (and drained) for the process's life.
        std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
        let url = line
            .trim()
            .strip_prefix("seasim-server listening on ")
            .unwrap_or_else(|| panic!("address line, got {line:?}"))
            .to_string();
        Self { child, url }
    }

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
                t.elapsed() < Duration::from_secs(120),
                "the process never stopped in the state the test needs"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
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

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
