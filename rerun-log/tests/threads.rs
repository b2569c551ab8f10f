//! A test binary of its own, so that no other test's threads come and go while it counts.

use seasim_rerun::sweep::{PointRun, Row, Table, write_sweep_rrd};
use seasim_rerun::{JobMeta, write_rrd};
use sim_engine::{Recorder, Scenario, simulate};
use std::time::Duration;

fn threads() -> usize {
    std::fs::read_dir("/proc/self/task").map_or(0, std::iter::Iterator::count)
}

/// The SDK's `Blueprint::send` leaves two threads behind per call; recordings (of runs, and of
/// sweeps, several recordings in one file) must not.
#[test]
fn writing_recordings_leaves_no_threads_behind() {
    let sc = Scenario {
        duration_s: 0.2,
        ..Scenario::default()
    };
    let mut rec = Recorder::default();
    simulate(&sc, &mut rec).expect("runs");
    let meta = JobMeta::new("t", Some("t"), "{}", &sc);
    let dir = tempfile::tempdir().expect("dir");
    write_rrd(&dir.path().join("warm.rrd"), &meta, &rec.samples, None).expect("written");
    std::thread::sleep(Duration::from_millis(200));
    let before = threads();
    for i in 0..20 {
        write_rrd(
            &dir.path().join(format!("{i}.rrd")),
            &meta,
            &rec.samples,
            None,
        )
        .expect("written");
    }
    let table = Table {
        id: "s".into(),
        name: Some("threads".into()),
        axes: vec!["gains.c".into()],
        rows: vec![Row {
            index: 0,
            values: vec![10.0],
            status: "succeeded".into(),
            metrics: None,
        }],
    };
    let points = [PointRun {
        meta: table.point_meta(&table.rows[0], meta.clone()),
        samples: rec.samples.clone(),
        result: None,
    }];
    for i in 0..10 {
        write_sweep_rrd(&dir.path().join(format!("sweep-{i}.rrd")), &table, &points)
            .expect("written");
    }
    std::thread::sleep(Duration::from_millis(500));
    let after = threads();
    assert!(
        after <= before + 2,
        "{before} threads before, {after} after 20 recordings and 10 sweep files"
    );
}
