//! The service's resources on the wire: jobs, sweeps, a job's live stream and the error body.
//! The server builds these and its clients read them, so both speak one definition.

use crate::{MetricsReport, RunResult};
use serde::{Deserialize, Serialize};
use sim_engine::Sample;
use std::collections::HashMap;
use utoipa::ToSchema;
use uuid::Uuid;

/// Where a job stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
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

impl std::fmt::Display for JobStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How a server's search (a margin search or a design search) stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SearchStatus {
    /// Its runs are being made.
    Running,
    /// The search ended with its answer.
    Succeeded,
    /// The search could not go on; `error` says why.
    Failed,
    /// Cancelled by a user (a margin search also when one of its jobs was).
    Cancelled,
}

impl SearchStatus {
    /// All statuses.
    pub const ALL: [SearchStatus; 4] = [
        SearchStatus::Running,
        SearchStatus::Succeeded,
        SearchStatus::Failed,
        SearchStatus::Cancelled,
    ];

    /// The status word stored and sent on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            SearchStatus::Running => "running",
            SearchStatus::Succeeded => "succeeded",
            SearchStatus::Failed => "failed",
            SearchStatus::Cancelled => "cancelled",
        }
    }

    /// Parse a status word.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|x| x.as_str() == s)
    }
}

/// A status as a store's column: its status word as text, on any database whose text type
/// `sqlx` maps (the `sqlx` feature, which the server enables). A word the enum does not know is
/// a decoding error, never a default.
#[cfg(feature = "sqlx")]
macro_rules! status_column {
    ($t:ty) => {
        impl<DB: sqlx::Database> sqlx::Type<DB> for $t
        where
            str: sqlx::Type<DB>,
        {
            fn type_info() -> DB::TypeInfo {
                <str as sqlx::Type<DB>>::type_info()
            }
            fn compatible(ty: &DB::TypeInfo) -> bool {
                <str as sqlx::Type<DB>>::compatible(ty)
            }
        }

        impl<'q, DB: sqlx::Database> sqlx::Encode<'q, DB> for $t
        where
            &'q str: sqlx::Encode<'q, DB>,
        {
            fn encode_by_ref(
                &self,
                buf: &mut <DB as sqlx::Database>::ArgumentBuffer<'q>,
            ) -> Result<sqlx::encode::IsNull, sqlx::error::BoxDynError> {
                let word: &'q str = self.as_str();
                <&'q str as sqlx::Encode<'q, DB>>::encode_by_ref(&word, buf)
            }
        }

        impl<'r, DB: sqlx::Database> sqlx::Decode<'r, DB> for $t
        where
            &'r str: sqlx::Decode<'r, DB>,
        {
            fn decode(
                value: <DB as sqlx::Database>::ValueRef<'r>,
            ) -> Result<Self, sqlx::error::BoxDynError> {
                let word = <&'r str as sqlx::Decode<'r, DB>>::decode(value)?;
                Self::parse(word).ok_or_else(|| format!("unknown status `{word}`").into())
            }
        }
    };
}

#[cfg(feature = "sqlx")]
status_column!(JobStatus);
#[cfg(feature = "sqlx")]
status_column!(SearchStatus);

/// The body of every error answer: `{"error": code, "field": path?, "message": text}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct ErrorBody {
    /// A stable code: `malformed`, `invalid_field`, `invalid_query`, `not_found`, `conflict`,
    /// `queue_full`, `rate_limited`, `body_too_large`, `unsupported_media_type`,
    /// `forbidden_origin`, `unauthorized`, `unavailable` or `internal`.
    pub error: String,
    /// The JSON path of the field (or the query parameter) at fault, when one is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// What is wrong, for a person.
    pub message: String,
}

/// Links of a job.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobLinks {
    /// This job.
    #[serde(rename = "self")]
    pub self_: String,
    /// Its live WebSocket stream.
    pub stream: String,
    /// Its telemetry.
    pub trace: String,
}

impl JobLinks {
    /// The links of job `id`.
    pub fn new(id: Uuid) -> Self {
        Self {
            self_: format!("/v1/jobs/{id}"),
            stream: format!("/v1/jobs/{id}/stream"),
            trace: format!("/v1/jobs/{id}/trace"),
        }
    }
}

/// Answer to a submission.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobAccepted {
    /// The job's id.
    pub id: Uuid,
    /// Always `queued`.
    pub status: JobStatus,
    /// Where to look next.
    pub links: JobLinks,
}

/// A job as the API shows it.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobView {
    /// Id.
    pub id: Uuid,
    /// Label.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Status.
    pub status: JobStatus,
    /// Fraction of the simulated duration done (1 when ended).
    pub progress: f64,
    /// Submission time (ms since the Unix epoch).
    pub created_ms: i64,
    /// Start of the last attempt (ms).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub started_ms: Option<i64>,
    /// End (ms).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub finished_ms: Option<i64>,
    /// Wall time of the last attempt (s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_s: Option<f64>,
    /// Attempts started (more than one after a restart or a lost worker).
    pub attempts: i64,
    /// The worker running it (`host/pid/index`), while it runs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub worker: Option<String>,
    /// Owning sweep.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sweep_id: Option<Uuid>,
    /// Status and metrics, when it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<RunResult>,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Links.
    pub links: JobLinks,
}

/// A page of jobs.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobPage {
    /// Jobs, newest first.
    pub jobs: Vec<JobView>,
    /// Jobs matching the filter.
    pub total: i64,
    /// Offset of the next page, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub next_offset: Option<i64>,
}

/// Answer to a cancellation.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct CancelAnswer {
    /// The job.
    pub id: Uuid,
    /// `cancelled` (it was queued), `cancelling` (it was running and stops within milliseconds)
    /// or `purged` (its data was removed).
    pub status: String,
}

/// Answer to a sweep submission.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SweepAccepted {
    /// The sweep's id.
    pub id: Uuid,
    /// Points in the sweep.
    pub points: usize,
    /// Distinct scenarios among them (each runs once).
    pub unique_points: usize,
    /// The sweep and its table.
    pub links: SweepLinks,
}

/// Links of a sweep.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SweepLinks {
    /// Progress and results table.
    #[serde(rename = "self")]
    pub self_: String,
    /// The table as CSV.
    pub results_csv: String,
    /// The sweep in Rerun: a recording comparing the points, and one per point.
    pub recording: String,
}

/// One row of a sweep's table.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SweepRow {
    /// Point index.
    pub index: i64,
    /// Axis path -> value.
    pub values: serde_json::Map<String, serde_json::Value>,
    /// The job that ran it (shared by identical points).
    pub job_id: Uuid,
    /// Its status.
    pub status: JobStatus,
    /// Its metrics, when it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics: Option<MetricsReport>,
    /// Divergence or failure message.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
}

/// A sweep's progress and table.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SweepView {
    /// Id.
    pub id: Uuid,
    /// Label.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Axis paths.
    pub axes: Vec<String>,
    /// Points.
    pub points: usize,
    /// Distinct jobs.
    pub unique_points: usize,
    /// Points whose job has ended.
    pub done: usize,
    /// `done / points`.
    pub progress: f64,
    /// Points by status.
    pub by_status: HashMap<String, usize>,
    /// One row per point; empty when asked for the counts only (`?rows=false`).
    pub rows: Vec<SweepRow>,
}

/// The metrics of [`crate::METRIC_KEYS`] measured over the window after `metrics.transient_s`: null when
/// that window is empty (a run no longer than the transient), so a design's objective or
/// constraint on one needs `duration_s > metrics.transient_s`.
pub const WINDOW_METRIC_KEYS: [&str; 10] = [
    "max_abs_error_after_transient_rad",
    "rms_error_rad",
    "iae_rad_s",
    "ise_rad2_s",
    "itae_rad_s2",
    "max_rel_error_after_transient",
    "rms_u_eq_m_s2",
    "total_variation_u_eq_m_s2",
    "rms_v_in_v",
    "rms_current_a",
];

/// Answer to a sweep's removal.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SweepPurged {
    /// The sweep.
    pub id: Uuid,
    /// Its jobs, removed with it.
    pub jobs: usize,
}

/// One message of a job's stream (`GET /v1/jobs/{id}/stream`, JSON text with a `type`). `state`,
/// `lagged` and `error` come from the stream itself; the others are what the job publishes, and
/// pass between processes unchanged.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LiveMsg {
    /// Where the job stands when the client joins: the stream's first message.
    State {
        /// Status.
        status: JobStatus,
        /// Fraction of the duration done.
        progress: f64,
        /// Simulated time reached (s).
        t_s: f64,
        /// The latest sample, if any.
        sample: Option<Sample>,
    },
    /// This client read too slowly and lost `missed` messages.
    Lagged {
        /// Messages lost.
        missed: u64,
    },
    /// The server could not encode a message.
    Error {
        /// Why.
        message: String,
    },
    /// A telemetry sample.
    Sample(Sample),
    /// Progress of the simulation.
    Progress {
        /// Simulated time reached (s).
        t_s: f64,
        /// Fraction of the duration.
        fraction: f64,
        /// Steps so far.
        steps: u64,
    },
    /// The job changed status (e.g. queued -> running).
    Status {
        /// New status.
        status: JobStatus,
    },
    /// The job ended.
    Final {
        /// Final status.
        status: JobStatus,
        /// The `RunResult`, when it ran.
        #[serde(skip_serializing_if = "Option::is_none")]
        result: Option<serde_json::Value>,
        /// Why it failed.
        #[serde(skip_serializing_if = "Option::is_none")]
        error: Option<String>,
    },
}

#[cfg(test)]
mod tests {
    use super::LiveMsg;
    use sim_engine::Sample;
    use sim_engine::metrics::MotorSample;

    /// A sample on the stream is the engine's sample as a flat object after its `type`: the
    /// motor's voltage and current beside the rest on the electromechanical plant, absent on the
    /// reduced one; it reads back to the same sample.
    #[test]
    fn a_sample_message_is_the_samples_fields_flat() {
        let s = Sample {
            t: 0.5,
            phi_d: 0.25,
            phi: 0.125,
            e: 0.125,
            dphi: -1.5,
            delta: 1e-4,
            ddelta: 2e-3,
            u_eq: -3.0,
            s: 4.0,
            tau_d: 0.75,
            motor: None,
        };
        let reduced = serde_json::to_string(&LiveMsg::Sample(s)).unwrap_or_default();
        assert_eq!(
            reduced,
            r#"{"type":"sample","t":0.5,"phi_d":0.25,"phi":0.125,"e":0.125,"dphi":-1.5,"delta":0.0001,"ddelta":0.002,"u_eq":-3.0,"s":4.0,"tau_d":0.75}"#
        );
        let em = Sample {
            motor: Some(MotorSample {
                v_in: 12.5,
                current_a: -0.5,
            }),
            ..s
        };
        let text = serde_json::to_string(&LiveMsg::Sample(em)).unwrap_or_default();
        assert_eq!(
            text,
            r#"{"type":"sample","t":0.5,"phi_d":0.25,"phi":0.125,"e":0.125,"dphi":-1.5,"delta":0.0001,"ddelta":0.002,"u_eq":-3.0,"s":4.0,"tau_d":0.75,"v_in_v":12.5,"current_a":-0.5}"#
        );
        for (json, want) in [(reduced, s), (text, em)] {
            match serde_json::from_str::<LiveMsg>(&json) {
                Ok(LiveMsg::Sample(back)) => assert_eq!(back, want),
                other => panic!("{json} read back as {other:?}"),
            }
        }
    }
}
