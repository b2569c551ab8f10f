//! Durable storage of jobs, sweeps, results and traces, behind the [`Store`] trait: the embedded
//! SQLite file for one machine ([`sqlite::SqliteStore`]) and PostgreSQL for a team's deployment of
//! API and worker processes on several machines ([`postgres::PgStore`]).
//!
//! The store *is* the queue: a job is durable from the moment `POST /v1/jobs` answers, and workers
//! claim the oldest queued job atomically. A claim is an attempt that holds the job under a
//! [`Lease`]: a worker id, the attempt number (`jobs.attempts` after the claim) and an expiry that
//! the worker's heartbeat extends. Any live process reaps expired leases, putting their jobs back
//! in the queue, so a killed worker's job runs again elsewhere. Every write an attempt makes
//! (heartbeat, end, release) is fenced by its attempt number: once the job has been taken from it,
//! a late write changes nothing, so a result is recorded exactly once. Each attempt leaves a row in
//! `job_attempts` (worker, start, end, outcome) that says who ran what.
//!
//! Each backend's schema is a series of numbered migrations (`server/migrations/<backend>/`), run
//! at start with `sqlx::migrate!`.

mod columns;
pub mod postgres;
pub mod shared;
pub mod sqlite;

use async_trait::async_trait;
use columns::Id;
pub use shared::Pools;
use shared::shared;
use std::collections::HashMap;
use uuid::Uuid;

pub use crate::trace::Layout;

/// A stored trace's size and columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraceShape {
    /// Samples.
    pub rows: u64,
    /// Their columns.
    pub layout: Layout,
}

/// A trace's layout from the row width a store read back.
pub fn stored_layout(row_bytes: i64) -> StoreResult<Layout> {
    usize::try_from(row_bytes)
        .ok()
        .and_then(Layout::from_row_bytes)
        .ok_or_else(|| StoreError(format!("bad trace row width {row_bytes}")))
}

/// A storage failure (the database is unreachable, a row is malformed).
#[derive(Debug, thiserror::Error)]
#[error("store: {0}")]
pub struct StoreError(pub String);

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        StoreError(e.to_string())
    }
}

impl From<sqlx::migrate::MigrateError> for StoreError {
    fn from(e: sqlx::migrate::MigrateError) -> Self {
        StoreError(format!("migrating the schema: {e}"))
    }
}

/// Result of a store call.
pub type StoreResult<T> = Result<T, StoreError>;

/// Milliseconds since the Unix epoch: the clock of every timestamp the server stores.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

pub use seasim_api::JobStatus;
use seasim_api::Limits;
pub use seasim_api::SearchStatus;

/// The ended statuses as an SQL list, for `status IN` (checked against [`JobStatus::is_final`]
/// by a test).
pub const ENDED_SQL: &str = "('succeeded', 'diverged', 'failed', 'cancelled')";

/// The jobs that belong to no sweep, no margin search and no design search, as an SQL condition
/// on `jobs`: only those are removed on their own; the others go with their sweep or search.
pub const OWN_JOB_SQL: &str = "sweep_id IS NULL AND id NOT IN (SELECT job_id FROM margin_runs) \
     AND id NOT IN (SELECT job_id FROM design_runs WHERE job_id IS NOT NULL)";

/// What retention may remove (see [`Store::expired`]).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Expired {
    /// Ended jobs of no sweep and no search.
    pub jobs: Vec<Uuid>,
    /// Sweeps whose jobs have all ended.
    pub sweeps: Vec<Uuid>,
    /// Margin searches that have ended, with all their jobs.
    pub margins: Vec<Uuid>,
    /// Design searches that have ended, with all their jobs.
    pub designs: Vec<Uuid>,
}

impl Expired {
    /// Whether there is nothing to remove.
    pub fn is_empty(&self) -> bool {
        self.lens().iter().all(|n| *n == 0)
    }

    /// The numbers of jobs, sweeps, margin and design searches listed.
    pub fn lens(&self) -> [usize; 4] {
        [
            self.jobs.len(),
            self.sweeps.len(),
            self.margins.len(),
            self.designs.len(),
        ]
    }
}

/// The columns of [`AttemptRecord`], for `SELECT`.
pub const ATTEMPT_COLS: &str = "attempt, worker_id, started_ms, ended_ms, outcome";

/// A job to insert.
#[derive(Debug, Clone)]
pub struct NewJob {
    /// Its id.
    pub id: Uuid,
    /// Label.
    pub name: Option<String>,
    /// The scenario JSON (canonical form of the validated spec).
    pub scenario: String,
    /// The sweep it belongs to.
    pub sweep_id: Option<Uuid>,
    /// Creation time (ms since the Unix epoch).
    pub created_ms: i64,
    /// The limits it was accepted under: it runs under them.
    pub limits: Limits,
}

/// The columns of a job row, for `SELECT` and `RETURNING`.
pub(crate) const JOB_COLS: &str = "seq, id, status, name, scenario, sweep_id, created_ms, \
    started_ms, finished_ms, attempts, result, error, lease_worker, progress, limits";

/// The `limits` column of a job or a search: the limits it was accepted under, as JSON.
pub(crate) fn limits_column(limits: &Limits) -> String {
    serde_json::to_string(limits).unwrap_or_default()
}

/// A `limits` column read back (`None`: stored before the store kept limits).
pub(crate) fn stored_limits(text: Option<&str>) -> StoreResult<Option<Limits>> {
    text.map(|t| serde_json::from_str(t).map_err(|e| StoreError(format!("bad limits {t}: {e}"))))
        .transpose()
}

/// The records of a backend's rows `R` (`PgRow`, `SqliteRow`), read the same way on both: one
/// definition of each row's mapping, whatever the database.
pub(crate) struct Rows<R>(std::marker::PhantomData<R>);

impl<R> Rows<R>
where
    R: sqlx::Row,
    for<'c> &'c str: sqlx::ColumnIndex<R>,
    Id: sqlx::Type<R::Database> + for<'r> sqlx::Decode<'r, R::Database>,
    i64: sqlx::Type<R::Database> + for<'r> sqlx::Decode<'r, R::Database>,
    f64: sqlx::Type<R::Database> + for<'r> sqlx::Decode<'r, R::Database>,
    String: sqlx::Type<R::Database> + for<'r> sqlx::Decode<'r, R::Database>,
    for<'r> &'r str: sqlx::Type<R::Database> + sqlx::Decode<'r, R::Database>,
    JobStatus: sqlx::Type<R::Database> + for<'r> sqlx::Decode<'r, R::Database>,
    SearchStatus: sqlx::Type<R::Database> + for<'r> sqlx::Decode<'r, R::Database>,
{
    /// A job from a row of [`JOB_COLS`].
    pub(crate) fn job(r: &R) -> StoreResult<JobRecord> {
        Ok(JobRecord {
            id: r.try_get::<Id, _>("id")?.0,
            seq: r.try_get("seq")?,
            status: r.try_get("status")?,
            name: r.try_get("name")?,
            scenario: r.try_get("scenario")?,
            sweep_id: r.try_get::<Option<Id>, _>("sweep_id")?.map(|s| s.0),
            created_ms: r.try_get("created_ms")?,
            started_ms: r.try_get("started_ms")?,
            finished_ms: r.try_get("finished_ms")?,
            attempts: r.try_get("attempts")?,
            result: r.try_get("result")?,
            error: r.try_get("error")?,
            worker: r.try_get("lease_worker")?,
            progress: r.try_get("progress")?,
            limits: stored_limits(r.try_get("limits")?)?,
        })
    }

    /// A search `id`'s own row (`name`, `spec`, `created_ms`, `status`, `ended_ms`, `error`,
    /// `limits`), with no runs.
    pub(crate) fn search<Run>(r: &R, id: Uuid) -> StoreResult<SearchRecord<Run>> {
        Ok(SearchRecord {
            id,
            name: r.try_get("name")?,
            spec: r.try_get("spec")?,
            created_ms: r.try_get("created_ms")?,
            status: r.try_get("status")?,
            ended_ms: r.try_get("ended_ms")?,
            error: r.try_get("error")?,
            limits: stored_limits(r.try_get("limits")?)?,
            runs: Vec::new(),
        })
    }

    /// A margin search's run from a row of `idx, scale, job_id`.
    pub(crate) fn margin_run(r: &R) -> StoreResult<MarginRunRecord> {
        Ok(MarginRunRecord {
            index: r.try_get("idx")?,
            scale: r.try_get("scale")?,
            job_id: r.try_get::<Id, _>("job_id")?.0,
        })
    }

    /// A design search's run from a row of `evaluation, case_idx, job_id, error`.
    pub(crate) fn design_run(r: &R) -> StoreResult<DesignRunRecord> {
        Ok(DesignRunRecord {
            evaluation: r.try_get("evaluation")?,
            case: r.try_get("case_idx")?,
            job_id: r.try_get::<Option<Id>, _>("job_id")?.map(|j| j.0),
            error: r.try_get("error")?,
        })
    }

    /// The job a claim returned (a row of [`JOB_COLS`]; none: the queue was empty), under the
    /// lease of `worker`'s new attempt.
    pub(crate) fn claimed(r: Option<&R>, worker: &str) -> StoreResult<Option<Claimed>> {
        let Some(job) = r.map(Self::job).transpose()? else {
            return Ok(None);
        };
        let lease = Lease {
            job_id: job.id,
            attempt: job.attempts,
            worker: worker.to_string(),
        };
        Ok(Some(Claimed { job, lease }))
    }

    /// What a heartbeat's fenced update returned: its `cancel_requested`, or no row when the
    /// attempt no longer holds the job.
    pub(crate) fn beat(r: Option<&R>) -> StoreResult<Beat>
    where
        bool: sqlx::Type<R::Database> + for<'r> sqlx::Decode<'r, R::Database>,
    {
        Ok(match r {
            Some(r) => Beat {
                held: true,
                cancel_requested: r.try_get("cancel_requested")?,
            },
            None => Beat {
                held: false,
                cancel_requested: false,
            },
        })
    }

    /// A reaping pass from the `status` of each job it reaped.
    pub(crate) fn reaped(rows: &[R]) -> StoreResult<Reaped> {
        let statuses = rows
            .iter()
            .map(|r| r.try_get::<JobStatus, _>("status"))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Reaped::from_statuses(&statuses))
    }
}

/// A stored job.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    /// Id.
    pub id: Uuid,
    /// Insertion order.
    pub seq: i64,
    /// Status.
    pub status: JobStatus,
    /// Label.
    pub name: Option<String>,
    /// Scenario JSON.
    pub scenario: String,
    /// Owning sweep.
    pub sweep_id: Option<Uuid>,
    /// Times (ms since the Unix epoch).
    pub created_ms: i64,
    /// When the last attempt started.
    pub started_ms: Option<i64>,
    /// When it ended.
    pub finished_ms: Option<i64>,
    /// How many times a worker has started it (more than 1 after a restart).
    pub attempts: i64,
    /// The `RunResult` JSON when it ran.
    pub result: Option<String>,
    /// Why it failed, for `failed` jobs.
    pub error: Option<String>,
    /// The worker holding the job while it runs.
    pub worker: Option<String>,
    /// Fraction done, as of the running attempt's last heartbeat (1 once ended).
    pub progress: f64,
    /// The limits it was accepted under (`None` for a job stored before jobs kept them).
    pub limits: Option<Limits>,
}

impl JobRecord {
    /// The stored result, when the job ran (`None` also for JSON the API can no longer read).
    pub fn run_result(&self) -> Option<seasim_api::RunResult> {
        self.result
            .as_deref()
            .and_then(|s| serde_json::from_str(s).ok())
    }

    /// The message that ends the job's live stream.
    pub fn final_msg(&self) -> seasim_api::LiveMsg {
        seasim_api::LiveMsg::Final {
            status: self.status,
            result: self
                .result
                .as_deref()
                .and_then(|s| serde_json::from_str(s).ok()),
            error: self.error.clone(),
        }
    }

    /// The stored scenario, compiled under the limits it was accepted under, for its run and
    /// for its recording alike; a job stored before jobs kept their limits is compiled under
    /// `server` (the server's own).
    pub fn compiled_scenario(
        &self,
        server: &Limits,
        memo: &sim_engine::Memo,
    ) -> Result<seasim_api::Compiled, seasim_api::FieldError> {
        seasim_api::parse_scenario(&self.scenario)
            .and_then(|s| s.compile_with(self.limits.as_ref().unwrap_or(server), memo))
    }
}

/// An attempt's hold on a running job. The attempt number fences the attempt's writes: they take
/// effect only while the job is running under this attempt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    /// The job.
    pub job_id: Uuid,
    /// The attempt (the job's `attempts` count after the claim).
    pub attempt: i64,
    /// Who runs it: `host/pid/index`.
    pub worker: String,
}

/// A claimed job and the lease its attempt holds.
#[derive(Debug, Clone)]
pub struct Claimed {
    /// The job as the claim left it (running).
    pub job: JobRecord,
    /// The attempt's lease.
    pub lease: Lease,
}

/// What a heartbeat learned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Beat {
    /// The attempt still holds the job (and its lease was extended).
    pub held: bool,
    /// A user asked for the job to be cancelled.
    pub cancel_requested: bool,
}

/// What a reaping pass did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Reaped {
    /// Jobs put back in the queue.
    pub requeued: u64,
    /// Jobs whose cancellation had been asked for, ended `cancelled`.
    pub cancelled: u64,
}

impl Reaped {
    /// Count reaped jobs by the status the reaping gave them (queued or cancelled), as stored.
    pub fn from_statuses(statuses: &[JobStatus]) -> Self {
        let cancelled = statuses
            .iter()
            .filter(|s| **s == JobStatus::Cancelled)
            .count() as u64;
        Self {
            requeued: statuses.len() as u64 - cancelled,
            cancelled,
        }
    }
}

/// One row of `job_attempts`.
#[derive(Debug, Clone, PartialEq, Eq, sqlx::FromRow)]
pub struct AttemptRecord {
    /// Attempt number.
    pub attempt: i64,
    /// Who ran it.
    #[sqlx(rename = "worker_id")]
    pub worker: String,
    /// Start (ms since the Unix epoch).
    pub started_ms: i64,
    /// End, once it ended.
    pub ended_ms: Option<i64>,
    /// `running`, `ended`, `expired`, `released` or `interrupted`.
    pub outcome: String,
}

/// What a worker stores when a job ends.
#[derive(Debug, Clone)]
pub struct Completion<'a> {
    /// Final status.
    pub status: JobStatus,
    /// The fraction of the duration the run reached (1 for a run that succeeded).
    pub progress: f64,
    /// `RunResult` JSON.
    pub result: Option<&'a str>,
    /// Failure reason.
    pub error: Option<&'a str>,
    /// Encoded telemetry (see [`crate::trace`]), of `layout`.
    pub trace: Option<&'a [u8]>,
    /// The columns of the trace's rows.
    pub layout: Layout,
    /// End time (ms).
    pub finished_ms: i64,
}

/// Listing filter: newest first.
#[derive(Debug, Clone, Default)]
pub struct ListFilter {
    /// Only this status.
    pub status: Option<JobStatus>,
    /// Page size.
    pub limit: i64,
    /// Rows to skip.
    pub offset: i64,
}

/// A sweep to insert.
#[derive(Debug, Clone)]
pub struct NewSweep {
    /// Id.
    pub id: Uuid,
    /// Label.
    pub name: Option<String>,
    /// The sweep request JSON.
    pub spec: String,
    /// Axis paths, in order.
    pub axes: Vec<String>,
    /// Creation time (ms).
    pub created_ms: i64,
}

/// One point of a stored sweep: its axis values and the job that runs it (shared by identical points).
#[derive(Debug, Clone, PartialEq)]
pub struct SweepPointRecord {
    /// Position in the sweep.
    pub index: i64,
    /// Axis values.
    pub values: Vec<f64>,
    /// The job.
    pub job_id: Uuid,
}

/// A stored sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRecord {
    /// Id.
    pub id: Uuid,
    /// Label.
    pub name: Option<String>,
    /// Axis paths.
    pub axes: Vec<String>,
    /// Creation time (ms).
    pub created_ms: i64,
    /// Points.
    pub points: Vec<SweepPointRecord>,
}

/// A sweep's head and how many of its points are at each status, without its points: what a poll
/// of its progress needs ([`Store::sweep_counts`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SweepCounts {
    /// Label.
    pub name: Option<String>,
    /// Axis paths.
    pub axes: Vec<String>,
    /// Distinct jobs (points with the same scenario share one).
    pub unique_points: usize,
    /// Points by their job's status (a job shared by several points counts once for each).
    pub by_status: Vec<(JobStatus, usize)>,
}

/// The counts of a sweep from its head's `name` and `axes` and the rows of its points' jobs'
/// statuses as `(status, points, jobs)`.
pub fn sweep_counts(
    name: Option<String>,
    axes: Vec<String>,
    rows: Vec<(JobStatus, i64, i64)>,
) -> SweepCounts {
    let mut unique_points = 0;
    let mut by_status = Vec::with_capacity(rows.len());
    for (status, points, jobs) in rows {
        unique_points += usize::try_from(jobs).unwrap_or(0);
        by_status.push((status, usize::try_from(points).unwrap_or(0)));
    }
    SweepCounts {
        name,
        axes,
        unique_points,
        by_status,
    }
}

/// A sweep in a listing: its size and how much of it has ended.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSummary {
    /// Id.
    pub id: Uuid,
    /// Label.
    pub name: Option<String>,
    /// Axis paths.
    pub axes: Vec<String>,
    /// Creation time (ms).
    pub created_ms: i64,
    /// Points.
    pub points: i64,
    /// Points whose job has ended.
    pub done: i64,
}

/// A search to insert: a margin search or a design search.
#[derive(Debug, Clone)]
pub struct NewSearch {
    /// Id.
    pub id: Uuid,
    /// Label.
    pub name: Option<String>,
    /// The request: for a margin search, `seasim_api::margin::MarginRequest` JSON as validated
    /// (its scenario in canonical form, its `max_scale` the one the search uses); for a design
    /// search, the `seasim_api::design::DesignSpec` as submitted.
    pub spec: String,
    /// Creation time (ms).
    pub created_ms: i64,
    /// The limits it was accepted under: its runs are planned, and its jobs run, under them.
    pub limits: Limits,
}

/// One run of a margin search: the disturbance's scale and the job that runs it.
#[derive(Debug, Clone, PartialEq)]
pub struct MarginRunRecord {
    /// Position in the search (0, 1, ...).
    pub index: i64,
    /// The disturbance's scale.
    pub scale: f64,
    /// The job.
    pub job_id: Uuid,
}

/// A stored search, a margin search's or a design search's, with its runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchRecord<R> {
    /// Id.
    pub id: Uuid,
    /// Label.
    pub name: Option<String>,
    /// The request ([`NewSearch::spec`]).
    pub spec: String,
    /// Creation time (ms).
    pub created_ms: i64,
    /// Status.
    pub status: SearchStatus,
    /// When it ended (ms).
    pub ended_ms: Option<i64>,
    /// Why it failed.
    pub error: Option<String>,
    /// The limits it was accepted under (`None` for a search stored before searches kept them).
    pub limits: Option<Limits>,
    /// Its runs, in order.
    pub runs: Vec<R>,
}

/// A stored margin search.
pub type MarginRecord = SearchRecord<MarginRunRecord>;

/// The tables of one kind of search, for the statements margin and design searches share: the
/// searches' rows (`id`, `status`, `created_ms`, `ended_ms`, `error`), and their runs' rows, which
/// name the search in `key` and their jobs in `job_id`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SearchTables {
    /// The searches.
    pub table: &'static str,
    /// Their runs.
    pub runs: &'static str,
    /// The runs' column naming their search.
    pub key: &'static str,
}

/// How a search ends ([`Store::end_search`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SearchEnd<'a> {
    /// The search's kind.
    pub kind: SearchKind,
    /// The search.
    pub id: Uuid,
    /// Its final status.
    pub status: SearchStatus,
    /// Why it failed or was cancelled.
    pub error: Option<&'a str>,
    /// When (ms since the Unix epoch).
    pub ended_ms: i64,
}

/// A kind of search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchKind {
    /// A margin search (`/v1/margins`).
    Margin,
    /// A design search (`/v1/designs`).
    Design,
}

impl SearchKind {
    /// Its tables.
    pub(crate) fn tables(self) -> &'static SearchTables {
        match self {
            SearchKind::Margin => &MARGINS,
            SearchKind::Design => &DESIGNS,
        }
    }
}

/// Margin searches' tables.
pub(crate) const MARGINS: SearchTables = SearchTables {
    table: "margins",
    runs: "margin_runs",
    key: "margin_id",
};

/// Design searches' tables.
pub(crate) const DESIGNS: SearchTables = SearchTables {
    table: "designs",
    runs: "design_runs",
    key: "design_id",
};

/// One case of one evaluated candidate of a design search: the job that runs it, or why there is
/// none (its scenario did not compile).
#[derive(Debug, Clone, PartialEq)]
pub struct DesignRunRecord {
    /// The candidate's position in the search (0 is the start point).
    pub evaluation: i64,
    /// The case's position in the design's cases.
    pub case: i64,
    /// The job, when the case's scenario compiled.
    pub job_id: Option<Uuid>,
    /// Why the case has no job.
    pub error: Option<String>,
}

/// A stored design search; its runs by evaluation, then case.
pub type DesignRecord = SearchRecord<DesignRunRecord>;

/// The storage interface. Implementations must be safe to call from many tasks (and, for a shared
/// store, many processes) at once, and [`Store::claim_next`] must hand each queued job to one
/// caller only.
#[async_trait]
pub trait Store: Send + Sync + 'static {
    /// Whether several processes may use this store at once. A store that is not shared belongs to
    /// one process, which at start re-queues whatever was running when the last one stopped.
    fn shared(&self) -> bool {
        matches!(self.pools(), Pools::Postgres(_))
    }
    /// Its connection pools, on which the statements both backends share run ([`shared`]).
    fn pools(&self) -> Pools<'_>;
    /// Insert jobs atomically (all or none).
    async fn insert_jobs(&self, jobs: &[NewJob]) -> StoreResult<()>;
    /// Insert a sweep, its points and its (unique) jobs atomically.
    async fn insert_sweep(
        &self,
        sweep: &NewSweep,
        points: &[SweepPointRecord],
        jobs: &[NewJob],
    ) -> StoreResult<()> {
        shared!(self, insert_sweep(sweep, points, jobs))
    }
    /// One job.
    async fn get_job(&self, id: Uuid) -> StoreResult<Option<JobRecord>> {
        shared!(self, get_job(id))
    }
    /// Several jobs by id (any order).
    async fn get_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<JobRecord>>;
    /// Several jobs, keyed by id.
    async fn jobs_by_id(&self, ids: &[Uuid]) -> StoreResult<HashMap<Uuid, JobRecord>> {
        let jobs = self.get_jobs(ids).await?;
        Ok(jobs.into_iter().map(|j| (j.id, j)).collect())
    }
    /// Jobs newest first, with the total count matching the filter.
    async fn list_jobs(&self, filter: &ListFilter) -> StoreResult<(Vec<JobRecord>, i64)>;
    /// Atomically mark the oldest queued job running under a new attempt by `worker`, leased for
    /// `lease_ms`, and return it.
    async fn claim_next(&self, worker: &str, lease_ms: i64) -> StoreResult<Option<Claimed>>;
    /// Extend the lease by `lease_ms` from now and record `progress`, if the attempt still holds
    /// the job; say whether it does and whether cancellation was asked for.
    async fn heartbeat(&self, lease: &Lease, lease_ms: i64, progress: f64) -> StoreResult<Beat>;
    /// Store an attempt's end (status, result, trace) if the attempt still holds the job; returns
    /// whether it did. Once the job reads as ended, its trace (or its having none) is stored too.
    async fn complete(&self, lease: &Lease, c: &Completion<'_>) -> StoreResult<bool>;
    /// Give a running job back to the queue (shutdown), if the attempt still holds it.
    async fn release(&self, lease: &Lease) -> StoreResult<bool>;
    /// Put every running job back in the queue (start of the one process of a store that is not
    /// shared); returns how many.
    async fn requeue_running(&self) -> StoreResult<u64>;
    /// Put the jobs whose lease has expired back in the queue (or end them `cancelled` when that
    /// was asked for).
    async fn reap_expired(&self) -> StoreResult<Reaped>;
    /// Cancel a job if it is still queued; returns whether it was.
    async fn cancel_queued(&self, id: Uuid, now_ms: i64) -> StoreResult<bool>;
    /// Ask the attempt running a job to stop (its heartbeat reads the request); returns whether
    /// the job is running.
    async fn request_cancel(&self, id: Uuid) -> StoreResult<bool> {
        shared!(self, request_cancel(id))
    }
    /// A job's attempts, in order.
    async fn attempts(&self, id: Uuid) -> StoreResult<Vec<AttemptRecord>> {
        shared!(self, attempts(id))
    }
    /// The length, in samples, and the layout of a job's stored trace; `None` when it has none.
    async fn trace_shape(&self, id: Uuid) -> StoreResult<Option<TraceShape>>;
    /// Samples `from .. from + n` of a job's trace, encoded (fewer at its end); `None` when it
    /// has no trace. Reads only what it returns, so a trace is served in bounded memory.
    async fn trace_rows(&self, id: Uuid, from: u64, n: u64) -> StoreResult<Option<Vec<u8>>>;
    /// A job's whole encoded trace, with its shape.
    async fn get_trace(&self, id: Uuid) -> StoreResult<Option<(TraceShape, Vec<u8>)>> {
        let Some(shape) = self.trace_shape(id).await? else {
            return Ok(None);
        };
        Ok(self
            .trace_rows(id, 0, shape.rows)
            .await?
            .map(|t| (shape, t)))
    }
    /// Job counts by status.
    async fn count_by_status(&self) -> StoreResult<Vec<(JobStatus, i64)>> {
        shared!(self, count_by_status())
    }
    /// One sweep with its points.
    async fn get_sweep(&self, id: Uuid) -> StoreResult<Option<SweepRecord>> {
        shared!(self, get_sweep(id))
    }
    /// The newest `limit` sweeps, newest first, with their progress.
    async fn list_sweeps(&self, limit: i64) -> StoreResult<Vec<SweepSummary>> {
        shared!(self, list_sweeps(limit))
    }
    /// One sweep's head and counts by status, in two statements that read no point's job row.
    async fn sweep_counts(&self, id: Uuid) -> StoreResult<Option<SweepCounts>> {
        shared!(self, sweep_counts(id))
    }
    /// Insert a margin search (`running`) with its first run and that run's job, atomically.
    async fn insert_margin(
        &self,
        margin: &NewSearch,
        run: &MarginRunRecord,
        job: &NewJob,
    ) -> StoreResult<()> {
        shared!(self, insert_margin(margin, run, job))
    }
    /// Add the next run of a margin search and its job, atomically, if the search is still
    /// running and has no run at `run.index` yet; returns whether it did. Several processes may
    /// try to add the same run: one succeeds.
    async fn add_margin_run(
        &self,
        margin: Uuid,
        run: &MarginRunRecord,
        job: &NewJob,
    ) -> StoreResult<bool> {
        shared!(self, add_margin_run(margin, run, job))
    }
    /// One margin search with its runs.
    async fn get_margin(&self, id: Uuid) -> StoreResult<Option<MarginRecord>> {
        shared!(self, get_margin(id))
    }
    /// Insert a design search (`running`) with its first runs and their jobs, atomically.
    async fn insert_design(
        &self,
        design: &NewSearch,
        runs: &[DesignRunRecord],
        jobs: &[NewJob],
    ) -> StoreResult<()> {
        shared!(self, insert_design(design, runs, jobs))
    }
    /// Add the runs of the next candidates of a design search and their jobs, atomically, if the
    /// search is still running and has no run at or after the first of `runs`' evaluations;
    /// returns whether it did. Several processes may try to add the same runs: one succeeds.
    async fn add_design_runs(
        &self,
        design: Uuid,
        runs: &[DesignRunRecord],
        jobs: &[NewJob],
    ) -> StoreResult<bool> {
        shared!(self, add_design_runs(design, runs, jobs))
    }
    /// One design search with its runs.
    async fn get_design(&self, id: Uuid) -> StoreResult<Option<DesignRecord>> {
        shared!(self, get_design(id))
    }
    /// End a running search as `end` says; returns whether it was running.
    async fn end_search(&self, end: &SearchEnd<'_>) -> StoreResult<bool> {
        shared!(self, end_search(end))
    }
    /// The search of `kind` a job runs for (a margin search's run, a design search's case), if
    /// it is one.
    async fn search_of_job(&self, kind: SearchKind, job: Uuid) -> StoreResult<Option<Uuid>> {
        shared!(self, search_of_job(kind, job))
    }
    /// Up to `limit` running searches of `kind`, oldest first.
    async fn running_searches(&self, kind: SearchKind, limit: i64) -> StoreResult<Vec<Uuid>> {
        shared!(self, running_searches(kind, limit))
    }
    /// Remove a search of `kind` that has ended and whose jobs have all ended, with its runs,
    /// jobs, traces and attempts; returns its jobs' ids, or `None` when there is no such search or
    /// it or one of its jobs has not ended.
    async fn remove_search(&self, kind: SearchKind, id: Uuid) -> StoreResult<Option<Vec<Uuid>>>;
    /// The newest `limit` searches of `kind`, newest first, without their runs.
    async fn recent_searches(
        &self,
        kind: SearchKind,
        limit: i64,
    ) -> StoreResult<Vec<SearchRecord<()>>> {
        shared!(self, recent_searches(kind, limit))
    }
    /// Whether the store answers.
    async fn ping(&self) -> StoreResult<()> {
        shared!(self, ping())
    }
    /// Up to `limit` jobs of no sweep and no margin search that ended before `cutoff_ms`, up to
    /// `limit` sweeps made before it whose jobs have all ended before it, and up to `limit`
    /// margin searches that ended before it.
    async fn expired(&self, cutoff_ms: i64, limit: i64) -> StoreResult<Expired> {
        shared!(self, expired(cutoff_ms, limit))
    }
    /// Remove the jobs among `ids` that have ended and belong to no sweep and no margin search
    /// (theirs go with them), with their traces and attempts; returns those removed.
    async fn remove_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<Uuid>>;
    /// Remove a sweep whose jobs have all ended, with its points, jobs, traces and attempts;
    /// returns its jobs' ids, or `None` when there is no such sweep or one of its jobs has not
    /// ended.
    async fn remove_sweep(&self, id: Uuid) -> StoreResult<Option<Vec<Uuid>>>;
    /// Bytes the store's data takes on disk.
    async fn disk_bytes(&self) -> StoreResult<u64>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ended_sql_lists_exactly_the_final_statuses() {
        let listed: Vec<&str> = ENDED_SQL
            .trim_matches(['(', ')'])
            .split(", ")
            .map(|s| s.trim_matches('\''))
            .collect();
        let fin: Vec<&str> = JobStatus::ALL
            .into_iter()
            .filter(|s| s.is_final())
            .map(JobStatus::as_str)
            .collect();
        assert_eq!(listed, fin);
    }
}
