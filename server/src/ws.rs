//! `GET /v1/jobs/{id}/stream`: a job's states, live, over WebSocket.
//!
//! The protocol (JSON text messages, each with a `type`):
//! 1. `state`: where the job stands when the client joins (status, progress, latest sample);
//! 2. `sample`s decimated to the client's `rate_hz` (default 50 Hz of simulated time), `progress`
//!    and `status` messages as they happen, and `lagged` (`missed`: how many messages this client
//!    lost because it read too slowly);
//! 3. `final`: the status and the result (metrics), after which the server closes the stream.
//!
//! [`pump`] is written over a generic `Sink` and `Stream` so that it can be tested with channels.

use crate::error::AppError;
use crate::live::{LiveMsg, Snapshot};
use crate::state::AppState;
use crate::store::JobStatus;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::response::Response;
use futures_util::{Sink, SinkExt, Stream, StreamExt};
use serde::Deserialize;
use std::sync::Arc;
use tokio::sync::broadcast;
use uuid::Uuid;

/// Stream options.
#[derive(Debug, Deserialize)]
pub struct StreamQuery {
    /// Sample rate to send (Hz of simulated time), default 50.
    pub rate_hz: Option<String>,
}

/// Upgrade to a WebSocket stream of the job.
pub async fn stream(
    State(state): State<AppState>,
    Path(id): Path<String>,
    crate::routes::ApiQuery(q): crate::routes::ApiQuery<StreamQuery>,
    headers: axum::http::HeaderMap,
    ws: WebSocketUpgrade,
) -> Result<Response, AppError> {
    let header = |h| headers.get(h).and_then(|v| v.to_str().ok());
    let origin = header(axum::http::header::ORIGIN);
    if !crate::access::origin_allowed(
        origin,
        header(axum::http::header::HOST),
        &state.config.cors_origins,
    ) {
        return Err(AppError::ForbiddenOrigin(
            origin.unwrap_or_default().to_string(),
        ));
    }
    let id = Uuid::parse_str(&id).map_err(|_| AppError::NotFound(format!("job {id}")))?;
    let rate = crate::routes::query_value::<f64>("rate_hz", q.rate_hz.as_deref())?.unwrap_or(50.0);
    if !(rate.is_finite() && rate > 0.0 && rate <= 1e5) {
        return Err(AppError::BadQuery {
            field: "rate_hz".into(),
            reason: format!("must be in (0, 100000], got {rate}"),
        });
    }
    let rec = state
        .store
        .get_job(id)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("job {id}")))?;
    // Subscribe before the upgrade completes, so nothing between now and the first read is lost.
    // A job that runs in another process gets its entry here, fed by the relay; the job is read
    // again after subscribing, since it may have ended before the entry existed.
    let source = if rec.status.is_final() {
        Source::Done(rec.final_msg())
    } else {
        let live = state.hub.open(id);
        if rec.status == JobStatus::Running && !live.is_local() {
            live.status(JobStatus::Running);
        }
        let sub = live.subscribe();
        match state.store.get_job(id).await? {
            Some(now) if now.status.is_final() => {
                if !live.is_local() {
                    state.hub.close(id);
                }
                Source::Done(now.final_msg())
            }
            _ => Source::Live(sub),
        }
    };
    Ok(ws.on_upgrade(move |socket: WebSocket| async move {
        let (sink, stream) = socket.split();
        let sink =
            sink.with(|s: String| async move { Ok::<_, axum::Error>(Message::Text(s.into())) });
        let incoming = stream.map(|_| ());
        let _ = pump(Box::pin(sink), incoming, source, rate).await;
    }))
}

/// Where the messages come from.
#[derive(Debug)]
pub enum Source {
    /// A live job: its receiver and snapshot.
    Live((broadcast::Receiver<Arc<LiveMsg>>, Snapshot)),
    /// A job that has ended: its final message.
    Done(LiveMsg),
}

fn text(m: &LiveMsg) -> String {
    serde_json::to_string(m).unwrap_or_else(|e| {
        text(&LiveMsg::Error {
            message: e.to_string(),
        })
    })
}

/// Forward a job's messages to `sink` until the final one (or until the client goes away: `incoming`
/// ends). Samples are decimated to `rate_hz` of simulated time.
pub async fn pump<Si, St>(
    mut sink: Si,
    incoming: St,
    source: Source,
    rate_hz: f64,
) -> Result<(), Si::Error>
where
    Si: Sink<String> + Unpin,
    St: Stream<Item = ()> + Send,
{
    let (mut rx, snap) = match source {
        Source::Done(m) => {
            sink.send(state_msg(&Snapshot {
                status: match &m {
                    LiveMsg::Final { status, .. } => Some(*status),
                    _ => None,
                },
                fraction: 1.0,
                ..Snapshot::default()
            }))
            .await?;
            sink.send(text(&m)).await?;
            return sink.close().await;
        }
        Source::Live(x) => x,
    };
    sink.send(state_msg(&snap)).await?;
    if let Some(f) = snap.final_msg {
        sink.send(text(&f)).await?;
        return sink.close().await;
    }
    let period = 1.0 / rate_hz;
    let mut next_t = snap.last_sample.map_or(0.0, |s| s.t + period);
    let mut incoming = std::pin::pin!(incoming);
    loop {
        tokio::select! {
            msg = rx.recv() => match msg {
                Ok(m) => {
                    match &*m {
                        LiveMsg::Sample(s) => {
                            if s.t + 1e-12 < next_t {
                                continue;
                            }
                            next_t = s.t + period;
                        }
                        LiveMsg::Final { .. } => {
                            sink.send(text(&m)).await?;
                            return sink.close().await;
                        }
                        _ => {}
                    }
                    sink.send(text(&m)).await?;
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    sink.send(text(&LiveMsg::Lagged { missed: n })).await?;
                }
                Err(broadcast::error::RecvError::Closed) => return sink.close().await,
            },
            client = incoming.next() => {
                if client.is_none() {
                    return Ok(());
                }
            }
        }
    }
}

fn state_msg(s: &Snapshot) -> String {
    text(&LiveMsg::State {
        status: s.status.unwrap_or(JobStatus::Queued),
        progress: s.fraction,
        t_s: s.t_s,
        sample: s.last_sample,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::live::{CHANNEL_CAPACITY, Hub};
    use serde_json::Value;
    use sim_engine::Sample;
    use std::sync::Mutex;

    /// A sink that collects what it is sent.
    fn collector() -> (
        impl Sink<String, Error = std::convert::Infallible> + Unpin,
        Arc<Mutex<Vec<Value>>>,
    ) {
        let out = Arc::new(Mutex::new(Vec::new()));
        let o = out.clone();
        let sink = futures_util::sink::unfold((), move |(), s: String| {
            let o = o.clone();
            async move {
                o.lock()
                    .expect("lock")
                    .push(serde_json::from_str(&s).expect("json"));
                Ok(())
            }
        });
        (Box::pin(sink), out)
    }

    fn sample(t: f64) -> Sample {
        Sample {
            t,
            ..Sample::default()
        }
    }

    #[tokio::test]
    async fn decimates_samples_and_ends_with_the_final_message() {
        let hub = Hub::default();
        let live = hub.open(Uuid::new_v4());
        live.status(JobStatus::Running);
        let (sink, out) = collector();
        let src = Source::Live(live.subscribe());
        let task = tokio::spawn(pump(sink, futures_util::stream::pending(), src, 50.0));
        for k in 0..=1000 {
            live.sample(&sample(f64::from(k) * 1e-3));
            if k % 200 == 0 {
                tokio::task::yield_now().await;
            }
        }
        live.finish(LiveMsg::Final {
            status: JobStatus::Succeeded,
            result: None,
            error: None,
        });
        task.await.expect("pump").expect("sink");
        let msgs = out.lock().expect("lock").clone();
        assert_eq!(msgs[0]["type"], "state");
        assert_eq!(msgs[0]["status"], "running");
        assert_eq!(msgs.last().expect("last")["type"], "final");
        let ts: Vec<f64> = msgs
            .iter()
            .filter(|m| m["type"] == "sample")
            .map(|m| m["t"].as_f64().expect("t"))
            .collect();
        // 1 s of samples at 1 kHz decimated to 50 Hz: 51 samples, 20 ms apart.
        assert_eq!(ts.len(), 51, "{ts:?}");
        assert!(ts.windows(2).all(|w| (w[1] - w[0] - 0.02).abs() < 1e-9));
    }

    #[tokio::test]
    async fn a_slow_reader_is_told_what_it_missed() {
        let hub = Hub::default();
        let live = hub.open(Uuid::new_v4());
        let src = Source::Live(live.subscribe());
        // Everything is sent before the reader starts: the channel overflows.
        let extra = 500;
        for k in 0..(CHANNEL_CAPACITY + extra) {
            live.sample(&sample(k as f64));
        }
        live.finish(LiveMsg::Final {
            status: JobStatus::Succeeded,
            result: None,
            error: None,
        });
        let (sink, out) = collector();
        pump(sink, futures_util::stream::pending(), src, 1e5)
            .await
            .expect("sink");
        let msgs = out.lock().expect("lock").clone();
        let lagged: Vec<&Value> = msgs.iter().filter(|m| m["type"] == "lagged").collect();
        assert_eq!(lagged.len(), 1);
        assert_eq!(lagged[0]["missed"], extra + 1);
        assert_eq!(msgs.last().expect("last")["type"], "final");
    }

    #[tokio::test]
    async fn a_job_that_has_ended_gets_state_and_final() {
        let (sink, out) = collector();
        let fin = LiveMsg::Final {
            status: JobStatus::Diverged,
            result: None,
            error: None,
        };
        pump(
            sink,
            futures_util::stream::pending(),
            Source::Done(fin),
            50.0,
        )
        .await
        .expect("sink");
        let msgs = out.lock().expect("lock").clone();
        assert_eq!(msgs.len(), 2);
        assert_eq!(msgs[0]["status"], "diverged");
        assert_eq!(msgs[1]["type"], "final");
    }
}
