//! Live streaming to a Rerun viewer or hub, off the simulation's thread.
//!
//! One streamer thread per server holds a `RecordingStream` per running job (recording id = job
//! id), all connected to the same gRPC URL. Simulations hand it batches through a bounded channel
//! with `try_send`: when the thread is behind (a slow viewer) or stuck (the SDK blocks once about
//! 100 MiB are buffered for a viewer that is not there), batches are dropped and counted, and the
//! simulation goes on at full speed. When a job ends its stream is flushed and dropped on a thread
//! of its own, so a dead viewer cannot hold up the streamer either.

use crate::recording::{JobMeta, log_end, log_samples, log_static};
use rerun::sink::{GrpcSink, GrpcSinkConnectionState, LogSink, SinkFlushError};
use rerun::{MemoryLimit, RecordingStream, RecordingStreamBuilder, ServerOptions};
use seasim_api::RunResult;
use sim_engine::Sample;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// Samples per batch: 0.1 s of 1 kHz telemetry.
pub const BATCH: usize = 100;
/// Commands the streamer thread may have waiting.
const CHANNEL: usize = 256;
/// How long a finished job's stream may take to flush before its telemetry counts as undelivered.
pub const FLUSH_TIMEOUT: Duration = Duration::from_millis(1500);

enum Cmd {
    Start(Box<JobMeta>, Arc<Counters>),
    Batch(String, Vec<Sample>),
    End(String, Option<Box<RunResult>>),
}

#[derive(Debug, Default)]
struct Counters {
    sent: AtomicU64,
    dropped: AtomicU64,
    /// `Some(true)`: flushed to the viewer; `Some(false)`: the flush failed or timed out.
    verdict: Mutex<Option<bool>>,
    done: Condvar,
}

impl Counters {
    fn decide(&self, delivered: bool) {
        let mut v = self
            .verdict
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if v.is_none() {
            *v = Some(delivered);
        }
        self.done.notify_all();
    }
}

/// What became of a job's live telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LiveReport {
    /// Samples handed to the viewer's stream.
    pub samples_sent: u64,
    /// Samples not delivered: dropped while the streamer was behind, plus everything sent if the
    /// final flush failed (the viewer never confirmed it).
    pub samples_dropped: u64,
    /// Whether the final flush reached the viewer.
    pub delivered: bool,
}

/// The live streaming thread and its channel.
#[derive(Debug, Clone)]
pub struct LiveStreamer {
    tx: SyncSender<Cmd>,
    url: String,
    dropped_total: Arc<AtomicU64>,
}

impl std::fmt::Debug for Cmd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Cmd::Start(..) => "Start",
            Cmd::Batch(..) => "Batch",
            Cmd::End(..) => "End",
        })
    }
}

impl LiveStreamer {
    /// Start the streamer thread for viewers or hubs at `url` (e.g.
    /// `rerun+http://127.0.0.1:9876/proxy`).
    pub fn connect(url: impl Into<String>) -> Result<Self, String> {
        let url = url.into();
        // Check the URL now, not at the first job.
        let probe: Result<rerun::external::re_uri::RedapUri, _> = url.parse();
        if !matches!(probe, Ok(rerun::external::re_uri::RedapUri::Proxy(_))) {
            return Err(format!(
                "`{url}` is not a Rerun proxy URL (like rerun+http://127.0.0.1:9876/proxy)"
            ));
        }
        let (tx, rx) = sync_channel(CHANNEL);
        let u = url.clone();
        std::thread::Builder::new()
            .name("rerun-live".into())
            .spawn(move || streamer(rx, u))
            .map_err(|e| e.to_string())?;
        Ok(Self {
            tx,
            url,
            dropped_total: Arc::new(AtomicU64::new(0)),
        })
    }

    /// Where it streams.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Samples dropped over all jobs so far.
    pub fn dropped_total(&self) -> u64 {
        self.dropped_total.load(Ordering::Relaxed)
    }

    /// Open a job's live recording. Never blocks.
    pub fn job(&self, meta: JobMeta) -> JobStream {
        let counters = Arc::new(Counters::default());
        let id = meta.recording_id.clone();
        let started = self
            .tx
            .try_send(Cmd::Start(Box::new(meta), counters.clone()))
            .is_ok();
        JobStream {
            tx: self.tx.clone(),
            id,
            buf: Vec::with_capacity(BATCH),
            counters,
            global: self.dropped_total.clone(),
            started,
        }
    }
}

/// One job's side of the live stream, owned by the simulation's observer.
#[derive(Debug)]
pub struct JobStream {
    tx: SyncSender<Cmd>,
    id: String,
    buf: Vec<Sample>,
    counters: Arc<Counters>,
    global: Arc<AtomicU64>,
    started: bool,
}

impl JobStream {
    /// Add a sample; a full batch goes to the streamer without waiting.
    #[inline]
    pub fn push(&mut self, s: &Sample) {
        self.buf.push(*s);
        if self.buf.len() >= BATCH {
            self.ship();
        }
    }

    fn drop_samples(&self, n: usize) {
        self.counters.dropped.fetch_add(n as u64, Ordering::Relaxed);
        self.global.fetch_add(n as u64, Ordering::Relaxed);
    }

    fn ship(&mut self) {
        if self.buf.is_empty() {
            return;
        }
        let batch = std::mem::replace(&mut self.buf, Vec::with_capacity(BATCH));
        if !self.started {
            self.drop_samples(batch.len());
            return;
        }
        if let Err(
            TrySendError::Full(Cmd::Batch(_, b)) | TrySendError::Disconnected(Cmd::Batch(_, b)),
        ) = self.tx.try_send(Cmd::Batch(self.id.clone(), batch))
        {
            self.drop_samples(b.len());
        }
    }

    /// End the job's stream with its result (`None`: the run could not start), and wait (at most
    /// `wait`) for the viewer to confirm the flush.
    pub fn finish(mut self, end: Option<&RunResult>, wait: Duration) -> LiveReport {
        self.ship();
        let end = end.map(|r| Box::new(r.clone()));
        let ended = self.started && self.tx.try_send(Cmd::End(self.id.clone(), end)).is_ok();
        let delivered = if ended {
            let guard = self
                .counters
                .verdict
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            let (guard, _) = self
                .counters
                .done
                .wait_timeout_while(guard, wait, |v| v.is_none())
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            guard.unwrap_or(false)
        } else {
            false
        };
        let sent = self.counters.sent.load(Ordering::Relaxed);
        let mut dropped = self.counters.dropped.load(Ordering::Relaxed);
        if !delivered && sent > 0 {
            dropped += sent;
            self.global.fetch_add(sent, Ordering::Relaxed);
        }
        LiveReport {
            samples_sent: sent,
            samples_dropped: dropped,
            delivered,
        }
    }
}

/// The SDK's gRPC sink, shared so that its connection state can be watched: a flush only says the
/// data went into the stream, not that a viewer got it, so a connection that dropped at any point
/// marks the job's telemetry as not delivered.
struct Watched(Arc<GrpcSink>);

impl LogSink for Watched {
    fn send(&self, msg: rerun::log::LogMsg) {
        self.0.send(msg);
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        self.0.flush_blocking(timeout)
    }

    fn default_batcher_config(&self) -> rerun::log::ChunkBatcherConfig {
        self.0.default_batcher_config()
    }
}

/// One job's live stream on the streamer thread.
struct Live {
    rec: RecordingStream,
    sink: Arc<GrpcSink>,
    meta: Box<JobMeta>,
    counters: Arc<Counters>,
    /// The connection dropped at some point: nothing more is sent, everything counts as lost.
    lost: bool,
}

impl Live {
    fn check(&mut self) {
        if matches!(self.sink.status(), GrpcSinkConnectionState::Disconnected(_)) {
            self.lost = true;
        }
    }
}

fn open(
    meta: Box<JobMeta>,
    counters: Arc<Counters>,
    uri: &rerun::external::re_uri::ProxyUri,
) -> Option<Live> {
    let sink = Arc::new(GrpcSink::new(uri.clone()));
    // `RecordingStream::new` with our sink directly: `set_sink` would wait (forever, if nobody
    // listens) for the swap's flush.
    let (_, store_info, properties, batcher_config, hooks, _) = meta.builder().into_args();
    let rec = RecordingStream::new(
        store_info,
        properties,
        batcher_config,
        hooks,
        Box::new(Watched(sink.clone())),
    )
    .ok()?;
    let _ = log_static(&rec, &meta);
    Some(Live {
        rec,
        sink,
        meta,
        counters,
        lost: false,
    })
}

fn streamer(rx: Receiver<Cmd>, url: String) {
    let Ok(rerun::external::re_uri::RedapUri::Proxy(uri)) = url.parse() else {
        return;
    };
    let mut streams: HashMap<String, Live> = HashMap::new();
    while let Ok(cmd) = rx.recv() {
        match cmd {
            Cmd::Start(meta, counters) => {
                let id = meta.recording_id.clone();
                match open(meta, counters.clone(), &uri) {
                    Some(live) => {
                        streams.insert(id, live);
                    }
                    None => counters.decide(false),
                }
            }
            Cmd::Batch(id, batch) => {
                if let Some(live) = streams.get_mut(&id) {
                    live.check();
                    let n = batch.len() as u64;
                    if !live.lost && log_samples(&live.rec, &live.meta, &batch).is_ok() {
                        live.counters.sent.fetch_add(n, Ordering::Relaxed);
                    } else {
                        live.counters.dropped.fetch_add(n, Ordering::Relaxed);
                    }
                }
            }
            Cmd::End(id, end) => {
                if let Some(mut live) = streams.remove(&id) {
                    live.check();
                    if let (false, Some(end)) = (live.lost, end) {
                        let _ = log_end(&live.rec, &live.meta, &end);
                    }
                    // Flush and drop on a thread of its own: a dead viewer must not stall the others.
                    let _ = std::thread::Builder::new()
                        .name("rerun-flush".into())
                        .spawn(move || {
                            let flushed = live.rec.flush_with_timeout(FLUSH_TIMEOUT).is_ok();
                            live.check();
                            let connected =
                                matches!(live.sink.status(), GrpcSinkConnectionState::Connected);
                            live.counters.decide(flushed && connected && !live.lost);
                        });
                }
            }
        }
    }
}

/// A gRPC hub hosted in this process: viewers connect to [`ViewerHub::url`] whenever they like and get
/// what is buffered (up to the memory limit, oldest dropped first).
#[derive(Debug)]
pub struct ViewerHub {
    _rec: RecordingStream,
    url: String,
}

impl ViewerHub {
    /// The URL viewers (and the live streamer) connect to.
    pub fn url(&self) -> &str {
        &self.url
    }
}

/// Host a gRPC hub on `bind_ip:port` buffering at most `memory_limit` (e.g. `25%` or `512MiB`).
pub fn serve_hub(bind_ip: &str, port: u16, memory_limit: &str) -> Result<ViewerHub, String> {
    let limit = MemoryLimit::parse(memory_limit).map_err(|e| format!("rerun memory limit: {e}"))?;
    let ip = bind_ip.to_string();
    // Built on a plain thread: the SDK must not run inside an async runtime's context.
    let rec = std::thread::spawn(move || {
        RecordingStreamBuilder::new(crate::APP_ID)
            .recording_id("seasim-hub")
            .serve_grpc_opts(
                ip,
                port,
                ServerOptions {
                    memory_limit: limit,
                    ..Default::default()
                },
            )
            .map_err(|e| e.to_string())
    })
    .join()
    .map_err(|_| "the hub thread panicked".to_string())??;
    Ok(ViewerHub {
        _rec: rec,
        url: format!("rerun+http://{bind_ip}:{port}/proxy"),
    })
}
