//! Traces served as CSV or columnar JSON, both keeping every value exactly (shortest round-trip
//! formatting).
//!
//! A trace is served as a stream ([`body`]): the store is read [`CHUNK_ROWS`] rows at a time and
//! each piece is encoded and sent before the next is read, so a request holds a few hundred
//! kilobytes whatever the trace's length. Columnar JSON (`{"t": [...], "phi_d": [...]}`) is
//! column-major while the store is row-major, so JSON reads the trace once per column; CSV once.

use crate::store::{Store, StoreResult, TraceShape};
use crate::trace::{CHUNK_ROWS, rows};
use axum::body::{Body, Bytes};
use futures_util::stream;
use std::io::Write as _;
use std::sync::Arc;
use tokio::sync::mpsc;
use uuid::Uuid;

/// Samples encoded per piece of the response body.
const PIECE_ROWS: usize = 1024;

/// How a trace is written out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `{"t": [...], "phi_d": [...], ...}`; non-finite values are `null`.
    Json,
    /// The header `t,phi_d,...,tau_d`, then one line per sample.
    Csv,
}

impl Format {
    /// The response's `Content-Type`.
    pub fn content_type(self) -> &'static str {
        match self {
            Format::Json => "application/json",
            Format::Csv => "text/csv; charset=utf-8",
        }
    }
}

/// Which samples of a trace are served: those with `from_s <= t <= to_s`, and of those the first
/// and every `every`-th after it. Samples are stored in time order, which lets a pass stop at the
/// first sample after `to_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Selection {
    /// Earliest time served (s).
    pub from_s: f64,
    /// Latest time served (s).
    pub to_s: f64,
    /// Keep one sample in this many (at least 1).
    pub every: u64,
}

impl Selection {
    /// Every sample.
    pub const ALL: Selection = Selection {
        from_s: f64::NEG_INFINITY,
        to_s: f64::INFINITY,
        every: 1,
    };

    /// A selection from query values, or the field at fault and why.
    pub fn new(
        from_s: Option<f64>,
        to_s: Option<f64>,
        every: Option<u64>,
    ) -> Result<Self, (&'static str, String)> {
        for (field, v) in [("from_s", from_s), ("to_s", to_s)] {
            if let Some(v) = v
                && !v.is_finite()
            {
                return Err((
                    field,
                    format!("must be a finite number of seconds, got {v}"),
                ));
            }
        }
        let sel = Selection {
            from_s: from_s.unwrap_or(f64::NEG_INFINITY),
            to_s: to_s.unwrap_or(f64::INFINITY),
            every: every.unwrap_or(1),
        };
        // `int64`, as the OpenAPI document states it.
        if sel.every == 0 || sel.every > i64::MAX as u64 {
            return Err((
                "every",
                format!("must be between 1 and {}, got {}", i64::MAX, sel.every),
            ));
        }
        if sel.from_s > sel.to_s {
            return Err((
                "to_s",
                format!("must not be before from_s ({} > {})", sel.from_s, sel.to_s),
            ));
        }
        Ok(sel)
    }
}

/// One pass over a trace's rows in time order, deciding which are served. Every pass of a
/// selection over the same trace keeps the same rows.
#[derive(Debug)]
struct Pass {
    sel: Selection,
    /// Rows in range seen so far.
    in_range: u64,
    /// A row after `to_s` has been seen: nothing more is served.
    done: bool,
}

impl Pass {
    fn new(sel: Selection) -> Self {
        Self {
            sel,
            in_range: 0,
            done: false,
        }
    }

    /// Whether the row at time `t` is served.
    fn keep(&mut self, t: f64) -> bool {
        if t > self.sel.to_s {
            self.done = true;
        }
        if self.done || t < self.sel.from_s {
            return false;
        }
        self.in_range += 1;
        (self.in_range - 1).is_multiple_of(self.sel.every)
    }
}

/// Write `v` as `serde_json` writes an `f64`: shortest round-trip digits, `null` when it is not
/// finite.
fn json_number(out: &mut Vec<u8>, v: f64) {
    // Writing to a Vec cannot fail.
    let _ = serde_json::to_writer(out, &v);
}

/// What goes wrong while a trace is served, after its headers have gone out.
#[derive(Debug, thiserror::Error)]
enum StreamError {
    #[error("{0}")]
    Store(#[from] crate::store::StoreError),
    #[error("the trace of job {0} was removed while it was being served")]
    Gone(Uuid),
    /// The client went away: nothing to report.
    #[error("the client closed the connection")]
    Closed,
}

/// Sends the pieces of a response body; a full channel makes the producer wait for the client.
type Pieces = mpsc::Sender<Result<Bytes, std::io::Error>>;

/// The body that serves job `id`'s trace, of `shape`, as `format`, restricted to `sel`.
///
/// A task reads the store and encodes; the body is a channel of two pieces from it, so a slow
/// client slows the task rather than filling memory, and a client that goes away stops it. A
/// store error after the headers have gone out ends the body early (the client sees a truncated
/// chunked response) and is logged.
pub fn body(
    store: Arc<dyn Store>,
    id: Uuid,
    shape: TraceShape,
    sel: Selection,
    format: Format,
) -> Body {
    let (tx, rx) = mpsc::channel(2);
    tokio::spawn(async move {
        let trace = Served {
            store: &*store,
            id,
            shape,
            tx: &tx,
        };
        let served = match format {
            Format::Csv => csv(trace, sel).await,
            Format::Json => json(trace, sel).await,
        };
        match served {
            Ok(()) | Err(StreamError::Closed) => {}
            Err(e) => {
                tracing::warn!(job = %id, "serving a trace: {e}");
                let _ = tx.send(Err(std::io::Error::other(e.to_string()))).await;
            }
        }
    });
    // A closed channel answers `None` however often it is polled: the compression layer polls
    // the body once more after its end.
    let mut rx = rx;
    Body::from_stream(stream::poll_fn(move |cx| rx.poll_recv(cx)))
}

async fn send(tx: &Pieces, piece: &mut Vec<u8>) -> Result<(), StreamError> {
    let bytes = Bytes::from(std::mem::take(piece));
    tx.send(Ok(bytes)).await.map_err(|_| StreamError::Closed)
}

/// The trace being served: the store it is read from, the job and the trace's shape, and the
/// channel its pieces go to.
#[derive(Clone, Copy)]
struct Served<'a> {
    store: &'a dyn Store,
    id: Uuid,
    shape: TraceShape,
    tx: &'a Pieces,
}

/// Read the trace in chunks and hand each chunk's rows, [`PIECE_ROWS`] at a time, to `encode`;
/// stop early once the pass is done.
async fn each_piece(
    trace: Served<'_>,
    pass: &mut Pass,
    mut encode: impl FnMut(&mut Pass, &[u8], &mut Vec<u8>),
) -> Result<(), StreamError> {
    let rows = trace.shape.rows;
    let mut from = 0;
    while from < rows && !pass.done {
        let n = CHUNK_ROWS.min(rows - from);
        let chunk: StoreResult<Option<Vec<u8>>> = trace.store.trace_rows(trace.id, from, n).await;
        let chunk = chunk?.ok_or(StreamError::Gone(trace.id))?;
        for part in chunk.chunks(PIECE_ROWS * trace.shape.layout.row_bytes()) {
            let mut piece = Vec::with_capacity(part.len() * 3);
            encode(pass, part, &mut piece);
            if !piece.is_empty() {
                send(trace.tx, &mut piece).await?;
            }
            if pass.done {
                break;
            }
        }
        from += n;
    }
    Ok(())
}

async fn csv(trace: Served<'_>, sel: Selection) -> Result<(), StreamError> {
    let layout = trace.shape.layout;
    let mut head = format!("{}\n", layout.csv_header()).into_bytes();
    send(trace.tx, &mut head).await?;
    let mut pass = Pass::new(sel);
    each_piece(trace, &mut pass, |pass, part, out| {
        for r in rows(part, layout) {
            if !pass.keep(r[0]) {
                continue;
            }
            for (i, v) in r[..layout.width()].iter().enumerate() {
                if i > 0 {
                    out.push(b',');
                }
                // Writing to a Vec cannot fail.
                let _ = write!(out, "{v}");
            }
            out.push(b'\n');
        }
    })
    .await
}

async fn json(trace: Served<'_>, sel: Selection) -> Result<(), StreamError> {
    let layout = trace.shape.layout;
    for (c, name) in layout.columns().enumerate() {
        let mut head = format!("{}\"{name}\":[", if c == 0 { "{" } else { "]," }).into_bytes();
        send(trace.tx, &mut head).await?;
        let mut pass = Pass::new(sel);
        let mut first = true;
        each_piece(trace, &mut pass, |pass, part, out| {
            for r in rows(part, layout) {
                if !pass.keep(r[0]) {
                    continue;
                }
                if !first {
                    out.push(b',');
                }
                first = false;
                json_number(out, r[c]);
            }
        })
        .await?;
    }
    send(trace.tx, &mut b"]}".to_vec()).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_numbers_read_back_bit_for_bit_and_non_finite_ones_are_null() {
        for v in [
            0.1,
            1.0,
            -2e-300,
            1e300,
            7e6,
            1.0 / 3.0,
            -0.0,
            f64::MIN_POSITIVE,
        ] {
            let mut out = Vec::new();
            json_number(&mut out, v);
            let back: f64 = serde_json::from_slice(&out).expect("a JSON number");
            assert_eq!(back.to_bits(), v.to_bits(), "{v}");
        }
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut out = Vec::new();
            json_number(&mut out, v);
            assert_eq!(out, b"null");
        }
    }

    #[test]
    fn a_selection_keeps_the_range_and_every_nth_sample_in_it() {
        let sel = Selection::new(Some(0.25), Some(0.75), Some(2)).expect("valid");
        let mut pass = Pass::new(sel);
        let kept: Vec<u32> = (0..=10)
            .filter(|&i| pass.keep(f64::from(i) / 10.0))
            .collect();
        // In range: 0.3 .. 0.7; every second of those from the first.
        assert_eq!(kept, vec![3, 5, 7]);
        assert!(pass.done, "0.8 is after to_s");
        let mut all = Pass::new(Selection::ALL);
        assert!((0..5).all(|i| all.keep(f64::from(i))));
    }

    #[test]
    fn a_bad_selection_names_its_field() {
        assert_eq!(
            Selection::new(None, None, Some(0)).map_err(|e| e.0),
            Err("every")
        );
        assert_eq!(
            Selection::new(Some(2.0), Some(1.0), None).map_err(|e| e.0),
            Err("to_s")
        );
        assert_eq!(
            Selection::new(Some(f64::NAN), None, None).map_err(|e| e.0),
            Err("from_s")
        );
    }
}
