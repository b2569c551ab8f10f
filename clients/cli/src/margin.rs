//! `seasim margin`: the robustness margin of a scenario to one of its disturbances, locally.

use crate::CliError;
use seasim_api::margin::{MarginReport, MarginSpec};
use sim_engine::margin::margin as search;
use std::path::Path;

/// `seasim margin`.
pub fn margin(path: &Path, spec: MarginSpec, pretty: bool) -> Result<(), CliError> {
    let (_, compiled) = crate::run::load(Some(path))?;
    let option = |field: &str| format!("--{}", field.replace('_', "-"));
    let criterion = spec
        .criterion(option)
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let result = search(&compiled.scenario, criterion, |scale| {
        eprintln!("seasim: running the disturbance at scale {scale}");
        Box::new(())
    })
    .map_err(|e| {
        let e = seasim_api::FieldError::from(e);
        if e.field == "disturbance" {
            CliError::Usage(format!("--disturbance: {}", e.reason))
        } else {
            CliError::Input(e)
        }
    })?;
    let report = MarginReport::from(&result);
    crate::run::print_json(&report, pretty)
}
