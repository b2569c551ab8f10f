//! Shared server state: configuration, store, live jobs, queue accounting and statistics.

use crate::config::Config;
use crate::error::AppError;
use crate::live::Hub;
use crate::stats::Stats;
use crate::store::Store;
use crate::viz::Viz;
use sim_engine::{EngineError, Memo, Observer, Outcome, Scenario};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use tokio::sync::{Notify, watch};

/// The function that runs one simulation: `sim_engine::simulate_in` with the server's [`Memo`],
/// replaceable in tests (for example by one that panics, to check that a panicking job fails
/// alone).
pub type Runner =
    Arc<dyn Fn(&Scenario, &mut dyn Observer, &Memo) -> Result<Outcome, EngineError> + Send + Sync>;

/// The engine's own runner.
pub fn engine_runner() -> Runner {
    Arc::new(sim_engine::simulate_in)
}

/// Queue accounting: how many jobs wait, against the capacity. The jobs themselves are in the store;
/// this counter makes "queue full" a constant-time check taken before anything is written, so a
/// refused submission leaves no trace.
#[derive(Debug)]
pub struct Queue {
    queued: Mutex<usize>,
    capacity: usize,
    /// Wakes idle workers when jobs arrive.
    pub notify: Notify,
}

impl Queue {
    /// An empty queue of `capacity`.
    pub fn new(capacity: usize) -> Self {
        Self {
            queued: Mutex::new(0),
            capacity,
            notify: Notify::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, usize> {
        self.queued
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Reserve room for `n` jobs, all or none.
    pub fn reserve(&self, n: usize) -> Result<(), AppError> {
        let mut q = self.lock();
        if *q + n > self.capacity {
            return Err(AppError::QueueFull {
                queued: *q,
                capacity: self.capacity,
                retry_after_s: 1,
            });
        }
        *q += n;
        Ok(())
    }

    /// Count `n` jobs the server queued itself to continue accepted work (the next run of a
    /// margin search): never refused, so that accepted work is not lost to a full queue.
    pub fn admit(&self, n: usize) {
        *self.lock() += n;
    }

    /// `n` jobs left the queue (claimed, cancelled, or a failed insert).
    pub fn release(&self, n: usize) {
        let mut q = self.lock();
        *q = q.saturating_sub(n);
    }

    /// Set the count (at startup, from the store).
    pub fn set(&self, n: usize) {
        *self.lock() = n;
    }

    /// Jobs waiting now.
    pub fn depth(&self) -> usize {
        *self.lock()
    }

    /// Capacity.
    pub fn capacity(&self) -> usize {
        self.capacity
    }
}

/// Everything the handlers and workers share.
pub struct Inner {
    /// Configuration.
    pub config: Config,
    /// Scenario limits derived from it.
    pub limits: seasim_api::Limits,
    /// The stability bounds and reference ranges that validations and runs compute: the jobs of
    /// a sweep or a margin search share plants and references.
    pub memo: Memo,
    /// Durable store.
    pub store: Arc<dyn Store>,
    /// Live jobs.
    pub hub: Hub,
    /// Queue accounting.
    pub queue: Queue,
    /// Counters for `/metrics`.
    pub stats: Stats,
    /// Runs simulations.
    pub runner: Runner,
    /// Rerun streaming and recordings.
    pub viz: Viz,
    /// Relays this process's live jobs to the others (a shared store's workers only).
    pub relay: Option<crate::relay::Relay>,
    /// The tokens that open `/v1` (none: open).
    pub tokens: crate::access::Tokens,
    /// `--submit-rate`, per client address.
    pub submit_limit: Option<crate::access::SubmitLimit>,
    /// This process's worker ids start with this: `host/pid`.
    pub process_id: String,
    /// Validations allowed to run at once (one per core): more wait their turn.
    pub validations: tokio::sync::Semaphore,
    /// Set when shutdown begins: workers stop claiming, running jobs go back to the queue.
    pub shutting_down: AtomicBool,
    /// Tells idle workers to exit.
    pub shutdown_tx: watch::Sender<bool>,
    /// Wakes [`crate::margins::drive`] when a job of no sweep ends here: the job may be a margin
    /// or design search's run.
    pub search_wake: Notify,
}

impl std::fmt::Debug for Inner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Inner")
            .field("config", &self.config)
            .field("queue", &self.queue)
            .finish_non_exhaustive()
    }
}

/// Cheaply clonable handle on [`Inner`].
#[derive(Debug, Clone)]
pub struct AppState(pub Arc<Inner>);

impl std::ops::Deref for AppState {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.0
    }
}

impl AppState {
    /// Whether shutdown has begun.
    pub fn is_shutting_down(&self) -> bool {
        self.shutting_down.load(Ordering::Acquire)
    }
}
