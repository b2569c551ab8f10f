//! `seasim bench`: engine throughput on one core.

use crate::CliError;
use serde::Serialize;
use sim_engine::simulate_in;
use std::path::Path;
use std::time::Instant;

#[derive(Debug, Serialize)]
struct BenchReport {
    scenario: String,
    solver: String,
    repeat: u32,
    steps: u64,
    rhs_evals: u64,
    /// Median wall time of one run (s).
    wall_s: f64,
    /// Fastest run (s).
    wall_min_s: f64,
    steps_per_s: f64,
    rhs_evals_per_s: f64,
    /// Simulated seconds per wall second.
    realtime_factor: f64,
}

/// A solver `seasim bench --solver` runs the scenario with, at its defaults.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum SolverChoice {
    /// The default: the fastest solver with error control for the scenario, default tolerances.
    Auto,
    /// Fixed-step RK4 at the engine's automatic step.
    Rk4,
    /// Adaptive Dormand-Prince 5(4), default tolerances.
    Dopri5,
    /// Adaptive Rodas5P, default tolerances.
    Rodas5p,
}

/// `seasim bench`: the scenario's own solver, or `solver` at its defaults.
pub fn bench(
    path: Option<&Path>,
    repeat: u32,
    solver: Option<SolverChoice>,
) -> Result<(), CliError> {
    let (mut spec, _) = crate::run::load(path)?;
    if let Some(choice) = solver {
        let kind = match choice {
            SolverChoice::Auto => "auto",
            SolverChoice::Rk4 => "rk4",
            SolverChoice::Dopri5 => "dopri5",
            SolverChoice::Rodas5p => "rodas5p",
        };
        spec.solver = serde_json::from_value(serde_json::json!({ "kind": kind }))
            .map_err(|e| CliError::Other(e.to_string()))?;
    }
    let compiled = spec.compile()?;
    let sc = &compiled.scenario;
    // One memo across the repeats, as a server keeps one across its jobs.
    let memo = sim_engine::Memo::new();
    let once = || -> Result<(f64, sim_engine::Outcome), CliError> {
        let t = Instant::now();
        let out = simulate_in(sc, &mut (), &memo).map_err(|e| CliError::Input(e.into()))?;
        Ok((t.elapsed().as_secs_f64(), out))
    };
    let (_, warm) = once()?;
    let mut walls = Vec::with_capacity(repeat.max(1) as usize);
    for _ in 0..repeat.max(1) {
        walls.push(once()?.0);
    }
    walls.sort_by(f64::total_cmp);
    let wall = walls[walls.len() / 2];
    let st = warm.stats;
    let report = BenchReport {
        scenario: spec
            .name
            .clone()
            .unwrap_or_else(|| path.map_or("paper (default)".into(), |p| p.display().to_string())),
        solver: st.method.as_str().to_string(),
        repeat: repeat.max(1),
        steps: st.steps,
        rhs_evals: st.rhs_evals,
        wall_s: wall,
        wall_min_s: walls[0],
        steps_per_s: st.steps as f64 / wall,
        rhs_evals_per_s: st.rhs_evals as f64 / wall,
        realtime_factor: warm.end_time_s / wall,
    };
    println!(
        "{}",
        serde_json::to_string_pretty(&report).map_err(|e| CliError::Other(e.to_string()))?
    );
    Ok(())
}
