//! Live streaming and recordings without any external viewer: an in-process hub, and a port where
//! nothing listens.

use seasim_rerun::{JobMeta, LiveStreamer, serve_hub, write_rrd};
use sim_engine::{Recorder, Scenario, simulate};
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("port")
}

fn run() -> (JobMeta, Vec<sim_engine::Sample>) {
    let sc = Scenario {
        duration_s: 0.5,
        ..Scenario::default()
    };
    let mut rec = Recorder::default();
    simulate(&sc, &mut rec).expect("runs");
    let meta = JobMeta::new("test-job", Some("test"), "{}", &sc);
    (meta, rec.samples)
}

#[test]
fn a_recording_file_is_written() {
    let (meta, samples) = run();
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("x.rrd");
    write_rrd(&path, &meta, &samples, None).expect("written");
    let len = std::fs::metadata(&path).expect("file").len();
    assert!(len > 20_000, "{len} bytes for {} samples", samples.len());
    let bad = write_rrd(&dir.path().join("no/such/dir/x.rrd"), &meta, &samples, None);
    assert!(bad.is_err());
}

#[test]
fn streaming_to_an_in_process_hub_is_delivered() {
    let (meta, samples) = run();
    let hub = serve_hub("127.0.0.1", free_port(), "64MiB").expect("hub");
    let live = LiveStreamer::connect(hub.url()).expect("streamer");
    let mut job = live.job(meta);
    for s in &samples {
        job.push(s);
    }
    let r = job.finish(None, Duration::from_secs(5));
    assert!(r.delivered, "{r:?}");
    assert_eq!(r.samples_sent, samples.len() as u64);
    assert_eq!(r.samples_dropped, 0);
    assert_eq!(live.dropped_total(), 0);
}

#[test]
fn streaming_to_nobody_never_blocks_and_counts_what_is_lost() {
    let (meta, samples) = run();
    let live = LiveStreamer::connect(format!("rerun+http://127.0.0.1:{}/proxy", free_port()))
        .expect("streamer");
    let t = Instant::now();
    let mut job = live.job(meta);
    for s in &samples {
        job.push(s);
    }
    let pushed = t.elapsed();
    let r = job.finish(None, Duration::from_secs(3));
    assert!(
        pushed < Duration::from_millis(200),
        "pushing took {pushed:?}"
    );
    assert!(!r.delivered);
    assert_eq!(r.samples_dropped, samples.len() as u64, "{r:?}");
    assert_eq!(live.dropped_total(), samples.len() as u64);
    assert!(
        LiveStreamer::connect("http://example").is_err(),
        "not a proxy URL"
    );
}
