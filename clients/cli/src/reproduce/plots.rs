//! Figs 2 and 3 as PNG and SVG, drawn with plotters.
//!
//! Each figure is drawn by one function generic over the backend and rendered twice, so the PNG and
//! the SVG show exactly the same thing.
//!
//! With exact derivatives the error decays exponentially over many decades, so a linear axis shows
//! nothing after the first second: both figures add `|e|` on a log scale, and Fig. 2 the error after
//! the transient on its own linear scale.

use super::claims::PAPER_ERROR_RAD;
use super::runs::{FIG2_WINDOW_S, Knob, RunRecord, STEADY_WINDOW_S, spread, sweep_runs};
use crate::CliError;
use plotters::coord::Shift;
use plotters::prelude::*;
use sim_engine::Sample;
use std::path::Path;

/// Result of drawing on a backend `DB`.
type Drawn<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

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
const FIG3_SIZE: (u32, u32) = (2000, 1200);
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

/// Fig. 2: the Fig. 2 run's response, its error (linear and log) and the error after the transient
/// on its own scale.
pub fn fig2(dir: &Path, base: &RunRecord) -> Result<(), CliError> {
    render!(dir, "fig2", FIG2_SIZE, |root| draw_fig2(root, base));
    Ok(())
}

fn draw_fig2<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &RunRecord) -> Drawn<DB> {
    root.fill(&WHITE)?;
    let g = run.gains();
    let title = format!(
        "Fig. 2 rerun: c = {}, rho = {}, k1 = {}, k2 = {} (sign switching, default gait){}",
        g.c,
        g.rho,
        g.k1,
        g.k2,
        suffix(run)
    );
    let body = root.titled(&title, (FONT, 28))?;
    let panels = body.split_evenly((2, 2));
    let s = &run.samples;
    let t_end = s.last().map_or(6.0, |x| x.t).max(1e-3);

    // Top left: phi and phi_d.
    let (lo, hi) = padded_range(s.iter().flat_map(|x| [x.phi, x.phi_d]));
    let (lo, hi) = (lo - 0.25 * (hi - lo), hi);
    let mut ch = ChartBuilder::on(&panels[0])
        .caption("Joint angle", (FONT, 22))
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(75)
        .build_cartesian_2d(0.0..t_end, lo..hi)?;
    ch.configure_mesh()
        .x_desc("t (s)")
        .y_desc("angle (rad)")
        .y_label_formatter(&ticks(lo, hi))
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()?;
    ch.draw_series(LineSeries::new(
        s.iter().map(|x| (x.t, x.phi)),
        COLOURS[0].stroke_width(4),
    ))?
    .label("phi (simulated)")
    .legend(legend_line(COLOURS[0], 4));
    ch.draw_series(DashedLineSeries::new(
        s.iter().map(|x| (x.t, x.phi_d)),
        10,
        7,
        REF_GREY.stroke_width(2),
    ))?
    .label("phi_d (reference, dashed)")
    .legend(legend_line(REF_GREY, 2));
    ch.configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT, 17))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()?;

    // Top right: e over the whole run.
    let (lo, hi) = padded_range(s.iter().map(|x| x.e));
    let mut ch = ChartBuilder::on(&panels[1])
        .caption("Tracking error e = phi_d - phi", (FONT, 22))
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(75)
        .build_cartesian_2d(0.0..t_end, lo..hi)?;
    ch.configure_mesh()
        .x_desc("t (s)")
        .y_desc("e (rad)")
        .y_label_formatter(&ticks(lo, hi))
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()?;
    ch.draw_series(LineSeries::new(
        s.iter().map(|x| (x.t, x.e)),
        COLOURS[3].stroke_width(2),
    ))?;

    // Bottom left: |e| on a log scale, with the paper's level.
    let (lo, hi) = log_range(std::iter::once(run));
    let mut ch = ChartBuilder::on(&panels[2])
        .caption(
            format!("|e| on a log scale (below {LOG_FLOOR_RAD:.0e} rad: drawn at the floor)"),
            (FONT, 22),
        )
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(75)
        .build_cartesian_2d(0.0..t_end, (lo..hi).log_scale())?;
    ch.configure_mesh()
        .x_desc("t (s)")
        .y_desc("|e| (rad)")
        .y_label_formatter(&log_tick)
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()?;
    ch.draw_series(LineSeries::new(
        s.iter().map(|x| (x.t, x.e.abs().max(lo))),
        COLOURS[3].stroke_width(2),
    ))?
    .label("|e|")
    .legend(legend_line(COLOURS[3], 2));
    ch.draw_series(DashedLineSeries::new(
        [(0.0, PAPER_ERROR_RAD), (t_end, PAPER_ERROR_RAD)],
        8,
        6,
        MARK_GREY.stroke_width(2),
    ))?
    .label("0.02 rad: the paper's error after the transient")
    .legend(legend_line(MARK_GREY, 2));
    ch.draw_series(DashedLineSeries::new(
        [(FIG2_WINDOW_S, lo), (FIG2_WINDOW_S, hi)],
        8,
        6,
        MARK_GREY.stroke_width(1),
    ))?
    .label(format!(
        "t = {FIG2_WINDOW_S} s: end of the transient window"
    ))
    .legend(legend_line(MARK_GREY, 1));
    ch.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 16))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()?;

    // Bottom right: e after the transient, in mrad, on its own scale.
    let late: Vec<&Sample> = s.iter().filter(|x| x.t >= FIG2_WINDOW_S).collect();
    let (lo, hi) = padded_range(late.iter().map(|x| 1e3 * x.e));
    let mut ch = ChartBuilder::on(&panels[3])
        .caption(
            format!("Error after the transient (t >= {FIG2_WINDOW_S} s), own scale"),
            (FONT, 22),
        )
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(75)
        .build_cartesian_2d(FIG2_WINDOW_S..t_end.max(FIG2_WINDOW_S + 1e-3), lo..hi)?;
    ch.configure_mesh()
        .x_desc("t (s)")
        .y_desc("e (mrad)")
        .y_label_formatter(&ticks(lo, hi))
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .draw()?;
    ch.draw_series(LineSeries::new(
        late.iter().map(|x| (x.t, 1e3 * x.e)),
        COLOURS[3].stroke_width(2),
    ))?;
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

fn draw_fig3<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, runs: &[RunRecord]) -> Drawn<DB> {
    root.fill(&WHITE)?;
    let body = root.titled(
        "Fig. 3 rerun: one gain changed at a time from c = 10, rho = 3, k1 = 1, k2 = 5",
        (FONT, 28),
    )?;
    let cells = body.split_evenly((2, 4));
    let reference: Option<&RunRecord> = runs.iter().find(|r| r.knob.is_none());
    for (col, knob) in Knob::ALL.into_iter().enumerate() {
        let sweep = sweep_runs(runs, knob);
        let present: Vec<&RunRecord> = sweep.iter().filter_map(|(_, r)| *r).collect();

        // Top: phi over the transient.
        let (head, plot) = cells[col].split_vertically(62);
        head.draw_text(
            &format!(
                "Sweep of {}: phi(t), first {FIG3_TRANSIENT_S} s",
                knob.name()
            ),
            &(FONT, 22).into_text_style(&head),
            (75, 8),
        )?;
        head.draw_text(
            &format!(
                "the four phi(t) differ by at most {:.2e} rad over the run",
                spread(&present)
            ),
            &(FONT, 16).into_text_style(&head),
            (75, 38),
        )?;
        let window = |x: &&Sample| x.t <= FIG3_TRANSIENT_S;
        let ref_samples: Vec<&Sample> = reference
            .or(present.first().copied())
            .map(|r| r.samples.iter().filter(window).collect())
            .unwrap_or_default();
        let (lo, hi) = padded_range(
            present
                .iter()
                .flat_map(|r| r.samples.iter().filter(window).map(|x| x.phi))
                .chain(ref_samples.iter().map(|x| x.phi_d)),
        );
        // Room below the curves for the legend.
        let (lo, hi) = (lo - 0.5 * (hi - lo), hi);
        let mut ch = ChartBuilder::on(&plot)
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(0.0..FIG3_TRANSIENT_S, lo..hi)?;
        ch.configure_mesh()
            .x_desc("t (s)")
            .y_desc("phi (rad)")
            .y_label_formatter(&ticks(lo, hi))
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()?;
        for (i, (v, run)) in sweep.iter().enumerate() {
            let pts: Vec<(f64, f64)> = run
                .map(|r| {
                    r.samples
                        .iter()
                        .filter(window)
                        .map(|x| (x.t, x.phi))
                        .collect()
                })
                .unwrap_or_default();
            ch.draw_series(LineSeries::new(pts, COLOURS[i].stroke_width(WIDTHS[i])))?
                .label(legend_label(knob, *v, *run))
                .legend(legend_line(COLOURS[i], WIDTHS[i].clamp(2, 6)));
        }
        ch.draw_series(DashedLineSeries::new(
            ref_samples.iter().map(|x| (x.t, x.phi_d)),
            10,
            7,
            REF_GREY.stroke_width(2),
        ))?
        .label("phi_d (reference, dashed)")
        .legend(legend_line(REF_GREY, 2));
        ch.configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()?;

        // Bottom: |e| on a log scale over the whole run, where the later error shows.
        let (head, plot) = cells[4 + col].split_vertically(40);
        head.draw_text(
            &format!(
                "Sweep of {}: |e(t)|, log scale (floor {LOG_FLOOR_RAD:.0e} rad)",
                knob.name()
            ),
            &(FONT, 19).into_text_style(&head),
            (75, 10),
        )?;
        let t_end = present
            .iter()
            .filter_map(|r| r.samples.last().map(|x| x.t))
            .fold(1e-3, f64::max);
        let (lo, hi) = log_range(present.iter().copied());
        let mut ch = ChartBuilder::on(&plot)
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(0.0..t_end, (lo..hi).log_scale())?;
        ch.configure_mesh()
            .x_desc("t (s)")
            .y_desc("|e| (rad)")
            .y_label_formatter(&log_tick)
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()?;
        ch.draw_series(DashedLineSeries::new(
            [(STEADY_WINDOW_S, lo), (STEADY_WINDOW_S, hi)],
            8,
            6,
            MARK_GREY.stroke_width(1),
        ))?
        .label(format!("t = {STEADY_WINDOW_S} s: steady-state window"))
        .legend(legend_line(MARK_GREY, 1));
        for (i, (v, run)) in sweep.iter().enumerate() {
            let pts: Vec<(f64, f64)> = run
                .map(|r| r.samples.iter().map(|x| (x.t, x.e.abs().max(lo))).collect())
                .unwrap_or_default();
            ch.draw_series(LineSeries::new(pts, COLOURS[i].stroke_width(2)))?
                .label(legend_label(knob, *v, *run))
                .legend(legend_line(COLOURS[i], 2));
        }
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

const HARDWARE_SIZE: (u32, u32) = (1800, 1000);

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
    root.fill(&WHITE)?;
    let body = root.titled(
        "Before hardware: |e| under heel strikes (1 N m, 30 ms, once per gait cycle)",
        (FONT, 28),
    )?;
    let cells = body.split_evenly((1, 2));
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
        let mut ch = ChartBuilder::on(cell)
            .caption(format!("{plant} plant"), (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t_end, (lo..hi).log_scale())?;
        ch.configure_mesh()
            .x_desc("t (s)")
            .y_desc("|e| (rad)")
            .y_label_formatter(&log_tick)
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()?;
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
            let pts: Vec<(f64, f64)> = r
                .heel_samples
                .iter()
                .map(|s| (s.t, s.e.abs().max(lo)))
                .collect();
            ch.draw_series(LineSeries::new(pts, colour.stroke_width(2)))?
                .label(r.controller)
                .legend(legend_line(colour, 3));
        }
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}
