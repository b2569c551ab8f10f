//! Durable storage of jobs, sweeps, results and traces, behind the [`Store`] trait so that a second
//! backend drops in beside the embedded SQLite one ([`sqlite::SqliteStore`]).
//!
//! The store *is* the queue: a job is durable from the moment `POST /v1/jobs` answers, workers claim
//! the oldest queued job atomically, and a restart puts jobs that were running back in the queue.

pub mod sqlite;

use async_trait::async_trait;
use serde::{Deserialize, Serialize};
use uuid::Uuid;

/// A storage failure (the database is unreachable, a row is malformed).
#[derive(Debug, thiserror::Error)]
#[error("store: {0}")]
pub struct StoreError(pub String);

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        StoreError(e.to_string())
    }
}

/// Result of a store call.
pub type StoreResult<T> = Result<T, StoreError>;

/// Where a job stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    /// Waiting for a worker.
    Queued,
    /// A worker is simulating it.
    Running,
    /// Ran to the end.
    Succeeded,
    /// The simulation diverged (a result, with its time).
    Diverged,
    /// Could not be run to the end (a limit, an internal error).
    Failed,
    /// Cancelled by a user.
    Cancelled,
}

impl JobStatus {
    /// All statuses, in display order.
    pub const ALL: [JobStatus; 6] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Diverged,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];

    /// The status word stored and sent on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Diverged => "diverged",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    /// Parse a status word.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.as_str() == s)
    }

    /// Whether the job has ended.
    pub fn is_final(self) -> bool {
        !matches!(self, JobStatus::Queued | JobStatus::Running)
    }
}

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
}

/// What a worker stores when a job ends.
#[derive(Debug, Clone)]
pub struct Completion<'a> {
    /// Final status.
    pub status: JobStatus,
    /// `RunResult` JSON.
    pub result: Option<&'a str>,
    /// Failure reason.
    pub error: Option<&'a str>,
    /// Encoded telemetry (see [`crate::trace`]).
    pub trace: Option<&'a [u8]>,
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

/// The storage interface. Implementations must be safe to call from many tasks at once, and
/// [`Store::claim_next`] must hand each queued job to one caller only.
#[async_trait]
pub trait Store: Send + Sync + 'static {
    /// Insert jobs atomically (all or none).
    async fn insert_jobs(&self, jobs: &[NewJob]) -> StoreResult<()>;
    /// Insert a sweep, its points and its (unique) jobs atomically.
    async fn insert_sweep(
        &self,
        sweep: &NewSweep,
        points: &[SweepPointRecord],
        jobs: &[NewJob],
    ) -> StoreResult<()>;
    /// One job.
    async fn get_job(&self, id: Uuid) -> StoreResult<Option<JobRecord>>;
    /// Several jobs by id (any order).
    async fn get_jobs(&self, ids: &[Uuid]) -> StoreResult<Vec<JobRecord>>;
    /// Jobs newest first, with the total count matching the filter.
    async fn list_jobs(&self, filter: &ListFilter) -> StoreResult<(Vec<JobRecord>, i64)>;
    /// Atomically mark the oldest queued job running and return it.
    async fn claim_next(&self, now_ms: i64) -> StoreResult<Option<JobRecord>>;
    /// Store a job's end (status, result, trace). Once the job reads as ended, its trace (or its
    /// having none) is stored too.
    async fn complete(&self, id: Uuid, c: &Completion<'_>) -> StoreResult<()>;
    /// Put a running job back in the queue (shutdown).
    async fn requeue(&self, id: Uuid) -> StoreResult<()>;
    /// Put every running job back in the queue (startup after a crash); returns how many.
    async fn requeue_running(&self) -> StoreResult<u64>;
    /// Cancel a job if it is still queued; returns whether it was.
    async fn cancel_queued(&self, id: Uuid, now_ms: i64) -> StoreResult<bool>;
    /// A job's encoded trace.
    async fn get_trace(&self, id: Uuid) -> StoreResult<Option<Vec<u8>>>;
    /// Job counts by status.
    async fn count_by_status(&self) -> StoreResult<Vec<(JobStatus, i64)>>;
    /// One sweep with its points.
    async fn get_sweep(&self, id: Uuid) -> StoreResult<Option<SweepRecord>>;
    /// Whether the store answers.
    async fn ping(&self) -> StoreResult<()>;
}
