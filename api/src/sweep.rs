//! Gain sweeps: a base scenario and axes over its numeric fields, expanded into points.
//!
//! An axis names a scenario field by JSON path (`gains.c`, `plant.k`, `disturbances[0].torque_nm`)
//! and gives its values, as a list or a range. The points are the full grid of the axes, or a seeded
//! random sample of it. Every point is validated like a submitted scenario; points that come out
//! identical share one run.

use crate::bounds;
use crate::scenario::{check_name, path_error};
use crate::{FieldError, Limits, ScenarioSpec, parse_scenario_doc};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sim_engine::Memo;
use utoipa::ToSchema;

/// Most points one sweep may have.
pub const MAX_SWEEP_POINTS: usize = 10_000;
/// Most axes one sweep may have (a grid of 14 two-valued axes already has more than
/// [`MAX_SWEEP_POINTS`] points).
pub const MAX_SWEEP_AXES: usize = 32;

/// A sweep request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// A label for the sweep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The base scenario (same JSON as a job); default the paper's.
    #[serde(default = "crate::empty_object")]
    #[schema(value_type = Object)]
    pub base: Value,
    /// The axes, one per swept field.
    pub axes: Vec<Axis>,
    /// Full grid (default) or a seeded random sample.
    #[serde(default)]
    pub mode: SweepMode,
}

/// One swept field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// JSON path of a numeric scenario field, e.g. `gains.k1` or `disturbances[0].torque_nm`.
    pub path: String,
    /// Explicit values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<f64>>,
    /// Or a range.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range: Option<Range>,
}

/// `num` values from `start` to `stop` inclusive, evenly or (with `log`) geometrically spaced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Range {
    /// First value.
    pub start: f64,
    /// Last value.
    pub stop: f64,
    /// Number of values.
    #[serde(deserialize_with = "crate::integer::usize")]
    pub num: usize,
    /// Geometric spacing (start and stop > 0).
    #[serde(default)]
    pub log: bool,
}

/// How points are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SweepMode {
    /// Every combination of the axes' values.
    #[default]
    Grid,
    /// A seeded random sample of points.
    Random(RandomSample),
}

/// `samples` points, each axis drawn independently: a list uniformly among its values, a range
/// uniformly (log-uniformly with `log`) between its ends. Seeded: the same seed, the same points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RandomSample {
    /// Number of points.
    #[serde(deserialize_with = "crate::integer::usize")]
    pub samples: usize,
    /// Seed.
    #[serde(default, deserialize_with = "crate::integer::u64")]
    pub seed: u64,
}

/// One point of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepPoint {
    /// Position in the sweep (0-based).
    pub index: usize,
    /// The value of each axis, in axis order.
    pub values: Vec<f64>,
    /// The point's scenario.
    pub spec: ScenarioSpec,
    /// Canonical JSON of the scenario: equal keys mean identical runs.
    pub key: String,
}

impl Axis {
    fn check(&self, i: usize) -> Result<AxisValues, FieldError> {
        let field = format!("axes[{i}]");
        match (&self.values, &self.range) {
            (Some(v), None) => {
                if v.is_empty() {
                    return Err(FieldError::new(
                        format!("{field}.values"),
                        "must not be empty",
                    ));
                }
                if let Some(j) = v.iter().position(|x| !x.is_finite()) {
                    return Err(FieldError::new(
                        format!("{field}.values[{j}]"),
                        "must be a finite number",
                    ));
                }
                Ok(AxisValues::List(v.clone()))
            }
            (None, Some(r)) => {
                if !(r.start.is_finite() && r.stop.is_finite()) {
                    return Err(FieldError::new(
                        format!("{field}.range"),
                        "start and stop must be finite",
                    ));
                }
                bounds::RANGE_NUM.check(format!("{field}.range.num"), r.num as u64)?;
                if r.log && (r.start <= 0.0 || r.stop <= 0.0) {
                    return Err(FieldError::new(
                        format!("{field}.range"),
                        "a log range needs start and stop > 0",
                    ));
                }
                Ok(AxisValues::Range(*r))
            }
            _ => Err(FieldError::new(field, bounds::AXIS_SOURCE.reason())),
        }
    }
}

enum AxisValues {
    List(Vec<f64>),
    Range(Range),
}

impl AxisValues {
    fn grid(&self) -> Vec<f64> {
        match self {
            AxisValues::List(v) => v.clone(),
            // The ends are `start` and `stop` exactly, not as the spacing's arithmetic rounds.
            AxisValues::Range(r) => (0..r.num)
                .map(|k| {
                    if k == 0 {
                        return r.start;
                    }
                    if k == r.num - 1 {
                        return r.stop;
                    }
                    let w = k as f64 / (r.num - 1) as f64;
                    if r.log {
                        (r.start.ln() + w * (r.stop.ln() - r.start.ln())).exp()
                    } else {
                        r.start + w * (r.stop - r.start)
                    }
                })
                .collect(),
        }
    }

    fn draw(&self, rng: &mut ChaCha8Rng) -> f64 {
        let u = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        match self {
            AxisValues::List(v) => v[((u * v.len() as f64) as usize).min(v.len() - 1)],
            AxisValues::Range(r) if r.log => {
                (r.start.ln() + u * (r.stop.ln() - r.start.ln())).exp()
            }
            AxisValues::Range(r) => r.start + u * (r.stop - r.start),
        }
    }
}

/// Set the number at `path` in `doc`, creating missing objects on the way.
pub(crate) fn set_path(doc: &mut Value, path: &str, v: f64) -> Result<(), String> {
    if !bounds::AXIS_PATH.admits(path.chars().count()) {
        return Err("is empty".into());
    }
    let mut cur = doc;
    let segments: Vec<&str> = path.split('.').collect();
    for (si, seg) in segments.iter().enumerate() {
        let (key, rest) = match seg.find('[') {
            Some(p) => (&seg[..p], &seg[p..]),
            None => (*seg, ""),
        };
        if key.is_empty() {
            return Err(format!("segment `{seg}` has no field name"));
        }
        let mut indices = Vec::new();
        let mut r = rest;
        while !r.is_empty() {
            let close = r
                .find(']')
                .ok_or_else(|| format!("unclosed `[` in `{seg}`"))?;
            if !r.starts_with('[') {
                return Err(format!("bad index syntax in `{seg}`"));
            }
            let idx: usize = r[1..close]
                .parse()
                .map_err(|_| format!("`{}` is not an index", &r[1..close]))?;
            indices.push(idx);
            r = &r[close + 1..];
        }
        let obj = cur
            .as_object_mut()
            .ok_or_else(|| format!("`{key}` is inside something that is not an object"))?;
        let last = si + 1 == segments.len() && indices.is_empty();
        if last {
            obj.insert(key.to_string(), number(v));
            return Ok(());
        }
        cur = obj
            .entry(key.to_string())
            .or_insert_with(crate::empty_object);
        for (ii, idx) in indices.iter().enumerate() {
            let arr = cur
                .as_array_mut()
                .ok_or_else(|| format!("`{key}` is not an array in the base scenario"))?;
            let len = arr.len();
            let el = arr
                .get_mut(*idx)
                .ok_or_else(|| format!("`{key}[{idx}]` does not exist (the base has {len})"))?;
            if si + 1 == segments.len() && ii + 1 == indices.len() {
                *el = number(v);
                return Ok(());
            }
            cur = el;
        }
    }
    Ok(())
}

/// A JSON number: integral values as integers, so integer fields (`seed`, `harmonics`) take them.
fn number(v: f64) -> Value {
    if v.fract() == 0.0 && v.abs() < 9.0e15 {
        if v >= 0.0 {
            Value::from(v as u64)
        } else {
            Value::from(v as i64)
        }
    } else {
        serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
    }
}

/// Parse a sweep request from JSON text; errors name the JSON path of the field at fault.
pub fn parse_sweep(json: &str) -> Result<SweepSpec, FieldError> {
    let de = &mut serde_json::Deserializer::from_str(json);
    let spec: SweepSpec = serde_path_to_error::deserialize(&mut *de).map_err(path_error)?;
    de.end()
        .map_err(|e| FieldError::new(FieldError::ROOT, e.to_string()))?;
    Ok(spec)
}

impl SweepSpec {
    /// The number of points, from the axes' sizes alone: nothing is expanded, so the cost is
    /// one step per axis whatever the request asks for. [`SweepSpec::expand`] checks this first.
    pub fn check_size(&self) -> Result<usize, FieldError> {
        if self.axes.is_empty() {
            return Err(FieldError::new("axes", "needs at least one axis"));
        }
        if !bounds::AXES.admits(self.axes.len()) {
            return Err(FieldError::new(
                "axes",
                format!("at most {MAX_SWEEP_AXES} axes, got {}", self.axes.len()),
            ));
        }
        let mut sizes = Vec::with_capacity(self.axes.len());
        for (i, a) in self.axes.iter().enumerate() {
            let (field, n) = match (&a.values, &a.range) {
                (Some(v), _) => (format!("axes[{i}].values"), v.len()),
                (None, Some(r)) => (format!("axes[{i}].range.num"), r.num),
                (None, None) => (format!("axes[{i}]"), 1),
            };
            if n > MAX_SWEEP_POINTS {
                return Err(FieldError::new(
                    field,
                    format!("at most {MAX_SWEEP_POINTS} values, got {n}"),
                ));
            }
            sizes.push(n);
        }
        match self.mode {
            SweepMode::Grid => sizes
                .iter()
                .try_fold(1usize, |acc, &n| acc.checked_mul(n))
                .filter(|&n| n <= MAX_SWEEP_POINTS)
                .ok_or_else(|| {
                    FieldError::new(
                        "axes",
                        format!("the grid has more than {MAX_SWEEP_POINTS} points"),
                    )
                }),
            SweepMode::Random(r) => bounds::RANDOM_SAMPLES
                .check("mode.random.samples", r.samples as u64)
                .map(|_| r.samples),
        }
    }

    /// Expand into points, each validated against `limits`. Errors name the axis or the scenario
    /// field, and for a point that fails validation, which point.
    pub fn expand(&self, limits: &Limits) -> Result<Vec<SweepPoint>, FieldError> {
        self.check_size()?;
        check_name("name", self.name.as_deref(), &bounds::SWEEP_NAME)?;
        if !self.base.is_object() {
            return Err(FieldError::new("base", "must be a scenario object"));
        }
        let axes: Vec<AxisValues> = self
            .axes
            .iter()
            .enumerate()
            .map(|(i, a)| a.check(i))
            .collect::<Result<_, _>>()?;
        // The base must be a valid scenario on its own.
        parse_scenario_doc(&self.base).map_err(|e| prefix("base", e))?;
        // The points share the base's plant and reference: one memo serves them all.
        let memo = Memo::new();

        let combos: Vec<Vec<f64>> = match self.mode {
            SweepMode::Grid => {
                let grids: Vec<Vec<f64>> = axes.iter().map(AxisValues::grid).collect();
                let total = grids
                    .iter()
                    .try_fold(1usize, |acc, g| acc.checked_mul(g.len()))
                    .filter(|&n| n <= MAX_SWEEP_POINTS)
                    .ok_or_else(|| {
                        FieldError::new(
                            "axes",
                            format!("the grid has more than {MAX_SWEEP_POINTS} points"),
                        )
                    })?;
                (0..total)
                    .map(|mut k| {
                        // Last axis fastest.
                        let mut v = vec![0.0; grids.len()];
                        for (a, g) in grids.iter().enumerate().rev() {
                            v[a] = g[k % g.len()];
                            k /= g.len();
                        }
                        v
                    })
                    .collect()
            }
            SweepMode::Random(RandomSample { samples, seed }) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                (0..samples)
                    .map(|_| axes.iter().map(|a| a.draw(&mut rng)).collect())
                    .collect()
            }
        };

        combos
            .into_iter()
            .enumerate()
            .map(|(index, values)| {
                let mut doc = self.base.clone();
                for (a, (axis, v)) in self.axes.iter().zip(&values).enumerate() {
                    set_path(&mut doc, &axis.path, *v)
                        .map_err(|r| FieldError::new(format!("axes[{a}].path"), r))?;
                }
                let describe = || {
                    self.axes
                        .iter()
                        .zip(&values)
                        .map(|(a, v)| format!("{} = {v}", a.path))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                let spec = parse_scenario_doc(&doc).map_err(|e| {
                    FieldError::new(
                        e.field,
                        format!("at sweep point {index} ({}): {}", describe(), e.reason),
                    )
                })?;
                spec.compile_with(limits, &memo).map_err(|e| {
                    FieldError::new(
                        e.field,
                        format!("at sweep point {index} ({}): {}", describe(), e.reason),
                    )
                })?;
                let key = serde_json::to_string(&spec).unwrap_or_default();
                Ok(SweepPoint {
                    index,
                    values,
                    spec,
                    key,
                })
            })
            .collect()
    }
}

/// `e` with its field under `p`.
pub(crate) fn prefix(p: &str, e: FieldError) -> FieldError {
    let field = if e.field.is_empty() || e.field == FieldError::ROOT {
        p.to_string()
    } else {
        format!("{p}.{}", e.field)
    };
    FieldError::new(field, e.reason)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use serde_json::json;

    fn sweep(v: Value) -> SweepSpec {
        serde_json::from_value(v).expect("sweep spec")
    }

    #[test]
    fn grid_is_the_cartesian_product_last_axis_fastest() {
        let s = sweep(json!({
            "axes": [
                {"path": "gains.c", "values": [5, 10]},
                {"path": "gains.k1", "range": {"start": 1, "stop": 3, "num": 3}}
            ]
        }));
        let pts = s.expand(&Limits::default()).expect("expands");
        let vals: Vec<Vec<f64>> = pts.iter().map(|p| p.values.clone()).collect();
        assert_eq!(
            vals,
            vec![
                vec![5.0, 1.0],
                vec![5.0, 2.0],
                vec![5.0, 3.0],
                vec![10.0, 1.0],
                vec![10.0, 2.0],
                vec![10.0, 3.0]
            ]
        );
        assert_eq!(pts[4].spec.gains.c, 10.0);
        assert_eq!(pts[4].spec.gains.k1, 2.0);
        assert_eq!(pts[4].spec.gains.rho, 3.0, "others keep the base");
    }

    /// The before-hardware fields sweep as the others do: a controller period over a base that
    /// has none becomes a sampled controller, and a gain over the digital set overrides that
    /// set's value only.
    #[test]
    fn the_period_and_the_digital_set_sweep() {
        let s = sweep(json!({
            "base": {"gains": {"set": "digital"}, "duration_s": 1.0},
            "axes": [{"path": "sampling.period_s", "values": [1e-3, 4e-3]},
                     {"path": "gains.k1", "values": [30, 60]}]
        }));
        let pts = s.expand(&Limits::default()).expect("expands");
        assert_eq!(pts.len(), 4);
        let last = &pts[3].spec;
        assert_eq!(last.sampling.map(|x| x.period_s), Some(4e-3));
        assert_eq!((last.gains.k1, last.gains.k2), (60.0, 300.0));
        let compiled = last.compile().expect("compiles");
        assert_eq!(compiled.scenario.gains.lambda, 3e-7);
        assert_eq!(compiled.scenario.sampling.map(|x| x.period_s), Some(4e-3));
    }

    #[test]
    fn ranges_end_exactly_on_stop() {
        for (start, stop, num, log) in [
            (1.0, 50.0, 7, true),
            (1e-4, 3e-2, 13, true),
            (0.1, 0.7, 9, false),
        ] {
            let r = AxisValues::Range(Range {
                start,
                stop,
                num,
                log,
            });
            let g = r.grid();
            assert_eq!((g[0], g[g.len() - 1], g.len()), (start, stop, num));
        }
    }

    #[test]
    fn identical_points_share_a_key_and_log_ranges_are_geometric() {
        let s = sweep(json!({
            "base": {"duration_s": 1.0},
            "axes": [{"path": "gains.rho", "values": [3, 3.0, 4]},
                     {"path": "plant.k", "range": {"start": 1e4, "stop": 1e5, "num": 2, "log": true}}]
        }));
        let pts = s.expand(&Limits::default()).expect("expands");
        assert_eq!(pts.len(), 6);
        assert_eq!(pts[0].key, pts[2].key);
        assert_ne!(pts[0].key, pts[1].key);
        assert!((pts[1].spec.plant.k - 1e5).abs() < 1e-6);
        assert_eq!(pts[0].spec.duration_s, 1.0);
    }

    #[test]
    fn random_mode_is_seeded_and_within_range() {
        let mk = |seed| {
            sweep(json!({
                "axes": [{"path": "gains.k2", "range": {"start": 2, "stop": 8, "num": 2}},
                         {"path": "gains.c", "values": [5, 20]}],
                "mode": {"random": {"samples": 20, "seed": seed}}
            }))
            .expand(&Limits::default())
            .expect("expands")
        };
        let (a, b, c) = (mk(1), mk(1), mk(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_eq!(a.len(), 20);
        assert!(a.iter().all(|p| (2.0..=8.0).contains(&p.values[0])));
        assert!(a.iter().all(|p| p.values[1] == 5.0 || p.values[1] == 20.0));
    }

    #[test]
    fn paths_into_arrays_and_bad_paths() {
        let s = sweep(json!({
            "base": {"disturbances": [{"kind": "constant", "torque_nm": 0.1}]},
            "axes": [{"path": "disturbances[0].torque_nm", "values": [0.2, 0.3]}]
        }));
        let pts = s.expand(&Limits::default()).expect("expands");
        assert!(pts[1].key.contains("0.3"));
        let bad = sweep(json!({"axes": [{"path": "disturbances[2].torque_nm", "values": [1]}]}));
        let e = bad.expand(&Limits::default()).unwrap_err();
        assert_eq!(e.field, "axes[0].path");
        let unknown = sweep(json!({"axes": [{"path": "gains.cc", "values": [1]}]}));
        let e = unknown.expand(&Limits::default()).unwrap_err();
        assert_eq!(e.field, "gains.cc");
        assert!(e.reason.contains("sweep point 0"), "{}", e.reason);
        let invalid = sweep(json!({"axes": [{"path": "gains.c", "values": [1, -1]}]}));
        let e = invalid.expand(&Limits::default()).unwrap_err();
        assert_eq!(e.field, "gains.c");
        assert!(
            e.reason.contains("sweep point 1 (gains.c = -1)"),
            "{}",
            e.reason
        );
        let neither = sweep(json!({"axes": [{"path": "gains.c"}]}));
        let e = neither.expand(&Limits::default()).unwrap_err();
        assert_eq!(
            (e.field.as_str(), e.reason.as_str()),
            ("axes[0]", "give exactly one of `values` and `range`")
        );
        let both = sweep(json!({"axes": [{"path": "gains.c", "values": [1],
                                           "range": {"start": 1, "stop": 2, "num": 2}}]}));
        assert_eq!(
            both.expand(&Limits::default()).unwrap_err().field,
            "axes[0]"
        );
        // `null` is a field left out.
        let nulls = sweep(json!({"axes": [{"path": "gains.c", "values": null,
                                            "range": {"start": 1, "stop": 2, "num": 2}}]}));
        assert_eq!(nulls.expand(&Limits::default()).expect("a range").len(), 2);
        let empty = sweep(json!({"axes": [{"path": "", "values": [1]}]}));
        let e = empty.expand(&Limits::default()).unwrap_err();
        assert_eq!(
            (e.field.as_str(), e.reason.as_str()),
            ("axes[0].path", "is empty")
        );
        let huge = sweep(json!({"axes": [
            {"path": "gains.c", "range": {"start": 1, "stop": 2, "num": 200}},
            {"path": "gains.k1", "range": {"start": 1, "stop": 2, "num": 200}}]}));
        assert_eq!(huge.expand(&Limits::default()).unwrap_err().field, "axes");
        let seeded = sweep(json!({"axes": [{"path": "seed", "values": [1, 2]}]}));
        assert_eq!(
            seeded.expand(&Limits::default()).expect("integers")[1]
                .spec
                .seed,
            2
        );
    }
}

#[cfg(test)]
mod parse_tests {
    use super::*;

    #[test]
    fn integral_counts_parse_and_modes_refuse_unknown_keys() {
        let s = parse_sweep(
            r#"{"axes": [{"path": "gains.c", "range": {"start": 1, "stop": 2, "num": 3.0}}],
                "mode": {"random": {"samples": 4.0, "seed": 1e3}}}"#,
        )
        .expect("integral numbers parse");
        assert_eq!(s.axes[0].range.map(|r| r.num), Some(3));
        assert_eq!(
            s.mode,
            SweepMode::Random(RandomSample {
                samples: 4,
                seed: 1000
            })
        );
        for bad in [
            r#"{"axes": [], "mode": {"random": {"samples": 4, "x": 1}}}"#,
            r#"{"axes": [], "mode": {"random": {"samples": 4}, "grid": null}}"#,
            r#"{"axes": [], "mode": {"random": {"samples": 4.5}}}"#,
        ] {
            assert!(parse_sweep(bad).is_err(), "{bad}");
        }
        let long = parse_sweep(&format!(
            r#"{{"name": "{}", "axes": [{{"path": "gains.c", "values": [1]}}]}}"#,
            "x".repeat(201)
        ))
        .expect("parses");
        assert_eq!(
            long.expand(&Limits::default()).expect_err("too long").field,
            "name"
        );
    }
}

#[cfg(test)]
mod size_tests {
    use super::*;

    fn range_axis(num: usize) -> Axis {
        Axis {
            path: "gains.k1".into(),
            values: None,
            range: Some(Range {
                start: 1.0,
                stop: 2.0,
                num,
                log: false,
            }),
        }
    }

    fn spec(axes: Vec<Axis>, mode: SweepMode) -> SweepSpec {
        SweepSpec {
            name: None,
            base: crate::empty_object(),
            axes,
            mode,
        }
    }

    #[test]
    fn the_size_comes_from_the_axes_alone() {
        let s = spec(vec![range_axis(100), range_axis(50)], SweepMode::Grid);
        assert_eq!(s.check_size(), Ok(5000));
        // usize::MAX values on each of 32 axes: refused at once, nothing built.
        let s = spec(vec![range_axis(usize::MAX); 32], SweepMode::Grid);
        assert_eq!(
            s.check_size().expect_err("too big").field,
            "axes[0].range.num"
        );
        let s = spec(vec![range_axis(10); 33], SweepMode::Grid);
        let e = s.check_size().expect_err("too many axes");
        assert_eq!(
            (e.field.as_str(), e.reason.as_str()),
            ("axes", "at most 32 axes, got 33")
        );
        let s = spec(vec![range_axis(10_000); 3], SweepMode::Grid);
        assert_eq!(
            s.check_size().expect_err("grid").reason,
            "the grid has more than 10000 points"
        );
        let s = spec(
            vec![range_axis(10_000); 3],
            SweepMode::Random(RandomSample {
                samples: 7,
                seed: 0,
            }),
        );
        assert_eq!(s.check_size(), Ok(7));
        // `expand` refuses with the size check's error.
        let s = spec(vec![range_axis(10); 33], SweepMode::Grid);
        assert_eq!(
            s.expand(&Limits::default()),
            Err(s.check_size().expect_err("big"))
        );
    }
}
