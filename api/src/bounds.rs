//! The range of every number a scenario holds, one table per section of the scenario. The
//! validation reads a field's range from here ([`Section::get`]) and the OpenAPI document is
//! given the same ranges ([`apply`]), so the two cannot disagree.
//!
//! What a table cannot say stays in the validation: relations between fields (a pulse no longer
//! than its period, a time inside the reference's period, the RK4 step under the closed loop's
//! stability bound, a run's sample count under the server's limit, a geometry with a moment arm).

use std::f64::consts::PI;
use utoipa::openapi::schema::Schema;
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
pub const SECTIONS: [&Section; 19] = [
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
    &SOLVER_DOPRI5,
    &METRICS,
];

/// The object schema of `section` in `doc`: the named schema, or for a tagged section the
/// variant whose `kind` is the section's.
fn object<'a>(
    doc: &'a mut OpenApi,
    section: &Section,
) -> Option<&'a mut utoipa::openapi::schema::Object> {
    let schema = doc.components.as_mut()?.schemas.get_mut(section.schema)?;
    let RefOr::T(schema) = schema else {
        return None;
    };
    match (schema, section.kind) {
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
        let Some(o) = object(doc, section) else {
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
        }
    }
    missing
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
