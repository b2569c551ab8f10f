//! Serving a trace costs bounded memory whatever its length: the peak resident size of this
//! process (server and client both) grows by less than 64 MiB while a 1 000 000-sample trace
//! (80 MB stored; about 200 MB as JSON or CSV) is served as JSON and as CSV, and every byte served
//! is what `serde_json` (JSON) and `f64`'s `Display` (CSV) write for the stored values.
//!
//! The peak is read from `/proc/self/status` (`VmHWM`) after resetting it through
//! `/proc/self/clear_refs`; this test is alone in its binary so that no other test allocates
//! meanwhile.

mod common;

use seasim_server::trace::{COLUMNS, ROW_BYTES};

const SAMPLES: u64 = 1_000_000;
const LIMIT_BYTES: u64 = 64 << 20;

fn sample(i: u64) -> [f64; 10] {
    let x = i as f64;
    [
        x * 1e-3,
        x.sin(),
        -x,
        x * 1e-9,
        1.0 / (x + 3.0),
        1e300,
        0.0,
        x,
        2.5,
        x.cos(),
    ]
}

/// A value of `/proc/self/status`, in bytes.
fn status_bytes(key: &str) -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    let line = status
        .lines()
        .find(|l| l.starts_with(key))
        .unwrap_or_else(|| panic!("{key} in /proc/self/status"));
    let kb: u64 = line
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .expect("a number of kB");
    kb * 1024
}

/// Appends the next part of the expected body; false once there is none.
type Producer = Box<dyn FnMut(&mut Vec<u8>) -> bool>;

/// The expected body, produced on demand and compared with what arrives, so neither side holds
/// the whole of it.
struct Expected {
    pending: Vec<u8>,
    next: Producer,
    compared: u64,
}

impl Expected {
    fn check(&mut self, got: &[u8]) {
        while self.pending.len() < got.len() {
            if !(self.next)(&mut self.pending) {
                break;
            }
        }
        let n = got.len().min(self.pending.len());
        assert_eq!(
            &got[..n],
            &self.pending[..n],
            "body differs after {} bytes",
            self.compared
        );
        assert_eq!(n, got.len(), "body longer than expected");
        self.pending.drain(..n);
        self.compared += n as u64;
    }

    fn finish(mut self) -> u64 {
        while (self.next)(&mut self.pending) {}
        assert!(self.pending.is_empty(), "body shorter than expected");
        self.compared
    }
}

fn expected_json() -> Expected {
    let (mut col, mut i) = (0usize, 0u64);
    Expected {
        pending: Vec::new(),
        compared: 0,
        next: Box::new(move |out| {
            if col == COLUMNS.len() {
                return false;
            }
            if i == 0 {
                let open = if col == 0 { "{" } else { "," };
                out.extend_from_slice(format!("{open}\"{}\":[", COLUMNS[col]).as_bytes());
            } else {
                out.push(b',');
            }
            out.extend_from_slice(&serde_json::to_vec(&sample(i)[col]).expect("number"));
            i += 1;
            if i == SAMPLES {
                out.push(b']');
                (col, i) = (col + 1, 0);
                if col == COLUMNS.len() {
                    out.push(b'}');
                }
            }
            true
        }),
    }
}

fn expected_csv() -> Expected {
    let mut i = 0u64;
    Expected {
        pending: b"t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d\n".to_vec(),
        compared: 0,
        next: Box::new(move |out| {
            if i == SAMPLES {
                return false;
            }
            let line: Vec<String> = sample(i)
                .iter()
                .map(std::string::ToString::to_string)
                .collect();
            out.extend_from_slice(line.join(",").as_bytes());
            out.push(b'\n');
            i += 1;
            true
        }),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serving_a_million_sample_trace_grows_peak_memory_by_less_than_64_mib() {
    let (dir, store) = common::sqlite_store("s.db").await;
    let id = {
        let mut trace = Vec::with_capacity(SAMPLES as usize * ROW_BYTES);
        for i in 0..SAMPLES {
            for v in sample(i) {
                trace.extend_from_slice(&v.to_le_bytes());
            }
        }
        common::ended_job(&*store, &trace, 2).await
    };
    let app = common::spawn_app_on_store(dir, store, |c| c.workers = Some(1)).await;
    let url = format!("{}/v1/jobs/{id}/trace", app.url);
    let http = &app.http;

    for (format, expected) in [("json", expected_json()), ("csv", expected_csv())] {
        // Warm-up: the first request sizes the allocator's pools and SQLite's page cache.
        let r = http
            .get(format!("{url}?format={format}&to_s=1"))
            .send()
            .await;
        assert_eq!(r.expect("request").status().as_u16(), 200);
        std::fs::write("/proc/self/clear_refs", "5").expect("reset the peak resident size");
        let base = status_bytes("VmRSS:");
        let mut r = http
            .get(format!("{url}?format={format}"))
            .send()
            .await
            .expect("request");
        assert_eq!(r.status().as_u16(), 200);
        assert_eq!(r.headers().get("content-length"), None, "{format}: chunked");
        let mut expected = expected;
        while let Some(piece) = r.chunk().await.expect("body") {
            expected.check(&piece);
        }
        let bytes = expected.finish();
        let growth = status_bytes("VmHWM:").saturating_sub(base);
        eprintln!(
            "{format}: {bytes} bytes served; peak resident size grew by {:.1} MiB",
            growth as f64 / f64::from(1 << 20)
        );
        assert!(
            growth < LIMIT_BYTES,
            "{format}: the peak resident size grew by {growth} bytes while serving {bytes}"
        );
    }
    app.stop().await;
}
