//! Live jobs: what a running (or queued) job publishes to WebSocket clients, and its cancel flag.
//!
//! A live job that somebody watches has a bounded broadcast channel, made by the first subscriber
//! (a queue of a thousand unwatched jobs would otherwise hold a thousand buffers of
//! [`CHANNEL_CAPACITY`] slots). The simulation thread sends into it without ever waiting: a slow
//! client falls behind, loses the oldest messages and is told how many it missed,
//! while the simulation runs on and memory stays bounded. A snapshot of where the job stands lets a
//! client that joins late start from the current state.

use crate::store::JobStatus;
pub use seasim_api::LiveMsg;
use sim_engine::Sample;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use tokio::sync::broadcast;
use uuid::Uuid;

/// Messages buffered per live job: about 4 s of 1 kHz telemetry.
pub const CHANNEL_CAPACITY: usize = 4096;

/// Where a live job stands, for clients that join late.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// Status (None until known).
    pub status: Option<JobStatus>,
    /// Fraction done.
    pub fraction: f64,
    /// Simulated time reached (s).
    pub t_s: f64,
    /// The latest sample.
    pub last_sample: Option<Sample>,
    /// The final message, once sent.
    pub final_msg: Option<Arc<LiveMsg>>,
}

/// Why a worker should stop a running job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// Keep going.
    None = 0,
    /// A user cancelled it.
    Cancelled = 1,
    /// The server is shutting down: put it back in the queue.
    Shutdown = 2,
}

/// A live job.
#[derive(Debug)]
pub struct LiveJob {
    /// The job.
    pub id: Uuid,
    /// Made by the first subscriber; until then every message lives only in the snapshot.
    tx: OnceLock<broadcast::Sender<Arc<LiveMsg>>>,
    stop: AtomicU8,
    /// A worker of this process runs the job (rather than a relay feeding it from another).
    local: AtomicBool,
    snapshot: Mutex<Snapshot>,
}

impl LiveJob {
    fn new(id: Uuid) -> Self {
        Self {
            id,
            tx: OnceLock::new(),
            stop: AtomicU8::new(0),
            local: AtomicBool::new(false),
            snapshot: Mutex::new(Snapshot {
                status: Some(JobStatus::Queued),
                ..Snapshot::default()
            }),
        }
    }

    /// Subscribe, then read the snapshot: together they miss nothing (a message sent after the
    /// subscription arrives on the receiver; anything before is summarised by the snapshot, which
    /// every publisher updates before it looks for a channel).
    pub fn subscribe(&self) -> (broadcast::Receiver<Arc<LiveMsg>>, Snapshot) {
        let rx = self
            .tx
            .get_or_init(|| broadcast::channel(CHANNEL_CAPACITY).0)
            .subscribe();
        let snap = self.lock().clone();
        (rx, snap)
    }

    /// Send `msg` to the subscribers, if any (never blocks; with none it is dropped, the snapshot
    /// having been updated). `msg` is built only when somebody listens.
    fn send(&self, msg: impl FnOnce() -> LiveMsg) {
        if let Some(tx) = self.tx.get()
            && tx.receiver_count() > 0
        {
            let _ = tx.send(Arc::new(msg()));
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Snapshot> {
        // A poisoned snapshot is still a valid snapshot: take it.
        self.snapshot
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Publish a sample (never blocks).
    pub fn sample(&self, s: &Sample) {
        self.sample_msg(*s);
    }

    /// Publish a message relayed from the process that runs the job.
    pub fn relayed(&self, msg: LiveMsg) {
        match msg {
            LiveMsg::Sample(m) => self.sample_msg(m),
            LiveMsg::Progress {
                t_s,
                fraction,
                steps,
            } => self.progress(t_s, fraction, steps),
            LiveMsg::Status { status } => self.status(status),
            m @ LiveMsg::Final { .. } => self.finish(m),
            // The stream's own messages are not relayed.
            LiveMsg::State { .. } | LiveMsg::Lagged { .. } | LiveMsg::Error { .. } => {}
        }
    }

    fn sample_msg(&self, m: Sample) {
        self.lock().last_sample = Some(m);
        // Nobody watching (the usual case in a sweep): the snapshot is all a late joiner needs.
        self.send(|| LiveMsg::Sample(m));
    }

    /// Publish progress.
    pub fn progress(&self, t_s: f64, fraction: f64, steps: u64) {
        {
            let mut s = self.lock();
            s.t_s = t_s;
            s.fraction = fraction;
        }
        self.send(|| LiveMsg::Progress {
            t_s,
            fraction,
            steps,
        });
    }

    /// Publish a status change.
    pub fn status(&self, status: JobStatus) {
        self.lock().status = Some(status);
        self.send(|| LiveMsg::Status { status });
    }

    /// Publish the final message.
    pub fn finish(&self, msg: LiveMsg) {
        let msg = Arc::new(msg);
        {
            let mut s = self.lock();
            if let LiveMsg::Final { status, .. } = &*msg {
                s.status = Some(*status);
            }
            s.final_msg = Some(msg.clone());
        }
        if let Some(tx) = self.tx.get() {
            let _ = tx.send(msg);
        }
    }

    /// Ask the worker to stop.
    pub fn request_stop(&self, r: StopReason) {
        // Cancellation wins over shutdown: a cancelled job must not be re-queued.
        let _ = self
            .stop
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |cur| {
                (cur != StopReason::Cancelled as u8 && r != StopReason::None).then_some(r as u8)
            });
    }

    /// Whether and why to stop.
    pub fn stop_reason(&self) -> StopReason {
        match self.stop.load(Ordering::Acquire) {
            1 => StopReason::Cancelled,
            2 => StopReason::Shutdown,
            _ => StopReason::None,
        }
    }

    /// Mark whether a worker of this process runs the job.
    pub fn set_local(&self, local: bool) {
        self.local.store(local, Ordering::Release);
    }

    /// Whether a worker of this process runs the job.
    pub fn is_local(&self) -> bool {
        self.local.load(Ordering::Acquire)
    }

    /// Fraction done, if running.
    pub fn fraction(&self) -> f64 {
        self.lock().fraction
    }
}

/// All live jobs.
#[derive(Debug, Default)]
pub struct Hub {
    jobs: Mutex<HashMap<Uuid, Arc<LiveJob>>>,
}

impl Hub {
    fn map(&self) -> std::sync::MutexGuard<'_, HashMap<Uuid, Arc<LiveJob>>> {
        self.jobs
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The live job for `id`, created if missing.
    pub fn open(&self, id: Uuid) -> Arc<LiveJob> {
        self.map()
            .entry(id)
            .or_insert_with(|| Arc::new(LiveJob::new(id)))
            .clone()
    }

    /// The live job for `id`, if there is one.
    pub fn get(&self, id: Uuid) -> Option<Arc<LiveJob>> {
        self.map().get(&id).cloned()
    }

    /// Forget a job that has ended (its subscribers keep their receivers).
    pub fn close(&self, id: Uuid) {
        self.map().remove(&id);
    }

    /// Every live job.
    pub fn all(&self) -> Vec<Arc<LiveJob>> {
        self.map().values().cloned().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cancellation_wins_over_shutdown() {
        let j = LiveJob::new(Uuid::new_v4());
        assert_eq!(j.stop_reason(), StopReason::None);
        j.request_stop(StopReason::Shutdown);
        assert_eq!(j.stop_reason(), StopReason::Shutdown);
        j.request_stop(StopReason::Cancelled);
        assert_eq!(j.stop_reason(), StopReason::Cancelled);
        j.request_stop(StopReason::Shutdown);
        assert_eq!(j.stop_reason(), StopReason::Cancelled);
    }

    #[tokio::test]
    async fn a_slow_subscriber_lags_but_never_blocks_the_sender() {
        let j = LiveJob::new(Uuid::new_v4());
        let (mut rx, snap) = j.subscribe();
        assert_eq!(snap.status, Some(JobStatus::Queued));
        let s = Sample::default();
        for _ in 0..(CHANNEL_CAPACITY + 100) {
            j.sample(&s);
        }
        match rx.recv().await {
            Err(broadcast::error::RecvError::Lagged(n)) => assert_eq!(n, 100),
            other => panic!("expected lag, got {other:?}"),
        }
    }

    #[tokio::test]
    async fn an_unwatched_job_has_no_channel_and_a_late_joiner_gets_where_it_stands() {
        let j = LiveJob::new(Uuid::new_v4());
        j.status(JobStatus::Running);
        let s = Sample {
            t: 0.25,
            phi: 0.1,
            ..Sample::default()
        };
        j.sample(&s);
        j.progress(0.25, 0.5, 1000);
        assert!(
            j.tx.get().is_none(),
            "nobody subscribed, yet a channel was made"
        );

        let (mut rx, snap) = j.subscribe();
        assert!(j.tx.get().is_some());
        assert_eq!(snap.status, Some(JobStatus::Running));
        assert_eq!((snap.t_s, snap.fraction), (0.25, 0.5));
        assert_eq!(snap.last_sample.map(|m| (m.t, m.phi)), Some((0.25, 0.1)));
        // From now on messages arrive on the receiver.
        j.progress(0.5, 1.0, 2000);
        match rx.recv().await.as_deref() {
            Ok(LiveMsg::Progress { steps, .. }) => assert_eq!(*steps, 2000),
            other => panic!("expected progress, got {other:?}"),
        }
    }
}
