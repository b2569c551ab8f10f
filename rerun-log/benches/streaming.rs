//! Engine throughput with live Rerun streaming on vs off, on the paper's 6 s scenario.
//!
//! `cargo bench -p seasim-rerun --bench streaming` prints JSON: steps per second without streaming,
//! with streaming into an in-process gRPC hub, and with streaming to a port where nothing listens,
//! and the slowdown of each against the first (target: under 10 %). Each figure is the median of
//! `SEASIM_BENCH_REPEAT` runs (default 5).

use seasim_rerun::{JobMeta, LiveStreamer, serve_hub};
use sim_engine::{Observer, Sample, Scenario, simulate};
use std::time::{Duration, Instant};

/// What a server job's observer does besides streaming: keep the trace.
struct Keep(Vec<Sample>);
impl Observer for Keep {
    fn sample(&mut self, s: &Sample) {
        self.0.push(*s);
    }
}

struct Stream(Vec<Sample>, seasim_rerun::JobStream);
impl Observer for Stream {
    fn sample(&mut self, s: &Sample) {
        self.0.push(*s);
        self.1.push(s);
    }
}

fn meta(i: usize, sc: &Scenario) -> JobMeta {
    JobMeta::new(format!("bench-{i}"), Some(&format!("bench {i}")), "{}", sc)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn main() {
    let repeat: usize = std::env::var("SEASIM_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let sc = Scenario::default();
    let steps = simulate(&sc, &mut ()).expect("runs").stats.steps as f64;

    let off = median(
        (0..repeat)
            .map(|_| {
                let t = Instant::now();
                simulate(&sc, &mut Keep(Vec::with_capacity(6001))).expect("runs");
                steps / t.elapsed().as_secs_f64()
            })
            .collect(),
    );

    let run_streaming = |url: &str| {
        let live = LiveStreamer::connect(url).expect("streamer");
        let mut rates = Vec::new();
        let mut dropped = 0;
        for i in 0..repeat {
            let mut obs = Stream(Vec::with_capacity(6001), live.job(meta(i, &sc)));
            let t = Instant::now();
            simulate(&sc, &mut obs).expect("runs");
            rates.push(steps / t.elapsed().as_secs_f64());
            dropped += obs.1.finish(None, Duration::from_secs(3)).samples_dropped;
        }
        (median(rates), dropped)
    };
    let hub = serve_hub("127.0.0.1", free_port(), "256MiB").expect("hub");
    let (hub_rate, hub_dropped) = run_streaming(hub.url());
    let nowhere = format!("rerun+http://127.0.0.1:{}/proxy", free_port());
    let (nowhere_rate, nowhere_dropped) = run_streaming(&nowhere);

    let slow = |r: f64| (1.0 - r / off) * 100.0;
    println!(
        "{{\n  \"scenario\": \"paper 6 s, RK4 auto step\",\n  \"steps\": {steps},\n  \"repeat\": {repeat},\n  \
         \"steps_per_s_streaming_off\": {off:.0},\n  \"steps_per_s_streaming_to_hub\": {hub_rate:.0},\n  \
         \"slowdown_hub_percent\": {:.2},\n  \"samples_dropped_hub\": {hub_dropped},\n  \
         \"steps_per_s_streaming_to_nobody\": {nowhere_rate:.0},\n  \"slowdown_nobody_percent\": {:.2},\n  \
         \"samples_dropped_nobody\": {nowhere_dropped},\n  \"target_under_10_percent\": {}\n}}",
        slow(hub_rate),
        slow(nowhere_rate),
        slow(hub_rate) < 10.0 && slow(nowhere_rate) < 10.0
    );
}
