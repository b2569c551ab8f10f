//! The range of every number a scenario holds, one table per section of the scenario. The
//! validation reads a field's range from here ([`Section::get`]) and the OpenAPI document is
//! given the same ranges ([`apply`]), so the two cannot disagree.
//!
//! Integer fields of a scenario and a sweep ([`Integer`]), and their arrays and names ([`Length`]),
//! have tables of their own; the `kind`-tagged variants, which refuse unknown fields, are closed in
//! the document (`additionalProperties: false`), and an object that takes exactly one of some
//! fields ([`ExactlyOne`]) is a `oneOf` of one closed object per field.
//!
//! What a table cannot say stays in the validation: relations between fields (a pulse no longer
//! than its period, a time inside the reference's period, the RK4 step under the closed loop's
//! stability bound, a run's sample count under the server's limit, a geometry with a moment arm).

use crate::FieldError;
use crate::sweep::{MAX_SWEEP_AXES, MAX_SWEEP_POINTS};
use sim_engine::reference::MAX_HARMONICS;
use sim_engine::sampling::PERIOD_SCAN_MAX_S;
use std::f64::consts::PI;
use utoipa::openapi::schema::{AdditionalProperties, Schema, SchemaType, Type};
use utoipa::openapi::{OpenApi, RefOr};

/// A closed `[lo, hi]` or half-open `(lo, hi]` range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    /// Smallest value (excluded when `open_lo`).
    pub lo: f64,
    /// Largest value (included).
    pub hi: f64,
    /// Whether `lo` itself is excluded.
    pub open_lo: bool,
}

impl Bound {
    /// `(lo, hi]`.
    pub const fn open(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            hi,
            open_lo: true,
        }
    }

    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Self {
        Self {
            lo,
            hi,
            open_lo: false,
        }
    }

    /// `[-b, b]`.
    pub const fn sym(b: f64) -> Self {
        Self::closed(-b, b)
    }

    /// `v` if it is finite and in the range; else the error naming the field `name`.
    pub fn check(&self, name: impl Into<String>, v: f64) -> Result<f64, FieldError> {
        if !v.is_finite() {
            return Err(FieldError::new(
                name,
                format!("must be a finite number, got {v}"),
            ));
        }
        let below = if self.open_lo {
            v <= self.lo
        } else {
            v < self.lo
        };
        if below || v > self.hi {
            let l = if self.open_lo { "(" } else { "[" };
            return Err(FieldError::new(
                name,
                format!("must be in {l}{}, {}], got {v}", self.lo, self.hi),
            ));
        }
        Ok(v)
    }
}

/// The ranges of one object of the scenario: `schema` is its name in the OpenAPI document, `kind`
/// the variant of a `kind`-tagged section it belongs to.
#[derive(Debug)]
pub struct Section {
    /// Schema name.
    pub schema: &'static str,
    /// The `kind` of the variant, for tagged sections.
    pub kind: Option<&'static str>,
    /// Field name -> range. For an array of numbers, the range of each item.
    pub fields: &'static [(&'static str, Bound)],
}

impl Section {
    /// The range of `field`, if the table has one.
    pub fn get(&self, field: &str) -> Option<Bound> {
        self.fields
            .iter()
            .find(|(f, _)| *f == field)
            .map(|(_, b)| *b)
    }

    /// `v` if it is in the range of `field`, else the error naming the field as `name(field)`
    /// gives it (a field the table lacks accepts nothing).
    pub fn check(
        &self,
        field: &str,
        v: f64,
        name: impl Fn(&str) -> String,
    ) -> Result<f64, FieldError> {
        self.get(field)
            .unwrap_or(Bound::closed(0.0, 0.0))
            .check(name(field), v)
    }
}

/// Largest torque a disturbance component may have (N m).
pub const MAX_TORQUE_NM: f64 = 1e4;
/// Largest start time of a reference step or a disturbance (s).
const MAX_START_S: f64 = 1e6;

macro_rules! section {
    ($name:ident, $schema:literal, $kind:expr, [$(($f:literal, $b:expr)),* $(,)?]) => {
        #[doc = concat!("Ranges of `", $schema, "`", " fields.")]
        pub const $name: Section = Section {
            schema: $schema,
            kind: $kind,
            fields: &[$(($f, $b)),*],
        };
    };
}

/// A run's duration (s), up to the server's `--max-duration` ([`duration`]); 3600 s by default.
pub const DURATION: Bound = Bound::open(0.0, 3600.0);

/// [`DURATION`] up to a server's limit.
pub fn duration(max_duration_s: f64) -> Bound {
    Bound {
        hi: max_duration_s,
        ..DURATION
    }
}

section!(
    TOP,
    "ScenarioSpec",
    None,
    [
        ("duration_s", DURATION),
        ("telemetry_hz", Bound::open(0.0, 1e5)),
    ]
);
section!(
    GAINS,
    "GainsSpec",
    None,
    [
        ("c", Bound::open(0.0, 1e4)),
        ("rho", Bound::closed(0.0, 1e6)),
        ("k1", Bound::open(0.0, 1e6)),
        ("k2", Bound::open(0.0, 1e6)),
        ("lambda", Bound::open(0.0, 1e6)),
    ]
);
section!(
    SWITCHING_SAT,
    "SwitchingSpec",
    Some("sat"),
    [("eps", Bound::open(0.0, 1e6))]
);
section!(
    SWITCHING_TANH,
    "SwitchingSpec",
    Some("tanh"),
    [("eps", Bound::open(0.0, 1e6))]
);
section!(
    REFERENCE_GAIT,
    "ReferenceSpec",
    Some("gait"),
    [("period_s", Bound::closed(0.01, 1e4))]
);
section!(
    REFERENCE_SINUSOID,
    "ReferenceSpec",
    Some("sinusoid"),
    [
        ("offset_rad", Bound::sym(PI)),
        ("amplitude_rad", Bound::sym(PI)),
        ("frequency_hz", Bound::open(0.0, 100.0)),
        ("phase_rad", Bound::sym(1e3)),
    ]
);
section!(
    REFERENCE_STEP,
    "ReferenceSpec",
    Some("smooth_step"),
    [
        ("initial_rad", Bound::sym(PI)),
        ("final_rad", Bound::sym(PI)),
        ("start_s", Bound::closed(0.0, MAX_START_S)),
        ("rise_s", Bound::closed(1e-3, 1e6)),
    ]
);
section!(
    REFERENCE_FIT,
    "ReferenceSpec",
    Some("fourier_fit"),
    [
        ("period_s", Bound::closed(0.01, 1e4)),
        ("values_rad", Bound::sym(PI)),
        // Each time is also at most the period.
        ("times_s", Bound::closed(0.0, 1e4)),
    ]
);
section!(
    DISTURBANCE_CONSTANT,
    "DisturbanceSpec",
    Some("constant"),
    [("torque_nm", Bound::sym(MAX_TORQUE_NM)),]
);
section!(
    DISTURBANCE_STEP,
    "DisturbanceSpec",
    Some("step"),
    [
        ("torque_nm", Bound::sym(MAX_TORQUE_NM)),
        ("start_s", Bound::closed(0.0, MAX_START_S)),
    ]
);
section!(
    DISTURBANCE_PULSE,
    "DisturbanceSpec",
    Some("pulse"),
    [
        ("torque_nm", Bound::sym(MAX_TORQUE_NM)),
        ("start_s", Bound::closed(0.0, MAX_START_S)),
        ("width_s", Bound::open(0.0, 1e6)),
    ]
);
section!(
    DISTURBANCE_PERIODIC,
    "DisturbanceSpec",
    Some("periodic"),
    [
        ("torque_nm", Bound::sym(MAX_TORQUE_NM)),
        ("period_s", Bound::open(0.0, 1e4)),
        ("start_s", Bound::closed(0.0, MAX_START_S)),
        // Also at most the period.
        ("width_s", Bound::open(0.0, 1e4)),
    ]
);
section!(
    DISTURBANCE_SINUSOID,
    "DisturbanceSpec",
    Some("sinusoid"),
    [
        ("amplitude_nm", Bound::sym(MAX_TORQUE_NM)),
        ("frequency_hz", Bound::open(0.0, 1e5)),
        ("phase_rad", Bound::sym(1e3)),
    ]
);
section!(
    DISTURBANCE_NOISE,
    "DisturbanceSpec",
    Some("noise"),
    [
        ("rms_nm", Bound::closed(0.0, MAX_TORQUE_NM)),
        ("cutoff_hz", Bound::open(0.0, 1e5)),
    ]
);
section!(
    PARAMS,
    "ParamsSpec",
    None,
    [
        ("m", Bound::open(0.0, 1e3)),
        ("B", Bound::closed(0.0, 1e4)),
        ("k", Bound::open(0.0, 1e9)),
        ("m_s", Bound::open(0.0, 1e3)),
        ("d1", Bound::closed(0.0, 10.0)),
        ("d2", Bound::closed(0.0, 10.0)),
        ("d3", Bound::open(0.0, 10.0)),
        ("d4", Bound::open(0.0, 10.0)),
        ("d5", Bound::open(0.0, 10.0)),
        ("g", Bound::closed(0.0, 100.0)),
    ]
);
section!(
    INITIAL_STATE,
    "InitialStateSpec",
    None,
    [
        ("phi_rad", Bound::sym(PI)),
        ("dphi_rad_s", Bound::sym(100.0)),
        ("delta_m", Bound::sym(0.1)),
        ("ddelta_m_s", Bound::sym(100.0)),
    ]
);
section!(
    SOLVER_RK4,
    "SolverSpec",
    Some("rk4"),
    [("dt_s", Bound::open(0.0, 1e-2))]
);
section!(
    SOLVER_DOPRI5,
    "SolverSpec",
    Some("dopri5"),
    [
        ("rtol", Bound::closed(1e-13, 1.0)),
        ("atol", Bound::open(0.0, 1.0)),
        ("max_dt_s", Bound::open(0.0, 1.0)),
    ]
);
section!(
    SOLVER_AUTO,
    "SolverSpec",
    Some("auto"),
    [
        ("rtol", Bound::closed(1e-13, 1.0)),
        ("atol", Bound::open(0.0, 1.0)),
    ]
);
section!(
    SOLVER_RODAS5P,
    "SolverSpec",
    Some("rodas5p"),
    [
        ("rtol", Bound::closed(1e-13, 1.0)),
        ("atol", Bound::open(0.0, 1.0)),
        ("max_dt_s", Bound::open(0.0, 1.0)),
    ]
);
section!(
    METRICS,
    "MetricsSpec",
    None,
    [
        ("transient_s", Bound::closed(0.0, 1e6)),
        ("settle_band_rad", Bound::open(0.0, 10.0)),
        ("rel_floor_rad", Bound::open(0.0, 10.0)),
    ]
);

/// Every section.
pub const SECTIONS: [&Section; 27] = [
    &TOP,
    &GAINS,
    &SWITCHING_SAT,
    &SWITCHING_TANH,
    &REFERENCE_GAIT,
    &REFERENCE_SINUSOID,
    &REFERENCE_STEP,
    &REFERENCE_FIT,
    &DISTURBANCE_CONSTANT,
    &DISTURBANCE_STEP,
    &DISTURBANCE_PULSE,
    &DISTURBANCE_PERIODIC,
    &DISTURBANCE_SINUSOID,
    &DISTURBANCE_NOISE,
    &PARAMS,
    &INITIAL_STATE,
    &SOLVER_RK4,
    &SOLVER_AUTO,
    &SOLVER_DOPRI5,
    &SOLVER_RODAS5P,
    &METRICS,
    &SAMPLING,
    &SENSOR_NOISE,
    &CONTROLLER_PID,
    &MOTOR,
    &MARGIN,
    &DESIGN_BUDGET,
];

section!(
    DESIGN_BUDGET,
    "BudgetSpec",
    None,
    [(
        "wall_time_s",
        Bound::open(0.0, crate::design::MAX_DESIGN_WALL_TIME_S)
    )]
);

section!(
    MARGIN,
    "MarginSpec",
    None,
    [
        ("tolerance_rad", Bound::open(0.0, 10.0)),
        ("rel_tol", Bound::closed(1e-6, 1.0)),
        ("max_scale", Bound::closed(1.0, 1e6)),
    ]
);

section!(
    MOTOR,
    "MotorParams",
    None,
    [
        ("r_ohm", Bound::open(0.0, 1e3)),
        ("l_h", Bound::open(0.0, 1.0)),
        ("k_t", Bound::open(0.0, 100.0)),
        ("k_emf", Bound::open(0.0, 100.0)),
        ("b_m", Bound::closed(0.0, 10.0)),
        ("j_eq", Bound::open(0.0, 10.0)),
        ("n_rad_m", Bound::open(0.0, 1e6)),
        ("eta", Bound::open(0.0, 1.0)),
        ("v_max", Bound::open(0.0, 1e4)),
    ]
);
section!(
    CONTROLLER_PID,
    "ControllerSpec",
    Some("pid"),
    [
        ("kp", Bound::closed(0.0, 1e4)),
        ("ki", Bound::closed(0.0, 1e5)),
        ("kd", Bound::closed(0.0, 1e3)),
        ("kp_delta", Bound::closed(0.0, 1e9)),
        ("kd_delta", Bound::closed(0.0, 1e6)),
        ("integral_limit_nm", Bound::closed(0.0, 1e3)),
    ]
);
section!(
    SAMPLING,
    "SamplingSpec",
    None,
    [("period_s", Bound::open(0.0, PERIOD_SCAN_MAX_S))]
);
section!(
    SENSOR_NOISE,
    "SensorNoiseSpec",
    None,
    [
        ("phi_rad", Bound::closed(0.0, 1.0)),
        ("dphi_rad_s", Bound::closed(0.0, 100.0)),
        ("delta_m", Bound::closed(0.0, 0.01)),
        ("ddelta_m_s", Bound::closed(0.0, 10.0)),
    ]
);

/// Where a field is in the OpenAPI document: the schema's name and, for a `kind`-tagged schema,
/// the variant's `kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Place {
    /// Schema name.
    pub schema: &'static str,
    /// The `kind` of the variant, for tagged schemas.
    pub kind: Option<&'static str>,
    /// The field.
    pub field: &'static str,
}

/// The range of an integer field, both ends included.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Integer {
    /// The field.
    pub place: Place,
    /// Smallest value.
    pub lo: u64,
    /// Largest value.
    pub hi: u64,
}

impl Integer {
    /// `v`, reported as `name`, within the range.
    pub fn check(&self, name: impl Into<String>, v: u64) -> Result<u64, FieldError> {
        if (self.lo..=self.hi).contains(&v) {
            Ok(v)
        } else {
            Err(FieldError::new(
                name,
                format!("must be between {} and {}, got {v}", self.lo, self.hi),
            ))
        }
    }
}

const fn place(schema: &'static str, kind: Option<&'static str>, field: &'static str) -> Place {
    Place {
        schema,
        kind,
        field,
    }
}

/// A scenario's seed: any `u64`.
pub const SEED: Integer = Integer {
    place: place("ScenarioSpec", None, "seed"),
    lo: 0,
    hi: u64::MAX,
};
/// A Fourier fit's number of harmonics.
pub const HARMONICS: Integer = Integer {
    place: place("ReferenceSpec", Some("fourier_fit"), "harmonics"),
    lo: 1,
    hi: MAX_HARMONICS as u64,
};
/// The number of sinusoids of a noise disturbance.
pub const NOISE_COMPONENTS: Integer = Integer {
    place: place("DisturbanceSpec", Some("noise"), "components"),
    lo: 1,
    hi: 1024,
};
/// The number of values of a sweep axis's range.
pub const RANGE_NUM: Integer = Integer {
    place: place("Range", None, "num"),
    lo: 1,
    hi: MAX_SWEEP_POINTS as u64,
};
/// The number of points of a random sweep.
pub const RANDOM_SAMPLES: Integer = Integer {
    place: place("RandomSample", None, "samples"),
    lo: 1,
    hi: MAX_SWEEP_POINTS as u64,
};
/// A random sweep's seed: any `u64`.
pub const RANDOM_SEED: Integer = Integer {
    place: place("RandomSample", None, "seed"),
    lo: 0,
    hi: u64::MAX,
};

/// The disturbance a margin search scales: an index into a scenario's disturbances.
pub const MARGIN_DISTURBANCE: Integer = Integer {
    place: place("MarginSpec", None, "disturbance"),
    lo: 0,
    hi: DISTURBANCES.max as u64 - 1,
};

/// The evaluations a design search may make.
pub const DESIGN_EVALUATIONS: Integer = Integer {
    place: place("BudgetSpec", None, "evaluations"),
    lo: 1,
    hi: crate::design::MAX_DESIGN_EVALUATIONS as u64,
};
/// The Monte Carlo cases of a design search.
pub const DESIGN_SAMPLES: Integer = Integer {
    place: place("UncertaintySpec", None, "samples"),
    lo: 0,
    hi: crate::design::MAX_DESIGN_CASES as u64,
};
/// The seed of a design search's Monte Carlo draws: any `u64`.
pub const DESIGN_SAMPLES_SEED: Integer = Integer {
    place: place("UncertaintySpec", None, "seed"),
    lo: 0,
    hi: u64::MAX,
};
/// The candidates a design search's optimizer asks at a time (CMA-ES needs at least 2, which
/// its check says).
pub const DESIGN_POPULATION: Integer = Integer {
    place: place("OptimizerSpec", None, "population"),
    lo: 1,
    hi: crate::design::MAX_DESIGN_EVALUATIONS as u64,
};
/// A design search optimizer's seed: any `u64`.
pub const DESIGN_SEED: Integer = Integer {
    place: place("OptimizerSpec", None, "seed"),
    lo: 0,
    hi: u64::MAX,
};

/// Every integer field.
pub const INTEGERS: [&Integer; 12] = [
    &SEED,
    &HARMONICS,
    &NOISE_COMPONENTS,
    &RANGE_NUM,
    &RANDOM_SAMPLES,
    &RANDOM_SEED,
    &MARGIN_DISTURBANCE,
    &DESIGN_EVALUATIONS,
    &DESIGN_SAMPLES,
    &DESIGN_SAMPLES_SEED,
    &DESIGN_POPULATION,
    &DESIGN_SEED,
];

/// How many items an array, or how many characters a string, may hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Length {
    /// The field.
    pub place: Place,
    /// Fewest.
    pub min: usize,
    /// Most; `usize::MAX` for no limit (the document then states none).
    pub max: usize,
}

impl Length {
    /// Whether `n` is within the range.
    pub fn admits(&self, n: usize) -> bool {
        (self.min..=self.max).contains(&n)
    }
}

/// A scenario's name, in characters.
pub const SCENARIO_NAME: Length = Length {
    place: place("ScenarioSpec", None, "name"),
    min: 0,
    max: 200,
};
/// A sweep's name, in characters.
pub const SWEEP_NAME: Length = Length {
    place: place("SweepSpec", None, "name"),
    min: 0,
    max: 200,
};
/// A margin search's name, in characters.
pub const MARGIN_NAME: Length = Length {
    place: place("MarginRequest", None, "name"),
    min: 0,
    max: 200,
};
/// A scenario's disturbance components (each is evaluated at every step).
pub const DISTURBANCES: Length = Length {
    place: place("ScenarioSpec", None, "disturbances"),
    min: 0,
    max: 100,
};
/// The samples of a Fourier fit (each time, if given, has its sample: the same count).
pub const FIT_VALUES: Length = Length {
    place: place("ReferenceSpec", Some("fourier_fit"), "values_rad"),
    min: 0,
    max: 100_000,
};
/// The times of a Fourier fit's samples.
pub const FIT_TIMES: Length = Length {
    place: place("ReferenceSpec", Some("fourier_fit"), "times_s"),
    ..FIT_VALUES
};
/// A sweep's axes.
pub const AXES: Length = Length {
    place: place("SweepSpec", None, "axes"),
    min: 1,
    max: MAX_SWEEP_AXES,
};
/// The values of a sweep axis given as a list.
pub const AXIS_VALUES: Length = Length {
    place: place("Axis", None, "values"),
    min: 1,
    max: MAX_SWEEP_POINTS,
};

/// The path of a sweep axis, in characters: not empty (what it names is checked against the base
/// scenario, point by point).
pub const AXIS_PATH: Length = Length {
    place: place("Axis", None, "path"),
    min: 1,
    max: usize::MAX,
};

/// A design search's name, in characters.
pub const DESIGN_NAME: Length = Length {
    place: place("DesignSpec", None, "name"),
    min: 0,
    max: 200,
};
/// The parameters of a design search.
pub const DESIGN_PARAMETERS: Length = Length {
    place: place("DesignSpec", None, "parameters"),
    min: 1,
    max: crate::design::MAX_DESIGN_PARAMETERS,
};
/// The named cases of a design search (none, when Monte Carlo samples give them all).
pub const DESIGN_CASES: Length = Length {
    place: place("DesignSpec", None, "cases"),
    min: 0,
    max: crate::design::MAX_DESIGN_CASES,
};
/// The constraints of a design search.
pub const DESIGN_CONSTRAINTS: Length = Length {
    place: place("DesignSpec", None, "constraints"),
    min: 0,
    max: crate::design::MAX_DESIGN_CONSTRAINTS,
};
/// A design parameter's range: `[lo, hi]`.
pub const PARAMETER_RANGE: Length = Length {
    place: place("ParameterSpec", None, "range"),
    min: 2,
    max: 2,
};
/// A design parameter's path, in characters: not empty (what it names is checked against the
/// base scenario).
pub const PARAMETER_PATH: Length = Length {
    place: place("ParameterSpec", None, "path"),
    min: 1,
    max: usize::MAX,
};
/// A design case's name, in characters.
pub const CASE_NAME: Length = Length {
    place: place("CaseSpec", None, "name"),
    min: 1,
    max: 200,
};

/// Every length.
pub const LENGTHS: [&Length; 16] = [
    &SCENARIO_NAME,
    &MARGIN_NAME,
    &DISTURBANCES,
    &SWEEP_NAME,
    &FIT_VALUES,
    &FIT_TIMES,
    &AXES,
    &AXIS_VALUES,
    &AXIS_PATH,
    &DESIGN_NAME,
    &DESIGN_PARAMETERS,
    &DESIGN_CASES,
    &DESIGN_CONSTRAINTS,
    &PARAMETER_RANGE,
    &PARAMETER_PATH,
    &CASE_NAME,
];

/// An object that takes exactly one of `fields`, each of the others left out or `null`. In the
/// document it is a `oneOf` with one object per field: that field required, the others `null`
/// if given, every other property as it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExactlyOne {
    /// Schema name.
    pub schema: &'static str,
    /// The fields, one of which is given.
    pub fields: &'static [&'static str],
}

impl ExactlyOne {
    /// What a request that gives none of the fields, or more than one, is told.
    pub fn reason(&self) -> String {
        let names: Vec<String> = self.fields.iter().map(|f| format!("`{f}`")).collect();
        match names.split_last() {
            Some((last, rest)) if !rest.is_empty() => {
                format!("give exactly one of {} and {last}", rest.join(", "))
            }
            _ => format!("give {}", names.concat()),
        }
    }
}

/// A sweep axis's values: a list or a range.
pub const AXIS_SOURCE: ExactlyOne = ExactlyOne {
    schema: "Axis",
    fields: &["values", "range"],
};

/// A design search's objective: a metric or a parameter.
pub const OBJECTIVE: ExactlyOne = ExactlyOne {
    schema: "ObjectiveSpec",
    fields: &["metric", "parameter"],
};

/// Every object that takes exactly one of some fields.
pub const EXACTLY_ONE: [&ExactlyOne; 2] = [&AXIS_SOURCE, &OBJECTIVE];

/// The `kind`-tagged schemas (and the sweep's mode) whose variants refuse unknown fields.
pub const CLOSED_VARIANTS: [&str; 7] = [
    "ControllerSpec",
    "SwitchingSpec",
    "ReferenceSpec",
    "DisturbanceSpec",
    "SolverSpec",
    "SweepMode",
    "DistributionSpec",
];

/// The object schema named `schema` in `doc`, or for a tagged schema (`kind` given) the variant
/// whose `kind` is that.
fn object<'a>(
    doc: &'a mut OpenApi,
    schema: &str,
    kind: Option<&str>,
) -> Option<&'a mut utoipa::openapi::schema::Object> {
    let schema = doc.components.as_mut()?.schemas.get_mut(schema)?;
    let RefOr::T(schema) = schema else {
        return None;
    };
    match (schema, kind) {
        (Schema::Object(o), None) => Some(o),
        (Schema::OneOf(one), Some(kind)) => one.items.iter_mut().find_map(|item| match item {
            RefOr::T(Schema::Object(o)) if variant_kind(o) == Some(kind) => Some(o),
            _ => None,
        }),
        _ => None,
    }
}

fn variant_kind(o: &utoipa::openapi::schema::Object) -> Option<&str> {
    let RefOr::T(Schema::Object(k)) = o.properties.get("kind")? else {
        return None;
    };
    k.enum_values.as_ref()?.first()?.as_str()
}

/// Write every range into `doc`'s schemas (`minimum` or `exclusiveMinimum`, `maximum`), with
/// `max_duration_s` (the server's limit) as the upper end of `duration_s`. Returns the fields it
/// could not find, which a test keeps empty.
pub fn apply(doc: &mut OpenApi, max_duration_s: f64) -> Vec<String> {
    use utoipa::openapi::schema::ArrayItems;
    let mut missing = Vec::new();
    for section in SECTIONS {
        let Some(o) = object(doc, section.schema, section.kind) else {
            missing.push(section.schema.to_string());
            continue;
        };
        for (field, b) in section.fields {
            let b = if section.schema == "ScenarioSpec" && *field == "duration_s" {
                duration(max_duration_s)
            } else {
                *b
            };
            let Some(RefOr::T(Schema::Object(p))) = o.properties.get_mut(*field) else {
                // An array of numbers: the range is its items'.
                if let Some(RefOr::T(Schema::Array(a))) = o.properties.get_mut(*field)
                    && let ArrayItems::RefOrSchema(item) = &mut a.items
                    && let RefOr::T(Schema::Object(p)) = item.as_mut()
                {
                    set(p, b);
                    continue;
                }
                missing.push(format!("{}.{field}", section.schema));
                continue;
            };
            set(p, b);
            // A server whose limit is below the default duration refuses a scenario that leaves
            // the duration out: the document then gives no default rather than an invalid one,
            // and the field is required.
            if p.default
                .as_ref()
                .and_then(serde_json::Value::as_f64)
                .is_some_and(|d| d > b.hi)
            {
                p.default = None;
                if !o.required.iter().any(|r| r == field) {
                    o.required.push(field.to_string());
                }
            }
        }
    }
    for i in INTEGERS {
        match property(doc, i.place) {
            Some(Schema::Object(p)) => set_integer(p, i),
            _ => missing.push(i.place.to_string()),
        }
    }
    for l in LENGTHS {
        match property(doc, l.place) {
            Some(Schema::Object(p)) => {
                p.min_length = (l.min > 0).then_some(l.min);
                p.max_length = (l.max < usize::MAX).then_some(l.max);
            }
            Some(Schema::Array(a)) => {
                a.min_items = (l.min > 0).then_some(l.min);
                a.max_items = (l.max < usize::MAX).then_some(l.max);
            }
            _ => missing.push(l.place.to_string()),
        }
    }
    for name in CLOSED_VARIANTS {
        let Some(RefOr::T(Schema::OneOf(one))) = doc
            .components
            .as_mut()
            .and_then(|c| c.schemas.get_mut(name))
        else {
            missing.push(name.to_string());
            continue;
        };
        for item in &mut one.items {
            // Objects only: a string variant (`"grid"`) has no properties to close.
            if let RefOr::T(Schema::Object(o)) = item
                && o.schema_type == SchemaType::Type(Type::Object)
            {
                o.additional_properties = Some(Box::new(AdditionalProperties::FreeForm(false)));
            }
        }
    }
    // Last: the lengths and ranges above are found in the object before it is split.
    for e in EXACTLY_ONE {
        if !exactly_one(doc, e) {
            missing.push(e.schema.to_string());
        }
    }
    missing
}

/// Replace the object schema `e.schema` by a `oneOf` of one object per field of `e` (see
/// [`ExactlyOne`]), each titled by its field and the schema (`ValuesAxis`); the `oneOf` keeps
/// the object's description. False if the object or one of
/// the fields is not in the document.
fn exactly_one(doc: &mut OpenApi, e: &ExactlyOne) -> bool {
    use utoipa::openapi::schema::OneOf;
    let Some(slot) = doc
        .components
        .as_mut()
        .and_then(|c| c.schemas.get_mut(e.schema))
    else {
        return false;
    };
    let RefOr::T(Schema::Object(o)) = slot else {
        return false;
    };
    if e.fields.iter().any(|f| !o.properties.contains_key(*f)) {
        return false;
    }
    // `null` alone, as a `oneOf` of one item: client generators read that as an optional
    // value, where a property of `type: null` or `enum: [null]` trips them.
    let null = |given: &str| {
        let mut one = OneOf::new();
        one.items = vec![RefOr::T(Schema::Object(
            utoipa::openapi::ObjectBuilder::new()
                .schema_type(Type::Null)
                .build(),
        ))];
        one.description = Some(format!("Not given with `{given}`: left out or `null`."));
        RefOr::T(Schema::OneOf(one))
    };
    let mut items = Vec::with_capacity(e.fields.len());
    for field in e.fields {
        let mut v = o.clone();
        v.description = None;
        // The variant's name for client generators: `ValuesAxis` for `Axis` with `values`.
        let mut title: String = field[..1].to_uppercase();
        title.push_str(&field[1..]);
        title.push_str(e.schema);
        v.title = Some(title);
        for (name, p) in &mut v.properties {
            if name == field {
                *p = non_null(p.clone());
            } else if e.fields.contains(&name.as_str()) {
                *p = null(field);
            }
        }
        if !v.required.iter().any(|r| r == field) {
            v.required.push(field.to_string());
        }
        items.push(RefOr::T(Schema::Object(v)));
    }
    let mut one = OneOf::new();
    one.items = items;
    one.description = o.description.take();
    *slot = RefOr::T(Schema::OneOf(one));
    true
}

/// `p` without `null` among the values it takes: a nullable type made plain, a `oneOf` with a
/// `null` item without it (and a `oneOf` of one item that item, with the description).
fn non_null(p: RefOr<Schema>) -> RefOr<Schema> {
    let is_null = |s: &RefOr<Schema>| matches!(s, RefOr::T(Schema::Object(o)) if o.schema_type == SchemaType::Type(Type::Null));
    let plain = |t: &mut SchemaType| {
        if let SchemaType::Array(ts) = t {
            ts.retain(|t| *t != Type::Null);
            if let [only] = ts.as_slice() {
                *t = SchemaType::Type(only.clone());
            }
        }
    };
    match p {
        RefOr::T(Schema::Object(mut o)) => {
            plain(&mut o.schema_type);
            RefOr::T(Schema::Object(o))
        }
        RefOr::T(Schema::Array(mut a)) => {
            plain(&mut a.schema_type);
            RefOr::T(Schema::Array(a))
        }
        RefOr::T(Schema::OneOf(mut one)) => {
            one.items.retain(|i| !is_null(i));
            if one.items.len() == 1 && one.default.is_none() && one.title.is_none() {
                let description = one.description.take();
                let mut only = one.items.remove(0);
                if let (RefOr::Ref(r), Some(d)) = (&mut only, description)
                    && r.description.is_empty()
                {
                    r.description = d;
                }
                only
            } else {
                RefOr::T(Schema::OneOf(one))
            }
        }
        other => other,
    }
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.kind {
            Some(k) => write!(f, "{}[{k}].{}", self.schema, self.field),
            None => write!(f, "{}.{}", self.schema, self.field),
        }
    }
}

/// The schema of the field at `place`.
fn property(doc: &mut OpenApi, place: Place) -> Option<&mut Schema> {
    match object(doc, place.schema, place.kind)?
        .properties
        .get_mut(place.field)?
    {
        RefOr::T(s) => Some(s),
        RefOr::Ref(_) => None,
    }
}

fn set_integer(p: &mut utoipa::openapi::schema::Object, i: &Integer) {
    use utoipa::Number;
    use utoipa::openapi::schema::{KnownFormat, SchemaFormat};
    let n = |v: u64| Number::UInt(usize::try_from(v).unwrap_or(usize::MAX));
    p.minimum = Some(n(i.lo));
    p.exclusive_minimum = None;
    p.maximum = Some(n(i.hi));
    // Past `int64` the range says it exactly and no format does.
    p.format = i64::try_from(i.hi)
        .is_ok()
        .then_some(SchemaFormat::KnownFormat(KnownFormat::Int64));
}

fn set(p: &mut utoipa::openapi::schema::Object, b: Bound) {
    use utoipa::Number;
    if b.open_lo {
        p.exclusive_minimum = Some(Number::Float(b.lo));
        p.minimum = None;
    } else {
        p.minimum = Some(Number::Float(b.lo));
    }
    p.maximum = Some(Number::Float(b.hi));
}
