//! The embedded default store: one SQLite file (WAL mode) through sqlx.

use super::columns::Id;
use super::shared::{Dialect, Shared};
use super::{
    Beat, Claimed, Completion, ENDED_SQL, JOB_COLS, JobRecord, Lease, ListFilter, NewJob,
    OWN_JOB_SQL, Pools, Reaped, SearchKind, SearchTables, Store, StoreError, StoreResult,
    TraceShape, now_ms, stored_layout,
};
use crate::trace::CHUNK_ROWS;
use async_trait::async_trait;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{QueryBuilder, Row, Sqlite, SqliteConnection, SqlitePool};
use std::path::Path;
use std::str::FromStr;
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};
use uuid::Uuid;

/// The embedded store's migrations (`server/migrations/sqlite`), compiled in.
static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("migrations/sqlite");

/// Jobs and sweeps in a SQLite file.
///
/// SQLite admits one writer at a time. Writes therefore go through a pool of exactly one
/// connection, where they wait in order on the pool's async semaphore; with several writing
/// connections they would instead collide on the file lock, and a loser sleeps through SQLite's
/// busy-retry schedule (1, 2, 5, 10 ... 100 ms), which is what made submissions slow under load.
/// Reads use their own pool: in WAL mode they never wait for the writer.
///
/// Submissions are committed in groups: each [`Store::insert_jobs`] call hands its rows to one
/// committing task and waits for its commit; the task takes every request that has arrived in the
/// meantime into one transaction. Under a burst of submissions that turns hundreds of
/// transactions into a few, without any caller being answered before its rows are durable.
#[derive(Debug, Clone)]
pub struct SqliteStore {
    path: std::path::PathBuf,
    write: SqlitePool,
    read: SqlitePool,
    inserts: mpsc::Sender<InsertRequest>,
}

/// One caller's jobs, waiting for the group commit.
#[derive(Debug)]
struct InsertRequest {
    jobs: Vec<NewJob>,
    done: oneshot::Sender<StoreResult<()>>,
}

/// Most requests committed together.
const GROUP_MAX: usize = 256;

/// The committing task: one transaction per group of waiting requests. If a group fails, its
/// requests are retried one transaction each, so one request's bad rows fail that request alone.
async fn group_commits(write: SqlitePool, mut rx: mpsc::Receiver<InsertRequest>) {
    let mut group = Vec::with_capacity(GROUP_MAX);
    while rx.recv_many(&mut group, GROUP_MAX).await > 0 {
        let all: Vec<&NewJob> = group.iter().flat_map(|r| r.jobs.iter()).collect();
        match Shared::<Sqlite>::insert_jobs_atomically(&write, &all).await {
            Ok(()) => {
                for req in group.drain(..) {
                    let _ = req.done.send(Ok(()));
                }
            }
            Err(e) if group.len() == 1 => {
                for req in group.drain(..) {
                    let _ = req.done.send(Err(StoreError(e.0.clone())));
                }
            }
            Err(_) => {
                for req in group.drain(..) {
                    let r = Shared::<Sqlite>::insert_jobs_atomically(&write, &req.jobs).await;
                    let _ = req.done.send(r);
                }
            }
        }
    }
}

impl SqliteStore {
    /// Open (creating if needed) the database file at `path`.
    pub async fn open(path: &Path) -> StoreResult<Self> {
        let opts = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))
            .map_err(StoreError::from)?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // WAL + NORMAL: a committed transaction survives a process crash (SIGKILL); only an OS
            // crash or power loss can lose the last commits.
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(10));
        let write = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(opts.clone())
            .await?;
        MIGRATOR.run(&write).await?;
        let read = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(opts.read_only(true))
            .await?;
        let (inserts, rx) = mpsc::channel(GROUP_MAX);
        tokio::spawn(group_commits(write.clone(), rx));
        Ok(Self {
            path: path.to_path_buf(),
            write,
            read,
            inserts,
        })
    }
}

impl Dialect for Sqlite {
    /// A statement stays far under SQLite's limit of 32 766 parameters.
    const ROWS_PER_INSERT: usize = 500;
    const LOCK_ROW: &'static str = "";

    fn insert_jobs_sql(insert: &str) -> String {
        insert.to_string()
    }
}

/// Rows per multi-row statement.
const ROWS_PER_INSERT: usize = <Sqlite as Dialect>::ROWS_PER_INSERT;

/// The `(job id, attempt)` of rows returned by an update of jobs.
fn attempt_keys(rows: &[sqlx::sqlite::SqliteRow]) -> StoreResult<Vec<(String, i64)>> {
    rows.iter()
        .map(|r| Ok((r.try_get("id")?, r.try_get("attempts")?)))
        .collect()
}

/// Close the rows of attempts that ended without storing an end, with `outcome`.
async fn end_attempts(
    conn: &mut SqliteConnection,
    attempts: &[(String, i64)],
    outcome: &str,
) -> StoreResult<()> {
    let now = now_ms();
    for (id, attempt) in attempts {
        sqlx::query(
            "UPDATE job_attempts SET ended_ms = ?, outcome = ? WHERE job_id = ? AND attempt = ?",
        )
        .bind(now)
        .bind(outcome)
        .bind(id)
        .bind(attempt)
        .execute(&mut *conn)
        .await?;
    }
    Ok(())
}

#[async_trait]
impl Store for SqliteStore {
    fn pools(&self) -> Pools<'_> {
        Pools::Sqlite {
            read: &self.read,
            write: &self.write,
        }
    }

    async fn insert_jobs(&self, jobs: &[NewJob]) -> StoreResult<()> {
        let (done, committed) = oneshot::channel();
        let req = InsertRequest {
            jobs: jobs.to_vec(),
            done,
        };
        let gone = || StoreError("the committing task has stopped".into());
        self.inserts.send(req).await.map_err(|_| gone())?;
        committed.await.map_err(|_| gone())?
    }

    async fn get_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<JobRecord>> {
        let mut out = Vec::with_capacity(ids.len());
        // Chunks keep the statement under SQLite's parameter limit.
        for chunk in ids.chunks(500) {
            let marks = vec!["?"; chunk.len()].join(",");
            let sql = format!("SELECT {JOB_COLS} FROM jobs WHERE id IN ({marks})");
            let mut q = sqlx::query(&sql);
            for id in chunk {
                q = q.bind(id.to_string());
            }
            for r in q.fetch_all(&self.read).await? {
                out.push(super::Rows::job(&r)?);
            }
        }
        Ok(out)
    }

    async fn list_jobs(&self, f: &ListFilter) -> StoreResult<(Vec<JobRecord>, i64)> {
        let (where_sql, status) = match f.status {
            Some(s) => ("WHERE status = ?", Some(s.as_str())),
            None => ("", None),
        };
        let sql =
            format!("SELECT {JOB_COLS} FROM jobs {where_sql} ORDER BY seq DESC LIMIT ? OFFSET ?");
        let mut q = sqlx::query(&sql);
        if let Some(s) = status {
            q = q.bind(s);
        }
        let rows = q.bind(f.limit).bind(f.offset).fetch_all(&self.read).await?;
        let jobs = rows
            .iter()
            .map(super::Rows::job)
            .collect::<StoreResult<Vec<_>>>()?;
        let count_sql = format!("SELECT COUNT(*) AS n FROM jobs {where_sql}");
        let mut cq = sqlx::query(&count_sql);
        if let Some(s) = status {
            cq = cq.bind(s);
        }
        let total: i64 = cq.fetch_one(&self.read).await?.try_get("n")?;
        Ok((jobs, total))
    }

    async fn claim_next(&self, worker: &str, lease_ms: i64) -> StoreResult<Option<Claimed>> {
        // One statement (its attempt row comes from a trigger): SQLite serialises writers, so two
        // workers never claim the same row.
        let now = now_ms();
        let row = sqlx::query(&format!(
            "UPDATE jobs SET status = 'running', started_ms = ?, attempts = attempts + 1, \
             lease_worker = ?, lease_expires_ms = ?, cancel_requested = 0, progress = 0 \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1) \
             AND status = 'queued' RETURNING {JOB_COLS}"
        ))
        .bind(now)
        .bind(worker)
        .bind(now + lease_ms)
        .fetch_optional(&self.write)
        .await?;
        super::Rows::claimed(row.as_ref(), worker)
    }

    async fn heartbeat(&self, lease: &Lease, lease_ms: i64, progress: f64) -> StoreResult<Beat> {
        let row = sqlx::query(
            "UPDATE jobs SET lease_expires_ms = ?, progress = ? \
             WHERE id = ? AND attempts = ? AND lease_worker = ? AND status = 'running' \
             RETURNING cancel_requested",
        )
        .bind(now_ms() + lease_ms)
        .bind(progress)
        .bind(lease.job_id.to_string())
        .bind(lease.attempt)
        .bind(&lease.worker)
        .fetch_optional(&self.write)
        .await?;
        super::Rows::beat(row.as_ref())
    }

    async fn complete(&self, lease: &Lease, c: &Completion<'_>) -> StoreResult<bool> {
        // Statements that are each their own transaction, rather than one transaction of more
        // round trips to the connection's thread: the write connection is free for group commits
        // and claims in between. Every one is fenced by the attempt. The trace goes first (any
        // pieces left by an interrupted attempt removed, then the new ones), the job row last, so
        // a job seen ended has its trace; a crash in between leaves the job `running`, to be run
        // again, and its new end replaces the trace (or removes it, for an end without one).
        const HELD: &str = "EXISTS (SELECT 1 FROM jobs WHERE id = ? AND attempts = ? AND lease_worker = ? \
             AND status = 'running')";
        let id = lease.job_id.to_string();
        sqlx::query(&format!(
            "DELETE FROM trace_chunks WHERE job_id = ? AND {HELD}"
        ))
        .bind(&id)
        .bind(&id)
        .bind(lease.attempt)
        .bind(&lease.worker)
        .execute(&self.write)
        .await?;
        if let Some(t) = c.trace {
            // Pieces of CHUNK_ROWS samples (an empty trace is one empty piece), ROWS_PER_INSERT
            // to a statement, each statement fenced.
            let row_bytes = c.layout.row_bytes();
            let pieces: Vec<(i64, &[u8])> = if t.is_empty() {
                vec![(0, t)]
            } else {
                (0..)
                    .zip(t.chunks(CHUNK_ROWS as usize * row_bytes))
                    .collect()
            };
            for group in pieces.chunks(ROWS_PER_INSERT) {
                let mut q = QueryBuilder::<Sqlite>::new(
                    "INSERT INTO trace_chunks (job_id, idx, samples, row_bytes) \
                     SELECT column1, column2, column3, column4 FROM (",
                );
                q.push_values(group, |mut row, (idx, piece)| {
                    row.push_bind(&id)
                        .push_bind(*idx)
                        .push_bind(*piece)
                        .push_bind(row_bytes as i64);
                });
                q.push(") WHERE EXISTS (SELECT 1 FROM jobs WHERE id = ")
                    .push_bind(&id)
                    .push(" AND attempts = ")
                    .push_bind(lease.attempt)
                    .push(" AND lease_worker = ")
                    .push_bind(&lease.worker)
                    .push(" AND status = 'running')");
                q.build().execute(&self.write).await?;
            }
        }
        // The trigger `job_attempt_ended` closes the attempt's row in the same statement.
        let r = sqlx::query(
            "UPDATE jobs SET status = ?, result = ?, error = ?, finished_ms = ?, \
             lease_worker = NULL, lease_expires_ms = NULL, progress = ? \
             WHERE id = ? AND attempts = ? AND lease_worker = ? AND status = 'running'",
        )
        .bind(c.status)
        .bind(c.result)
        .bind(c.error)
        .bind(c.finished_ms)
        .bind(c.progress)
        .bind(&id)
        .bind(lease.attempt)
        .bind(&lease.worker)
        .execute(&self.write)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    async fn release(&self, lease: &Lease) -> StoreResult<bool> {
        let mut tx = self.write.begin().await?;
        let r = sqlx::query(
            "UPDATE jobs SET status = 'queued', lease_worker = NULL, lease_expires_ms = NULL, \
             progress = 0 WHERE id = ? AND attempts = ? AND lease_worker = ? AND status = 'running'",
        )
        .bind(lease.job_id.to_string())
        .bind(lease.attempt)
        .bind(&lease.worker)
        .execute(&mut *tx)
        .await?;
        let held = r.rows_affected() == 1;
        if held {
            end_attempts(
                &mut tx,
                &[(lease.job_id.to_string(), lease.attempt)],
                "released",
            )
            .await?;
        }
        tx.commit().await?;
        Ok(held)
    }

    async fn requeue_running(&self) -> StoreResult<u64> {
        let mut tx = self.write.begin().await?;
        let rows = sqlx::query(
            "UPDATE jobs SET status = 'queued', lease_worker = NULL, lease_expires_ms = NULL, \
             progress = 0 WHERE status = 'running' RETURNING id, attempts",
        )
        .fetch_all(&mut *tx)
        .await?;
        let ended = attempt_keys(&rows)?;
        end_attempts(&mut tx, &ended, "interrupted").await?;
        tx.commit().await?;
        Ok(ended.len() as u64)
    }

    async fn reap_expired(&self) -> StoreResult<Reaped> {
        let now = now_ms();
        let mut tx = self.write.begin().await?;
        let rows = sqlx::query(
            "UPDATE jobs SET \
               status = CASE WHEN cancel_requested THEN 'cancelled' ELSE 'queued' END, \
               finished_ms = CASE WHEN cancel_requested THEN ? ELSE NULL END, \
               lease_worker = NULL, lease_expires_ms = NULL \
             WHERE status = 'running' AND lease_expires_ms < ? RETURNING id, attempts, status",
        )
        .bind(now)
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        let ended = attempt_keys(&rows)?;
        // After the trigger, which marks a cancelled job's attempt `ended`.
        end_attempts(&mut tx, &ended, "expired").await?;
        tx.commit().await?;
        super::Rows::reaped(&rows)
    }

    async fn cancel_queued(&self, id: Uuid, now_ms: i64) -> StoreResult<bool> {
        let r = sqlx::query(
            "UPDATE jobs SET status = 'cancelled', finished_ms = ? WHERE id = ? AND status = 'queued'",
        )
        .bind(now_ms)
        .bind(id.to_string())
        .execute(&self.write)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    async fn trace_shape(&self, id: Uuid) -> StoreResult<Option<TraceShape>> {
        // `length` of a blob reads its size, not its content.
        let (pieces, bytes, row_bytes): (i64, i64, i64) = sqlx::query_as(
            "SELECT COUNT(*), COALESCE(SUM(length(samples)), 0), COALESCE(MAX(row_bytes), 0) \
             FROM trace_chunks WHERE job_id = ?",
        )
        .bind(id.to_string())
        .fetch_one(&self.read)
        .await?;
        if pieces == 0 {
            return Ok(None);
        }
        let layout = stored_layout(row_bytes)?;
        Ok(Some(TraceShape {
            rows: bytes as u64 / layout.row_bytes() as u64,
            layout,
        }))
    }

    async fn trace_rows(&self, id: Uuid, from: u64, n: u64) -> StoreResult<Option<Vec<u8>>> {
        let first = from / CHUNK_ROWS;
        let last = (from + n.max(1) - 1) / CHUNK_ROWS;
        let pieces: Vec<(i64, Vec<u8>, i64)> = sqlx::query_as(
            "SELECT idx, samples, row_bytes FROM trace_chunks \
             WHERE job_id = ? AND idx BETWEEN ? AND ? ORDER BY idx",
        )
        .bind(id.to_string())
        .bind(first as i64)
        .bind(last as i64)
        .fetch_all(&self.read)
        .await?;
        let Some((_, _, row_bytes)) = pieces.first() else {
            // No trace at all, or a range past its end.
            return Ok(self.trace_shape(id).await?.map(|_| Vec::new()));
        };
        let row_bytes = stored_layout(*row_bytes)?.row_bytes();
        let mut skip = (from - first * CHUNK_ROWS) as usize * row_bytes;
        let want = n as usize * row_bytes;
        let mut out = Vec::with_capacity(want.min(pieces.len() * CHUNK_ROWS as usize * row_bytes));
        for (_, piece, _) in &pieces {
            let part = piece.get(skip..).unwrap_or_default();
            skip = skip.saturating_sub(piece.len());
            out.extend_from_slice(&part[..part.len().min(want - out.len())]);
        }
        Ok(Some(out))
    }

    async fn remove_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<Uuid>> {
        let mut removed = Vec::with_capacity(ids.len());
        for chunk in ids.chunks(ROWS_PER_INSERT) {
            let mut tx = self.write.begin().await?;
            let mut q = QueryBuilder::<Sqlite>::new("DELETE FROM jobs WHERE id IN (");
            let mut list = q.separated(", ");
            for id in chunk {
                list.push_bind(id.to_string());
            }
            q.push(format!(
                ") AND {OWN_JOB_SQL} AND status IN {ENDED_SQL} RETURNING id"
            ));
            let gone: Vec<(Id,)> = q.build_query_as().fetch_all(&mut *tx).await?;
            for table in ["trace_chunks", "job_attempts"] {
                if gone.is_empty() {
                    break;
                }
                let mut q =
                    QueryBuilder::<Sqlite>::new(format!("DELETE FROM {table} WHERE job_id IN ("));
                let mut list = q.separated(", ");
                for (id,) in &gone {
                    list.push_bind(*id);
                }
                q.push(")");
                q.build().execute(&mut *tx).await?;
            }
            tx.commit().await?;
            removed.extend(gone.iter().map(|(Id(id),)| *id));
        }
        Ok(removed)
    }

    async fn remove_sweep(&self, id: Uuid) -> StoreResult<Option<Vec<Uuid>>> {
        let sid = id.to_string();
        let mut tx = self.write.begin().await?;
        let (exists, running): (i64, i64) = sqlx::query_as(&format!(
            "SELECT (SELECT COUNT(*) FROM sweeps WHERE id = ?1), \
             (SELECT COUNT(*) FROM jobs WHERE sweep_id = ?1 AND status NOT IN {ENDED_SQL})"
        ))
        .bind(&sid)
        .fetch_one(&mut *tx)
        .await?;
        if exists == 0 || running > 0 {
            return Ok(None);
        }
        for table in ["trace_chunks", "job_attempts"] {
            sqlx::query(&format!(
                "DELETE FROM {table} WHERE job_id IN (SELECT id FROM jobs WHERE sweep_id = ?)"
            ))
            .bind(&sid)
            .execute(&mut *tx)
            .await?;
        }
        sqlx::query("DELETE FROM sweep_points WHERE sweep_id = ?")
            .bind(&sid)
            .execute(&mut *tx)
            .await?;
        let jobs: Vec<(Id,)> = sqlx::query_as("DELETE FROM jobs WHERE sweep_id = ? RETURNING id")
            .bind(&sid)
            .fetch_all(&mut *tx)
            .await?;
        sqlx::query("DELETE FROM sweeps WHERE id = ?")
            .bind(&sid)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(Some(jobs.into_iter().map(|(Id(j),)| j).collect()))
    }

    async fn remove_search(&self, kind: SearchKind, id: Uuid) -> StoreResult<Option<Vec<Uuid>>> {
        let t = kind.tables();
        let sid = id.to_string();
        let SearchTables { table, runs, key } = *t;
        let mut tx = self.write.begin().await?;
        let (ended, open): (i64, i64) = sqlx::query_as(&format!(
            "SELECT (SELECT COUNT(*) FROM {table} WHERE id = ?1 AND status <> 'running'), \
             (SELECT COUNT(*) FROM {runs} r JOIN jobs j ON j.id = r.job_id \
              WHERE r.{key} = ?1 AND j.status NOT IN {ENDED_SQL})"
        ))
        .bind(&sid)
        .fetch_one(&mut *tx)
        .await?;
        if ended == 0 || open > 0 {
            return Ok(None);
        }
        for jobs_table in ["trace_chunks", "job_attempts"] {
            sqlx::query(&format!(
                "DELETE FROM {jobs_table} WHERE job_id IN (SELECT job_id FROM {runs} WHERE {key} = ?)"
            ))
            .bind(&sid)
            .execute(&mut *tx)
            .await?;
        }
        let jobs: Vec<(Id,)> = sqlx::query_as(&format!(
            "DELETE FROM jobs WHERE id IN (SELECT job_id FROM {runs} WHERE {key} = ?) RETURNING id"
        ))
        .bind(&sid)
        .fetch_all(&mut *tx)
        .await?;
        for (sql_table, column) in [(runs, key), (table, "id")] {
            sqlx::query(&format!("DELETE FROM {sql_table} WHERE {column} = ?"))
                .bind(&sid)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(Some(jobs.into_iter().map(|(Id(j),)| j).collect()))
    }

    async fn disk_bytes(&self) -> StoreResult<u64> {
        // The database file and its write-ahead log (freed pages stay in the file for reuse).
        let mut total = 0;
        for suffix in ["", "-wal"] {
            let mut p = self.path.clone().into_os_string();
            p.push(suffix);
            match std::fs::metadata(&p) {
                Ok(m) => total += m.len(),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(StoreError(format!("{}: {e}", self.path.display()))),
            }
        }
        Ok(total)
    }
}
