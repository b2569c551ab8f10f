//! Live jobs across processes, through PostgreSQL's `LISTEN`/`NOTIFY`.
//!
//! A worker process relays what its running jobs publish (status, progress and samples decimated
//! to [`RELAY_HZ`] of simulated time) as [`LiveNote`]s on [`LIVE_CHANNEL`], batched every
//! [`BATCH_PERIOD`] and packed under PostgreSQL's 8000-byte payload limit. The simulation thread
//! hands messages to the relay with `try_send` on a bounded channel, so a slow database never
//! slows a simulation: what does not fit is dropped and counted, as for a slow WebSocket client.
//!
//! An API process listens ([`listen`]) and feeds the notes into its own hub, where its WebSocket
//! clients read them exactly as they read a job running in the same process. A job's end is
//! announced by the store in the statement that stores it, so a note that a job ended always
//! finds its end stored. The same listener wakes idle workers when jobs are queued.

use crate::live::LiveMsg;
use crate::state::AppState;
use crate::stats::Stats;
use crate::store::postgres::{JOBS_CHANNEL, LIVE_CHANNEL, LiveNote, PgStore};
use sqlx::postgres::PgListener;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use uuid::Uuid;

/// Rate of relayed samples and progress (Hz of simulated time): a WebSocket client of another
/// process gets at most this rate, whatever its `rate_hz`.
pub const RELAY_HZ: f64 = 50.0;
/// Largest payload the relay sends (PostgreSQL refuses 8000 bytes and more).
pub const PAYLOAD_BUDGET: usize = 7900;
/// How often the relay sends what has gathered.
pub const BATCH_PERIOD: Duration = Duration::from_millis(50);
/// Messages waiting to be relayed, at most.
const QUEUE: usize = 8192;

/// The worker side of the relay: cheap to clone, never blocks.
#[derive(Debug, Clone)]
pub struct Relay {
    tx: mpsc::Sender<(Uuid, LiveMsg)>,
}

impl Relay {
    /// Start the task that sends relayed messages through `pg`.
    pub fn start(pg: Arc<PgStore>) -> Self {
        let (tx, rx) = mpsc::channel(QUEUE);
        tokio::spawn(send_batches(pg, rx));
        Self { tx }
    }

    /// Queue `msg` of `job` for relaying, or drop it (counted in `stats`) when the queue is full.
    pub fn send(&self, stats: &Stats, job: Uuid, msg: LiveMsg) {
        if self.tx.try_send((job, msg)).is_err() {
            stats.relay_dropped.inc();
        }
    }
}

async fn send_batches(pg: Arc<PgStore>, mut rx: mpsc::Receiver<(Uuid, LiveMsg)>) {
    let mut batch = Vec::new();
    while rx.recv_many(&mut batch, QUEUE).await > 0 {
        for payload in pack(pg.origin(), &batch) {
            if let Err(e) = pg.notify(LIVE_CHANNEL, &payload).await {
                tracing::warn!(error = %e, "relaying live messages failed");
            }
        }
        batch.clear();
        tokio::time::sleep(BATCH_PERIOD).await;
    }
}

/// Pack messages into notes of at most [`PAYLOAD_BUDGET`] bytes, one job per note, keeping their
/// order within each job.
pub fn pack(from: Uuid, batch: &[(Uuid, LiveMsg)]) -> Vec<String> {
    let empty_len = |job| {
        serde_json::to_string(&LiveNote {
            job,
            from,
            ended: false,
            msgs: Vec::new(),
        })
        .map_or(0, |s| s.len())
    };
    let mut out = Vec::new();
    let mut note: Option<(LiveNote, usize)> = None;
    let flush = |note: &mut Option<(LiveNote, usize)>, out: &mut Vec<String>| {
        if let Some((n, _)) = note.take()
            && let Ok(s) = serde_json::to_string(&n)
        {
            out.push(s);
        }
    };
    for (job, msg) in batch {
        // `"msgs":[...]` and a comma between messages.
        let len = serde_json::to_string(msg).map_or(usize::MAX, |s| s.len()) + 1;
        if note
            .as_ref()
            .is_some_and(|(n, used)| n.job != *job || used + len > PAYLOAD_BUDGET)
        {
            flush(&mut note, &mut out);
        }
        let (n, used) = note.get_or_insert_with(|| {
            (
                LiveNote {
                    job: *job,
                    from,
                    ended: false,
                    msgs: Vec::new(),
                },
                empty_len(*job) + "\"msgs\":[]".len() + 1,
            )
        });
        if *used + len > PAYLOAD_BUDGET {
            tracing::warn!(job = %job, bytes = len, "a live message too large to relay");
            continue;
        }
        n.msgs.push(msg.clone());
        *used += len;
    }
    flush(&mut note, &mut out);
    out
}

/// Listen for notifications: wake idle workers when jobs are queued (`wake_workers`), and feed
/// relayed messages and job ends into this process's hub (`feed_hub`, for its WebSocket clients).
/// Runs until the process ends; a lost connection is re-established, after which every job this
/// process is watching is checked against the store (an end announced while the connection was
/// down would otherwise be missed).
pub async fn listen(state: AppState, pg: Arc<PgStore>, wake_workers: bool, feed_hub: bool) {
    let channels: Vec<&str> = [(wake_workers, JOBS_CHANNEL), (feed_hub, LIVE_CHANNEL)]
        .into_iter()
        .filter_map(|(on, c)| on.then_some(c))
        .collect();
    loop {
        let mut listener = match PgListener::connect_with(pg.pool()).await {
            Ok(l) => l,
            Err(e) => {
                tracing::warn!(error = %e, "connecting the notification listener failed");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        if let Err(e) = listener.listen_all(channels.iter().copied()).await {
            tracing::warn!(error = %e, "LISTEN failed");
            tokio::time::sleep(Duration::from_secs(1)).await;
            continue;
        }
        resync(&state).await;
        loop {
            match listener.try_recv().await {
                Ok(Some(n)) if n.channel() == JOBS_CHANNEL => state.queue.notify.notify_one(),
                Ok(Some(n)) => on_note(&state, &pg, n.payload()).await,
                Ok(None) => {
                    // The connection was lost and is back: notes in between are gone.
                    tracing::warn!("the notification listener reconnected");
                    resync(&state).await;
                    if wake_workers {
                        state.queue.notify.notify_one();
                    }
                }
                Err(e) => {
                    tracing::warn!(error = %e, "the notification listener failed");
                    break;
                }
            }
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
}

async fn on_note(state: &AppState, pg: &PgStore, payload: &str) {
    let note: LiveNote = match serde_json::from_str(payload) {
        Ok(n) => n,
        Err(e) => {
            tracing::warn!(error = %e, "a malformed live note");
            return;
        }
    };
    // Only jobs somebody here watches have an entry in this process's hub.
    let Some(live) = state.hub.get(note.job) else {
        return;
    };
    if note.ended {
        // Whoever ended it (this process too: a reaper's cancellation), the end is stored.
        finish_if_ended(state, note.job).await;
        return;
    }
    if note.from == pg.origin() {
        // Our own job: the hub has these already.
        return;
    }
    for m in note.msgs {
        live.relayed(m);
    }
}

/// If job `id` has ended in the store, send its final message to this process's watchers and
/// forget it.
pub async fn finish_if_ended(state: &AppState, id: Uuid) {
    match state.store.get_job(id).await {
        Ok(Some(rec)) if rec.status.is_final() => {
            if let Some(live) = state.hub.get(id) {
                live.finish(rec.final_msg());
            }
            state.hub.close(id);
        }
        Ok(_) => {}
        Err(e) => tracing::warn!(job = %id, error = %e, "reading a job's end failed"),
    }
}

/// Check every watched job against the store.
async fn resync(state: &AppState) {
    for live in state.hub.all() {
        finish_if_ended(state, live.id).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::JobStatus;

    fn sample(t: f64) -> LiveMsg {
        LiveMsg::Sample(sim_engine::Sample {
            t,
            phi_d: 0.123456789,
            phi: -0.987654321,
            e: 1e-7,
            dphi: 3.25,
            delta: 6e-4,
            ddelta: -1e-3,
            u_eq: -7e6,
            s: 0.5,
            tau_d: 0.0,
            motor: None,
        })
    }

    #[test]
    fn notes_stay_under_the_payload_limit_and_keep_every_message_in_order() {
        let (a, b) = (Uuid::new_v4(), Uuid::new_v4());
        let mut batch: Vec<(Uuid, LiveMsg)> = (0..300).map(|k| (a, sample(f64::from(k)))).collect();
        batch.push((
            b,
            LiveMsg::Status {
                status: JobStatus::Running,
            },
        ));
        batch.extend((300..400).map(|k| (a, sample(f64::from(k)))));
        let notes = pack(Uuid::new_v4(), &batch);
        assert!(notes.len() >= 4, "{} notes", notes.len());
        let mut seen = Vec::new();
        for n in &notes {
            assert!(n.len() <= PAYLOAD_BUDGET, "{} bytes", n.len());
            let note: LiveNote = serde_json::from_str(n).expect("a note parses");
            for m in note.msgs {
                seen.push((note.job, m));
            }
        }
        assert_eq!(seen.len(), batch.len());
        for ((j1, m1), (j2, m2)) in seen.iter().zip(&batch) {
            assert_eq!(j1, j2);
            assert_eq!(
                serde_json::to_string(m1).expect("json"),
                serde_json::to_string(m2).expect("json")
            );
        }
    }
}
