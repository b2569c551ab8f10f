//! The blueprint a recording opens with, written as blueprint-store messages.
//!
//! The SDK's `rerun::blueprint` builders (0.36) cannot set a time series view's legend or visible
//! time range, nor a 2-D view's visual bounds, and `Blueprint::send` builds its messages through a
//! memory stream whose threads outlive it. This module writes the archetypes the viewer reads
//! (`ViewportBlueprint` at `viewport`, `ContainerBlueprint` at `container/<id>`, `ViewBlueprint`
//! and `ViewContents` at `view/<id>`, each view's property archetype at `view/<id>/<Archetype>`,
//! the panels' `PanelBlueprint`s) straight into chunks: plain data, no stream, no thread, so that
//! each recording gets the blueprint of what it holds.

use rerun::external::re_log_types::{BlueprintActivationCommand, SetStoreInfo};
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, PanelBlueprint, PlotLegend, ScalarAxis, TimePanelBlueprint, ViewBlueprint,
    ViewContents, ViewportBlueprint, VisibleTimeRanges, VisualBounds2D,
};
use rerun::external::re_sdk_types::blueprint::components::{
    ColumnShare, ContainerKind, Corner2D, IncludedContent, PanelState, QueryExpression,
    RootContainer, RowShare, ViewClass, VisibleTimeRange,
};
use rerun::external::re_sdk_types::datatypes::{
    Range1D, Range2D, TimeInt, TimeRange, TimeRangeBoundary,
};
use rerun::log::{Chunk, ChunkResult, LogMsg, RowId};
use rerun::{AsComponents, RecordingStream, RecordingStreamBuilder, TimePoint, Timeline};
use uuid::Uuid;

/// What kind of view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// Scalars against a timeline.
    TimeSeries,
    /// A 2-D scene.
    Spatial2D,
    /// A text (Markdown) document.
    TextDocument,
    /// A tensor or image, colour-mapped.
    Tensor,
}

impl Class {
    fn identifier(self) -> &'static str {
        match self {
            Class::TimeSeries => "TimeSeries",
            Class::Spatial2D => "2D",
            Class::TextDocument => "TextDocument",
            Class::Tensor => "Tensor",
        }
    }
}

/// Where a time series view's legend goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Legend {
    /// No legend: the view's name names its one series.
    Hidden,
    /// In the top right corner, away from the start of a run where the transient is.
    TopRight,
}

/// One view.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    /// Its kind.
    pub class: Class,
    /// The name in its tab.
    pub name: String,
    /// Entities shown (entity paths; each with its children).
    pub contents: Vec<String>,
    /// Time series: the legend.
    pub legend: Option<Legend>,
    /// Time series: show the timeline from this value on (seconds on a duration timeline, or the
    /// sequence number) instead of all of it; the scalar axis then fits what is shown.
    pub from: Option<(&'static str, i64)>,
    /// Time series: the scalar axis' range (`None`: fitted to the data by the viewer).
    pub range: Option<[f64; 2]>,
    /// 2-D: the visible region `[x_min, x_max, y_min, y_max]` in scene units.
    pub bounds: Option<[f64; 4]>,
}

impl View {
    /// A view of `class` named `name` showing `contents`.
    pub fn new(class: Class, name: impl Into<String>, contents: &[&str]) -> Self {
        Self {
            class,
            name: name.into(),
            contents: contents.iter().map(|c| (*c).to_string()).collect(),
            legend: None,
            from: None,
            range: None,
            bounds: None,
        }
    }

    /// A time series view with its legend at `legend`.
    pub fn series(name: impl Into<String>, contents: &[&str], legend: Legend) -> Self {
        Self {
            legend: Some(legend),
            ..Self::new(Class::TimeSeries, name, contents)
        }
    }
}

/// How views are laid out.
#[derive(Debug, Clone, PartialEq)]
pub enum Layout {
    /// Side by side, with relative widths (empty: equal).
    Horizontal(Vec<Layout>, Vec<f32>),
    /// One above the other, with relative heights (empty: equal).
    Vertical(Vec<Layout>, Vec<f32>),
    /// One view.
    View(View),
}

/// Blueprint chunks are all on this sequence timeline, at 0.
const BLUEPRINT_TIMELINE: &str = "blueprint";

struct Writer {
    store: rerun::StoreId,
    msgs: Vec<LogMsg>,
}

impl Writer {
    fn log(&mut self, path: &str, arch: &dyn AsComponents) -> ChunkResult<()> {
        let at = TimePoint::from([(Timeline::new_sequence(BLUEPRINT_TIMELINE), 0)]);
        let chunk = Chunk::builder(path)
            .with_archetype(RowId::new(), at, arch)
            .build()?;
        let msg = chunk.to_arrow_msg()?;
        self.msgs.push(LogMsg::ArrowMsg(self.store.clone(), msg));
        Ok(())
    }

    /// Log `layout` and return its blueprint path and id.
    fn layout(&mut self, layout: &Layout) -> ChunkResult<(String, Uuid)> {
        match layout {
            Layout::View(v) => self.view(v),
            Layout::Horizontal(children, shares) | Layout::Vertical(children, shares) => {
                let id = Uuid::new_v4();
                let path = format!("container/{id}");
                let mut contents = Vec::with_capacity(children.len());
                for c in children {
                    contents.push(IncludedContent(self.layout(c)?.0.into()));
                }
                let kind = if matches!(layout, Layout::Horizontal(..)) {
                    ContainerKind::Horizontal
                } else {
                    ContainerKind::Vertical
                };
                let mut arch = ContainerBlueprint::new(kind).with_contents(contents);
                if !shares.is_empty() {
                    arch = if kind == ContainerKind::Horizontal {
                        arch.with_col_shares(shares.iter().map(|&s| ColumnShare(s.into())))
                    } else {
                        arch.with_row_shares(shares.iter().map(|&s| RowShare(s.into())))
                    };
                }
                self.log(&path, &arch)?;
                Ok((path, id))
            }
        }
    }

    fn view(&mut self, v: &View) -> ChunkResult<(String, Uuid)> {
        let id = Uuid::new_v4();
        let path = format!("view/{id}");
        self.log(
            &format!("{path}/ViewContents"),
            &ViewContents::new(v.contents.iter().flat_map(|c| {
                let c = c.trim_end_matches('/');
                [
                    QueryExpression(c.to_string().into()),
                    QueryExpression(format!("{c}/**").into()),
                ]
            })),
        )?;
        self.log(
            &path,
            &ViewBlueprint::new(ViewClass(v.class.identifier().into()))
                .with_display_name(v.name.clone())
                .with_space_origin("/"),
        )?;
        match v.legend {
            Some(Legend::Hidden) => {
                self.log(
                    &format!("{path}/PlotLegend"),
                    &PlotLegend::new().with_visible(false),
                )?;
            }
            Some(Legend::TopRight) => {
                self.log(
                    &format!("{path}/PlotLegend"),
                    &PlotLegend::new()
                        .with_corner(Corner2D::RightTop)
                        .with_visible(true),
                )?;
            }
            None => {}
        }
        if let Some((timeline, from)) = v.from {
            self.log(
                &format!("{path}/VisibleTimeRanges"),
                &VisibleTimeRanges::new([VisibleTimeRange(
                    rerun::external::re_sdk_types::datatypes::VisibleTimeRange {
                        timeline: timeline.to_string().into(),
                        range: TimeRange {
                            start: TimeRangeBoundary::Absolute(TimeInt(from)),
                            end: TimeRangeBoundary::Infinite,
                        },
                    },
                )]),
            )?;
        }
        if let Some(r) = v.range {
            self.log(
                &format!("{path}/ScalarAxis"),
                &ScalarAxis::new().with_range(Range1D(r)),
            )?;
        }
        if let Some([x0, x1, y0, y1]) = v.bounds {
            self.log(
                &format!("{path}/VisualBounds2D"),
                &VisualBounds2D::new(Range2D {
                    x_range: Range1D([x0, x1]),
                    y_range: Range1D([y0, y1]),
                }),
            )?;
        }
        Ok((path, id))
    }
}

/// The blueprint messages of `root` for application `app_id`, opening on `timeline`, with the
/// command that makes it the recording's active and default blueprint. A lone view is put in a
/// container: the viewport's root is one.
pub fn messages(
    app_id: &str,
    root: &Layout,
    timeline: &str,
) -> ChunkResult<(Vec<LogMsg>, BlueprintActivationCommand)> {
    let (_, info, ..) = RecordingStreamBuilder::new(crate::recording::app_id(app_id))
        .recording_id(rerun::external::re_log_types::RecordingId::random())
        .blueprint()
        .into_args();
    let store = info.store_id.clone();
    let mut w = Writer {
        store: store.clone(),
        msgs: vec![LogMsg::SetStoreInfo(SetStoreInfo {
            row_id: *RowId::new(),
            info,
        })],
    };
    let (_, root_id) = match root {
        Layout::View(_) => w.layout(&Layout::Vertical(vec![root.clone()], vec![]))?,
        _ => w.layout(root)?,
    };
    w.log(
        "viewport",
        &ViewportBlueprint::new()
            .with_root_container(RootContainer(root_id.into()))
            .with_auto_layout(false)
            .with_auto_views(false),
    )?;
    // The views get the whole window; the panels stay one click away, and the time panel keeps
    // its play controls.
    for panel in ["blueprint_panel", "selection_panel"] {
        w.log(
            panel,
            &PanelBlueprint::new().with_state(PanelState::Collapsed),
        )?;
    }
    w.log(
        "time_panel",
        &TimePanelBlueprint::new()
            .with_state(PanelState::Collapsed)
            .with_timeline(timeline),
    )?;
    Ok((
        w.msgs,
        BlueprintActivationCommand {
            blueprint_id: store,
            make_active: true,
            make_default: true,
        },
    ))
}

/// Send `root`, opening on `timeline`, to `rec` as its active and default blueprint.
pub fn send(rec: &RecordingStream, app_id: &str, root: &Layout, timeline: &str) -> ChunkResult<()> {
    let (msgs, cmd) = messages(app_id, root, timeline)?;
    rec.send_blueprint(msgs, cmd);
    Ok(())
}

/// A scalar axis range for data spanning `[min, max]` in a view `rows_in_column` views tall (in
/// a 900 px window) that the viewer labels readably, or `None` where its own fit does.
///
/// The viewer labels ticks at powers of ten only, and a label needs about 24 px. Data spanning
/// less than 2.5 times its decade `d` (say -0.58 to 0.61 mm, `d` = 1 mm) has at most one or two
/// multiples of `d` inside it, often only `0`, and sub-decade ticks too close to label; data
/// spanning more multiples of `d` than the view has room for labels none. Such a span is rounded
/// out to whole multiples of `d` (-1 to 1 mm), or of `10 d` where those are still too many.
pub fn labelled_range(min: f64, max: f64, rows_in_column: usize) -> Option<[f64; 2]> {
    let span = max - min;
    if !(span.is_finite() && span > 0.0) {
        return None;
    }
    let height_px = 820.0 / rows_in_column.max(1) as f64 - 50.0;
    let room = (height_px / 24.0).floor().max(2.0);
    let d = 10f64.powf(span.log10().floor());
    let ticks = span / d;
    if (2.5..=room).contains(&ticks) {
        return None;
    }
    let out = |d: f64| [(min / d).floor() * d, (max / d).ceil() * d];
    let [lo, hi] = out(d);
    if ((hi - lo) / d).round() <= room {
        Some([lo, hi])
    } else {
        Some(out(10.0 * d))
    }
}

#[cfg(test)]
mod tests {
    use super::labelled_range;

    #[test]
    fn spans_the_viewer_would_label_poorly_are_rounded_out_to_decades() {
        // The paper's deflection (mm) and its U_eq after the transient (m/s^2), three views tall.
        assert_eq!(labelled_range(-0.576, 0.612, 3), Some([-1.0, 1.0]));
        assert_eq!(labelled_range(-4.48, 7.05, 3), Some([-10.0, 10.0]));
        // Its joint angle (rad): the viewer labels every 0.1 rad itself.
        assert_eq!(labelled_range(-0.236, 0.441, 3), None);
        // Nine tenths in a view four tall: too many to label, so whole units.
        assert_eq!(labelled_range(-0.2, 0.7, 4), Some([-1.0, 1.0]));
        // A few tenths in one view with room: rounded out to tenths.
        assert_eq!(labelled_range(0.0, 0.12, 3), Some([0.0, 0.2]));
        assert_eq!(labelled_range(1.0, 1.0, 3), None);
        assert_eq!(labelled_range(f64::INFINITY, f64::NEG_INFINITY, 3), None);
        assert_eq!(labelled_range(0.0, f64::NAN, 3), None);
    }
}
