//! The counters behind `GET /metrics`, kept and encoded by `prometheus-client` (the OpenMetrics
//! text format, which Prometheus reads).
//!
//! The counters and the request histogram are updated where things happen; the figures that are
//! read off the store and the queue at scrape time (jobs by status, queue depth, disk in use) are
//! set on their gauges just before the registry is encoded.

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Registry;
use std::sync::atomic::{AtomicI64, AtomicU64};

/// Upper bounds of the request-latency histogram buckets (s).
const BUCKETS: [f64; 12] = [
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 5.0,
];

/// Upper bounds of the job-phase histogram buckets (s): 10 us to 3 s, about three per decade.
const PHASE_BUCKETS: [f64; 16] = [
    1e-5, 3e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 0.1, 0.2, 0.5, 1.0, 3.0,
];

/// A part of a job's way through a worker, timed on `seasim_job_phase_seconds{phase}`.
///
/// On a worker's own path, one after the other for each job: [`Phase::Claim`],
/// [`Phase::Start`], [`Phase::Compile`], [`Phase::Simulate`], [`Phase::Thread`] and
/// [`Phase::EndWait`]; between jobs, [`Phase::Idle`]. Beside that path, overlapping the next
/// job's simulation: [`Phase::StoreEnd`] and [`Phase::Finish`]; and, once per job end,
/// [`Phase::SearchPass`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// Claiming the next queued job from the store (a claim that found one).
    Claim,
    /// Opening the job's live channel and its heartbeat, and telling watchers it runs.
    Start,
    /// Parsing and compiling the stored scenario.
    Compile,
    /// The engine's run, on the simulation thread (the trace, live samples and Rerun stream
    /// included).
    Simulate,
    /// Handing the run to the simulation thread and its outcome back, around [`Phase::Simulate`],
    /// with the result made from the outcome and the live Rerun stream ended.
    Thread,
    /// The worker waiting for the previous job's end to be stored before it hands over this one.
    EndWait,
    /// Waiting for a job to be queued.
    Idle,
    /// Storing a job's end: status, result and trace, in one transaction.
    StoreEnd,
    /// Telling a job's watchers it ended and closing its live channel.
    Finish,
    /// One pass of the search driver over the running margin and design searches.
    SearchPass,
}

impl Phase {
    /// Every phase, in the order above.
    pub const ALL: [Phase; 10] = [
        Phase::Claim,
        Phase::Start,
        Phase::Compile,
        Phase::Simulate,
        Phase::Thread,
        Phase::EndWait,
        Phase::Idle,
        Phase::StoreEnd,
        Phase::Finish,
        Phase::SearchPass,
    ];

    /// Its label value.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Claim => "claim",
            Phase::Start => "start",
            Phase::Compile => "compile",
            Phase::Simulate => "simulate",
            Phase::Thread => "thread",
            Phase::EndWait => "end_wait",
            Phase::Idle => "idle",
            Phase::StoreEnd => "store_end",
            Phase::Finish => "finish",
            Phase::SearchPass => "search_pass",
        }
    }
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct PhaseLabel {
    phase: String,
}

/// A request's labels on the latency histogram.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RequestLabels {
    method: String,
    route: String,
    status: u16,
}

/// One label: which part of the disk, which job status.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct PartLabel {
    part: String,
}

#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
struct StatusLabel {
    status: String,
}

/// What the caller reads off the store and the queue at scrape time.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Jobs in the store by status.
    pub jobs: &'a [(&'a str, i64)],
    /// Jobs waiting for a worker.
    pub queue_depth: usize,
    /// Most jobs the queue takes.
    pub queue_capacity: usize,
    /// Worker tasks of this process.
    pub workers: usize,
    /// Disk in use, by part (bytes).
    pub disk: &'a [(&'a str, u64)],
}

/// Server counters, and the registry that encodes them.
#[derive(Debug)]
pub struct Stats {
    /// Workers simulating right now.
    pub busy_workers: Gauge,
    /// Integrator steps taken by finished attempts.
    pub steps: Counter,
    /// Wall time spent simulating (s), summed over workers.
    pub sim_busy_s: Counter<f64, AtomicU64>,
    /// Telemetry samples that could not be delivered to a live viewer.
    pub telemetry_dropped: Counter,
    /// Attempts of this process whose job was taken from them (lease expired) before their end
    /// could be stored; their ends were discarded.
    pub attempts_superseded: Counter,
    /// Jobs this process put back in the queue (or ended, if cancelled) after their lease expired.
    pub leases_reaped: Counter,
    /// Live messages the cross-process relay dropped.
    pub relay_dropped: Counter,
    /// Jobs removed by retention (a sweep's jobs included).
    pub jobs_removed: Counter,
    /// Sweeps removed by retention.
    pub sweeps_removed: Counter,
    requests: Family<RequestLabels, Histogram>,
    phases: Family<PhaseLabel, Histogram>,
    /// The histogram of each phase of [`Phase::ALL`], by its position.
    phase_hists: Vec<Histogram>,
    steps_per_second: Gauge<f64, AtomicU64>,
    jobs: Family<StatusLabel, Gauge>,
    queue_depth: Gauge,
    queue_capacity: Gauge,
    workers: Gauge,
    disk: Family<PartLabel, Gauge<i64, AtomicI64>>,
    /// Every metric above, registered once at construction and only read after.
    registry: Registry,
}

/// Registers each listed metric field of `$s` (a [`Stats`]) on `$s.registry`, under its name and
/// help, in the order listed, which is the order a scrape lists them in. The registry gets a
/// clone, which shares the field's value.
macro_rules! register {
    ($s:ident; $($field:ident: $name:literal, $help:literal;)*) => {
        $($s.registry.register($name, $help, $s.$field.clone());)*
    };
}

impl Default for Stats {
    fn default() -> Self {
        let requests =
            Family::<RequestLabels, Histogram>::new_with_constructor(|| Histogram::new(BUCKETS));
        let mut s = Stats {
            busy_workers: Gauge::default(),
            steps: Counter::default(),
            sim_busy_s: Counter::default(),
            telemetry_dropped: Counter::default(),
            attempts_superseded: Counter::default(),
            leases_reaped: Counter::default(),
            relay_dropped: Counter::default(),
            jobs_removed: Counter::default(),
            sweeps_removed: Counter::default(),
            requests,
            phases: Family::new_with_constructor(|| Histogram::new(PHASE_BUCKETS)),
            phase_hists: Vec::new(),
            steps_per_second: Gauge::default(),
            jobs: Family::default(),
            queue_depth: Gauge::default(),
            queue_capacity: Gauge::default(),
            workers: Gauge::default(),
            disk: Family::default(),
            registry: Registry::default(),
        };
        register! { s;
            disk: "seasim_disk_bytes",
                "Disk in use: the store's data and this process's recordings";
            jobs: "seasim_jobs",
                "Jobs in the store by status";
            queue_depth: "seasim_queue_depth",
                "Jobs waiting for a worker";
            queue_capacity: "seasim_queue_capacity",
                "Most jobs the queue takes";
            workers: "seasim_workers",
                "Worker tasks";
            busy_workers: "seasim_workers_busy",
                "Workers simulating now";
            steps: "seasim_sim_steps",
                "Integrator steps of finished attempts";
            sim_busy_s: "seasim_sim_busy_seconds",
                "Wall time spent simulating, summed over workers";
            steps_per_second: "seasim_sim_steps_per_second",
                "Steps per busy worker-second, over all finished attempts";
            telemetry_dropped: "seasim_telemetry_dropped",
                "Telemetry samples a live viewer did not get";
            attempts_superseded: "seasim_attempts_superseded",
                "Attempts whose lease expired before their end was stored (end discarded)";
            leases_reaped: "seasim_leases_reaped",
                "Jobs put back in the queue by this process after their lease expired";
            relay_dropped: "seasim_relay_dropped",
                "Live messages not relayed to other processes (relay queue full)";
            jobs_removed: "seasim_retention_jobs_removed",
                "Ended jobs removed by retention (with their traces and recordings)";
            sweeps_removed: "seasim_retention_sweeps_removed",
                "Sweeps removed by retention, with their jobs";
            requests: "seasim_http_request_duration_seconds",
                "Request latency";
            phases: "seasim_job_phase_seconds",
                "Wall time of each part of a job's way through this process's workers";
        }
        // Every phase is made at the start, so that a scrape lists them all whatever has
        // happened yet, and an observation needs no look-up.
        s.phase_hists = Phase::ALL
            .iter()
            .map(|p| {
                s.phases
                    .get_or_create(&PhaseLabel {
                        phase: p.as_str().to_string(),
                    })
                    .clone()
            })
            .collect();
        s
    }
}

impl Stats {
    /// Record one request's latency.
    pub fn observe_request(&self, method: &str, route: &str, status: u16, seconds: f64) {
        self.requests
            .get_or_create(&RequestLabels {
                method: method.to_string(),
                route: route.to_string(),
                status,
            })
            .observe(seconds);
    }

    /// Record how long one `phase` took.
    pub fn observe_phase(&self, phase: Phase, d: std::time::Duration) {
        if let Some(h) = self.phase_hists.get(phase as usize) {
            h.observe(d.as_secs_f64());
        }
    }

    /// Record a finished simulation attempt.
    pub fn observe_run(&self, steps: u64, wall_s: f64) {
        self.steps.inc_by(steps);
        self.sim_busy_s.inc_by(wall_s);
    }

    /// Every metric in the OpenMetrics text format, with the figures of `now`.
    pub fn render(&self, now: &Snapshot<'_>) -> String {
        self.disk.clear();
        for (part, bytes) in now.disk {
            self.disk
                .get_or_create(&PartLabel {
                    part: (*part).to_string(),
                })
                .set(i64::try_from(*bytes).unwrap_or(i64::MAX));
        }
        self.jobs.clear();
        for (status, n) in now.jobs {
            self.jobs
                .get_or_create(&StatusLabel {
                    status: (*status).to_string(),
                })
                .set(*n);
        }
        self.queue_depth.set(gauge(now.queue_depth));
        self.queue_capacity.set(gauge(now.queue_capacity));
        self.workers.set(gauge(now.workers));
        let busy_s = self.sim_busy_s.get();
        self.steps_per_second.set(if busy_s > 0.0 {
            self.steps.get() as f64 / busy_s
        } else {
            0.0
        });
        let mut out = String::new();
        // Writing to a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &self.registry);
        out
    }
}

fn gauge(n: usize) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_phase_is_at_its_position_in_all() {
        for (i, p) in Phase::ALL.iter().enumerate() {
            assert_eq!(*p as usize, i, "{p:?}");
        }
    }

    #[test]
    fn render_writes_every_family_with_the_figures_of_the_scrape() {
        let stats = Stats::default();
        stats.observe_run(120, 0.5);
        stats.attempts_superseded.inc();
        stats.observe_request("GET", "/v1/jobs/{id}", 200, 0.002);
        stats.observe_phase(Phase::StoreEnd, std::time::Duration::from_millis(3));
        let text = stats.render(&Snapshot {
            jobs: &[("queued", 3), ("succeeded", 7)],
            queue_depth: 3,
            queue_capacity: 1024,
            workers: 2,
            disk: &[("store", 4096), ("recordings", 0)],
        });
        let lines: Vec<&str> = text.lines().collect();
        for want in [
            "seasim_jobs{status=\"queued\"} 3",
            "seasim_jobs{status=\"succeeded\"} 7",
            "seasim_queue_depth 3",
            "seasim_queue_capacity 1024",
            "seasim_workers 2",
            "seasim_disk_bytes{part=\"store\"} 4096",
            "seasim_sim_steps_total 120",
            "seasim_sim_steps_per_second 240.0",
            "seasim_attempts_superseded_total 1",
            "# TYPE seasim_http_request_duration_seconds histogram",
            "seasim_http_request_duration_seconds_count{method=\"GET\",route=\"/v1/jobs/{id}\",status=\"200\"} 1",
            "seasim_job_phase_seconds_count{phase=\"store_end\"} 1",
            "seasim_job_phase_seconds_count{phase=\"claim\"} 0",
            "# EOF",
        ] {
            assert!(lines.contains(&want), "no line {want:?} in\n{text}");
        }
        // The bucket of 2.5 ms holds the 2 ms request, the one of 1 ms does not.
        let bucket = |le: &str, n: u32| {
            format!(
                "seasim_http_request_duration_seconds_bucket{{le=\"{le}\",method=\"GET\",\
                 route=\"/v1/jobs/{{id}}\",status=\"200\"}} {n}"
            )
        };
        assert!(lines.contains(&bucket("0.0025", 1).as_str()), "{text}");
        assert!(lines.contains(&bucket("0.001", 0).as_str()), "{text}");
        // A status gone from the store is gone from the scrape.
        let text = stats.render(&Snapshot {
            jobs: &[("succeeded", 7)],
            queue_depth: 0,
            queue_capacity: 1024,
            workers: 2,
            disk: &[],
        });
        assert!(!text.contains("status=\"queued\""), "{text}");
    }
}
