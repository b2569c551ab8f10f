//! Figs 2 and 3 and the before-hardware figure as PNG and SVG, drawn with plotters.
//!
//! Each figure is drawn by one function generic over the backend and rendered twice, so the PNG and
//! the SVG show exactly the same thing. A figure is a list of panels: [`Look::chart`] builds a
//! panel's axes in its figure's [`Look`], [`curve`] draws its series with a [`Pen`] each and
//! [`legend`] boxes their labels.
//!
//! With exact derivatives the error decays exponentially over many decades, so a linear axis shows
//! nothing after the first second: both figures add `|e|` on a log scale, and Fig. 2 the error after
//! the transient on its own linear scale.

use super::claims::PAPER_ERROR_RAD;
use super::runs::{FIG2_WINDOW_S, Knob, RunRecord, STEADY_WINDOW_S, spread, sweep_runs};
use crate::CliError;
use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use sim_engine::Sample;
use std::ops::Range;
use std::path::Path;

/// Error of drawing on a backend `DB`.
type DrawError<DB> = DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>;
/// Result of drawing on a backend `DB`.
type Drawn<DB> = Result<(), DrawError<DB>>;
/// A panel's chart on a backend `DB`: time along x, the y coordinate `Y` (linear or log) up.
type Chart<'a, DB, Y> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>;

const FONT: &str = "sans-serif";
/// Curve colours (matplotlib's tab10): one per sweep value.
const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];
/// The reference's colour (drawn dashed, on top of the responses).
const REF_GREY: RGBColor = RGBColor(60, 60, 60);
/// Marker lines (the paper's error level, window starts).
const MARK_GREY: RGBColor = RGBColor(150, 150, 150);
/// Line widths of the four sweep curves, widest first: curves that coincide still show as nested
/// stripes instead of the last one hiding the others.
const WIDTHS: [u32; 4] = [8, 5, 3, 1];

const FIG2_SIZE: (u32, u32) = (1600, 1150);
const FIG2_LOOK: Look = Look {
    margin: 14,
    label_areas: (50, 75),
    fonts: (16, 18),
};
const FIG3_SIZE: (u32, u32) = (2000, 1200);
const FIG3_LOOK: Look = Look {
    margin: 10,
    label_areas: (45, 65),
    fonts: (15, 17),
};
/// Fig. 3's top row shows this window (s): where the transients differ.
const FIG3_TRANSIENT_S: f64 = 2.0;
/// Floor of the log-scale `|e|` axes (rad): zero crossings of `e` would otherwise pull them down to
/// 1e-16; smaller values are drawn on the floor.
const LOG_FLOOR_RAD: f64 = 1e-11;

fn plot_error<E: std::error::Error + Send + Sync>(
    path: &Path,
    e: DrawingAreaErrorKind<E>,
) -> CliError {
    CliError::Other(format!("{}: drawing failed: {e}", path.display()))
}

/// Render `draw` into `dir/stem.png` and `dir/stem.svg` (a macro, since the drawing function is
/// generic over the backend and a closure cannot be).
macro_rules! render {
    ($dir:expr, $stem:literal, $size:expr, $draw:expr) => {{
        let png = $dir.join(concat!($stem, ".png"));
        {
            let root = BitMapBackend::new(&png, $size).into_drawing_area();
            $draw(&root).map_err(|e| plot_error(&png, e))?;
            root.present().map_err(|e| plot_error(&png, e))?;
        }
        let svg = $dir.join(concat!($stem, ".svg"));
        {
            let root = SVGBackend::new(&svg, $size).into_drawing_area();
            $draw(&root).map_err(|e| plot_error(&svg, e))?;
            root.present().map_err(|e| plot_error(&svg, e))?;
        }
    }};
}

/// `(lo, hi)` of `values` with 6 % padding on each side; a constant signal gets a small band around
/// it.
fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        0.06 * span
    } else {
        0.05 * lo.abs().max(1e-9)
    };
    (lo - pad, hi + pad)
}

/// A tick formatter with enough decimals for an axis spanning `lo..hi`, and no "-0.0".
fn ticks(lo: f64, hi: f64) -> impl Fn(&f64) -> String {
    let step = (hi - lo).abs() / 8.0;
    let decimals = if step > 0.0 {
        (-step.log10()).ceil().clamp(0.0, 9.0) as usize
    } else {
        2
    };
    move |v: &f64| {
        let v = if v.abs() < 1e-6 * step { 0.0 } else { *v };
        format!("{v:.decimals$}")
    }
}

/// `1e-3`-style labels for log axes.
fn log_tick(v: &f64) -> String {
    format!("{v:.0e}")
}

fn legend_line(colour: RGBColor, width: u32) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(width))
}

/// " (diverged at 1.234 s)" for runs that did not succeed, empty otherwise.
fn suffix(run: &RunRecord) -> String {
    let note = run.failure_note();
    if note.is_empty() {
        note
    } else {
        format!(" ({note})")
    }
}

/// The `|e|` axis range over `runs`' samples: from the smallest positive value (not below
/// [`LOG_FLOOR_RAD`]) to three decades above the largest, room for the legend.
fn log_range<'a>(runs: impl Iterator<Item = &'a RunRecord> + Clone) -> (f64, f64) {
    let abs = runs.flat_map(|r| r.samples.iter().map(|x| x.e.abs()));
    let hi = abs.clone().fold(LOG_FLOOR_RAD * 10.0, f64::max);
    let lo = abs
        .filter(|e| *e > 0.0)
        .fold(hi, f64::min)
        .max(LOG_FLOOR_RAD);
    (lo, hi * 1e3)
}

/// How a figure's panels look (sizes in pixels).
struct Look {
    /// Space around each panel.
    margin: u32,
    /// Height of the x axis's label area, width of the y axis's.
    label_areas: (u32, u32),
    /// Font sizes of the tick labels and of the axis descriptions.
    fonts: (u32, u32),
}

impl Look {
    /// A panel on `area`: `caption` (if any) above it, time over `t` along x and `y` up, with its
    /// mesh, its tick labels and the axis descriptions "t (s)" and `y_desc` drawn.
    fn chart<'a, DB: DrawingBackend, Y: Scale>(
        &self,
        area: &'a DrawingArea<DB, Shift>,
        caption: Option<&str>,
        t: Range<f64>,
        y: Y,
        y_desc: &str,
    ) -> Result<Chart<'a, DB, Y::Coord>, DrawError<DB>> {
        let mut builder = ChartBuilder::on(area);
        if let Some(caption) = caption {
            builder.caption(caption, (FONT, 22));
        }
        let mut ch = builder
            .margin(self.margin)
            .x_label_area_size(self.label_areas.0)
            .y_label_area_size(self.label_areas.1)
            .build_cartesian_2d(t, y.coord())?;
        ch.configure_mesh()
            .x_desc("t (s)")
            .y_desc(y_desc)
            .y_label_formatter(&|v: &f64| y.label(v))
            .label_style((FONT, self.fonts.0))
            .axis_desc_style((FONT, self.fonts.1))
            .draw()?;
        Ok(ch)
    }
}

/// A panel's y axis: the coordinate its chart is built on and the labels of its ticks.
trait Scale {
    type Coord: Ranged<ValueType = f64> + ValueFormatter<f64>;
    fn coord(&self) -> Self::Coord;
    fn label(&self, v: &f64) -> String;
}

/// A linear y axis over `lo..hi`, labelled by [`ticks`].
struct Linear(f64, f64);

impl Scale for Linear {
    type Coord = RangedCoordf64;
    fn coord(&self) -> RangedCoordf64 {
        (self.0..self.1).into()
    }
    fn label(&self, v: &f64) -> String {
        ticks(self.0, self.1)(v)
    }
}

/// A log-scale y axis over `lo..hi`, labelled by [`log_tick`].
struct Logarithmic(f64, f64);

impl Scale for Logarithmic {
    type Coord = LogCoord<f64>;
    fn coord(&self) -> LogCoord<f64> {
        (self.0..self.1).log_scale().into()
    }
    fn label(&self, v: &f64) -> String {
        log_tick(v)
    }
}

/// How a series is drawn: its colour, its width in the plot and beside its legend label, and for a
/// dashed line the lengths of its dashes and gaps (all in pixels).
#[derive(Clone, Copy)]
struct Pen {
    colour: RGBColor,
    width: u32,
    legend_width: u32,
    dashes: Option<(u32, u32)>,
}

impl Pen {
    /// A solid line of `colour`, `width` pixels wide, as wide in the legend.
    const fn solid(colour: RGBColor, width: u32) -> Self {
        Pen {
            colour,
            width,
            legend_width: width,
            dashes: None,
        }
    }

    /// This pen, `width` pixels wide in the legend.
    const fn legend_width(self, width: u32) -> Self {
        Pen {
            legend_width: width,
            ..self
        }
    }

    /// This pen, drawing dashes `dash` pixels long with gaps `gap` long.
    const fn dashed(self, dash: u32, gap: u32) -> Self {
        Pen {
            dashes: Some((dash, gap)),
            ..self
        }
    }

    /// A marker line (a level or a window start): dashed, light grey, `width` pixels wide.
    const fn marker(width: u32) -> Self {
        Pen::solid(MARK_GREY, width).dashed(8, 6)
    }
}

/// Draw `points` with `pen`, listed in the legend as `label`.
fn curve<DB: DrawingBackend, Y: Ranged<ValueType = f64>>(
    ch: &mut Chart<'_, DB, Y>,
    points: impl IntoIterator<Item = (f64, f64)>,
    pen: Pen,
    label: impl Into<String>,
) -> Drawn<DB> {
    let style = pen.colour.stroke_width(pen.width);
    let drawn = match pen.dashes {
        None => ch.draw_series(LineSeries::new(points, style))?,
        Some((dash, gap)) => {
            let points: Vec<(f64, f64)> = points.into_iter().collect();
            ch.draw_series(DashedLineSeries::new(points, dash, gap, style))?
        }
    };
    drawn
        .label(label)
        .legend(legend_line(pen.colour, pen.legend_width));
    Ok(())
}

/// Draw the reference `phi_d` at `points`: dashed, dark grey, on top of the responses.
fn reference<DB: DrawingBackend, Y: Ranged<ValueType = f64>>(
    ch: &mut Chart<'_, DB, Y>,
    points: impl IntoIterator<Item = (f64, f64)>,
) -> Drawn<DB> {
    let pen = Pen::solid(REF_GREY, 2).dashed(10, 7);
    curve(ch, points, pen, "phi_d (reference, dashed)")
}

/// Draw the legend of `ch`'s labelled series at `position`: labels in `size`-pixel type, in a white
/// box with a black border.
fn legend<'a, DB: DrawingBackend + 'a, Y: Ranged<ValueType = f64>>(
    ch: &mut Chart<'a, DB, Y>,
    position: SeriesLabelPosition,
    size: u32,
) -> Drawn<DB> {
    ch.configure_series_labels()
        .position(position)
        .label_font((FONT, size))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
}

/// Clear `root` to white, write `title` across its top and split the rest into `grid` (rows,
/// columns) equal cells.
fn frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    grid: (usize, usize),
) -> Result<Vec<DrawingArea<DB, Shift>>, DrawError<DB>> {
    root.fill(&WHITE)?;
    let body = root.titled(title, (FONT, 28))?;
    Ok(body.split_evenly(grid))
}

/// Fig. 2: the Fig. 2 run's response, its error (linear and log) and the error after the transient
/// on its own scale.
pub fn fig2(dir: &Path, base: &RunRecord) -> Result<(), CliError> {
    render!(dir, "fig2", FIG2_SIZE, |root| draw_fig2(root, base));
    Ok(())
}

fn draw_fig2<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &RunRecord) -> Drawn<DB> {
    let g = run.gains();
    let title = format!(
        "Fig. 2 rerun: c = {}, rho = {}, k1 = {}, k2 = {} (sign switching, default gait){}",
        g.c,
        g.rho,
        g.k1,
        g.k2,
        suffix(run)
    );
    let panels = frame(root, &title, (2, 2))?;
    let s = &run.samples;
    let t_end = s.last().map_or(6.0, |x| x.t).max(1e-3);

    // Top left: phi and phi_d.
    let (lo, hi) = padded_range(s.iter().flat_map(|x| [x.phi, x.phi_d]));
    let y = Linear(lo - 0.25 * (hi - lo), hi);
    let caption = Some("Joint angle");
    let mut ch = FIG2_LOOK.chart(&panels[0], caption, 0.0..t_end, y, "angle (rad)")?;
    let phi = s.iter().map(|x| (x.t, x.phi));
    curve(&mut ch, phi, Pen::solid(COLOURS[0], 4), "phi (simulated)")?;
    reference(&mut ch, s.iter().map(|x| (x.t, x.phi_d)))?;
    legend(&mut ch, SeriesLabelPosition::LowerRight, 17)?;

    // Top right: e over the whole run.
    let (lo, hi) = padded_range(s.iter().map(|x| x.e));
    let caption = Some("Tracking error e = phi_d - phi");
    let mut ch = FIG2_LOOK.chart(&panels[1], caption, 0.0..t_end, Linear(lo, hi), "e (rad)")?;
    let e = s.iter().map(|x| (x.t, x.e));
    ch.draw_series(LineSeries::new(e, COLOURS[3].stroke_width(2)))?;

    // Bottom left: |e| on a log scale, with the paper's level.
    let (lo, hi) = log_range(std::iter::once(run));
    let caption = format!("|e| on a log scale (below {LOG_FLOOR_RAD:.0e} rad: drawn at the floor)");
    let y = Logarithmic(lo, hi);
    let mut ch = FIG2_LOOK.chart(&panels[2], Some(&caption), 0.0..t_end, y, "|e| (rad)")?;
    let abs_e = s.iter().map(|x| (x.t, x.e.abs().max(lo)));
    curve(&mut ch, abs_e, Pen::solid(COLOURS[3], 2), "|e|")?;
    let paper = [(0.0, PAPER_ERROR_RAD), (t_end, PAPER_ERROR_RAD)];
    let label = "0.02 rad: the paper's error after the transient";
    curve(&mut ch, paper, Pen::marker(2), label)?;
    let window = [(FIG2_WINDOW_S, lo), (FIG2_WINDOW_S, hi)];
    let label = format!("t = {FIG2_WINDOW_S} s: end of the transient window");
    curve(&mut ch, window, Pen::marker(1), label)?;
    legend(&mut ch, SeriesLabelPosition::UpperRight, 16)?;

    // Bottom right: e after the transient, in mrad, on its own scale.
    let late: Vec<&Sample> = s.iter().filter(|x| x.t >= FIG2_WINDOW_S).collect();
    let (lo, hi) = padded_range(late.iter().map(|x| 1e3 * x.e));
    let caption = format!("Error after the transient (t >= {FIG2_WINDOW_S} s), own scale");
    let t = FIG2_WINDOW_S..t_end.max(FIG2_WINDOW_S + 1e-3);
    let mut ch = FIG2_LOOK.chart(&panels[3], Some(&caption), t, Linear(lo, hi), "e (mrad)")?;
    let e_mrad = late.iter().map(|x| (x.t, 1e3 * x.e));
    ch.draw_series(LineSeries::new(e_mrad, COLOURS[3].stroke_width(2)))?;
    Ok(())
}

/// Fig. 3: one column per swept gain; top row phi over the transient, bottom row |e| on a log scale
/// over the whole run.
pub fn fig3(dir: &Path, runs: &[RunRecord]) -> Result<(), CliError> {
    render!(dir, "fig3", FIG3_SIZE, |root| draw_fig3(root, runs));
    Ok(())
}

fn legend_label(knob: Knob, v: f64, run: Option<&RunRecord>) -> String {
    match run {
        None => format!("{} = {v} (not run)", knob.name()),
        Some(r) => format!("{} = {v}{}", knob.name(), suffix(r)),
    }
}

/// One column of Fig. 3: the swept gain, each of its values with its run (`None`: not run), and
/// the runs there are.
struct Sweep<'r> {
    knob: Knob,
    values: Vec<(f64, Option<&'r RunRecord>)>,
    present: Vec<&'r RunRecord>,
}

impl<'r> Sweep<'r> {
    fn of(runs: &'r [RunRecord], knob: Knob) -> Self {
        let values = sweep_runs(runs, knob);
        let present = values.iter().filter_map(|(_, r)| *r).collect();
        Sweep {
            knob,
            values,
            present,
        }
    }

    /// Each value's legend label and points (none for a value not run), in sweep order.
    fn curves(
        &self,
        points: impl Fn(&RunRecord) -> Vec<(f64, f64)>,
    ) -> Vec<(String, Vec<(f64, f64)>)> {
        self.values
            .iter()
            .map(|(v, run)| {
                let label = legend_label(self.knob, *v, *run);
                (label, run.map(&points).unwrap_or_default())
            })
            .collect()
    }
}

/// Write `text` in `size`-pixel type on a Fig. 3 heading area, `y` pixels from its top, starting
/// where the plot below it starts.
fn fig3_heading<DB: DrawingBackend>(
    head: &DrawingArea<DB, Shift>,
    text: &str,
    size: u32,
    y: i32,
) -> Drawn<DB> {
    let x = (FIG3_LOOK.margin + FIG3_LOOK.label_areas.1) as i32;
    head.draw_text(text, &(FONT, size).into_text_style(head), (x, y))
}

fn draw_fig3<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, runs: &[RunRecord]) -> Drawn<DB> {
    let title = "Fig. 3 rerun: one gain changed at a time from c = 10, rho = 3, k1 = 1, k2 = 5";
    let cells = frame(root, title, (2, 4))?;
    let base: Option<&RunRecord> = runs.iter().find(|r| r.knob.is_none());
    for (col, knob) in Knob::ALL.into_iter().enumerate() {
        let sweep = Sweep::of(runs, knob);
        fig3_transient(&cells[col], &sweep, base)?;
        fig3_log_error(&cells[4 + col], &sweep)?;
    }
    Ok(())
}

/// Fig. 3, top: phi over the transient for each value of the sweep, and the reference (that of
/// `base`, the Fig. 2 run, or else of the sweep's first run).
fn fig3_transient<DB: DrawingBackend>(
    cell: &DrawingArea<DB, Shift>,
    sweep: &Sweep,
    base: Option<&RunRecord>,
) -> Drawn<DB> {
    let name = sweep.knob.name();
    let (head, plot) = cell.split_vertically(62);
    let title = format!("Sweep of {name}: phi(t), first {FIG3_TRANSIENT_S} s");
    fig3_heading(&head, &title, 22, 8)?;
    let spread = format!(
        "the four phi(t) differ by at most {:.2e} rad over the run",
        spread(&sweep.present)
    );
    fig3_heading(&head, &spread, 16, 38)?;
    let window = |x: &&Sample| x.t <= FIG3_TRANSIENT_S;
    let ref_samples: Vec<&Sample> = base
        .or(sweep.present.first().copied())
        .map(|r| r.samples.iter().filter(window).collect())
        .unwrap_or_default();
    let (lo, hi) = padded_range(
        sweep
            .present
            .iter()
            .flat_map(|r| r.samples.iter().filter(window).map(|x| x.phi))
            .chain(ref_samples.iter().map(|x| x.phi_d)),
    );
    // Room below the curves for the legend.
    let y = Linear(lo - 0.5 * (hi - lo), hi);
    let mut ch = FIG3_LOOK.chart(&plot, None, 0.0..FIG3_TRANSIENT_S, y, "phi (rad)")?;
    let phi = |r: &RunRecord| {
        r.samples
            .iter()
            .filter(window)
            .map(|x| (x.t, x.phi))
            .collect()
    };
    for (i, (label, pts)) in sweep.curves(phi).into_iter().enumerate() {
        let pen = Pen::solid(COLOURS[i], WIDTHS[i]).legend_width(WIDTHS[i].clamp(2, 6));
        curve(&mut ch, pts, pen, label)?;
    }
    reference(&mut ch, ref_samples.iter().map(|x| (x.t, x.phi_d)))?;
    legend(&mut ch, SeriesLabelPosition::LowerLeft, 16)
}

/// Fig. 3, bottom: |e| on a log scale over the whole run, where the later error shows, for each
/// value of the sweep.
fn fig3_log_error<DB: DrawingBackend>(cell: &DrawingArea<DB, Shift>, sweep: &Sweep) -> Drawn<DB> {
    let (head, plot) = cell.split_vertically(40);
    let title = format!(
        "Sweep of {}: |e(t)|, log scale (floor {LOG_FLOOR_RAD:.0e} rad)",
        sweep.knob.name()
    );
    fig3_heading(&head, &title, 19, 10)?;
    let t_end = sweep
        .present
        .iter()
        .filter_map(|r| r.samples.last().map(|x| x.t))
        .fold(1e-3, f64::max);
    let (lo, hi) = log_range(sweep.present.iter().copied());
    let y = Logarithmic(lo, hi);
    let mut ch = FIG3_LOOK.chart(&plot, None, 0.0..t_end, y, "|e| (rad)")?;
    let window = [(STEADY_WINDOW_S, lo), (STEADY_WINDOW_S, hi)];
    let label = format!("t = {STEADY_WINDOW_S} s: steady-state window");
    curve(&mut ch, window, Pen::marker(1), label)?;
    let abs_e = |r: &RunRecord| r.samples.iter().map(|x| (x.t, x.e.abs().max(lo))).collect();
    for (i, (label, pts)) in sweep.curves(abs_e).into_iter().enumerate() {
        curve(&mut ch, pts, Pen::solid(COLOURS[i], 2), label)?;
    }
    legend(&mut ch, SeriesLabelPosition::UpperRight, 16)
}

const HARDWARE_SIZE: (u32, u32) = (1800, 1000);
const HARDWARE_LOOK: Look = Look {
    margin: 15,
    label_areas: (45, 70),
    fonts: (15, 17),
};

/// The before-hardware figure: `|e|` under heel strikes for every configuration that runs to the
/// end, the reduced plant on the left, the electromechanical on the right.
pub fn hardware(dir: &Path, rows: &[super::hardware::Row]) -> Result<(), CliError> {
    render!(dir, "hardware", HARDWARE_SIZE, |root| draw_hardware(
        root, rows
    ));
    Ok(())
}

fn draw_hardware<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    rows: &[super::hardware::Row],
) -> Drawn<DB> {
    let title = "Before hardware: |e| under heel strikes (1 N m, 30 ms, once per gait cycle)";
    let cells = frame(root, title, (1, 2))?;
    for (cell, plant) in cells.iter().zip(["reduced", "electromechanical"]) {
        let ran: Vec<&super::hardware::Row> = rows
            .iter()
            .filter(|r| r.plant == plant && r.heel_strikes.error_after_transient_rad.is_some())
            .collect();
        let lo = 1e-6;
        let hi = ran
            .iter()
            .flat_map(|r| r.heel_samples.iter().map(|s| s.e.abs()))
            .fold(lo * 10.0, f64::max)
            * 1e2;
        let t_end = ran
            .iter()
            .filter_map(|r| r.heel_samples.last().map(|s| s.t))
            .fold(1e-3, f64::max);
        let caption = format!("{plant} plant");
        let y = Logarithmic(lo, hi);
        let mut ch = HARDWARE_LOOK.chart(cell, Some(&caption), 0.0..t_end, y, "|e| (rad)")?;
        // One colour per controller, the same in both panels.
        let controllers: Vec<&str> = rows.iter().fold(Vec::new(), |mut v, r| {
            if !v.contains(&r.controller) {
                v.push(r.controller);
            }
            v
        });
        for r in &ran {
            let i = controllers
                .iter()
                .position(|c| *c == r.controller)
                .unwrap_or(0);
            let RGBAColor(red, green, blue, _) = Palette99::pick(i).to_rgba();
            let colour = RGBColor(red, green, blue);
            let pts = r.heel_samples.iter().map(|s| (s.t, s.e.abs().max(lo)));
            let pen = Pen::solid(colour, 2).legend_width(3);
            curve(&mut ch, pts, pen, r.controller)?;
        }
        legend(&mut ch, SeriesLabelPosition::UpperRight, 16)?;
    }
    Ok(())
}
