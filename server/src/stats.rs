//! Counters behind `GET /metrics`, in the Prometheus text format.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

/// Upper bounds of the request-latency histogram buckets (s).
const BUCKETS: [f64; 12] = [
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 5.0,
];

#[derive(Debug, Default, Clone)]
struct Histogram {
    counts: [u64; BUCKETS.len()],
    count: u64,
    sum: f64,
}

/// Server counters.
#[derive(Debug, Default)]
pub struct Stats {
    /// Workers simulating right now.
    pub busy_workers: AtomicUsize,
    /// Integrator steps taken by finished attempts.
    pub steps_total: AtomicU64,
    /// Wall time spent simulating (ns), summed over workers.
    pub sim_busy_ns: AtomicU64,
    /// Telemetry samples that could not be delivered to a live viewer.
    pub telemetry_dropped: AtomicU64,
    /// Attempts of this process whose job was taken from them (lease expired) before their end
    /// could be stored; their ends were discarded.
    pub attempts_superseded: AtomicU64,
    /// Jobs this process put back in the queue (or ended, if cancelled) after their lease expired.
    pub leases_reaped: AtomicU64,
    /// Live messages the cross-process relay dropped.
    pub relay_dropped: AtomicU64,
    /// Jobs removed by retention (a sweep's jobs included).
    pub jobs_removed: AtomicU64,
    /// Sweeps removed by retention.
    pub sweeps_removed: AtomicU64,
    latency: Mutex<BTreeMap<(String, String, u16), Histogram>>,
}

impl Stats {
    /// Record one request's latency.
    pub fn observe_request(&self, method: &str, route: &str, status: u16, seconds: f64) {
        let mut m = self.latency.lock().unwrap_or_else(|p| p.into_inner());
        let h = m
            .entry((method.to_string(), route.to_string(), status))
            .or_default();
        for (c, b) in h.counts.iter_mut().zip(BUCKETS) {
            if seconds <= b {
                *c += 1;
            }
        }
        h.count += 1;
        h.sum += seconds;
    }

    /// Record a finished simulation attempt.
    pub fn observe_run(&self, steps: u64, wall_ns: u64) {
        self.steps_total.fetch_add(steps, Ordering::Relaxed);
        self.sim_busy_ns.fetch_add(wall_ns, Ordering::Relaxed);
    }

    /// Render everything, with the job counts and queue figures supplied by the caller.
    pub fn render(
        &self,
        jobs: &[(&str, i64)],
        queue_depth: usize,
        queue_capacity: usize,
        workers: usize,
        disk: &[(&str, u64)],
    ) -> String {
        let mut o = String::new();
        let _ = writeln!(
            o,
            "# HELP seasim_disk_bytes Disk in use: the store's data and this process's recordings."
        );
        let _ = writeln!(o, "# TYPE seasim_disk_bytes gauge");
        for (part, bytes) in disk {
            let _ = writeln!(o, "seasim_disk_bytes{{part=\"{part}\"}} {bytes}");
        }
        let _ = writeln!(o, "# HELP seasim_jobs Jobs in the store by status.");
        let _ = writeln!(o, "# TYPE seasim_jobs gauge");
        for (s, n) in jobs {
            let _ = writeln!(o, "seasim_jobs{{status=\"{s}\"}} {n}");
        }
        let _ = writeln!(o, "# HELP seasim_queue_depth Jobs waiting for a worker.");
        let _ = writeln!(o, "# TYPE seasim_queue_depth gauge");
        let _ = writeln!(o, "seasim_queue_depth {queue_depth}");
        let _ = writeln!(o, "# HELP seasim_queue_capacity Most jobs the queue takes.");
        let _ = writeln!(o, "# TYPE seasim_queue_capacity gauge");
        let _ = writeln!(o, "seasim_queue_capacity {queue_capacity}");
        let _ = writeln!(o, "# HELP seasim_workers Worker tasks.");
        let _ = writeln!(o, "# TYPE seasim_workers gauge");
        let _ = writeln!(o, "seasim_workers {workers}");
        let _ = writeln!(o, "# HELP seasim_workers_busy Workers simulating now.");
        let _ = writeln!(o, "# TYPE seasim_workers_busy gauge");
        let _ = writeln!(
            o,
            "seasim_workers_busy {}",
            self.busy_workers.load(Ordering::Relaxed)
        );
        let steps = self.steps_total.load(Ordering::Relaxed);
        let busy_s = self.sim_busy_ns.load(Ordering::Relaxed) as f64 * 1e-9;
        let _ = writeln!(
            o,
            "# HELP seasim_sim_steps_total Integrator steps of finished attempts."
        );
        let _ = writeln!(o, "# TYPE seasim_sim_steps_total counter");
        let _ = writeln!(o, "seasim_sim_steps_total {steps}");
        let _ = writeln!(
            o,
            "# HELP seasim_sim_busy_seconds_total Wall time spent simulating, summed over workers."
        );
        let _ = writeln!(o, "# TYPE seasim_sim_busy_seconds_total counter");
        let _ = writeln!(o, "seasim_sim_busy_seconds_total {busy_s}");
        let _ = writeln!(
            o,
            "# HELP seasim_sim_steps_per_second Steps per busy worker-second, over all finished attempts."
        );
        let _ = writeln!(o, "# TYPE seasim_sim_steps_per_second gauge");
        let rate = if busy_s > 0.0 {
            steps as f64 / busy_s
        } else {
            0.0
        };
        let _ = writeln!(o, "seasim_sim_steps_per_second {rate}");
        let _ = writeln!(
            o,
            "# HELP seasim_telemetry_dropped_total Telemetry samples a live viewer did not get."
        );
        let _ = writeln!(o, "# TYPE seasim_telemetry_dropped_total counter");
        let _ = writeln!(
            o,
            "seasim_telemetry_dropped_total {}",
            self.telemetry_dropped.load(Ordering::Relaxed)
        );
        for (name, help, v) in [
            (
                "seasim_attempts_superseded_total",
                "Attempts whose lease expired before their end was stored (end discarded).",
                &self.attempts_superseded,
            ),
            (
                "seasim_leases_reaped_total",
                "Jobs put back in the queue by this process after their lease expired.",
                &self.leases_reaped,
            ),
            (
                "seasim_relay_dropped_total",
                "Live messages not relayed to other processes (relay queue full).",
                &self.relay_dropped,
            ),
            (
                "seasim_retention_jobs_removed_total",
                "Ended jobs removed by retention (with their traces and recordings).",
                &self.jobs_removed,
            ),
            (
                "seasim_retention_sweeps_removed_total",
                "Sweeps removed by retention, with their jobs.",
                &self.sweeps_removed,
            ),
        ] {
            let _ = writeln!(o, "# HELP {name} {help}");
            let _ = writeln!(o, "# TYPE {name} counter");
            let _ = writeln!(o, "{name} {}", v.load(Ordering::Relaxed));
        }
        let _ = writeln!(
            o,
            "# HELP seasim_http_request_duration_seconds Request latency."
        );
        let _ = writeln!(o, "# TYPE seasim_http_request_duration_seconds histogram");
        let m = self.latency.lock().unwrap_or_else(|p| p.into_inner());
        for ((method, route, status), h) in m.iter() {
            let labels = format!("method=\"{method}\",route=\"{route}\",status=\"{status}\"");
            for (c, b) in h.counts.iter().zip(BUCKETS) {
                let _ = writeln!(
                    o,
                    "seasim_http_request_duration_seconds_bucket{{{labels},le=\"{b}\"}} {c}"
                );
            }
            let _ = writeln!(
                o,
                "seasim_http_request_duration_seconds_bucket{{{labels},le=\"+Inf\"}} {}",
                h.count
            );
            let _ = writeln!(
                o,
                "seasim_http_request_duration_seconds_sum{{{labels}}} {}",
                h.sum
            );
            let _ = writeln!(
                o,
                "seasim_http_request_duration_seconds_count{{{labels}}} {}",
                h.count
            );
        }
        o
    }
}
