//! Engine throughput: the paper's 6 s scenario at the default solver (RK4, automatic step) and
//! by Rodas5P, a 1 s slice of it, and one controller evaluation.
//!
//! `cargo bench -p sim-engine` (criterion); `seasim bench` gives the same figure as JSON.

use criterion::{Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use sim_engine::{Reference, Scenario, Solver, Switching, simulate};
use std::hint::black_box;
use std::time::Duration;

fn paper_runs(c: &mut Criterion) {
    let paper = Scenario::default();
    let steps = simulate(&paper, &mut ())
        .expect("paper scenario runs")
        .stats
        .steps;
    let mut g = c.benchmark_group("paper_6s");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .measurement_time(Duration::from_secs(15));
    g.throughput(Throughput::Elements(steps));
    g.bench_function("rk4_auto_step", |b| {
        b.iter(|| simulate(black_box(&paper), &mut ()).expect("runs"))
    });
    // The same run by the linearly implicit solver at its default tolerances.
    let rodas = Scenario {
        solver: Solver::Rodas5p {
            rtol: 1e-6,
            atol: 1e-9,
            max_dt_s: None,
        },
        ..Scenario::default()
    };
    let steps = simulate(&rodas, &mut ()).expect("runs").stats.steps;
    g.throughput(Throughput::Elements(steps));
    g.bench_function("rodas5p", |b| {
        b.iter(|| simulate(black_box(&rodas), &mut ()).expect("runs"))
    });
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
    g.bench_function("dopri5", |b| {
        b.iter(|| simulate(black_box(&smooth), &mut ()).expect("runs"))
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
        })
    });
}

criterion_group!(benches, paper_runs, controller);
criterion_main!(benches);
