//! `seasim bench`: engine throughput on one core.

use crate::CliError;
use serde::Serialize;
use sim_engine::simulate;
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

/// `seasim bench`.
pub fn bench(path: Option<&Path>, repeat: u32) -> Result<(), CliError> {
    let (spec, compiled) = crate::run::load(path)?;
    let sc = &compiled.scenario;
    let once = || -> Result<(f64, sim_engine::Outcome), CliError> {
        let t = Instant::now();
        let out = simulate(sc, &mut ()).map_err(|e| CliError::Input(e.into()))?;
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
        solver: format!("{:?}", st.method).to_lowercase(),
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
