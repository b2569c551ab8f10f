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
use axum::extract::{Path, Query, State};
use axum::response::Response;
use futures_util::{Sink, SinkExt, Stream, StreamExt};
use serde::Deserialize;
use serde_json::json;
use std::sync::Arc;
use tokio::sync::broadcast;
use uuid::Uuid;

/// Stream options.
#[derive(Debug, Deserialize)]
pub struct StreamQuery {
    /// Sample rate to send (Hz of simulated time), default 50.
    pub rate_hz: Option<f64>,
}

/// Upgrade to a WebSocket stream of the job.
pub async fn stream(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<StreamQuery>,
    ws: WebSocketUpgrade,
) -> Result<Response, AppError> {
    let id = Uuid::parse_str(&id).map_err(|_| AppError::NotFound(format!("job {id}")))?;
    let rate = q.rate_hz.unwrap_or(50.0);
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
    let source = match state.hub.get(id) {
        Some(live) if !rec.status.is_final() => Source::Live(live.subscribe()),
        _ => Source::Done(final_from_record(&rec)),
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

/// The final message of a stored job.
pub fn final_from_record(rec: &crate::store::JobRecord) -> LiveMsg {
    LiveMsg::Final {
        status: rec.status,
        result: rec
            .result
            .as_deref()
            .and_then(|s| serde_json::from_str(s).ok()),
        error: rec.error.clone(),
    }
}

fn text(m: &LiveMsg) -> String {
    serde_json::to_string(m)
        .unwrap_or_else(|e| json!({"type": "error", "message": e.to_string()}).to_string())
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
                    sink.send(json!({"type": "lagged", "missed": n}).to_string()).await?;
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
    json!({
        "type": "state",
        "status": s.status.unwrap_or(JobStatus::Queued),
        "progress": s.fraction,
        "t_s": s.t_s,
        "sample": s.last_sample,
    })
    .to_string()
}
