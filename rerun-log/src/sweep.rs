//! A sweep in Rerun: one `.rrd` file holding a recording per chosen point, all under the sweep's
//! own application id (the viewer lists them together, each named by its axis values, so several
//! can be selected and compared), and one `sweep` recording that plots each metric against each
//! swept axis and, for a full grid of two axes, shows the error metrics as heat maps.
//!
//! Rerun plots scalars against timelines, and a timeline holds integers: each axis becomes a
//! sequence timeline holding the axis value times a power of ten large enough to keep it exact
//! (up to six decimals; the timeline's name says the factor), so points are spaced as their values
//! are.

use crate::blueprint::{self, Class, Layout, Legend, View};
use crate::recording::{JobMeta, app_id, log_run};
use rerun::components::{Scalar, Text};
use rerun::log::LogMsg;
use rerun::sink::{FileSink, LogSink, SinkFlushError};
use rerun::{
    AnyValues, RecordingStream, RecordingStreamBuilder, RecordingStreamResult, Scalars,
    SeriesLines, SeriesPoints, Tensor, TextDocument, TimeColumn,
};
use seasim_api::{METRIC_KEYS, RunResult};
use sim_engine::Sample;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

/// The metrics the sweep recording's blueprint shows (all of them are logged).
pub const SHOWN: [&str; 4] = [
    "max_abs_error_after_transient_rad",
    "rms_error_rad",
    "peak_abs_delta_m",
    "rms_u_eq_m_s2",
];

/// The colours of the [`SHOWN`] metrics; the others get the viewer's.
pub const SHOWN_COLORS: [[u8; 3]; 4] = [
    [214, 39, 40],
    [31, 119, 180],
    [44, 160, 44],
    [148, 103, 189],
];

/// Most rows the summary's table lists.
const TABLE_ROWS: usize = 100;

/// One point of the sweep's table.
#[derive(Debug, Clone)]
pub struct Row {
    /// Its index in the sweep.
    pub index: i64,
    /// The value of each axis, in axis order.
    pub values: Vec<f64>,
    /// Its job's status, or the run's when it ran.
    pub status: String,
    /// Its metrics, by the names of [`METRIC_KEYS`], when it ran.
    pub metrics: Option<Vec<(&'static str, Option<f64>)>>,
}

/// The sweep as a whole.
#[derive(Debug, Clone)]
pub struct Table {
    /// The sweep's id.
    pub id: String,
    /// Its label.
    pub name: Option<String>,
    /// The axes' paths.
    pub axes: Vec<String>,
    /// Every point.
    pub rows: Vec<Row>,
}

impl Table {
    /// The application id its recordings share.
    pub fn application_id(&self) -> String {
        match &self.name {
            Some(n) => format!("seasim sweep {n}"),
            None => format!("seasim sweep {}", self.id),
        }
    }

    /// A point's recording name: its axis values.
    pub fn point_name(&self, row: &Row) -> String {
        self.axes
            .iter()
            .zip(&row.values)
            .map(|(a, v)| format!("{a} = {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// A point's run, labelled as one point of this sweep: `meta` gets the sweep's application,
    /// a recording id of its own, the axis values as its name and its `sweep` property.
    pub fn point_meta(&self, row: &Row, mut meta: JobMeta) -> JobMeta {
        meta.application_id = self.application_id();
        meta.recording_id = format!("{}-point-{}", self.id, row.index);
        meta.name = format!("#{} {}", row.index, self.point_name(row));
        meta.point = self.axes.iter().cloned().zip(row.values.clone()).collect();
        meta
    }
}

/// A point's recording: its run (from its job's trace) and result.
#[derive(Debug, Clone)]
pub struct PointRun {
    /// The recording's labels ([`Table::point_meta`]).
    pub meta: JobMeta,
    /// Its samples.
    pub samples: Vec<Sample>,
    /// Its result.
    pub result: Option<RunResult>,
}

/// The factor that makes every value of an axis an integer (a power of ten, at most 10^6), and
/// the timeline's name.
fn axis_timeline(path: &str, values: impl Iterator<Item = f64> + Clone) -> (String, f64) {
    let exact = |f: f64| {
        values
            .clone()
            .all(|v| ((v * f).round() - v * f).abs() <= 1e-9 * (v * f).abs().max(1.0))
    };
    let digits = (0..=6).find(|&d| exact(10f64.powi(d))).unwrap_or(6);
    let factor = 10f64.powi(digits);
    let name = if digits == 0 {
        path.to_string()
    } else {
        format!("{path} x {}", factor as i64)
    };
    (name, factor)
}

/// The axes' distinct values in order, when the points are the full grid of exactly two axes.
fn grid2(t: &Table) -> Option<[Vec<f64>; 2]> {
    if t.axes.len() != 2 {
        return None;
    }
    let distinct = |i: usize| {
        let mut v: Vec<f64> = t.rows.iter().map(|r| r.values[i]).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let (a, b) = (distinct(0), distinct(1));
    let mut seen = vec![false; a.len() * b.len()];
    if t.rows.len() != seen.len() {
        return None;
    }
    for r in &t.rows {
        let i = a.binary_search_by(|x| x.total_cmp(&r.values[0])).ok()?;
        let j = b.binary_search_by(|x| x.total_cmp(&r.values[1])).ok()?;
        if std::mem::replace(&mut seen[j * a.len() + i], true) {
            return None;
        }
    }
    Some([a, b])
}

fn metric(r: &Row, key: &str) -> Option<f64> {
    r.metrics
        .as_ref()?
        .iter()
        .find(|(k, _)| *k == key)
        .and_then(|(_, v)| *v)
}

/// A point's figure for `key` where it ranks: only a run that succeeded has one. A run that
/// diverged, failed or was cancelled has partial metrics, listed in the table but never plotted
/// or called the best.
fn figure(r: &Row, key: &str) -> Option<f64> {
    metric(r, key).filter(|_| r.status == "succeeded")
}

/// The summary: axes, progress, the best point, and the table.
fn markdown(t: &Table, points: &[PointRun]) -> String {
    let ran = t.rows.iter().filter(|r| r.metrics.is_some()).count();
    let mut md = format!(
        "# Sweep {}\n\nAxes: {}. Points: {}, {} with results. Recordings of single points in this \
         file: {}.\n",
        t.name.as_deref().unwrap_or(&t.id),
        t.axes.join(", "),
        t.rows.len(),
        ran,
        points.len()
    );
    let key = SHOWN[0];
    if let Some(best) = t
        .rows
        .iter()
        .filter_map(|r| Some((figure(r, key)?, r)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
    {
        let _ = write!(
            md,
            "\nSmallest {key}: {:.4e} at point #{} ({}).\n",
            best.0,
            best.1.index,
            t.point_name(best.1)
        );
    }
    md.push_str("\n| # | ");
    md.push_str(&t.axes.join(" | "));
    md.push_str(" | status | ");
    md.push_str(&SHOWN.join(" | "));
    md.push_str(" |\n|");
    md.push_str(&"---|".repeat(2 + t.axes.len() + SHOWN.len()));
    md.push('\n');
    for r in t.rows.iter().take(TABLE_ROWS) {
        let _ = write!(md, "| {} | ", r.index);
        for v in &r.values {
            let _ = write!(md, "{v} | ");
        }
        md.push_str(&r.status);
        for k in SHOWN {
            match metric(r, k) {
                Some(v) => {
                    let _ = write!(md, " | {v:.4e}");
                }
                None => md.push_str(" | -"),
            }
        }
        md.push_str(" |\n");
    }
    if t.rows.len() > TABLE_ROWS {
        let _ = write!(
            md,
            "\n{} more points: the sweep's CSV has them all.\n",
            t.rows.len() - TABLE_ROWS
        );
    }
    md
}

/// The sweep recording's layout: each shown metric against the axes, the heat maps, the summary.
fn layout(t: &Table, grid: bool, timelines: &[String]) -> Layout {
    let legend = if grid {
        Legend::TopRight
    } else {
        Legend::Hidden
    };
    let axis_note = if timelines.len() > 1 {
        " (axis: the time panel's timeline)"
    } else {
        ""
    };
    let plots = SHOWN
        .iter()
        .map(|k| {
            Layout::View(View::series(
                format!(
                    "{k} vs {}{axis_note}",
                    timelines.first().map_or("", String::as_str)
                ),
                &[&format!("/metrics/{k}")],
                legend,
            ))
        })
        .collect();
    let mut right = Vec::new();
    if grid {
        for k in &SHOWN[..2] {
            right.push(Layout::View(View::new(
                Class::Tensor,
                format!("{k}: {} across, {} down", t.axes[0], t.axes[1]),
                &[&format!("/heatmap/{k}")],
            )));
        }
    }
    right.push(Layout::View(View::new(
        Class::TextDocument,
        "Sweep",
        &["/summary"],
    )));
    Layout::Horizontal(
        vec![
            Layout::Vertical(plots, vec![]),
            Layout::Vertical(right, vec![]),
        ],
        vec![1.3, 1.0],
    )
}

/// Log the sweep recording into `rec`.
pub fn log_sweep(
    rec: &RecordingStream,
    t: &Table,
    points: &[PointRun],
) -> RecordingStreamResult<()> {
    rec.send_recording_name(format!(
        "sweep {}: metrics vs {}",
        t.name.as_deref().unwrap_or(&t.id),
        t.axes.join(", ")
    ))?;
    rec.send_property(
        "sweep",
        &AnyValues::default()
            .with_component::<Text>("axes", [t.axes.join(", ")])
            .with_component::<Scalar>("points", [t.rows.len() as f64]),
    )?;
    rec.log_static(
        "summary",
        &TextDocument::new(markdown(t, points)).with_media_type(rerun::MediaType::markdown()),
    )?;
    let ran: Vec<&Row> = t.rows.iter().filter(|r| r.metrics.is_some()).collect();
    let axes: Vec<(String, f64)> = t
        .axes
        .iter()
        .enumerate()
        .map(|(i, a)| axis_timeline(a, t.rows.iter().map(move |r| r.values[i])))
        .collect();
    let grid = grid2(t);
    for key in METRIC_KEYS {
        let at: Vec<&Row> = ran
            .iter()
            .copied()
            .filter(|r| figure(r, key).is_some())
            .collect();
        if at.is_empty() {
            continue;
        }
        // A grid of two axes: one line per value of the second axis, against the first. Otherwise
        // one series, a line for a single axis and points for more.
        let groups: Vec<(String, Option<f64>, Vec<&Row>)> = match &grid {
            Some([_, second]) => second
                .iter()
                .map(|v| {
                    let rows = at.iter().copied().filter(|r| r.values[1] == *v).collect();
                    (format!("{} = {v}", t.axes[1]), Some(*v), rows)
                })
                .collect(),
            None => vec![(key.to_string(), None, at)],
        };
        let shown = SHOWN.iter().position(|k| *k == key);
        let n_groups = groups.len();
        for (g, (name, v, mut rows)) in groups.into_iter().enumerate() {
            if rows.is_empty() {
                continue;
            }
            let path = match v {
                Some(_) => format!("metrics/{key}/{g}"),
                None => format!("metrics/{key}"),
            };
            let color = match (v, shown) {
                (Some(_), _) => Some(palette(g, n_groups)),
                (None, Some(i)) => Some(SHOWN_COLORS[i]),
                (None, None) => None,
            };
            let mut points = SeriesPoints::new()
                .with_names([name.as_str()])
                .with_marker_sizes([4.0]);
            let mut lines = SeriesLines::new()
                .with_names([name.as_str()])
                .with_widths([2.0]);
            if let Some(c) = color {
                points = points.with_colors([c]);
                lines = lines.with_colors([c]);
            }
            rec.log_static(path.as_str(), &points)?;
            if t.axes.len() == 1 || v.is_some() {
                rec.log_static(path.as_str(), &lines)?;
            }
            // Sorted along the first axis, so that lines run left to right.
            rows.sort_by(|a, b| a.values[0].total_cmp(&b.values[0]));
            let columns: Vec<TimeColumn> = axes
                .iter()
                .enumerate()
                .map(|(i, (name, f))| {
                    TimeColumn::new_sequence(
                        rerun::TimelineName::try_new(name.as_str())
                            .unwrap_or_else(|_| rerun::TimelineName::from_static_str("axis")),
                        rows.iter().map(|r| (r.values[i] * f).round() as i64),
                    )
                })
                .collect();
            rec.send_columns(
                path.as_str(),
                columns,
                Scalars::update_fields()
                    .with_scalars(rows.iter().map(|r| metric(r, key).unwrap_or(f64::NAN)))
                    .columns_of_unit_batches()?,
            )?;
        }
    }
    if let Some([a, b]) = &grid {
        for key in &SHOWN[..2] {
            let mut cells = vec![f64::NAN; a.len() * b.len()];
            for r in &t.rows {
                let i = a.partition_point(|x| x.total_cmp(&r.values[0]).is_lt());
                let j = b.partition_point(|x| x.total_cmp(&r.values[1]).is_lt());
                cells[j * a.len() + i] = figure(r, key).unwrap_or(f64::NAN);
            }
            let data = rerun::datatypes::TensorData::new(
                vec![b.len() as u64, a.len() as u64],
                rerun::datatypes::TensorBuffer::F64(cells.clone().into()),
            )
            .with_dim_names([t.axes[1].as_str(), t.axes[0].as_str()]);
            let finite = cells.iter().copied().filter(|c| c.is_finite());
            let lo = finite.clone().fold(f64::INFINITY, f64::min);
            let hi = finite.fold(f64::NEG_INFINITY, f64::max);
            let mut tensor = Tensor::new(data);
            if lo < hi {
                tensor = tensor.with_value_range([lo, hi]);
            }
            rec.log_static(format!("heatmap/{key}"), &tensor)?;
        }
    }
    let names: Vec<String> = axes.iter().map(|(n, _)| n.clone()).collect();
    blueprint::send(
        rec,
        &t.application_id(),
        &layout(t, grid.is_some(), &names),
        names.first().map_or("axis", String::as_str),
    )?;
    Ok(())
}

/// The `i`-th of `n` line colours, from dark blue to yellow (viridis' ends and middle).
fn palette(i: usize, n: usize) -> [u8; 3] {
    const STOPS: [[f64; 3]; 3] = [
        [68.0, 1.0, 84.0],
        [33.0, 145.0, 140.0],
        [253.0, 231.0, 37.0],
    ];
    let x = if n > 1 {
        i as f64 / (n - 1) as f64
    } else {
        0.0
    } * 2.0;
    let (k, f) = ((x.floor() as usize).min(1), x - (x.floor()).min(1.0));
    let c = |j: usize| (STOPS[k][j] + f * (STOPS[k + 1][j] - STOPS[k][j])).round() as u8;
    [c(0), c(1), c(2)]
}

/// Messages from several recording streams into one file.
struct Shared(Arc<FileSink>);

impl LogSink for Shared {
    fn send(&self, msg: LogMsg) {
        LogSink::send(&*self.0, msg);
    }

    fn flush_blocking(&self, timeout: Duration) -> Result<(), SinkFlushError> {
        LogSink::flush_blocking(&*self.0, timeout)
    }

    fn default_batcher_config(&self) -> rerun::log::ChunkBatcherConfig {
        LogSink::default_batcher_config(&*self.0)
    }

    fn defers_finalization_to_shutdown(&self) -> bool {
        true
    }
}

fn stream(
    sink: &Arc<FileSink>,
    builder: RecordingStreamBuilder,
) -> RecordingStreamResult<RecordingStream> {
    let (_, store_info, properties, batcher_config, hooks, _) = builder.into_args();
    RecordingStream::new(
        store_info,
        properties,
        batcher_config,
        hooks,
        Box::new(Shared(sink.clone())),
    )
}

/// Write the sweep recording and one recording per entry of `points` to `path`.
pub fn write_sweep_rrd(path: &Path, t: &Table, points: &[PointRun]) -> Result<(), String> {
    let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let sink = Arc::new(FileSink::new(path).map_err(|e| err(&e))?);
    {
        let rec = stream(
            &sink,
            RecordingStreamBuilder::new(app_id(&t.application_id())).recording_id(t.id.clone()),
        )
        .map_err(|e| err(&e))?;
        log_sweep(&rec, t, points).map_err(|e| err(&e))?;
        rec.flush_blocking().map_err(|e| err(&e))?;
    }
    for p in points {
        let rec = stream(&sink, p.meta.builder()).map_err(|e| err(&e))?;
        log_run(&rec, &p.meta, &p.samples, p.result.as_ref()).map_err(|e| err(&e))?;
        rec.flush_blocking().map_err(|e| err(&e))?;
    }
    // The last reference: dropping it ends the file.
    let sink = Arc::try_unwrap(sink).map_err(|_| err(&"the file is still in use"))?;
    sink.flush_blocking(Duration::from_mins(1))
        .map_err(|e| err(&e))?;
    drop(sink);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{Row, Table, axis_timeline, grid2, palette};

    fn table(points: &[[f64; 2]]) -> Table {
        Table {
            id: "s".into(),
            name: None,
            axes: vec!["gains.c".into(), "gains.k2".into()],
            rows: points
                .iter()
                .enumerate()
                .map(|(i, v)| Row {
                    index: i as i64,
                    values: v.to_vec(),
                    status: "succeeded".into(),
                    metrics: None,
                })
                .collect(),
        }
    }

    #[test]
    fn an_axis_timeline_holds_its_values_exactly() {
        let t = |v: &[f64]| axis_timeline("gains.k1", v.iter().copied());
        assert_eq!(t(&[5.0, 10.0, 40.0]), ("gains.k1".to_string(), 1.0));
        assert_eq!(t(&[0.5, 1.0, 2.0]), ("gains.k1 x 10".to_string(), 10.0));
        assert_eq!(t(&[0.001, -0.25]), ("gains.k1 x 1000".to_string(), 1000.0));
        // More decimals than six: rounded at the sixth.
        assert_eq!(t(&[1.0 / 3.0]).1, 1e6);
    }

    #[test]
    fn only_a_full_grid_of_two_axes_is_a_heat_map() {
        let full = table(&[[5.0, 1.0], [10.0, 1.0], [5.0, 25.0], [10.0, 25.0]]);
        assert_eq!(grid2(&full), Some([vec![5.0, 10.0], vec![1.0, 25.0]]));
        let missing = table(&[[5.0, 1.0], [10.0, 1.0], [5.0, 25.0]]);
        assert_eq!(grid2(&missing), None);
        let twice = table(&[[5.0, 1.0], [5.0, 1.0], [5.0, 25.0], [10.0, 25.0]]);
        assert_eq!(grid2(&twice), None);
    }

    #[test]
    fn the_palette_runs_from_dark_blue_to_yellow() {
        assert_eq!(palette(0, 3), [68, 1, 84]);
        assert_eq!(palette(1, 3), [33, 145, 140]);
        assert_eq!(palette(2, 3), [253, 231, 37]);
        assert_eq!(palette(0, 1), [68, 1, 84]);
    }
}
