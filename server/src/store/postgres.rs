//! The team store: PostgreSQL, shared by any number of API and worker processes on any number of
//! machines.
//!
//! Claims take the oldest queued job with `FOR UPDATE SKIP LOCKED`, so concurrent workers never
//! wait on each other's row locks. Lease times are read off the database's clock
//! ([`DB_NOW_MS`]), so hosts whose clocks disagree still agree on when a lease expires. Every
//! change a waiting process must hear of is announced with `pg_notify` in the statement that makes
//! it, so the notification is delivered exactly when the change commits:
//!
//! - [`JOBS_CHANNEL`]: jobs were queued (idle workers wake and claim);
//! - [`LIVE_CHANNEL`]: a job ended ([`LiveNote::ended`]), and, from workers, batches of a running
//!   job's live messages (the relay's).
//!
//! Submissions commit durably: a `202` means the job survives a crash of the database. The writes
//! of attempts commit asynchronously (`synchronous_commit = off`), so a worker does not wait for
//! a WAL flush between two jobs. A database crash can lose their last fraction of a second, which
//! only rewinds jobs: a lost claim leaves its job queued (to be claimed again, by the same attempt
//! number but another lease), a lost end leaves it running until its lease expires and it runs
//! again. Every write of an attempt is fenced by its attempt number *and* its worker id, so an
//! attempt whose claim was lost cannot write over the attempt that replaced it, and each job's end
//! is still recorded once.

use super::shared::{Dialect, Shared};
use super::{
    Beat, Claimed, Completion, ENDED_SQL, JOB_COLS, JobRecord, JobStatus, Lease, ListFilter,
    NewJob, OWN_JOB_SQL, Pools, Reaped, SearchKind, SearchStatus, SearchTables, Store, StoreError,
    StoreResult, TraceShape, stored_layout,
};
use async_trait::async_trait;
use seasim_api::LiveMsg;
use serde::{Deserialize, Serialize};
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::{PgPool, Postgres, Row};
use std::str::FromStr;
use std::time::Duration;
use uuid::Uuid;

/// The PostgreSQL migrations (`server/migrations/postgres`), compiled in.
static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("migrations/postgres");

/// Channel on which an insert of queued jobs (or a lease given back) wakes idle workers.
pub const JOBS_CHANNEL: &str = "seasim_jobs";
/// Channel of [`LiveNote`]s: job ends and relayed live messages.
pub const LIVE_CHANNEL: &str = "seasim_live";
/// The database's clock in ms since the Unix epoch, as SQL.
const DB_NOW_MS: &str = "(extract(epoch FROM clock_timestamp()) * 1000)::bigint";

/// One notification on [`LIVE_CHANNEL`]. PostgreSQL limits a payload to 8000 bytes; the relay
/// keeps every note under its payload budget.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LiveNote {
    /// The job.
    pub job: Uuid,
    /// The process that sent it (a process ignores its own notes: its hub already has them).
    pub from: Uuid,
    /// The job has ended; its end is stored (read it back for the final message).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub ended: bool,
    /// Live messages of a running job, oldest first.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub msgs: Vec<LiveMsg>,
}

/// Jobs and sweeps in PostgreSQL.
#[derive(Debug, Clone)]
pub struct PgStore {
    pool: PgPool,
    /// For the writes of attempts (claims, heartbeats, ends, releases, reaping), which commit
    /// without waiting for the WAL flush: see the module docs.
    attempts_pool: PgPool,
    /// This process's id in [`LiveNote::from`].
    origin: Uuid,
}

/// Inserts of queued jobs announce them on [`JOBS_CHANNEL`] in the same statement (delivered when
/// the caller's transaction commits).
impl Dialect for Postgres {
    /// A statement stays under PostgreSQL's limit of 65 535 parameters.
    const ROWS_PER_INSERT: usize = 1000;
    const LOCK_ROW: &'static str = " FOR UPDATE";

    fn insert_jobs_sql(insert: &str) -> String {
        format!(
            "WITH ins AS ({insert} RETURNING 1) \
             SELECT pg_notify('{JOBS_CHANNEL}', '') WHERE EXISTS (SELECT 1 FROM ins)"
        )
    }
}

impl PgStore {
    /// Connect to `url` (`postgres://...`) and bring the schema up to date.
    pub async fn connect(url: &str) -> StoreResult<Self> {
        let opts = PgConnectOptions::from_str(url)?.application_name("seasim-server");
        let pool = PgPoolOptions::new()
            .max_connections(16)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(opts.clone())
            .await?;
        MIGRATOR.run(&pool).await?;
        let attempts_pool = PgPoolOptions::new()
            .max_connections(8)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(opts.options([("synchronous_commit", "off")]))
            .await?;
        Ok(Self {
            pool,
            attempts_pool,
            origin: Uuid::new_v4(),
        })
    }

    /// The connection pool (for listeners and the relay).
    pub fn pool(&self) -> &PgPool {
        &self.pool
    }

    /// This process's id in [`LiveNote::from`].
    pub fn origin(&self) -> Uuid {
        self.origin
    }

    /// The payload of a note that `job` has ended.
    fn ended_note(&self, job: Uuid) -> StoreResult<String> {
        serde_json::to_string(&LiveNote {
            job,
            from: self.origin,
            ended: true,
            msgs: Vec::new(),
        })
        .map_err(|e| StoreError(e.to_string()))
    }

    /// Send `payload` on `channel` now.
    pub async fn notify(&self, channel: &str, payload: &str) -> StoreResult<()> {
        sqlx::query("SELECT pg_notify($1, $2)")
            .bind(channel)
            .bind(payload)
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}

#[async_trait]
impl Store for PgStore {
    fn pools(&self) -> Pools<'_> {
        Pools::Postgres(&self.pool)
    }

    async fn insert_jobs(&self, jobs: &[NewJob]) -> StoreResult<()> {
        Shared::<Postgres>::insert_jobs_atomically(&self.pool, jobs).await
    }

    async fn get_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<JobRecord>> {
        sqlx::query(&format!("SELECT {JOB_COLS} FROM jobs WHERE id = ANY($1)"))
            .bind(ids)
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(super::Rows::job)
            .collect()
    }

    async fn list_jobs(&self, f: &ListFilter) -> StoreResult<(Vec<JobRecord>, i64)> {
        let status = f.status.map(JobStatus::as_str);
        let rows = sqlx::query(&format!(
            "SELECT {JOB_COLS} FROM jobs WHERE ($1::text IS NULL OR status = $1) \
             ORDER BY seq DESC LIMIT $2 OFFSET $3"
        ))
        .bind(status)
        .bind(f.limit)
        .bind(f.offset)
        .fetch_all(&self.pool)
        .await?;
        let jobs = rows
            .iter()
            .map(super::Rows::job)
            .collect::<StoreResult<Vec<_>>>()?;
        let total: i64 =
            sqlx::query("SELECT COUNT(*) AS n FROM jobs WHERE ($1::text IS NULL OR status = $1)")
                .bind(status)
                .fetch_one(&self.pool)
                .await?
                .try_get("n")?;
        Ok((jobs, total))
    }

    async fn claim_next(&self, worker: &str, lease_ms: i64) -> StoreResult<Option<Claimed>> {
        // One statement: the row lock taken by the inner SELECT holds until it commits, and
        // SKIP LOCKED lets another worker take the next row meanwhile instead of waiting.
        let row = sqlx::query(&format!(
            "WITH next AS ( \
               SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1 \
               FOR UPDATE SKIP LOCKED \
             ), claimed AS ( \
               UPDATE jobs j SET status = 'running', started_ms = {DB_NOW_MS}, \
                 attempts = j.attempts + 1, lease_worker = $1, \
                 lease_expires_ms = {DB_NOW_MS} + $2, cancel_requested = FALSE, progress = 0 \
               FROM next WHERE j.seq = next.seq RETURNING j.* \
             ), attempt AS ( \
               INSERT INTO job_attempts (job_id, attempt, worker_id, started_ms, outcome) \
               SELECT id, attempts, $1, started_ms, 'running' FROM claimed \
             ) \
             SELECT {JOB_COLS} FROM claimed"
        ))
        .bind(worker)
        .bind(lease_ms)
        .fetch_optional(&self.attempts_pool)
        .await?;
        super::Rows::claimed(row.as_ref(), worker)
    }

    async fn heartbeat(&self, lease: &Lease, lease_ms: i64, progress: f64) -> StoreResult<Beat> {
        let row = sqlx::query(&format!(
            "UPDATE jobs SET lease_expires_ms = {DB_NOW_MS} + $1, progress = $2 \
             WHERE id = $3 AND attempts = $4 AND lease_worker = $5 AND status = 'running' \
             RETURNING cancel_requested"
        ))
        .bind(lease_ms)
        .bind(progress)
        .bind(lease.job_id)
        .bind(lease.attempt)
        .bind(&lease.worker)
        .fetch_optional(&self.attempts_pool)
        .await?;
        super::Rows::beat(row.as_ref())
    }

    async fn complete(&self, lease: &Lease, c: &Completion<'_>) -> StoreResult<bool> {
        // One statement, atomic by itself: the fenced update of the job, the trace, the attempt's
        // row and the note that the job ended take effect together or not at all.
        let row = sqlx::query(
            "WITH done AS ( \
               UPDATE jobs SET status = $3, result = $4, error = $5, finished_ms = $6, \
                 lease_worker = NULL, lease_expires_ms = NULL, progress = $12 \
               WHERE id = $1 AND attempts = $2 AND lease_worker = $10 AND status = 'running' \
               RETURNING id \
             ), attempt AS ( \
               UPDATE job_attempts SET ended_ms = $6, outcome = 'ended' \
               WHERE job_id = $1 AND attempt = $2 AND EXISTS (SELECT 1 FROM done) \
             ), put AS ( \
               INSERT INTO traces (job_id, samples, row_bytes) SELECT id, $7, $11 FROM done \
               WHERE $7 IS NOT NULL \
               ON CONFLICT (job_id) DO UPDATE SET samples = EXCLUDED.samples, \
                 row_bytes = EXCLUDED.row_bytes \
             ), gone AS ( \
               DELETE FROM traces WHERE job_id IN (SELECT id FROM done) AND $7 IS NULL \
             ), note AS ( \
               SELECT pg_notify($8, $9) FROM done \
             ) \
             SELECT (SELECT count(*) FROM done) AS n, (SELECT count(*) FROM note) AS notes",
        )
        .bind(lease.job_id)
        .bind(lease.attempt)
        .bind(c.status)
        .bind(c.result)
        .bind(c.error)
        .bind(c.finished_ms)
        .bind(c.trace)
        .bind(LIVE_CHANNEL)
        .bind(self.ended_note(lease.job_id)?)
        .bind(&lease.worker)
        .bind(c.layout.row_bytes() as i32)
        .bind(c.progress)
        .fetch_one(&self.attempts_pool)
        .await?;
        Ok(row.try_get::<i64, _>("n")? == 1)
    }

    async fn release(&self, lease: &Lease) -> StoreResult<bool> {
        let row = sqlx::query(&format!(
            "WITH r AS ( \
               UPDATE jobs SET status = 'queued', lease_worker = NULL, lease_expires_ms = NULL, \
                 progress = 0 \
               WHERE id = $1 AND attempts = $2 AND lease_worker = $4 AND status = 'running' \
               RETURNING id \
             ), attempt AS ( \
               UPDATE job_attempts SET ended_ms = {DB_NOW_MS}, outcome = 'released' \
               WHERE job_id = $1 AND attempt = $2 AND EXISTS (SELECT 1 FROM r) \
             ), wake AS (SELECT pg_notify($3, '') FROM r) \
             SELECT (SELECT count(*) FROM r) AS n, (SELECT count(*) FROM wake) AS woken"
        ))
        .bind(lease.job_id)
        .bind(lease.attempt)
        .bind(JOBS_CHANNEL)
        .bind(&lease.worker)
        .fetch_one(&self.attempts_pool)
        .await?;
        Ok(row.try_get::<i64, _>("n")? == 1)
    }

    async fn requeue_running(&self) -> StoreResult<u64> {
        // A shared store's running jobs may be running elsewhere right now: they come back only
        // through their leases.
        Ok(0)
    }

    async fn reap_expired(&self) -> StoreResult<Reaped> {
        let rows = sqlx::query(&format!(
            "WITH expired AS ( \
               SELECT id, attempts FROM jobs \
               WHERE status = 'running' AND lease_expires_ms < {DB_NOW_MS} \
               FOR UPDATE SKIP LOCKED \
             ), reaped AS ( \
               UPDATE jobs j SET \
                 status = CASE WHEN j.cancel_requested THEN 'cancelled' ELSE 'queued' END, \
                 finished_ms = CASE WHEN j.cancel_requested THEN {DB_NOW_MS} END, \
                 lease_worker = NULL, lease_expires_ms = NULL \
               FROM expired e WHERE j.id = e.id RETURNING j.id, j.status, e.attempts \
             ), attempt AS ( \
               UPDATE job_attempts a SET ended_ms = {DB_NOW_MS}, outcome = 'expired' \
               FROM reaped r WHERE a.job_id = r.id AND a.attempt = r.attempts \
             ), ended AS ( \
               SELECT pg_notify($1, json_build_object('job', id, 'from', $3::uuid, \
                 'ended', true)::text) FROM reaped WHERE status = 'cancelled' \
             ), wake AS ( \
               SELECT pg_notify($2, '') FROM reaped WHERE status = 'queued' \
             ) \
             SELECT status, (SELECT count(*) FROM ended) AS notes, \
               (SELECT count(*) FROM wake) AS woken FROM reaped"
        ))
        .bind(LIVE_CHANNEL)
        .bind(JOBS_CHANNEL)
        .bind(self.origin)
        .fetch_all(&self.attempts_pool)
        .await?;
        super::Rows::reaped(&rows)
    }

    async fn cancel_queued(&self, id: Uuid, now_ms: i64) -> StoreResult<bool> {
        let row = sqlx::query(
            "WITH c AS ( \
               UPDATE jobs SET status = 'cancelled', finished_ms = $2 \
               WHERE id = $1 AND status = 'queued' RETURNING id \
             ), note AS (SELECT pg_notify($3, $4) FROM c) \
             SELECT (SELECT count(*) FROM c) AS n, (SELECT count(*) FROM note) AS notes",
        )
        .bind(id)
        .bind(now_ms)
        .bind(LIVE_CHANNEL)
        .bind(self.ended_note(id)?)
        .fetch_one(&self.pool)
        .await?;
        Ok(row.try_get::<i64, _>("n")? == 1)
    }

    async fn trace_shape(&self, id: Uuid) -> StoreResult<Option<TraceShape>> {
        // The length of an out-of-line value is read from its pointer, without fetching it.
        let row = sqlx::query(
            "SELECT octet_length(samples) AS n, row_bytes FROM traces WHERE job_id = $1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        let layout = stored_layout(row.try_get::<i32, _>("row_bytes")?.into())?;
        let bytes = row.try_get::<i32, _>("n")?;
        Ok(Some(TraceShape {
            rows: bytes as u64 / layout.row_bytes() as u64,
            layout,
        }))
    }

    async fn trace_rows(&self, id: Uuid, from: u64, n: u64) -> StoreResult<Option<Vec<u8>>> {
        // `STORAGE EXTERNAL` (uncompressed, migration 0003): a substring fetches only the TOAST
        // chunks it covers. A bytea is at most 1 GiB, so the offsets fit an int4; rows past the
        // end are clamped to it.
        let rows = |r: u64| {
            i32::try_from(r)
                .map_err(|_| StoreError(format!("trace offset of {r} samples is out of range")))
        };
        let row = sqlx::query(
            "SELECT substring(samples FROM (LEAST($2::bigint * row_bytes, 2147483646) + 1)::int \
             FOR LEAST($3::bigint * row_bytes, 2147483647)::int) AS part \
             FROM traces WHERE job_id = $1",
        )
        .bind(id)
        .bind(rows(from)?)
        .bind(rows(n)?)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|r| r.try_get("part")).transpose()?)
    }

    async fn remove_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<Uuid>> {
        // The rows that refer to a job go first (foreign keys); an ended job changes no more, so
        // the jobs picked at the start are still removable at the end.
        let mut tx = self.pool.begin().await?;
        let gone: Vec<(Uuid,)> = sqlx::query_as(&format!(
            "SELECT id FROM jobs WHERE id = ANY($1) AND {OWN_JOB_SQL} \
             AND status IN {ENDED_SQL} FOR UPDATE"
        ))
        .bind(ids)
        .fetch_all(&mut *tx)
        .await?;
        let gone: Vec<Uuid> = gone.into_iter().map(|(id,)| id).collect();
        for sql in [
            "DELETE FROM traces WHERE job_id = ANY($1)",
            "DELETE FROM job_attempts WHERE job_id = ANY($1)",
            "DELETE FROM jobs WHERE id = ANY($1)",
        ] {
            sqlx::query(sql)
                .bind(gone.as_slice())
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(gone)
    }

    async fn remove_sweep(&self, id: Uuid) -> StoreResult<Option<Vec<Uuid>>> {
        let mut tx = self.pool.begin().await?;
        let (exists, running): (bool, i64) = sqlx::query_as(&format!(
            "SELECT EXISTS (SELECT 1 FROM sweeps WHERE id = $1), \
             (SELECT COUNT(*) FROM jobs WHERE sweep_id = $1 AND status NOT IN {ENDED_SQL})"
        ))
        .bind(id)
        .fetch_one(&mut *tx)
        .await?;
        if !exists || running > 0 {
            return Ok(None);
        }
        let jobs: Vec<(Uuid,)> = sqlx::query_as("SELECT id FROM jobs WHERE sweep_id = $1")
            .bind(id)
            .fetch_all(&mut *tx)
            .await?;
        let jobs: Vec<Uuid> = jobs.into_iter().map(|(j,)| j).collect();
        // The rows that refer to others go first (foreign keys). The last statement says whether
        // this call removed the sweep: a concurrent removal waits on its row, then finds it gone.
        let mut removed = false;
        for (sql, by_job) in [
            ("DELETE FROM traces WHERE job_id = ANY($1)", true),
            ("DELETE FROM job_attempts WHERE job_id = ANY($1)", true),
            ("DELETE FROM sweep_points WHERE sweep_id = $1", false),
            ("DELETE FROM jobs WHERE id = ANY($1)", true),
            ("DELETE FROM sweeps WHERE id = $1", false),
        ] {
            let q = sqlx::query(sql);
            let q = if by_job {
                q.bind(jobs.as_slice())
            } else {
                q.bind(id)
            };
            removed = q.execute(&mut *tx).await?.rows_affected() == 1;
        }
        tx.commit().await?;
        Ok(removed.then_some(jobs))
    }

    async fn remove_search(&self, kind: SearchKind, id: Uuid) -> StoreResult<Option<Vec<Uuid>>> {
        let t = kind.tables();
        let SearchTables { table, runs, key } = *t;
        let mut tx = self.pool.begin().await?;
        // The search's row is locked first, so a concurrent removal waits, then finds it gone.
        let ended: Option<(SearchStatus,)> = sqlx::query_as(&format!(
            "SELECT status FROM {table} WHERE id = $1 FOR UPDATE"
        ))
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?;
        if ended.is_none_or(|(s,)| s == SearchStatus::Running) {
            return Ok(None);
        }
        let jobs: Vec<(Uuid, JobStatus)> = sqlx::query_as(&format!(
            "SELECT j.id, j.status FROM {runs} r JOIN jobs j ON j.id = r.job_id WHERE r.{key} = $1"
        ))
        .bind(id)
        .fetch_all(&mut *tx)
        .await?;
        for (_, s) in &jobs {
            if !s.is_final() {
                return Ok(None);
            }
        }
        let jobs: Vec<Uuid> = jobs.into_iter().map(|(j, _)| j).collect();
        // The rows that refer to others go first (foreign keys).
        for (sql, by_job) in [
            (
                "DELETE FROM traces WHERE job_id = ANY($1)".to_string(),
                true,
            ),
            (
                "DELETE FROM job_attempts WHERE job_id = ANY($1)".to_string(),
                true,
            ),
            (format!("DELETE FROM {runs} WHERE {key} = $1"), false),
            ("DELETE FROM jobs WHERE id = ANY($1)".to_string(), true),
            (format!("DELETE FROM {table} WHERE id = $1"), false),
        ] {
            let q = sqlx::query(&sql);
            let q = if by_job {
                q.bind(jobs.as_slice())
            } else {
                q.bind(id)
            };
            q.execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(Some(jobs))
    }

    async fn disk_bytes(&self) -> StoreResult<u64> {
        let (bytes,): (i64,) = sqlx::query_as("SELECT pg_database_size(current_database())")
            .fetch_one(&self.pool)
            .await?;
        Ok(bytes as u64)
    }
}
