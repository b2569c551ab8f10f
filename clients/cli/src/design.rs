//! `seasim design`: a design search, locally: every candidate's cases run on the engine here.

use crate::CliError;
use seasim_api::Limits;
use seasim_api::design::{engine, parse_design, run_design};
use sim_engine::Memo;
use std::path::Path;

/// `seasim design`: read the design JSON, run its search, print the report as JSON on stdout and
/// a one-line summary on stderr, and write its recording to `rrd` when asked.
pub fn design(path: &Path, rrd: Option<&Path>, pretty: bool) -> Result<(), CliError> {
    if rrd.is_some() && cfg!(not(feature = "rerun")) {
        return Err(CliError::Other(
            "--rrd needs a build with the `rerun` feature".into(),
        ));
    }
    let text = crate::run::read_text(Some(path))?;
    let design = parse_design(&text)
        .and_then(|spec| spec.design(&Limits::default()))
        .map_err(CliError::Design)?;
    let memo = Memo::new();
    let report = run_design(&design, engine(&memo));
    if let Some(rrd) = rrd {
        write_recording(rrd, &report)?;
    }
    crate::run::print_json(&report, pretty)?;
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

#[cfg(feature = "rerun")]
fn write_recording(path: &Path, report: &seasim_api::design::DesignReport) -> Result<(), CliError> {
    use seasim_rerun::design::{DesignRecording, write_design_rrd};
    let d = DesignRecording {
        id: format!("local-{}", uuid::Uuid::new_v4()),
        name: report.name.as_deref(),
        parameters: &report.parameters,
        history: &report.history,
        best: (report.evaluations > 0).then_some(&report.best),
        stopped: report.stopped.as_deref(),
    };
    write_design_rrd(path, &d).map_err(CliError::Other)
}

#[cfg(not(feature = "rerun"))]
fn write_recording(_: &Path, _: &seasim_api::design::DesignReport) -> Result<(), CliError> {
    Err(CliError::Other(
        "--rrd needs a build with the `rerun` feature".into(),
    ))
}
