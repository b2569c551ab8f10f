//! Run the paper's scenario once and print the outcome.
use sim_engine::{Scenario, Solver, simulate};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut sc = Scenario::default();
    if let Some(dt) = args.get(1) {
        let dt: f64 = dt.parse().expect("dt");
        sc.solver = if dt > 0.0 { Solver::Rk4 { dt_s: Some(dt) } } else { Solver::Dopri5 { rtol: 1e-6, atol: 1e-9, max_dt_s: None } };
    }
    let t = std::time::Instant::now();
    let out = simulate(&sc, &mut ());
    let el = t.elapsed().as_secs_f64();
    match out {
        Ok(o) => println!("{:#?}\nwall {el:.3}s  steps/s {:.3e}", o, o.stats.steps as f64 / el),
        Err(e) => println!("error: {e}"),
    }
}
