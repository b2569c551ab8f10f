//! A test binary of its own, so that no other test's threads come and go while it counts.

use seasim_rerun::{JobMeta, write_rrd};
use sim_engine::{Geometry, PlantParams, Recorder, Scenario, simulate};
use std::time::Duration;

fn threads() -> usize {
    std::fs::read_dir("/proc/self/task").map_or(0, |d| d.count())
}

/// The SDK's `Blueprint::send` leaves two threads behind per call; recordings must not.
#[test]
fn writing_recordings_leaves_no_threads_behind() {
    let sc = Scenario {
        duration_s: 0.2,
        ..Scenario::default()
    };
    let mut rec = Recorder::default();
    simulate(&sc, &mut rec).expect("runs");
    let meta = JobMeta {
        recording_id: "t".into(),
        name: "t".into(),
        scenario_json: "{}".into(),
        geometry: Geometry::new(PlantParams::default()),
        telemetry_hz: sc.telemetry_hz,
    };
    let dir = tempfile::tempdir().expect("dir");
    write_rrd(&dir.path().join("warm.rrd"), &meta, &rec.samples).expect("written");
    std::thread::sleep(Duration::from_millis(200));
    let before = threads();
    for i in 0..20 {
        write_rrd(&dir.path().join(format!("{i}.rrd")), &meta, &rec.samples).expect("written");
    }
    std::thread::sleep(Duration::from_millis(500));
    let after = threads();
    assert!(
        after <= before + 2,
        "{before} threads before, {after} after 20 recordings"
    );
}
