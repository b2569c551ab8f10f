//! A design search in Rerun: one recording on the `evaluation` sequence timeline, with each
//! evaluation's objective (feasible and infeasible candidates in two colours), the best objective
//! so far, each evaluation's violation, and every parameter's value, so that how the search
//! converged and where it went can be read off one timeline. A Markdown summary gives the best
//! candidate and why the search stopped.
//!
//! The recording is made from the search's history as `seasim design` reports it or a server's
//! `GET /v1/designs/{id}` answers it ([`seasim_api::design::HistoryEntry`]): the same search gives
//! the same recording wherever it ran.

use crate::blueprint::{self, Layout, Legend, View};
use crate::recording::app_id;
use rerun::{
    RecordingStream, RecordingStreamBuilder, RecordingStreamResult, Scalars, SeriesLines,
    SeriesPoints, TextDocument, TimeColumn,
};
use seasim_api::design::{BestDesign, HistoryEntry};
use std::fmt::Write as _;
use std::path::Path;

/// The timeline every value of a search recording is on: the evaluation's index.
pub const TIMELINE: &str = "evaluation";

/// Entity of the feasible candidates' objectives.
pub const FEASIBLE: &str = "objective/feasible";
/// Entity of the infeasible candidates' objectives.
pub const INFEASIBLE: &str = "objective/infeasible";
/// Entity of the best candidate's objective after each evaluation.
pub const BEST: &str = "objective/best";
/// Entity of each evaluation's violation.
pub const VIOLATION: &str = "violation";

/// Colours of the feasible, infeasible and best objectives.
pub const COLORS: [[u8; 3]; 3] = [[44, 160, 44], [214, 39, 40], [31, 119, 180]];

/// Most parameters shown in a view each; more share one view.
const VIEWS_OF_ONE_PARAMETER: usize = 6;

/// A design search as its recording shows it.
#[derive(Debug, Clone)]
pub struct DesignRecording<'a> {
    /// The search's id (a server's) or a label (a local search's): the recording's id.
    pub id: String,
    /// Its label.
    pub name: Option<&'a str>,
    /// The parameters' paths, in the order of each entry's `values`.
    pub parameters: &'a [String],
    /// Every evaluation, in order.
    pub history: &'a [HistoryEntry],
    /// The best candidate, when there is one.
    pub best: Option<&'a BestDesign>,
    /// Why the search ended; `None` while it runs.
    pub stopped: Option<&'a str>,
}

/// The entity of parameter `i`.
pub fn parameter_entity(i: usize) -> String {
    format!("parameters/{i}")
}

/// The index of the best entry of `history[..=k]` for each `k`, as the search ranks them: the
/// smallest told value (finite before infinite), the earlier on ties.
fn best_so_far(history: &[HistoryEntry]) -> Vec<usize> {
    let mut best: Option<(usize, f64)> = None;
    history
        .iter()
        .enumerate()
        .map(|(k, h)| {
            let v = h.value.unwrap_or(f64::INFINITY);
            match best {
                Some((_, b)) if v >= b => {}
                _ => best = Some((k, v)),
            }
            best.map_or(k, |(i, _)| i)
        })
        .collect()
}

impl DesignRecording<'_> {
    fn label(&self) -> &str {
        self.name.unwrap_or(&self.id)
    }

    /// The application id: the search's own, so that the viewer lists it apart from jobs.
    pub fn application_id(&self) -> String {
        format!("seasim design {}", self.label())
    }

    /// The summary: the best candidate, its objective and constraints, and why the search ended.
    pub fn markdown(&self) -> String {
        let mut md = format!("# Design search {}\n\n", self.label());
        let _ = writeln!(
            md,
            "{} evaluations; {}.\n",
            self.history.len(),
            self.stopped
                .map_or_else(|| "still running".to_string(), |s| format!("stopped: {s}"))
        );
        let Some(best) = self.best else {
            return md;
        };
        let _ = writeln!(
            md,
            "Best: evaluation {}, {}, objective {}.\n",
            best.index,
            if best.feasible {
                "feasible"
            } else {
                "infeasible"
            },
            best.objective
                .map_or_else(|| "not measured".to_string(), |o| format!("{o:e}"))
        );
        md.push_str("| parameter | value |\n|---|---|\n");
        for (path, v) in &best.values {
            let _ = writeln!(md, "| `{path}` | {v} |");
        }
        if !best.constraints.is_empty() {
            md.push_str("\n| constraint | worst | case | holds | binds |\n|---|---|---|---|---|\n");
            for c in &best.constraints {
                let _ = writeln!(
                    md,
                    "| `{}` | {} | {} | {} | {} |",
                    c.constraint,
                    c.worst
                        .map_or_else(|| "-".to_string(), |w| format!("{w:e}")),
                    c.worst_case.as_deref().unwrap_or("-"),
                    if c.satisfied { "yes" } else { "no" },
                    if c.binding { "yes" } else { "no" },
                );
            }
        }
        md
    }

    /// What the recording shows: the objective above, the violation, then the parameters.
    fn layout(&self) -> Layout {
        let mut rows = vec![
            Layout::View(View::series(
                "Objective: each evaluation, and the best so far",
                &["objective"],
                Legend::TopRight,
            )),
            Layout::View(View::series(
                "Violation (0: feasible)",
                &[VIOLATION],
                Legend::Hidden,
            )),
        ];
        let entities: Vec<String> = (0..self.parameters.len()).map(parameter_entity).collect();
        if self.parameters.len() <= VIEWS_OF_ONE_PARAMETER {
            rows.extend(self.parameters.iter().zip(&entities).map(|(p, e)| {
                Layout::View(View::series(p.as_str(), &[e.as_str()], Legend::Hidden))
            }));
        } else {
            rows.push(Layout::View(View::series(
                "Parameters",
                &["parameters"],
                Legend::TopRight,
            )));
        }
        Layout::Vertical(rows, vec![])
    }
}

/// One scalar series on the evaluation timeline: `(index, value)` pairs.
fn send_series(
    rec: &RecordingStream,
    entity: &str,
    points: impl Iterator<Item = (usize, f64)>,
) -> RecordingStreamResult<()> {
    let (at, values): (Vec<i64>, Vec<f64>) = points.map(|(k, v)| (k as i64, v)).unzip();
    if at.is_empty() {
        return Ok(());
    }
    rec.send_columns(
        entity,
        [TimeColumn::new_sequence(TIMELINE, at)],
        Scalars::update_fields()
            .with_scalars(values)
            .columns_of_unit_batches()?,
    )?;
    Ok(())
}

/// Log the whole search into `rec`.
pub fn log_design(rec: &RecordingStream, d: &DesignRecording<'_>) -> RecordingStreamResult<()> {
    rec.send_recording_name(format!(
        "design {}: objective and parameters vs evaluations",
        d.label()
    ))?;
    rec.log_static(
        "summary",
        &TextDocument::new(d.markdown()).with_media_type(rerun::MediaType::markdown()),
    )?;
    for (entity, name, color) in [
        (FEASIBLE, "feasible", COLORS[0]),
        (INFEASIBLE, "infeasible", COLORS[1]),
    ] {
        rec.log_static(
            entity,
            &SeriesPoints::new()
                .with_names([name])
                .with_colors([color])
                .with_marker_sizes([3.0]),
        )?;
    }
    rec.log_static(
        BEST,
        &SeriesLines::new()
            .with_names(["best so far"])
            .with_colors([COLORS[2]])
            .with_widths([2.0]),
    )?;
    rec.log_static(
        VIOLATION,
        &SeriesPoints::new()
            .with_names(["violation"])
            .with_colors([COLORS[1]])
            .with_marker_sizes([3.0]),
    )?;
    for (i, p) in d.parameters.iter().enumerate() {
        rec.log_static(
            parameter_entity(i),
            &SeriesLines::new()
                .with_names([p.as_str()])
                .with_widths([1.5]),
        )?;
    }

    let objective = |feasible: bool| {
        d.history
            .iter()
            .enumerate()
            .filter(move |(_, h)| h.feasible == feasible)
            .filter_map(|(k, h)| h.objective.map(|o| (k, o)))
    };
    send_series(rec, FEASIBLE, objective(true))?;
    send_series(rec, INFEASIBLE, objective(false))?;
    let best = best_so_far(d.history);
    send_series(
        rec,
        BEST,
        best.iter()
            .enumerate()
            .filter_map(|(k, &b)| d.history[b].objective.map(|o| (k, o))),
    )?;
    send_series(
        rec,
        VIOLATION,
        d.history
            .iter()
            .enumerate()
            .filter_map(|(k, h)| h.violation.map(|v| (k, v))),
    )?;
    for i in 0..d.parameters.len() {
        send_series(
            rec,
            &parameter_entity(i),
            d.history
                .iter()
                .enumerate()
                .filter_map(|(k, h)| h.values.get(i).map(|v| (k, *v))),
        )?;
    }
    blueprint::send(rec, &d.application_id(), &d.layout(), TIMELINE)?;
    Ok(())
}

/// Write the recording of a design search to `path` (overwriting it).
pub fn write_design_rrd(path: &Path, d: &DesignRecording<'_>) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let rec = RecordingStreamBuilder::new(app_id(&d.application_id()))
        .recording_id(d.id.clone())
        .save(path)
        .map_err(|e| err(&e))?;
    log_design(&rec, d).map_err(|e| err(&e))?;
    rec.flush_blocking().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::best_so_far;
    use seasim_api::design::HistoryEntry;

    fn entry(value: Option<f64>) -> HistoryEntry {
        HistoryEntry {
            index: 0,
            values: vec![],
            unit: vec![],
            objective: value,
            feasible: true,
            violation: Some(0.0),
            value,
            job_ids: vec![],
        }
    }

    #[test]
    fn the_best_so_far_is_the_smallest_told_value_the_earlier_on_ties() {
        let h: Vec<HistoryEntry> = [None, Some(3.0), Some(5.0), Some(3.0), Some(1.0), None]
            .into_iter()
            .map(entry)
            .collect();
        assert_eq!(best_so_far(&h), vec![0, 1, 1, 1, 4, 4]);
        assert_eq!(best_so_far(&[]), Vec::<usize>::new());
    }
}
