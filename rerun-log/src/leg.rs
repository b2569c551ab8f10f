//! The linkage drawn as a leg: the pelvis (B-A-E), the thigh (E-D-C) with its joints and mass,
//! the actuator (B-C) as a spring coloured by its deflection, and a ghost of the leg where the
//! reference wants it (`phi_d`), so that the tracking error is seen as well as read.

use crate::recording::TIMELINE;
use rerun::{LineStrips2D, Points2D, RecordingStream, RecordingStreamResult, TimeColumn};
use sim_engine::{Geometry, Sample};

/// Entity paths of the drawing.
pub const PELVIS: &str = "leg/pelvis";
/// The pelvis points A, B and the hip joint E.
pub const PELVIS_POINTS: &str = "leg/pelvis/points";
/// The thigh E-D-C.
pub const THIGH: &str = "leg/thigh";
/// The moving points D, C and the mass F.
pub const JOINTS: &str = "leg/joints";
/// The actuator B-C.
pub const ACTUATOR: &str = "leg/actuator";
/// The leg at `phi_d`.
pub const TARGET: &str = "leg/target";

/// The deflection at which the actuator is drawn fully red (m).
pub const DEFLECTION_FULL_SCALE_M: f64 = 1e-3;

/// Frames drawn per second of simulated time, at most.
pub const FRAME_HZ: f64 = 50.0;

const THIGH_COLOR: [u8; 3] = [31, 119, 180];
const PELVIS_COLOR: [u8; 3] = [90, 90, 90];
const TARGET_COLOR: [u8; 4] = [120, 120, 120, 110];
const RELAXED: [u8; 3] = [44, 160, 44];
const LOADED: [u8; 3] = [214, 39, 40];

/// Scene coordinates: y up in the model, down in a 2-D view, so y is flipped.
fn p(q: [f64; 2]) -> [f32; 2] {
    [q[0] as f32, -q[1] as f32]
}

/// The region the drawing occupies in scene coordinates, `[x_min, x_max, y_min, y_max]`, with a
/// margin: the leg swings on a circle of radius `max(|ED|, |EC|)` about E.
pub fn bounds(geometry: &Geometry) -> [f64; 4] {
    let lk = geometry.linkage(0.0);
    let reach = lk.d[1].abs().max(lk.c[0].hypot(lk.c[1]));
    let margin = 0.25 * reach;
    let x0 = lk.b[0].min(-reach) - margin;
    let x1 = reach + margin;
    // Flipped: the pelvis (y = d4 up) is at -d4.
    let y0 = -lk.a[1] - margin;
    let y1 = reach + margin;
    [x0, x1, y0, y1]
}

/// The actuator's colour: green relaxed, red at [`DEFLECTION_FULL_SCALE_M`] or more.
fn deflection_color(delta_m: f64) -> [u8; 3] {
    let x = (delta_m.abs() / DEFLECTION_FULL_SCALE_M).clamp(0.0, 1.0);
    let mix = |a: u8, b: u8| (f64::from(a) + x * (f64::from(b) - f64::from(a))).round() as u8;
    [
        mix(RELAXED[0], LOADED[0]),
        mix(RELAXED[1], LOADED[1]),
        mix(RELAXED[2], LOADED[2]),
    ]
}

/// The actuator from B to C: straight ends with a zigzag spring in its middle third.
fn spring(b: [f64; 2], c: [f64; 2]) -> Vec<[f32; 2]> {
    const COILS: usize = 6;
    let (dx, dy) = (c[0] - b[0], c[1] - b[1]);
    let len = dx.hypot(dy);
    let (ux, uy) = (dx / len, dy / len);
    let (nx, ny) = (-uy, ux);
    let amp = 0.06 * len;
    let at = |f: f64, side: f64| p([b[0] + f * dx + side * nx, b[1] + f * dy + side * ny]);
    let mut pts = vec![at(0.0, 0.0), at(1.0 / 3.0, 0.0)];
    for i in 0..2 * COILS {
        let f = 1.0 / 3.0 + (i as f64 + 0.5) / (2 * COILS) as f64 / 3.0;
        let side = if i % 2 == 0 { amp } else { -amp };
        pts.push(at(f, side));
    }
    pts.extend([at(2.0 / 3.0, 0.0), at(1.0, 0.0)]);
    pts
}

/// The parts that do not move: the pelvis B-A-E and its three points.
pub fn log_static(rec: &RecordingStream, geometry: &Geometry) -> RecordingStreamResult<()> {
    let lk = geometry.linkage(0.0);
    rec.log_static(
        PELVIS,
        &LineStrips2D::new([[p(lk.b), p(lk.a), p(lk.e)]])
            .with_colors([PELVIS_COLOR])
            .with_radii([0.003])
            .with_labels(["pelvis"]),
    )?;
    rec.log_static(
        PELVIS_POINTS,
        &Points2D::new([p(lk.a), p(lk.b), p(lk.e)])
            .with_labels(["A", "B", "E (hip)"])
            .with_radii([0.0045])
            .with_colors([PELVIS_COLOR]),
    )
}

/// The moving parts for the samples of `samples` that fall on the [`FRAME_HZ`] grid.
pub fn log_frames(
    rec: &RecordingStream,
    geometry: &Geometry,
    telemetry_hz: f64,
    samples: &[Sample],
) -> RecordingStreamResult<()> {
    let every = (telemetry_hz / FRAME_HZ).round().max(1.0) as usize;
    let frames: Vec<&Sample> = samples
        .iter()
        .filter(|s| ((s.t * telemetry_hz).round() as usize).is_multiple_of(every))
        .collect();
    if frames.is_empty() {
        return Ok(());
    }
    let n = frames.len();
    let times = || TimeColumn::new_duration_secs(TIMELINE, frames.iter().map(|s| s.t));
    let mut thigh = Vec::with_capacity(n);
    let mut joints = Vec::with_capacity(3 * n);
    let mut actuator = Vec::with_capacity(n);
    let mut colors = Vec::with_capacity(n);
    let mut labels = Vec::with_capacity(n);
    let mut target = Vec::with_capacity(2 * n);
    for s in &frames {
        let lk = geometry.linkage(s.phi);
        thigh.push(vec![p(lk.e), p(lk.d), p(lk.c)]);
        joints.extend([p(lk.d), p(lk.c), p(lk.f)]);
        actuator.push(spring(lk.b, lk.c));
        colors.push(deflection_color(s.delta));
        labels.push(format!("SEA B-C, Delta {:+.3} mm", s.delta * 1e3));
        let gd = geometry.linkage(s.phi_d);
        target.push(vec![p(gd.e), p(gd.d), p(gd.c)]);
        target.push(vec![p(gd.b), p(gd.c)]);
    }
    rec.send_columns(
        THIGH,
        [times()],
        LineStrips2D::update_fields()
            .with_strips(thigh)
            .with_colors(std::iter::repeat_n(THIGH_COLOR, n))
            .with_radii(std::iter::repeat_n(0.004, n))
            .with_labels(std::iter::repeat_n("thigh E-D-C", n))
            .columns_of_unit_batches()?,
    )?;
    rec.send_columns(
        JOINTS,
        [times()],
        Points2D::update_fields()
            .with_positions(joints)
            .with_radii(std::iter::repeat_n(0.005, 3 * n))
            .with_colors(std::iter::repeat_n(THIGH_COLOR, 3 * n))
            .with_labels(["D", "C", "F (mass)"].repeat(n))
            .columns(std::iter::repeat_n(3usize, n))?,
    )?;
    rec.send_columns(
        ACTUATOR,
        [times()],
        LineStrips2D::update_fields()
            .with_strips(actuator)
            .with_colors(colors)
            .with_radii(std::iter::repeat_n(0.0025, n))
            .with_labels(labels)
            .columns_of_unit_batches()?,
    )?;
    rec.send_columns(
        TARGET,
        [times()],
        LineStrips2D::update_fields()
            .with_strips(target)
            .with_colors(std::iter::repeat_n(TARGET_COLOR, 2 * n))
            .with_radii(std::iter::repeat_n(0.0015, 2 * n))
            .with_labels(["leg at phi_d", ""].repeat(n))
            .columns(std::iter::repeat_n(2usize, n))?,
    )?;
    Ok(())
}
