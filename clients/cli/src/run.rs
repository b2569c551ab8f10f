//! `seasim run`: one scenario, locally.

use crate::CliError;
use seasim_api::{Compiled, RunResult, ScenarioSpec, parse_scenario};
use sim_engine::{Observer, Sample, simulate};
use std::io::{BufWriter, Read, Write};
use std::path::Path;

/// The text of a scenario file (`-`: standard input; `None`: the paper's scenario, `{}`).
pub fn read_text(path: Option<&Path>) -> Result<String, CliError> {
    match path {
        None => Ok("{}".to_string()),
        Some(p) if p.as_os_str() == "-" => {
            let mut s = String::new();
            std::io::stdin()
                .read_to_string(&mut s)
                .map_err(|e| CliError::io(p, e))?;
            Ok(s)
        }
        Some(p) => std::fs::read_to_string(p).map_err(|e| CliError::io(p, e)),
    }
}

/// Print `value` as JSON on standard output, indented with `pretty`.
pub fn print_json(value: &impl serde::Serialize, pretty: bool) -> Result<(), CliError> {
    let text = if pretty {
        serde_json::to_string_pretty(value)
    } else {
        serde_json::to_string(value)
    }
    .map_err(|e| CliError::Other(e.to_string()))?;
    println!("{text}");
    Ok(())
}

/// Read and validate a scenario file (`-`: standard input; `None`: the paper's scenario).
pub fn load(path: Option<&Path>) -> Result<(ScenarioSpec, Compiled), CliError> {
    let text = read_text(path)?;
    let spec = parse_scenario(&text)?;
    let compiled = spec.compile()?;
    Ok((spec, compiled))
}

/// Writes telemetry samples as CSV rows as they arrive, and keeps them for a recording.
struct CsvTelemetry<W: Write> {
    csv: Option<W>,
    error: Option<std::io::Error>,
    keep: Option<Vec<Sample>>,
}

impl<W: Write> Observer for CsvTelemetry<W> {
    fn sample(&mut self, s: &Sample) {
        if let Some(k) = &mut self.keep {
            k.push(*s);
        }
        let Some(out) = &mut self.csv else {
            return;
        };
        if self.error.is_some() {
            return;
        }
        let f = s.fields();
        let motor = s.motor.map(|m| [m.v_in, m.current_a]);
        let mut line = String::with_capacity(240);
        for (i, v) in f.iter().chain(motor.iter().flatten()).enumerate() {
            if i > 0 {
                line.push(',');
            }
            // Shortest round-trip representation: the CSV holds the exact f64 values.
            line.push_str(&v.to_string());
        }
        line.push('\n');
        if let Err(e) = out.write_all(line.as_bytes()) {
            self.error = Some(e);
        }
    }
}

/// `seasim run`.
pub fn run(
    path: Option<&Path>,
    trace: Option<&Path>,
    rrd: Option<&Path>,
    pretty: bool,
) -> Result<(), CliError> {
    let (spec, compiled) = load(path)?;
    let csv = match trace {
        Some(tp) => {
            let file = std::fs::File::create(tp).map_err(|e| CliError::io(tp, e))?;
            let mut w = BufWriter::new(file);
            // A run on the electromechanical plant has the motor's two columns too.
            let header = match compiled.scenario.motor {
                Some(_) => format!("{},{}", Sample::CSV_HEADER, Sample::MOTOR_CSV_HEADER),
                None => Sample::CSV_HEADER.to_string(),
            };
            writeln!(w, "{header}").map_err(|e| CliError::io(tp, e))?;
            Some(w)
        }
        None => None,
    };
    let mut obs = CsvTelemetry {
        csv,
        error: None,
        keep: rrd.map(|_| Vec::new()),
    };
    let outcome = simulate(&compiled.scenario, &mut obs).map_err(|e| CliError::Input(e.into()))?;
    if let (Some(tp), Some(w)) = (trace, obs.csv.as_mut()) {
        if let Some(e) = obs.error.take() {
            return Err(CliError::io(tp, e));
        }
        w.flush().map_err(|e| CliError::io(tp, e))?;
    }
    let result = RunResult::from_outcome(&outcome, compiled.fit.as_ref());
    if let (Some(rp), Some(samples)) = (rrd, obs.keep.as_ref()) {
        write_recording(rp, &spec, &compiled, samples, &result)?;
    }
    print_json(&result, pretty)
}

#[cfg(feature = "rerun")]
fn write_recording(
    path: &Path,
    spec: &ScenarioSpec,
    compiled: &Compiled,
    samples: &[Sample],
    result: &RunResult,
) -> Result<(), CliError> {
    let meta = seasim_rerun::JobMeta::new(
        format!("local-{}", uuid::Uuid::new_v4()),
        spec.name.as_deref(),
        serde_json::to_string_pretty(spec).map_err(|e| CliError::Other(e.to_string()))?,
        &compiled.scenario,
    );
    seasim_rerun::write_rrd(path, &meta, samples, Some(result)).map_err(CliError::Other)
}

#[cfg(not(feature = "rerun"))]
fn write_recording(
    _path: &Path,
    _spec: &ScenarioSpec,
    _compiled: &Compiled,
    _samples: &[Sample],
    _result: &RunResult,
) -> Result<(), CliError> {
    Err(CliError::Other(
        "--rrd needs a build with the `rerun` feature".into(),
    ))
}
