//! The pages' plots, drawn by the server as SVG with plotters: a job's angle and error over time,
//! a sweep's metric over its axis (one axis) or as a heat map (a two-axis grid).
//!
//! A trace can hold two million samples; a plot is a few hundred pixels wide. [`Decimated`] keeps,
//! for each of [`BUCKETS`] slices of the run, the first sample and the samples at the smallest and
//! largest error, so that a peak of `e` is drawn however short it is.

use plotters::prelude::*;
use sim_engine::Sample;

/// Slices of a run kept for its plots.
pub const BUCKETS: usize = 800;

const FONT: &str = "sans-serif";
const BLUE: RGBColor = RGBColor(31, 119, 180);
const RED: RGBColor = RGBColor(214, 39, 40);
const GREY: RGBColor = RGBColor(60, 60, 60);

/// A run's samples thinned for plotting (see the module's doc).
#[derive(Debug, Default)]
pub struct Decimated {
    /// `(t, phi_d, phi, e)`, in time order.
    pub points: Vec<[f64; 4]>,
}

impl Decimated {
    /// Keep from `samples` (consecutive samples of the run, the first of them its sample number
    /// `first`) what the plots need, the run being cut into slices of `per_bucket` samples.
    pub fn push(&mut self, samples: &[Sample], first: u64, per_bucket: u64) {
        let mut i = first;
        let mut bucket: Vec<&Sample> = Vec::new();
        for s in samples {
            bucket.push(s);
            i += 1;
            if i.is_multiple_of(per_bucket) {
                self.flush(&bucket);
                bucket.clear();
            }
        }
        self.flush(&bucket);
    }

    fn flush(&mut self, bucket: &[&Sample]) {
        let (Some(first), Some(lo), Some(hi)) = (
            bucket.first(),
            bucket.iter().min_by(|a, b| a.e.total_cmp(&b.e)),
            bucket.iter().max_by(|a, b| a.e.total_cmp(&b.e)),
        ) else {
            return;
        };
        let mut keep = vec![*first, *lo, *hi];
        keep.sort_by(|a, b| a.t.total_cmp(&b.t));
        keep.dedup_by(|a, b| a.t == b.t);
        for s in keep {
            self.points.push([s.t, s.phi_d, s.phi, s.e]);
        }
    }
}

/// A tick label: four significant digits at most, no trailing zeros.
fn short(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    // |x| >= 1e-300 here, so the exponent is within ±310.
    let digits = (3 - x.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{x:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn svg_error<E: std::fmt::Debug>(e: E) -> String {
    format!("drawing failed: {e:?}")
}

fn finite_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        return None;
    }
    let pad = ((hi - lo) * 0.05).max(1e-12);
    Some((lo - pad, hi + pad))
}

/// `phi` against `phi_d` over time, and `e` below it, as one SVG.
pub fn job_svg(d: &Decimated) -> Result<String, String> {
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(svg_error)?;
        let (top, bottom) = root.split_vertically(300);
        let (t0, t1) = finite_range(d.points.iter().map(|p| p[0])).ok_or("no samples")?;
        let angle = "hip angle: reference φd and response φ (rad)";
        time_chart(&top, angle, t0..t1, d, &[(1, "φd", GREY), (2, "φ", BLUE)])?;
        let error = "tracking error e = φd − φ (rad)";
        time_chart(&bottom, error, t0..t1, d, &[(3, "", RED)])?;
        root.present().map_err(svg_error)?;
    }
    Ok(out)
}

/// Columns of `d` (index into its points, legend label, colour) over time on one chart, the y
/// axis fitted to them; a legend when there is more than one.
fn time_chart(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    caption: &str,
    t: std::ops::Range<f64>,
    d: &Decimated,
    series: &[(usize, &str, RGBColor)],
) -> Result<(), String> {
    let values = d
        .points
        .iter()
        .flat_map(|p| series.iter().map(move |(col, _, _)| p[*col]));
    let (y0, y1) = finite_range(values).ok_or("no values")?;
    let mut c = ChartBuilder::on(area)
        .caption(caption, (FONT, 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(t, y0..y1)
        .map_err(svg_error)?;
    c.configure_mesh()
        .x_desc("t (s)")
        .label_style((FONT, 13))
        .draw()
        .map_err(svg_error)?;
    for (col, label, colour) in series {
        let style = colour.stroke_width(2);
        c.draw_series(LineSeries::new(
            d.points.iter().map(|p| (p[0], p[*col])),
            style,
        ))
        .map_err(svg_error)?
        .label(*label)
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
    }
    if series.len() > 1 {
        c.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 13))
            .draw()
            .map_err(svg_error)?;
    }
    Ok(())
}

/// A metric against a sweep's one axis (log scale for the metric when it is positive).
pub fn axis_svg(axis: &str, metric: &str, points: &[(f64, f64)]) -> Result<String, String> {
    let mut pts: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (x0, x1) = finite_range(pts.iter().map(|p| p.0)).ok_or("no points have run")?;
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (900, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(svg_error)?;
        let caption = format!("{metric} against {axis}");
        if pts.iter().all(|p| p.1 > 0.0) {
            let (y0, y1) = finite_range(pts.iter().map(|p| p.1.log10())).ok_or("no values")?;
            let y = (10f64.powf(y0)..10f64.powf(y1)).log_scale();
            line_chart(&root, &caption, axis, &pts, x0..x1, y)?;
        } else {
            let (y0, y1) = finite_range(pts.iter().map(|p| p.1)).ok_or("no values")?;
            line_chart(&root, &caption, axis, &pts, x0..x1, y0..y1)?;
        }
        root.present().map_err(svg_error)?;
    }
    Ok(out)
}

/// Points joined by a line on a chart whose y axis is `y` (linear or logarithmic).
fn line_chart<Y>(
    root: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    caption: &str,
    axis: &str,
    pts: &[(f64, f64)],
    x: std::ops::Range<f64>,
    y: Y,
) -> Result<(), String>
where
    Y: plotters::coord::ranged1d::AsRangedCoord<Value = f64>,
    Y::CoordDescType: plotters::coord::ranged1d::ValueFormatter<f64>,
{
    let mut c = ChartBuilder::on(root)
        .caption(caption, (FONT, 18))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(x, y)
        .map_err(svg_error)?;
    c.configure_mesh()
        .x_desc(axis)
        .y_label_formatter(&|v| short(*v))
        .label_style((FONT, 13))
        .draw()
        .map_err(svg_error)?;
    c.draw_series(LineSeries::new(pts.iter().copied(), BLUE.stroke_width(2)))
        .map_err(svg_error)?;
    c.draw_series(pts.iter().map(|p| Circle::new(*p, 4, BLUE.filled())))
        .map_err(svg_error)?;
    Ok(())
}

/// A heat map of `metric` over a two-axis grid: `xs` and `ys` are the axes' distinct values in
/// ascending order, `cell(i, j)` the metric at `(xs[i], ys[j])` (`None`: not run, or not finite).
/// Colours follow log10 of the metric when every value is positive (viridis; dark is small).
pub fn heatmap_svg(
    (x_axis, xs): (&str, &[f64]),
    (y_axis, ys): (&str, &[f64]),
    metric: &str,
    cell: impl Fn(usize, usize) -> Cell,
) -> Result<String, String> {
    let cell = &cell;
    let all = || (0..xs.len()).flat_map(move |i| (0..ys.len()).map(move |j| cell(i, j)));
    let values: Vec<f64> = all()
        .filter_map(|c| match c {
            Cell::Value(v) => Some(v),
            Cell::NotSucceeded | Cell::NoFigure => None,
        })
        .collect();
    let log = values.iter().all(|v| *v > 0.0);
    let scale = |v: f64| if log { v.log10() } else { v };
    let (lo, hi) = finite_range(values.iter().map(|v| scale(*v))).ok_or("no points have run")?;
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(svg_error)?;
        let (map, bar) = root.split_horizontally(780);
        let mut c = ChartBuilder::on(&map)
            .caption(
                format!("{}{metric}", if log { "log10 " } else { "" }),
                (FONT, 18),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70)
            // A segmented `0..n` has n + 1 segments (0 ..= n): `0..n - 1` has one per value.
            .build_cartesian_2d(
                (0..xs.len().saturating_sub(1)).into_segmented(),
                (0..ys.len().saturating_sub(1)).into_segmented(),
            )
            .map_err(svg_error)?;
        let label = |vals: &[f64], v: &SegmentValue<usize>| match v {
            SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
                vals.get(*i).map_or(String::new(), |x| short(*x))
            }
            SegmentValue::Last => String::new(),
        };
        c.configure_mesh()
            .disable_mesh()
            .x_desc(x_axis)
            .y_desc(y_axis)
            .x_label_formatter(&|v| label(xs, v))
            .y_label_formatter(&|v| label(ys, v))
            .label_style((FONT, 13))
            .draw()
            .map_err(svg_error)?;
        let mut cells = Vec::new();
        for i in 0..xs.len() {
            for j in 0..ys.len() {
                let colour = match cell(i, j) {
                    Cell::Value(v) => ViridisRGB::get_color_normalized(scale(v), lo, hi),
                    Cell::NotSucceeded => NOT_SUCCEEDED,
                    Cell::NoFigure => NO_FIGURE,
                };
                cells.push(Rectangle::new(
                    [
                        (SegmentValue::Exact(i), SegmentValue::Exact(j)),
                        (SegmentValue::Exact(i + 1), SegmentValue::Exact(j + 1)),
                    ],
                    colour.filled(),
                ));
            }
        }
        c.draw_series(cells).map_err(svg_error)?;

        // The colour bar, with the value at its ends and middle.
        let mut b = ChartBuilder::on(&bar)
            .margin_top(40)
            .margin_bottom(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..1.0, lo..hi)
            .map_err(svg_error)?;
        b.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_labels(5)
            .label_style((FONT, 12))
            .draw()
            .map_err(svg_error)?;
        let steps = 64;
        b.draw_series((0..steps).map(|k| {
            let a = lo + (hi - lo) * f64::from(k) / f64::from(steps);
            let z = lo + (hi - lo) * f64::from(k + 1) / f64::from(steps);
            Rectangle::new(
                [(0.0, a), (1.0, z)],
                ViridisRGB::get_color_normalized(a, lo, hi).filled(),
            )
        }))
        .map_err(svg_error)?;
        // A legend entry under the bar for each kind of cell without a figure that the map has.
        let mut y = 556;
        for (kind, colour, text) in [
            (Cell::NotSucceeded, NOT_SUCCEEDED, "did not succeed"),
            (Cell::NoFigure, NO_FIGURE, "no figure"),
        ] {
            if all().any(|c| c == kind) {
                root.draw(&Rectangle::new([(784, y), (796, y + 12)], colour.filled()))
                    .map_err(svg_error)?;
                root.draw(&Text::new(text, (800, y), (FONT, 12).into_font()))
                    .map_err(svg_error)?;
                y += 20;
            }
        }
        root.present().map_err(svg_error)?;
    }
    Ok(out)
}

/// What a heat map's cell shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell {
    /// The metric of a point that succeeded.
    Value(f64),
    /// A point that diverged, failed or was cancelled: its own colour, whatever its metrics.
    NotSucceeded,
    /// A point not run yet, or whose metric is null.
    NoFigure,
}

/// The colour of a cell whose run did not succeed.
const NOT_SUCCEEDED: RGBColor = RED;
/// The colour of a cell with no figure.
const NO_FIGURE: RGBColor = RGBColor(220, 220, 220);

#[cfg(test)]
mod tests {
    use super::{Decimated, short};
    use sim_engine::Sample;

    fn sample(t: f64, e: f64) -> Sample {
        Sample {
            t,
            phi_d: 0.0,
            phi: -e,
            e,
            dphi: 0.0,
            delta: 0.0,
            ddelta: 0.0,
            u_eq: 0.0,
            s: 0.0,
            tau_d: 0.0,
            motor: None,
        }
    }

    #[test]
    fn a_one_sample_spike_survives_thinning() {
        // A million samples read in chunks of 8192, thinned to slices of 1250: the spike at
        // sample 654 321, in the middle of a chunk and a slice, is kept, and so is the dip.
        let n = 1_000_000u64;
        let all: Vec<Sample> = (0..n)
            .map(|i| {
                let e = match i {
                    654_321 => 5.0,
                    7 => -3.0,
                    _ => 1e-3,
                };
                sample(i as f64 * 1e-6, e)
            })
            .collect();
        let mut d = Decimated::default();
        for (k, chunk) in all.chunks(8192).enumerate() {
            d.push(chunk, (k * 8192) as u64, 1250);
        }
        assert!(d.points.len() <= 3 * 800 + 3 * 125, "{}", d.points.len());
        assert!(
            d.points
                .iter()
                .any(|p| p[3] == 5.0 && p[0] == 654_321.0 * 1e-6)
        );
        assert!(d.points.iter().any(|p| p[3] == -3.0));
        assert!(d.points.windows(2).all(|w| w[0][0] < w[1][0]), "time order");
        assert_eq!(d.points[0][0], 0.0);
    }

    #[test]
    fn tick_labels() {
        assert_eq!(short(0.0), "0");
        assert_eq!(short(0.30000000000000004), "0.3");
        assert_eq!(short(18.915), "18.91");
        assert_eq!(short(50.0), "50");
        assert_eq!(short(-2.5e-3), "-0.0025");
        assert_eq!(short(1e-300), "0");
        assert_eq!(short(f64::NAN), "NaN");
    }
}
