//! Engine throughput: the paper's 6 s scenario at the default solver (`auto`, which runs Rodas5P
//! there) and by RK4 at its automatic step, in the same run; a 1 s slice of it by Dormand-Prince;
//! one controller evaluation.
//!
//! `cargo bench -p sim-engine` (criterion); `seasim bench --solver KIND` gives the same figures as
//! JSON. The repeated runs share one [`Memo`], as a server's jobs do: its stability bound is
//! computed once.

use criterion::{Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use sim_engine::{Memo, Reference, Scenario, Solver, Switching, simulate, simulate_in};
use std::hint::black_box;
use std::time::Duration;

fn paper_runs(c: &mut Criterion) {
    let mut g = c.benchmark_group("paper_6s");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .measurement_time(Duration::from_secs(15));
    let rk4 = Scenario {
        solver: Solver::Rk4 { dt_s: None },
        ..Scenario::default()
    };
    for (name, sc) in [("default", Scenario::default()), ("rk4_auto_step", rk4)] {
        let steps = simulate(&sc, &mut ()).expect("runs").stats.steps;
        g.throughput(Throughput::Elements(steps));
        let memo = Memo::new();
        g.bench_function(name, |b| {
            b.iter(|| simulate_in(black_box(&sc), &mut (), &memo).expect("runs"));
        });
    }
    g.finish();

    let smooth = Scenario {
        duration_s: 1.0,
        switching: Switching::Tanh { eps: 0.05 },
        solver: Solver::Dopri5 {
            rtol: 1e-6,
            atol: 1e-9,
            max_dt_s: None,
        },
        ..Scenario::default()
    };
    let steps = simulate(&smooth, &mut ()).expect("runs").stats.steps;
    let mut g = c.benchmark_group("tanh_1s");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .measurement_time(Duration::from_secs(12));
    g.throughput(Throughput::Elements(steps));
    let memo = Memo::new();
    g.bench_function("dopri5", |b| {
        b.iter(|| simulate_in(black_box(&smooth), &mut (), &memo).expect("runs"));
    });
    g.finish();
}

fn controller(c: &mut Criterion) {
    let sc = Scenario::default();
    let ctrl = sc.controller();
    let r = Reference::default_gait();
    c.bench_function("controller_eval", |b| {
        let mut t = 0.0;
        b.iter(|| {
            t += 1e-5;
            let x: [f64; 4] = [0.2, 0.3, 1e-4, 1e-3];
            let (s, co) = x[0].sin_cos();
            black_box(ctrl.control(black_box(x), s, co, &r.eval(t)))
        });
    });
}

criterion_group!(benches, paper_runs, controller);
criterion_main!(benches);
