//! The statements that read the same on both backends, written once over sqlx's [`Database`]:
//! the inserts of jobs, sweeps and searches, the reads of jobs, sweeps and searches, and the
//! searches' own writes. A backend hands its pools to [`Store::pools`](super::Store::pools),
//! and the trait's provided methods run these statements on them ([`shared!`]). The job queue's
//! statements (claims, leases, ends, traces, removals) differ between PostgreSQL (`SKIP LOCKED`,
//! the database's clock, `NOTIFY`) and SQLite (one writer, triggers, chunked traces) and stay
//! with each backend.
//!
//! The statements use `$N` placeholders, which both databases read, and bind the columns that
//! the two store differently through [`Id`] and [`List`].

use super::columns::{Id, List};
use super::{
    ATTEMPT_COLS, AttemptRecord, DESIGNS, DesignRecord, DesignRunRecord, ENDED_SQL, Expired,
    JOB_COLS, JobRecord, JobStatus, MARGINS, MarginRecord, MarginRunRecord, NewJob, NewSearch,
    NewSweep, OWN_JOB_SQL, Rows, SearchEnd, SearchKind, SearchRecord, SearchStatus, SearchTables,
    StoreResult, SweepCounts, SweepPointRecord, SweepRecord, SweepSummary, limits_column,
};
use sqlx::{ColumnIndex, Database, Decode, Encode, Executor, IntoArguments, Pool, Row, Type};
use std::borrow::Borrow;
use uuid::Uuid;

/// A backend's connection pools.
#[derive(Debug, Clone, Copy)]
pub enum Pools<'a> {
    /// PostgreSQL's pool, for reads and writes.
    Postgres(&'a sqlx::PgPool),
    /// SQLite's pool of readers and its pool of the one writing connection.
    Sqlite {
        /// The readers.
        read: &'a sqlx::SqlitePool,
        /// The writer.
        write: &'a sqlx::SqlitePool,
    },
}

/// Run the shared statement `$method($args)` on a store's pools ([`Store::pools`](super::Store::pools)).
macro_rules! shared {
    ($store:expr, $method:ident($($arg:expr),*)) => {
        match $store.pools() {
            $crate::store::shared::Pools::Postgres(pool) => {
                $crate::store::shared::Shared::new(pool, pool).$method($($arg),*).await
            }
            $crate::store::shared::Pools::Sqlite { read, write } => {
                $crate::store::shared::Shared::new(read, write).$method($($arg),*).await
            }
        }
    };
}
pub(crate) use shared;

/// What differs between the backends in the statements written here.
pub(crate) trait Dialect: Database {
    /// Rows per multi-row `INSERT`, so that a statement stays under the database's limit of
    /// parameters (a row has at most 7).
    const ROWS_PER_INSERT: usize;
    /// What a `SELECT` of one row adds to lock it until the transaction ends (nothing where
    /// the one writing connection already serialises writers).
    const LOCK_ROW: &'static str;
    /// The statement that runs `insert`, an `INSERT` of queued jobs: on PostgreSQL it also wakes
    /// idle workers.
    fn insert_jobs_sql(insert: &str) -> String;
}

/// A value of a column that both backends bind and read.
pub(crate) trait Value<DB: Database>:
    for<'q> Encode<'q, DB> + for<'r> Decode<'r, DB> + Type<DB> + Send + Sync
{
}

impl<DB: Database, T> Value<DB> for T where
    T: for<'q> Encode<'q, DB> + for<'r> Decode<'r, DB> + Type<DB> + Send + Sync
{
}

/// The shared statements on one backend's pools: `read` for reads, `write` for writes (the same
/// pool on PostgreSQL).
pub(crate) struct Shared<'a, DB: Database> {
    read: &'a Pool<DB>,
    write: &'a Pool<DB>,
}

/// A row of [`Shared::list_sweeps`]: id, name, axes, creation time, points, points ended.
type SummaryRow = (Id, Option<String>, List<String>, i64, i64, i64);

/// The columns of a search's own row.
const SEARCH_COLS: &str = "name, spec, created_ms, status, ended_ms, error, limits";

/// Each public method is the [`Store`](super::Store) method of its name, which documents it. The
/// bounds say what both backends bind and read: they hold for `Postgres` and `Sqlite`.
impl<'a, DB> Shared<'a, DB>
where
    DB: Dialect,
    for<'c> &'c mut DB::Connection: Executor<'c, Database = DB>,
    for<'q> DB::Arguments<'q>: IntoArguments<'q, DB>,
    for<'c> &'c str: ColumnIndex<DB::Row>,
    usize: ColumnIndex<DB::Row>,
    for<'q> &'q str: Encode<'q, DB> + Type<DB>,
    for<'q> Option<&'q str>: Encode<'q, DB>,
    for<'r> &'r str: Decode<'r, DB>,
    str: Type<DB>,
    Id: Value<DB>,
    Option<Id>: Value<DB>,
    List<String>: Value<DB>,
    List<f64>: Value<DB>,
    i64: Value<DB>,
    f64: Value<DB>,
    bool: Value<DB>,
    String: Value<DB>,
{
    /// The statements on `read` and `write`.
    pub(crate) fn new(read: &'a Pool<DB>, write: &'a Pool<DB>) -> Self {
        Self { read, write }
    }

    pub(crate) async fn insert_sweep(
        &self,
        sweep: &NewSweep,
        points: &[SweepPointRecord],
        jobs: &[NewJob],
    ) -> StoreResult<()> {
        let mut tx = self.write.begin().await?;
        sqlx::query(
            "INSERT INTO sweeps (id, name, spec, axes, created_ms) VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(Id(sweep.id))
        .bind(sweep.name.as_deref())
        .bind(sweep.spec.as_str())
        .bind(List(sweep.axes.clone()))
        .bind(sweep.created_ms)
        .execute(&mut *tx)
        .await?;
        Self::insert_job_rows(&mut tx, jobs).await?;
        for chunk in points.chunks(DB::ROWS_PER_INSERT) {
            let sql = format!(
                "INSERT INTO sweep_points (sweep_id, idx, vals, job_id) {}",
                values_sql(chunk.len(), 4)
            );
            let mut q = sqlx::query(&sql);
            for p in chunk {
                q = q
                    .bind(Id(sweep.id))
                    .bind(p.index)
                    .bind(List(p.values.clone()))
                    .bind(Id(p.job_id));
            }
            q.execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    pub(crate) async fn get_job(&self, id: Uuid) -> StoreResult<Option<JobRecord>> {
        let sql = format!("SELECT {JOB_COLS} FROM jobs WHERE id = $1");
        let row = sqlx::query(&sql)
            .bind(Id(id))
            .fetch_optional(self.read)
            .await?;
        row.as_ref().map(Rows::job).transpose()
    }

    pub(crate) async fn request_cancel(&self, id: Uuid) -> StoreResult<bool> {
        let running = sqlx::query(
            "UPDATE jobs SET cancel_requested = TRUE WHERE id = $1 AND status = 'running' \
             RETURNING id",
        )
        .bind(Id(id))
        .fetch_optional(self.write)
        .await?;
        Ok(running.is_some())
    }

    pub(crate) async fn attempts(&self, id: Uuid) -> StoreResult<Vec<AttemptRecord>> {
        let sql =
            format!("SELECT {ATTEMPT_COLS} FROM job_attempts WHERE job_id = $1 ORDER BY attempt");
        Ok(sqlx::query_as(&sql)
            .bind(Id(id))
            .fetch_all(self.read)
            .await?)
    }

    pub(crate) async fn count_by_status(&self) -> StoreResult<Vec<(JobStatus, i64)>> {
        Ok(
            sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
                .fetch_all(self.read)
                .await?,
        )
    }

    pub(crate) async fn get_sweep(&self, id: Uuid) -> StoreResult<Option<SweepRecord>> {
        let head: Option<(Option<String>, List<String>, i64)> =
            sqlx::query_as("SELECT name, axes, created_ms FROM sweeps WHERE id = $1")
                .bind(Id(id))
                .fetch_optional(self.read)
                .await?;
        let Some((name, List(axes), created_ms)) = head else {
            return Ok(None);
        };
        let points: Vec<(i64, List<f64>, Id)> = sqlx::query_as(
            "SELECT idx, vals, job_id FROM sweep_points WHERE sweep_id = $1 ORDER BY idx",
        )
        .bind(Id(id))
        .fetch_all(self.read)
        .await?;
        Ok(Some(SweepRecord {
            id,
            name,
            axes,
            created_ms,
            points: points
                .into_iter()
                .map(|(index, List(values), Id(job_id))| SweepPointRecord {
                    index,
                    values,
                    job_id,
                })
                .collect(),
        }))
    }

    pub(crate) async fn sweep_counts(&self, id: Uuid) -> StoreResult<Option<SweepCounts>> {
        let head: Option<(Option<String>, List<String>)> =
            sqlx::query_as("SELECT name, axes FROM sweeps WHERE id = $1")
                .bind(Id(id))
                .fetch_optional(self.read)
                .await?;
        let Some((name, List(axes))) = head else {
            return Ok(None);
        };
        let rows: Vec<(JobStatus, i64, i64)> = sqlx::query_as(
            "SELECT j.status, COUNT(*) AS points, COUNT(DISTINCT j.id) AS jobs \
             FROM sweep_points p JOIN jobs j ON j.id = p.job_id WHERE p.sweep_id = $1 \
             GROUP BY j.status",
        )
        .bind(Id(id))
        .fetch_all(self.read)
        .await?;
        Ok(Some(super::sweep_counts(name, axes, rows)))
    }

    pub(crate) async fn list_sweeps(&self, limit: i64) -> StoreResult<Vec<SweepSummary>> {
        let sql = format!(
            "SELECT s.id, s.name, s.axes, s.created_ms, COUNT(*) AS points, \
             SUM(CASE WHEN j.status IN {ENDED_SQL} THEN 1 ELSE 0 END) AS done \
             FROM (SELECT id, name, axes, created_ms FROM sweeps ORDER BY created_ms DESC LIMIT $1) s \
             JOIN sweep_points p ON p.sweep_id = s.id JOIN jobs j ON j.id = p.job_id \
             GROUP BY s.id, s.name, s.axes, s.created_ms ORDER BY s.created_ms DESC"
        );
        let rows: Vec<SummaryRow> = sqlx::query_as(&sql)
            .bind(limit)
            .fetch_all(self.read)
            .await?;
        Ok(rows
            .into_iter()
            .map(
                |(Id(id), name, List(axes), created_ms, points, done)| SweepSummary {
                    id,
                    name,
                    axes,
                    created_ms,
                    points,
                    done,
                },
            )
            .collect())
    }

    pub(crate) async fn ping(&self) -> StoreResult<()> {
        sqlx::query("SELECT 1").execute(self.read).await?;
        Ok(())
    }

    pub(crate) async fn expired(&self, cutoff_ms: i64, limit: i64) -> StoreResult<Expired> {
        let ids = |sql: String| async move {
            let rows: Vec<(Id,)> = sqlx::query_as(&sql)
                .bind(cutoff_ms)
                .bind(limit)
                .fetch_all(self.read)
                .await?;
            StoreResult::Ok(rows.into_iter().map(|(Id(id),)| id).collect())
        };
        let jobs = format!(
            "SELECT id FROM jobs WHERE {OWN_JOB_SQL} AND finished_ms < $1 \
             AND status IN {ENDED_SQL} ORDER BY finished_ms LIMIT $2"
        );
        let sweeps = format!(
            "SELECT id FROM sweeps s WHERE created_ms < $1 AND NOT EXISTS (SELECT 1 FROM jobs j \
             WHERE j.sweep_id = s.id AND (j.status NOT IN {ENDED_SQL} OR j.finished_ms >= $1)) \
             ORDER BY created_ms LIMIT $2"
        );
        Ok(Expired {
            jobs: ids(jobs).await?,
            sweeps: ids(sweeps).await?,
            margins: ids(expired_searches_sql(&MARGINS)).await?,
            designs: ids(expired_searches_sql(&DESIGNS)).await?,
        })
    }

    pub(crate) async fn insert_margin(
        &self,
        margin: &NewSearch,
        run: &MarginRunRecord,
        job: &NewJob,
    ) -> StoreResult<()> {
        let mut tx = self.write.begin().await?;
        Self::insert_search(&mut tx, &MARGINS, margin).await?;
        Self::insert_job_rows(&mut tx, std::slice::from_ref(job)).await?;
        sqlx::query(
            "INSERT INTO margin_runs (margin_id, idx, scale, job_id) VALUES ($1, $2, $3, $4)",
        )
        .bind(Id(margin.id))
        .bind(run.index)
        .bind(run.scale)
        .bind(Id(run.job_id))
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    pub(crate) async fn add_margin_run(
        &self,
        margin: Uuid,
        run: &MarginRunRecord,
        job: &NewJob,
    ) -> StoreResult<bool> {
        // The job first (the run refers to it), then the run: a second process adding the same
        // run waits on the first's key, then finds it taken, and its job goes with its rollback.
        let mut tx = self.write.begin().await?;
        Self::insert_job_rows(&mut tx, std::slice::from_ref(job)).await?;
        let added = sqlx::query(
            "INSERT INTO margin_runs (margin_id, idx, scale, job_id) SELECT $1, $2, $3, $4 \
             WHERE EXISTS (SELECT 1 FROM margins WHERE id = $1 AND status = 'running') \
             ON CONFLICT (margin_id, idx) DO NOTHING RETURNING idx",
        )
        .bind(Id(margin))
        .bind(run.index)
        .bind(run.scale)
        .bind(Id(run.job_id))
        .fetch_optional(&mut *tx)
        .await?
        .is_some();
        if added {
            tx.commit().await?;
        } else {
            tx.rollback().await?;
        }
        Ok(added)
    }

    pub(crate) async fn get_margin(&self, id: Uuid) -> StoreResult<Option<MarginRecord>> {
        let Some(mut search) = self.search_head(&MARGINS, id).await? else {
            return Ok(None);
        };
        search.runs = sqlx::query(
            "SELECT idx, scale, job_id FROM margin_runs WHERE margin_id = $1 ORDER BY idx",
        )
        .bind(Id(id))
        .fetch_all(self.read)
        .await?
        .iter()
        .map(Rows::margin_run)
        .collect::<StoreResult<Vec<_>>>()?;
        Ok(Some(search))
    }

    pub(crate) async fn insert_design(
        &self,
        design: &NewSearch,
        runs: &[DesignRunRecord],
        jobs: &[NewJob],
    ) -> StoreResult<()> {
        let mut tx = self.write.begin().await?;
        Self::insert_search(&mut tx, &DESIGNS, design).await?;
        Self::insert_job_rows(&mut tx, jobs).await?;
        Self::insert_design_rows(&mut tx, design.id, runs).await?;
        tx.commit().await?;
        Ok(())
    }

    pub(crate) async fn add_design_runs(
        &self,
        design: Uuid,
        runs: &[DesignRunRecord],
        jobs: &[NewJob],
    ) -> StoreResult<bool> {
        let Some(first) = runs.first() else {
            return Ok(false);
        };
        // The search's row is locked first ([`Dialect::LOCK_ROW`]): a second process adding the
        // same runs waits, then finds them there, and a cancellation waits for the runs to be
        // stored, so that it sees their jobs and stops them.
        let mut tx = self.write.begin().await?;
        let sql = format!("SELECT status FROM designs WHERE id = $1{}", DB::LOCK_ROW);
        let status: Option<(SearchStatus,)> = sqlx::query_as(&sql)
            .bind(Id(design))
            .fetch_optional(&mut *tx)
            .await?;
        if status.is_none_or(|(s,)| s != SearchStatus::Running) {
            return Ok(false);
        }
        let (taken,): (bool,) = sqlx::query_as(
            "SELECT EXISTS (SELECT 1 FROM design_runs WHERE design_id = $1 AND evaluation >= $2)",
        )
        .bind(Id(design))
        .bind(first.evaluation)
        .fetch_one(&mut *tx)
        .await?;
        if taken {
            return Ok(false);
        }
        Self::insert_job_rows(&mut tx, jobs).await?;
        Self::insert_design_rows(&mut tx, design, runs).await?;
        tx.commit().await?;
        Ok(true)
    }

    pub(crate) async fn get_design(&self, id: Uuid) -> StoreResult<Option<DesignRecord>> {
        let Some(mut search) = self.search_head(&DESIGNS, id).await? else {
            return Ok(None);
        };
        search.runs = sqlx::query(
            "SELECT evaluation, case_idx, job_id, error FROM design_runs WHERE design_id = $1 \
             ORDER BY evaluation, case_idx",
        )
        .bind(Id(id))
        .fetch_all(self.read)
        .await?
        .iter()
        .map(Rows::design_run)
        .collect::<StoreResult<Vec<_>>>()?;
        Ok(Some(search))
    }

    pub(crate) async fn end_search(&self, end: &SearchEnd<'_>) -> StoreResult<bool> {
        let sql = format!(
            "UPDATE {} SET status = $1, error = $2, ended_ms = $3 \
             WHERE id = $4 AND status = 'running' RETURNING id",
            end.kind.tables().table
        );
        let running = sqlx::query(&sql)
            .bind(end.status)
            .bind(end.error)
            .bind(end.ended_ms)
            .bind(Id(end.id))
            .fetch_optional(self.write)
            .await?;
        Ok(running.is_some())
    }

    pub(crate) async fn search_of_job(
        &self,
        kind: SearchKind,
        job: Uuid,
    ) -> StoreResult<Option<Uuid>> {
        let t = kind.tables();
        let sql = format!("SELECT {} FROM {} WHERE job_id = $1", t.key, t.runs);
        let row: Option<(Id,)> = sqlx::query_as(&sql)
            .bind(Id(job))
            .fetch_optional(self.read)
            .await?;
        Ok(row.map(|(Id(id),)| id))
    }

    pub(crate) async fn running_searches(
        &self,
        kind: SearchKind,
        limit: i64,
    ) -> StoreResult<Vec<Uuid>> {
        let sql = format!(
            "SELECT id FROM {} WHERE status = 'running' ORDER BY created_ms LIMIT $1",
            kind.tables().table
        );
        let rows: Vec<(Id,)> = sqlx::query_as(&sql)
            .bind(limit)
            .fetch_all(self.read)
            .await?;
        Ok(rows.into_iter().map(|(Id(id),)| id).collect())
    }

    pub(crate) async fn recent_searches(
        &self,
        kind: SearchKind,
        limit: i64,
    ) -> StoreResult<Vec<SearchRecord<()>>> {
        let sql = format!(
            "SELECT id, {SEARCH_COLS} FROM {} ORDER BY created_ms DESC LIMIT $1",
            kind.tables().table
        );
        let rows = sqlx::query(&sql).bind(limit).fetch_all(self.read).await?;
        rows.iter()
            .map(|row| Rows::search(row, row.try_get::<Id, _>("id")?.0))
            .collect()
    }

    /// Insert `jobs` all or none: up to [`Dialect::ROWS_PER_INSERT`] rows are one statement, atomic
    /// by itself (one round trip, without `BEGIN` and `COMMIT`); more rows take one transaction.
    pub(crate) async fn insert_jobs_atomically<J: Borrow<NewJob>>(
        pool: &Pool<DB>,
        jobs: &[J],
    ) -> StoreResult<()> {
        if jobs.len() <= DB::ROWS_PER_INSERT {
            let mut conn = pool.acquire().await?;
            return Self::insert_job_rows(&mut conn, jobs).await;
        }
        let mut tx = pool.begin().await?;
        Self::insert_job_rows(&mut tx, jobs).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Insert queued jobs' rows, [`Dialect::ROWS_PER_INSERT`] to a statement (atomic only within a
    /// statement: callers with more rows hold a transaction).
    async fn insert_job_rows<J: Borrow<NewJob>>(
        conn: &mut DB::Connection,
        jobs: &[J],
    ) -> StoreResult<()> {
        for chunk in jobs.chunks(DB::ROWS_PER_INSERT) {
            let sql = DB::insert_jobs_sql(&format!(
                "INSERT INTO jobs (id, status, name, scenario, sweep_id, created_ms, limits) {}",
                values_sql(chunk.len(), 7)
            ));
            let mut q = sqlx::query(&sql);
            for j in chunk {
                let j: &NewJob = j.borrow();
                q = q
                    .bind(Id(j.id))
                    .bind(JobStatus::Queued)
                    .bind(j.name.as_deref())
                    .bind(j.scenario.as_str())
                    .bind(j.sweep_id.map(Id))
                    .bind(j.created_ms)
                    .bind(limits_column(&j.limits));
            }
            q.execute(&mut *conn).await?;
        }
        Ok(())
    }

    /// Insert a design search's run rows, [`Dialect::ROWS_PER_INSERT`] to a statement.
    async fn insert_design_rows(
        conn: &mut DB::Connection,
        design_id: Uuid,
        runs: &[DesignRunRecord],
    ) -> StoreResult<()> {
        for chunk in runs.chunks(DB::ROWS_PER_INSERT) {
            let sql = format!(
                "INSERT INTO design_runs (design_id, evaluation, case_idx, job_id, error) {}",
                values_sql(chunk.len(), 5)
            );
            let mut q = sqlx::query(&sql);
            for r in chunk {
                q = q
                    .bind(Id(design_id))
                    .bind(r.evaluation)
                    .bind(r.case)
                    .bind(r.job_id.map(Id))
                    .bind(r.error.as_deref());
            }
            q.execute(&mut *conn).await?;
        }
        Ok(())
    }

    /// Insert a search's own row (`running`) into `t`'s table.
    async fn insert_search(
        conn: &mut DB::Connection,
        t: &SearchTables,
        search: &NewSearch,
    ) -> StoreResult<()> {
        let sql = format!(
            "INSERT INTO {} (id, name, spec, created_ms, status, limits) \
             VALUES ($1, $2, $3, $4, $5, $6)",
            t.table
        );
        sqlx::query(&sql)
            .bind(Id(search.id))
            .bind(search.name.as_deref())
            .bind(search.spec.as_str())
            .bind(search.created_ms)
            .bind(SearchStatus::Running)
            .bind(limits_column(&search.limits))
            .execute(&mut *conn)
            .await?;
        Ok(())
    }

    /// The search `id`'s own row, with no runs yet.
    async fn search_head<R: Send>(
        &self,
        t: &SearchTables,
        id: Uuid,
    ) -> StoreResult<Option<SearchRecord<R>>> {
        let sql = format!("SELECT {SEARCH_COLS} FROM {} WHERE id = $1", t.table);
        let row = sqlx::query(&sql)
            .bind(Id(id))
            .fetch_optional(self.read)
            .await?;
        row.map(|row| Rows::search(&row, id)).transpose()
    }
}

/// `VALUES ($1, ..., $cols), ...`: `rows` rows of `cols` placeholders each.
fn values_sql(rows: usize, cols: usize) -> String {
    let row = |r: usize| {
        let marks: Vec<String> = (1..=cols).map(|c| format!("${}", r * cols + c)).collect();
        format!("({})", marks.join(", "))
    };
    let rows: Vec<String> = (0..rows).map(row).collect();
    format!("VALUES {}", rows.join(", "))
}

/// The searches of one kind that retention may remove: ended before `$1`, with every job ended
/// before it, at most `$2`, oldest first.
fn expired_searches_sql(t: &SearchTables) -> String {
    format!(
        "SELECT id FROM {table} m WHERE status <> 'running' AND ended_ms < $1 \
         AND NOT EXISTS (SELECT 1 FROM {runs} r JOIN jobs j ON j.id = r.job_id \
         WHERE r.{key} = m.id AND (j.status NOT IN {ENDED_SQL} OR j.finished_ms >= $1)) \
         ORDER BY ended_ms LIMIT $2",
        table = t.table,
        runs = t.runs,
        key = t.key,
    )
}
