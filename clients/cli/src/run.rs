//! `seasim run`: one scenario, locally.

use crate::CliError;
use seasim_api::{Compiled, RunResult, ScenarioSpec, parse_scenario};
use sim_engine::{Observer, Sample, simulate};
use std::io::{BufWriter, Read, Write};
use std::path::Path;

/// Read and validate a scenario file (`-`: standard input; `None`: the paper's scenario).
pub fn load(path: Option<&Path>) -> Result<(ScenarioSpec, Compiled), CliError> {
    let text = match path {
        None => "{}".to_string(),
        Some(p) if p.as_os_str() == "-" => {
            let mut s = String::new();
            std::io::stdin()
                .read_to_string(&mut s)
                .map_err(|e| CliError::io(p, e))?;
            s
        }
        Some(p) => std::fs::read_to_string(p).map_err(|e| CliError::io(p, e))?,
    };
    let spec = parse_scenario(&text)?;
    let compiled = spec.compile()?;
    Ok((spec, compiled))
}

/// Writes telemetry samples as CSV rows as they arrive.
struct CsvTrace<W: Write> {
    out: W,
    error: Option<std::io::Error>,
}

impl<W: Write> Observer for CsvTrace<W> {
    fn sample(&mut self, s: &Sample) {
        if self.error.is_some() {
            return;
        }
        let f = s.fields();
        let mut line = String::with_capacity(200);
        for (i, v) in f.iter().enumerate() {
            if i > 0 {
                line.push(',');
            }
            // Shortest round-trip representation: the CSV holds the exact f64 values.
            line.push_str(&v.to_string());
        }
        line.push('\n');
        if let Err(e) = self.out.write_all(line.as_bytes()) {
            self.error = Some(e);
        }
    }
}

/// `seasim run`.
pub fn run(path: Option<&Path>, trace: Option<&Path>, pretty: bool) -> Result<(), CliError> {
    let (_spec, compiled) = load(path)?;
    let outcome = match trace {
        Some(tp) => {
            let file = std::fs::File::create(tp).map_err(|e| CliError::io(tp, e))?;
            let mut w = BufWriter::new(file);
            writeln!(w, "{}", Sample::CSV_HEADER).map_err(|e| CliError::io(tp, e))?;
            let mut obs = CsvTrace {
                out: w,
                error: None,
            };
            let out =
                simulate(&compiled.scenario, &mut obs).map_err(|e| CliError::Input(e.into()))?;
            if let Some(e) = obs.error.take() {
                return Err(CliError::io(tp, e));
            }
            obs.out.flush().map_err(|e| CliError::io(tp, e))?;
            out
        }
        None => simulate(&compiled.scenario, &mut ()).map_err(|e| CliError::Input(e.into()))?,
    };
    let result = RunResult::from_outcome(&outcome, compiled.fit.as_ref());
    let text = if pretty {
        serde_json::to_string_pretty(&result)
    } else {
        serde_json::to_string(&result)
    }
    .map_err(|e| CliError::Other(e.to_string()))?;
    println!("{text}");
    Ok(())
}
