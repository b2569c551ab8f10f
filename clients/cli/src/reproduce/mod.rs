//! `seasim reproduce`: rerun the paper's Figs 2 and 3 and judge docs/model.md's claims about them.
//!
//! - [`runs`]: the 13 distinct gain sets (the Fig. 2 gains, then each sweep's other values) and how
//!   each is simulated;
//! - [`claims`]: the claims of docs/model.md section 7 and the rules that judge them from the runs;
//! - [`plots`]: `fig2.{png,svg}` and `fig3.{png,svg}`;
//! - [`report`]: `report.md` and `runs.json`;
//! - [`hardware`]: the "before hardware" section (`hardware.{png,svg}`, `hardware.json` and its
//!   part of `report.md`).

mod claims;
mod hardware;
mod plots;
mod report;
mod runs;

use crate::CliError;
use std::path::Path;

/// `seasim reproduce --out DIR`: write the figures, `report.md` and `runs.json` into `out` and print
/// one line per claim.
pub fn reproduce(out: &Path) -> Result<(), CliError> {
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let runs = runs::run_all();
    let claims = claims::judge(&runs);

    let base = runs
        .iter()
        .find(|r| r.knob.is_none())
        .ok_or_else(|| CliError::Other("reproduce: the Fig. 2 run is missing".into()))?;
    plots::fig2(out, base)?;
    plots::fig3(out, &runs)?;

    let rows = hardware::rows()?;
    plots::hardware(out, &rows)?;

    let md_path = out.join("report.md");
    let md = report::markdown(&runs, &claims) + &hardware::markdown(&rows);
    std::fs::write(&md_path, md).map_err(|e| CliError::io(&md_path, e))?;
    let hw_path = out.join("hardware.json");
    let hw = serde_json::to_string_pretty(&rows)
        .map_err(|e| CliError::Other(format!("{}: {e}", hw_path.display())))?;
    std::fs::write(&hw_path, hw).map_err(|e| CliError::io(&hw_path, e))?;
    let json_path = out.join("runs.json");
    let file = report::RunsFile {
        definitions: report::Definitions::current(),
        runs: &runs,
        claims: &claims,
    };
    let json = serde_json::to_string_pretty(&file)
        .map_err(|e| CliError::Other(format!("{}: {e}", json_path.display())))?;
    std::fs::write(&json_path, json).map_err(|e| CliError::io(&json_path, e))?;

    for c in &claims {
        println!(
            "({}) {}: {} -- {}",
            c.id,
            c.verdict.as_str(),
            c.text,
            c.measured
        );
    }
    println!(
        "wrote fig2.png, fig2.svg, fig3.png, fig3.svg, hardware.png, hardware.svg, report.md, \
         runs.json, hardware.json to {}",
        out.display()
    );
    Ok(())
}
