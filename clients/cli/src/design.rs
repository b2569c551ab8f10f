//! `seasim design`: a design search, locally: every candidate's cases run on the engine here.

use crate::CliError;
use seasim_api::Limits;
use seasim_api::design::{engine, parse_design, run_design};
use sim_engine::Memo;
use std::path::Path;

/// `seasim design`: read the design JSON, run its search, print the report as JSON on stdout and
/// a one-line summary on stderr.
pub fn design(path: &Path, pretty: bool) -> Result<(), CliError> {
    let text = crate::run::read_text(Some(path))?;
    let design = parse_design(&text)
        .and_then(|spec| spec.design(&Limits::default()))
        .map_err(CliError::Design)?;
    let memo = Memo::new();
    let report = run_design(&design, engine(&memo));
    let text = if pretty {
        serde_json::to_string_pretty(&report)
    } else {
        serde_json::to_string(&report)
    }
    .map_err(|e| CliError::Other(e.to_string()))?;
    println!("{text}");
    let best = &report.best;
    let values: Vec<String> = best
        .values
        .iter()
        .map(|(p, v)| format!("{p} = {v}"))
        .collect();
    eprintln!(
        "seasim: design: {} evaluations ({}), best #{}: {}, objective {}, {}",
        report.evaluations,
        report.stopped.as_deref().unwrap_or("not ended"),
        best.index,
        values.join(", "),
        best.objective
            .map_or_else(|| "not measured".to_string(), |o| format!("{o:e}")),
        if best.feasible {
            "feasible".to_string()
        } else {
            match best.violation {
                Some(v) => format!("infeasible (violation {v:e})"),
                None => "infeasible (a case did not run)".to_string(),
            }
        }
    );
    Ok(())
}
