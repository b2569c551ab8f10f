//! The scenario a user submits, and its validation into an engine [`Scenario`].

use crate::FieldError;
use crate::bounds::{self, Bound, Section};
use serde::{Deserialize, Serialize};
use sim_engine::plant::MotorParams;
use sim_engine::sampling::{Sampling, SensorNoise};
use sim_engine::{
    Disturbance, FourierFit, Gains, Law, Memo, MetricsConfig, Noise, PidGains, PlantParams,
    Profile, PulseShape, Reference, Scenario, SmoothStep, Solver, Switching, fit_fourier,
};
use utoipa::ToSchema;

/// Limits on what one scenario may ask for. The server may tighten them from its configuration,
/// and keeps with each job the limits it was accepted under (as this JSON), so that the job runs
/// under them whatever the server's configuration is when it runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Longest simulated duration (s).
    pub max_duration_s: f64,
    /// Most integrator steps.
    pub max_steps: u64,
    /// Most telemetry samples (`duration_s * telemetry_hz`).
    pub max_samples: f64,
}

impl Limits {
    /// The limits of a server started with its defaults: `duration_s` up to [`bounds::DURATION`],
    /// the engine's [`sim_engine::DEFAULT_MAX_STEPS`], ten million telemetry samples. The
    /// server's flags take their defaults from here.
    pub const DEFAULT: Self = Self {
        max_duration_s: bounds::DURATION.hi,
        max_steps: sim_engine::DEFAULT_MAX_STEPS,
        max_samples: 10_000_000.0,
    };
}

impl Default for Limits {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// A scenario: every field may be left out and then takes the paper's value (Table I, the Fig. 2
/// gains, sign switching, the default gait, no disturbance, zero initial state, 6 s, 1 kHz telemetry).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioSpec {
    /// A label for the run (shown in listings and viewers).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Simulated time (s), in `(0, max]`: `max` is the server's `--max-duration-s` (3600 by default).
    pub duration_s: f64,
    /// Which controller runs: the paper's sliding-mode law (default) or the cascaded PID baseline.
    #[serde(skip_serializing_if = "ControllerSpec::is_smc")]
    pub controller: ControllerSpec,
    /// Gains of the sliding-mode law.
    pub gains: GainsSpec,
    /// Switching function of the sliding-mode term.
    pub switching: SwitchingSpec,
    /// Reference trajectory `phi_d(t)`.
    pub reference: ReferenceSpec,
    /// Disturbance torques on the link, summed.
    pub disturbances: Vec<DisturbanceSpec>,
    /// The true plant's parameters (defaults: Table I).
    pub plant: ParamsSpec,
    /// The controller's nominal parameters (defaults: Table I, independently of `plant`).
    pub nominal: ParamsSpec,
    /// Initial state.
    pub initial_state: InitialStateSpec,
    /// Integrator.
    pub solver: SolverSpec,
    /// Telemetry sampling rate (Hz), in `(0, 100000]`.
    pub telemetry_hz: f64,
    /// Metric settings.
    pub metrics: MetricsSpec,
    /// Seed for the random parts (noise). The same scenario and seed give bit-identical results.
    #[serde(deserialize_with = "crate::integer::u64")]
    pub seed: u64,
    /// A digital controller: it reads the state every `period_s` through sensors with white
    /// noise and holds its output in between (zero-order hold). Left out: the controller acts
    /// continuously.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sampling: Option<SamplingSpec>,
}

/// A sampled controller (docs/model.md section 6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SamplingSpec {
    /// Controller period (s), in `(0, 1]`: the controller reads the state at `t_k = k period_s`.
    pub period_s: f64,
    /// RMS of the white noise on each measured state; left out: perfect sensors. The noise is
    /// drawn from the scenario's `seed`.
    #[serde(default)]
    pub sensor_noise: SensorNoiseSpec,
}

/// RMS of the white noise added to each measured state at every sample, each in `[0, max]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoiseSpec {
    /// On the joint angle (rad).
    pub phi_rad: f64,
    /// On the joint velocity (rad/s).
    pub dphi_rad_s: f64,
    /// On the spring deflection (m).
    pub delta_m: f64,
    /// On the deflection rate (m/s).
    pub ddelta_m_s: f64,
}

impl Default for ScenarioSpec {
    fn default() -> Self {
        Self {
            name: None,
            duration_s: 6.0,
            controller: ControllerSpec::Smc {},
            gains: GainsSpec::default(),
            switching: SwitchingSpec::Sign {},
            reference: ReferenceSpec::Gait { period_s: 1.2 },
            disturbances: Vec::new(),
            plant: ParamsSpec::default(),
            nominal: ParamsSpec::default(),
            initial_state: InitialStateSpec::default(),
            solver: SolverSpec::Auto {
                rtol: default_rtol(),
                atol: default_atol(),
            },
            telemetry_hz: 1000.0,
            metrics: MetricsSpec::default(),
            seed: 0,
            sampling: None,
        }
    }
}

/// The controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ControllerSpec {
    /// The paper's backstepping sliding-mode law (eqs 28-46) with the scenario's `gains` and
    /// `switching`.
    Smc {},
    /// A cascaded PID: a joint-angle PID with gravity compensation gives the SEA force, an inner
    /// PD loop the deflection (see the README). `gains` and `switching` do not apply. Missing gains
    /// take the defaults: an outer loop near 30 rad/s, an inner one near 300 rad/s.
    Pid {
        /// Proportional gain (N m/rad), default 5.
        #[serde(default = "pid::kp")]
        kp: f64,
        /// Integral gain (N m/(rad s)), default 15.
        #[serde(default = "pid::ki")]
        ki: f64,
        /// Derivative gain (N m s/rad), default 0.33.
        #[serde(default = "pid::kd")]
        kd: f64,
        /// Inner-loop stiffness on the deflection error (1/s^2), default 80000.
        #[serde(default = "pid::kp_delta")]
        kp_delta: f64,
        /// Inner-loop damping on the deflection rate (1/s), default 420.
        #[serde(default = "pid::kd_delta")]
        kd_delta: f64,
        /// Anti-windup: the largest torque the integral term may give (N m), default 1.
        #[serde(default = "pid::integral_limit_nm")]
        integral_limit_nm: f64,
    },
}

impl ControllerSpec {
    fn is_smc(&self) -> bool {
        matches!(self, ControllerSpec::Smc {})
    }
}

/// The PID's defaults, field by field, for serde.
mod pid {
    use sim_engine::PidGains;
    macro_rules! defaults {
        ($($f:ident),*) => {$(
            pub(super) fn $f() -> f64 {
                PidGains::default().$f
            }
        )*};
    }
    defaults!(kp, ki, kd, kp_delta, kd_delta, integral_limit_nm);
}

/// Controller gains (eqs 30, 34, 41, 46); missing ones take the values of the gain `set`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
// `deny_unknown_fields` and `default` describe `GainsInput`, which does the reading; here they
// tell the OpenAPI document the same.
#[serde(from = "GainsInput", deny_unknown_fields, default)]
pub struct GainsSpec {
    /// The named gain set the fields left out take their values from: `paper` (the Fig. 2
    /// gains: c 10, rho 3, k1 1, k2 5, lambda 1) or `digital` (c 100, rho 10, k1 30, k2 300,
    /// lambda 3e-7: a set that works as a 1 kHz digital controller with sensor noise).
    pub set: GainSet,
    /// Sliding-surface slope (1/s).
    pub c: f64,
    /// Switching gain (rad/s^2).
    pub rho: f64,
    /// First backstepping gain (1/s).
    pub k1: f64,
    /// Second backstepping gain (1/s).
    pub k2: f64,
    /// Lyapunov weight (1 = the paper).
    pub lambda: f64,
}

/// A named gain set. (Read through a string, so that a number in its place gets serde's
/// "invalid type" message rather than one about the enum's representation.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case", try_from = "String")]
pub enum GainSet {
    /// The paper's Fig. 2 gains.
    #[default]
    Paper,
    /// A set that works as a digital controller at 1 kHz with sensor noise
    /// (`sim_engine::Gains::digital`).
    Digital,
}

impl TryFrom<String> for GainSet {
    type Error = String;

    fn try_from(name: String) -> Result<Self, String> {
        match name.as_str() {
            "paper" => Ok(GainSet::Paper),
            "digital" => Ok(GainSet::Digital),
            other => Err(format!(
                "unknown variant `{other}`, expected `paper` or `digital`"
            )),
        }
    }
}

impl GainSet {
    /// The set's gains.
    pub fn gains(self) -> Gains {
        match self {
            GainSet::Paper => Gains::default(),
            GainSet::Digital => Gains::digital(),
        }
    }
}

/// [`GainsSpec`] as written: the set and the gains given (a gain given must be a number: `null`
/// is refused, as the document's `number` says).
#[derive(Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct GainsInput {
    set: GainSet,
    #[serde(deserialize_with = "number")]
    c: Option<f64>,
    #[serde(deserialize_with = "number")]
    rho: Option<f64>,
    #[serde(deserialize_with = "number")]
    k1: Option<f64>,
    #[serde(deserialize_with = "number")]
    k2: Option<f64>,
    #[serde(deserialize_with = "number")]
    lambda: Option<f64>,
}

/// A field that, when present, holds a number.
fn number<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
    f64::deserialize(d).map(Some)
}

impl From<GainsInput> for GainsSpec {
    fn from(i: GainsInput) -> Self {
        let g = i.set.gains();
        Self {
            set: i.set,
            c: i.c.unwrap_or(g.c),
            rho: i.rho.unwrap_or(g.rho),
            k1: i.k1.unwrap_or(g.k1),
            k2: i.k2.unwrap_or(g.k2),
            lambda: i.lambda.unwrap_or(g.lambda),
        }
    }
}

impl Default for GainsSpec {
    fn default() -> Self {
        GainsInput::default().into()
    }
}

/// Switching function.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SwitchingSpec {
    /// `sign(s)`, as in the paper. (A struct variant, so that stray fields such as `eps` are refused.)
    Sign {},
    /// `sat(s / eps)`.
    Sat {
        /// Boundary-layer half-width (rad/s).
        eps: f64,
    },
    /// `tanh(s / eps)`.
    Tanh {
        /// Boundary-layer width (rad/s).
        eps: f64,
    },
}

/// Reference trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceSpec {
    /// The default hip gait of docs/model.md section 4, optionally with another period.
    Gait {
        /// Gait period (s), default 1.2.
        #[serde(default = "default_gait_period")]
        period_s: f64,
    },
    /// `offset_rad + amplitude_rad sin(2 pi frequency_hz t + phase_rad)`.
    Sinusoid {
        /// Mean (rad).
        #[serde(default)]
        offset_rad: f64,
        /// Amplitude (rad).
        amplitude_rad: f64,
        /// Frequency (Hz).
        frequency_hz: f64,
        /// Phase (rad).
        #[serde(default)]
        phase_rad: f64,
    },
    /// A C4-smooth step from `initial_rad` to `final_rad` over `rise_s` starting at `start_s`.
    SmoothStep {
        /// Value before (rad).
        #[serde(default)]
        initial_rad: f64,
        /// Value after (rad).
        final_rad: f64,
        /// Start (s).
        #[serde(default)]
        start_s: f64,
        /// Rise time (s).
        rise_s: f64,
    },
    /// Samples of one periodic cycle, fitted by a truncated Fourier series of `harmonics` harmonics
    /// (least squares); the fit residual comes back in the result.
    FourierFit {
        /// Cycle period (s).
        period_s: f64,
        /// Sample values (rad).
        values_rad: Vec<f64>,
        /// Sample times within the cycle (s); default: evenly spaced from 0, `period_s / n` apart.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        times_s: Option<Vec<f64>>,
        /// Number of harmonics.
        #[serde(deserialize_with = "crate::integer::usize")]
        harmonics: usize,
    },
}

fn default_gait_period() -> f64 {
    1.2
}

/// Pulse shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ShapeSpec {
    /// Constant over the width.
    Rect,
    /// Half a sine period over the width.
    HalfSine,
}

/// One disturbance torque component (N m); the plant sees their sum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DisturbanceSpec {
    /// A constant torque.
    Constant {
        /// Torque (N m).
        torque_nm: f64,
    },
    /// A torque switched on at `start_s`.
    Step {
        /// Torque (N m).
        torque_nm: f64,
        /// Switch-on time (s).
        start_s: f64,
    },
    /// One pulse.
    Pulse {
        /// Shape, default `rect`.
        #[serde(default = "default_shape")]
        shape: ShapeSpec,
        /// Peak torque (N m).
        torque_nm: f64,
        /// Start (s).
        start_s: f64,
        /// Width (s).
        width_s: f64,
    },
    /// A pulse every `period_s` (default: the gait period), e.g. heel strikes.
    Periodic {
        /// Shape, default `half_sine`.
        #[serde(default = "default_periodic_shape")]
        shape: ShapeSpec,
        /// Peak torque (N m).
        torque_nm: f64,
        /// Time between pulses (s); default the reference's period.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        period_s: Option<f64>,
        /// Start of the first pulse (s).
        #[serde(default)]
        start_s: f64,
        /// Width of each pulse (s).
        width_s: f64,
    },
    /// `amplitude_nm sin(2 pi frequency_hz t + phase_rad)`.
    Sinusoid {
        /// Amplitude (N m).
        amplitude_nm: f64,
        /// Frequency (Hz).
        frequency_hz: f64,
        /// Phase (rad).
        #[serde(default)]
        phase_rad: f64,
    },
    /// Seeded band-limited noise (random-phase multisine) of RMS `rms_nm` up to `cutoff_hz`.
    Noise {
        /// RMS torque (N m).
        rms_nm: f64,
        /// Highest frequency (Hz).
        cutoff_hz: f64,
        /// Number of sinusoids, default 32.
        #[serde(
            default = "default_components",
            deserialize_with = "crate::integer::usize"
        )]
        components: usize,
    },
}

fn default_shape() -> ShapeSpec {
    ShapeSpec::Rect
}
fn default_periodic_shape() -> ShapeSpec {
    ShapeSpec::HalfSine
}
fn default_components() -> usize {
    32
}

/// Physical and geometric parameters, named as in docs/model.md; missing ones take Table I.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ParamsSpec {
    /// Link mass (kg).
    pub m: f64,
    /// Joint viscous friction (N m s/rad).
    #[serde(rename = "B")]
    pub b: f64,
    /// SEA spring stiffness (N/m).
    pub k: f64,
    /// SEA output mass in eq. 25 (kg).
    pub m_s: f64,
    /// |CD| (m).
    pub d1: f64,
    /// |DF| (m).
    pub d2: f64,
    /// |FE| (m).
    pub d3: f64,
    /// |EA| (m).
    pub d4: f64,
    /// |AB| (m).
    pub d5: f64,
    /// Gravitational acceleration (m/s^2).
    pub g: f64,
    /// `reduced` (eq. 25, the paper's; default) or `electromechanical` (docs/model.md 5: the DC motor,
    /// ball screw and nut behind the spring, with `motor`). Only `plant` may be
    /// electromechanical: the controller's nominal model is the reduced plant.
    #[serde(skip_serializing_if = "PlantKind::is_reduced")]
    pub kind: PlantKind,
    /// The motor and drive of the electromechanical plant; missing fields take the paper's
    /// identification.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motor: Option<MotorParams>,
}

/// Which plant model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// The paper's reduced plant (eqs 7 and 25).
    #[default]
    Reduced,
    /// The link, spring, ball screw and DC motor (docs/model.md section 5).
    Electromechanical,
}

impl PlantKind {
    fn is_reduced(&self) -> bool {
        *self == PlantKind::Reduced
    }
}

impl Default for ParamsSpec {
    fn default() -> Self {
        let p = PlantParams::default();
        Self {
            m: p.m,
            b: p.b,
            k: p.k,
            m_s: p.m_s,
            d1: p.d1,
            d2: p.d2,
            d3: p.d3,
            d4: p.d4,
            d5: p.d5,
            g: p.g,
            kind: PlantKind::Reduced,
            motor: None,
        }
    }
}

/// Initial state; default all zeros (leg hanging at rest, spring relaxed).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct InitialStateSpec {
    /// Joint angle (rad).
    pub phi_rad: f64,
    /// Joint velocity (rad/s).
    pub dphi_rad_s: f64,
    /// Spring deflection (m).
    pub delta_m: f64,
    /// Spring deflection rate (m/s).
    pub ddelta_m_s: f64,
}

/// Integrator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SolverSpec {
    /// The default: the fastest solver that keeps its error within `rtol` and `atol` for this
    /// scenario. Rodas5P for the continuous sliding-mode law on the reduced plant, Dormand-Prince
    /// for everything else. The result's `solver.kind` names the one that ran.
    Auto {
        /// Relative tolerance, default 1e-6.
        #[serde(default = "default_rtol")]
        rtol: f64,
        /// Absolute tolerance, default 1e-9.
        #[serde(default = "default_atol")]
        atol: f64,
    },
    /// Fixed-step RK4. Without `dt_s` the engine picks a step under the stability bound; a `dt_s`
    /// above the bound is refused.
    Rk4 {
        /// Step (s).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        dt_s: Option<f64>,
    },
    /// Adaptive Dormand-Prince 5(4).
    Dopri5 {
        /// Relative tolerance, default 1e-6.
        #[serde(default = "default_rtol")]
        rtol: f64,
        /// Absolute tolerance, default 1e-9.
        #[serde(default = "default_atol")]
        atol: f64,
        /// Largest step (s); default the telemetry period.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max_dt_s: Option<f64>,
    },
    /// Adaptive Rodas5P, linearly implicit with the exact Jacobian: its step follows the
    /// tolerances, not the closed loop's fast mode, which it damps. The continuous sliding-mode
    /// law on the reduced plant only.
    Rodas5p {
        /// Relative tolerance, default 1e-6.
        #[serde(default = "default_rtol")]
        rtol: f64,
        /// Absolute tolerance, default 1e-9.
        #[serde(default = "default_atol")]
        atol: f64,
        /// Largest step (s); default none.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        max_dt_s: Option<f64>,
    },
}

fn default_rtol() -> f64 {
    sim_engine::DEFAULT_RTOL
}
fn default_atol() -> f64 {
    sim_engine::DEFAULT_ATOL
}

/// Metric settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsSpec {
    /// Start of the evaluation window (s), default 1.0.
    pub transient_s: f64,
    /// Settling band on |e| (rad), default 0.02.
    pub settle_band_rad: f64,
    /// Smallest |phi_d| at which |e|/|phi_d| is taken (rad), default 0.05.
    pub rel_floor_rad: f64,
}

impl Default for MetricsSpec {
    fn default() -> Self {
        let m = MetricsConfig::default();
        Self {
            transient_s: m.transient_s,
            settle_band_rad: m.settle_band_rad,
            rel_floor_rad: m.rel_floor_rad,
        }
    }
}

/// Parse a scenario from JSON text. An empty document (`{}`) is the paper's scenario. Errors name
/// the JSON path of the field at fault (unknown fields, wrong types, malformed JSON).
pub fn parse_scenario(json: &str) -> Result<ScenarioSpec, FieldError> {
    // Shapes first, on well-formed JSON; a syntax error is left to the typed parse, which knows
    // the path.
    if let Ok(v) = serde_json::from_str::<serde_json::Value>(json) {
        check_objects(&v)?;
    }
    let de = &mut serde_json::Deserializer::from_str(json);
    let spec: ScenarioSpec = serde_path_to_error::deserialize(&mut *de).map_err(path_error)?;
    de.end()
        .map_err(|e| FieldError::new(FieldError::ROOT, e.to_string()))?;
    Ok(spec)
}

/// A scenario from a JSON document already read (a sweep's point, a design's case, a margin
/// search's scenario), with [`parse_scenario`]'s checks and field paths, without writing the
/// document out as text to read it again.
pub fn parse_scenario_doc(doc: &serde_json::Value) -> Result<ScenarioSpec, FieldError> {
    check_objects(doc)?;
    serde_path_to_error::deserialize(doc).map_err(path_error)
}

/// The sections that are JSON objects.
const OBJECT_SECTIONS: [&str; 10] = [
    "gains",
    "switching",
    "reference",
    "plant",
    "nominal",
    "initial_state",
    "solver",
    "metrics",
    "sampling",
    "controller",
];

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "boolean",
        serde_json::Value::Number(_) => "number",
        serde_json::Value::String(_) => "string",
        serde_json::Value::Array(_) => "sequence",
        serde_json::Value::Object(_) => "map",
    }
}

/// serde's derived visitors also take a struct as a positional array (`{"gains": [20]}` would set
/// `c`); a scenario and its sections are objects only.
fn check_objects(v: &serde_json::Value) -> Result<(), FieldError> {
    let not_object = |field: String, v: &serde_json::Value| {
        FieldError::new(
            field,
            format!("invalid type: {}, expected an object", json_kind(v)),
        )
    };
    // Other wrong types get serde's own message; only arrays would slip through.
    let Some(obj) = v.as_object() else {
        return if v.is_array() {
            Err(not_object(String::new(), v))
        } else {
            Ok(())
        };
    };
    for key in OBJECT_SECTIONS {
        if let Some(x) = obj.get(key)
            && x.is_array()
        {
            return Err(not_object(key.to_string(), x));
        }
    }
    if let Some(serde_json::Value::Array(items)) = obj.get("disturbances") {
        for (i, x) in items.iter().enumerate() {
            if x.is_array() {
                return Err(not_object(format!("disturbances[{i}]"), x));
            }
        }
    }
    Ok(())
}

/// A deserialisation error with its JSON path. serde_path_to_error writes `?` for positions it
/// cannot name (inside a truncated document): those segments are dropped. Inside `kind`-tagged
/// sections serde buffers the content and the path stops at the section; for unknown fields the
/// key is in the message, and is appended.
pub(crate) fn path_error(e: serde_path_to_error::Error<serde_json::Error>) -> FieldError {
    let path = e.path().to_string();
    let reason = e.into_inner().to_string();
    let mut segs: Vec<&str> = if path == "." {
        Vec::new()
    } else {
        path.split('.').filter(|s| *s != "?").collect()
    };
    let unknown = reason
        .strip_prefix("unknown field `")
        .and_then(|r| r.split('`').next());
    if let Some(key) = unknown
        && segs.last().is_none_or(|l| *l != key)
        && !segs.is_empty()
    {
        segs.push(key);
    }
    if segs.is_empty() {
        return FieldError::new(FieldError::ROOT, reason);
    }
    FieldError::new(segs.join("."), reason)
}

/// A name (`field`) of at most `length`'s characters, as JSON Schema's `maxLength` counts them.
pub(crate) fn check_name(
    field: &str,
    name: Option<&str>,
    length: &bounds::Length,
) -> Result<(), FieldError> {
    let n = name.map_or(0, |s| s.chars().count());
    if length.admits(n) {
        Ok(())
    } else {
        Err(FieldError::new(
            field,
            format!("must be at most {} characters, got {n}", length.max),
        ))
    }
}

/// A validated scenario, ready for the engine.
#[derive(Debug, Clone, PartialEq)]
pub struct Compiled {
    /// The engine scenario.
    pub scenario: Scenario,
    /// The Fourier fit, for a `fourier_fit` reference.
    pub fit: Option<FourierFit>,
}

/// Checks numbers of one part of the scenario (`path`) against their ranges ([`crate::bounds`]).
struct Check<'a> {
    path: &'a str,
}

impl Check<'_> {
    fn name(&self, field: &str) -> String {
        if self.path.is_empty() {
            field.to_string()
        } else if field.is_empty() {
            self.path.to_string()
        } else {
            format!("{}.{field}", self.path)
        }
    }

    /// `v` must be finite and within `b`.
    fn num(&self, field: &str, v: f64, b: Bound) -> Result<f64, FieldError> {
        b.check(self.name(field), v)
    }

    /// `v` (reported as `field`) within the range `section` gives `key`.
    fn at(&self, section: &Section, key: &str, field: &str, v: f64) -> Result<f64, FieldError> {
        let b = section.get(key).ok_or_else(|| {
            FieldError::new(self.name(field), "has no range (a fault of the server)")
        })?;
        self.num(field, v, b)
    }

    /// `v` within the range `section` gives `field`.
    fn field(&self, section: &Section, field: &str, v: f64) -> Result<f64, FieldError> {
        self.at(section, field, field, v)
    }

    /// An adaptive solver's `rtol`, `atol` and `max_dt_s`, within `section`'s ranges.
    fn tolerances(
        &self,
        section: &Section,
        rtol: f64,
        atol: f64,
        max_dt_s: Option<f64>,
    ) -> Result<(f64, f64, Option<f64>), FieldError> {
        Ok((
            self.field(section, "rtol", rtol)?,
            self.field(section, "atol", atol)?,
            max_dt_s
                .map(|h| self.field(section, "max_dt_s", h))
                .transpose()?,
        ))
    }
}

impl ScenarioSpec {
    /// Validate every field and build the engine scenario, with the default [`Limits`].
    pub fn compile(&self) -> Result<Compiled, FieldError> {
        self.compile_with(&Limits::default(), &Memo::new())
    }

    /// Validate every field against `limits` and build the engine scenario. Physics-level checks
    /// (RK4's stability bound and step count, a scenario the named solver does not run) happen
    /// here too, so a scenario that compiles runs; the bounds they compute are kept in `memo`.
    /// Sections are checked in the document's order, so the first error is the first bad field.
    pub fn compile_with(&self, limits: &Limits, memo: &Memo) -> Result<Compiled, FieldError> {
        let (duration_s, telemetry_hz) = self.span(limits)?;
        check_name("name", self.name.as_deref(), &bounds::SCENARIO_NAME)?;
        let law = self.controller.compile()?;
        let gains = self.gains.compile()?;
        let switching = self.switching.compile()?;
        let (reference, fit, disturbance) = self.reference_and_disturbance()?;
        let plant = self.plant.compile("plant")?;
        let motor = self.plant.compile_motor("plant")?;
        let nominal = self.nominal.compile("nominal")?;
        self.nominal.compile_motor("nominal")?;
        let initial_state = self.initial_state.compile()?;
        let solver = self.solver.compile()?;
        let metrics = self.metrics.compile()?;
        let sampling = self
            .sampling
            .as_ref()
            .map(|sp| sp.compile(self.seed))
            .transpose()?;

        let scenario = Scenario {
            duration_s,
            plant,
            nominal,
            gains,
            switching,
            reference,
            disturbance,
            initial_state,
            solver,
            telemetry_hz,
            metrics,
            max_steps: limits.max_steps,
            sampling,
            law,
            motor,
            ..Scenario::default()
        };
        scenario.check(memo)?;
        Ok(Compiled { scenario, fit })
    }

    /// `duration_s` and `telemetry_hz`, within `limits` (the samples they make too).
    fn span(&self, limits: &Limits) -> Result<(f64, f64), FieldError> {
        let top = Check { path: "" };
        let duration_s = top.num(
            "duration_s",
            self.duration_s,
            bounds::duration(limits.max_duration_s),
        )?;
        let telemetry_hz = top.field(&bounds::TOP, "telemetry_hz", self.telemetry_hz)?;
        if duration_s * telemetry_hz > limits.max_samples {
            return Err(FieldError::new(
                "telemetry_hz",
                format!(
                    "{telemetry_hz} Hz over {duration_s} s is {:.0} samples, over the limit of {:.0}",
                    duration_s * telemetry_hz,
                    limits.max_samples
                ),
            ));
        }
        Ok((duration_s, telemetry_hz))
    }

    /// The reference (with its fit, for a fitted one) and the disturbance profile, whose periodic
    /// components take the reference's period.
    fn reference_and_disturbance(
        &self,
    ) -> Result<(Reference, Option<FourierFit>, Profile), FieldError> {
        if !bounds::DISTURBANCES.admits(self.disturbances.len()) {
            return Err(FieldError::new(
                "disturbances",
                format!(
                    "at most {} components, got {}",
                    bounds::DISTURBANCES.max,
                    self.disturbances.len()
                ),
            ));
        }
        let (reference, fit) = self.reference.compile()?;
        let period = reference.period_s();
        let disturbance = Profile {
            parts: self
                .disturbances
                .iter()
                .enumerate()
                .map(|(i, d)| d.compile(i, period, self.seed))
                .collect::<Result<_, _>>()?,
        };
        Ok((reference, fit, disturbance))
    }
}

impl ControllerSpec {
    fn compile(&self) -> Result<Law, FieldError> {
        let co = Check { path: "controller" };
        Ok(match *self {
            ControllerSpec::Smc {} => Law::Smc,
            ControllerSpec::Pid {
                kp,
                ki,
                kd,
                kp_delta,
                kd_delta,
                integral_limit_nm,
            } => Law::Pid(PidGains {
                kp: co.field(&bounds::CONTROLLER_PID, "kp", kp)?,
                ki: co.field(&bounds::CONTROLLER_PID, "ki", ki)?,
                kd: co.field(&bounds::CONTROLLER_PID, "kd", kd)?,
                kp_delta: co.field(&bounds::CONTROLLER_PID, "kp_delta", kp_delta)?,
                kd_delta: co.field(&bounds::CONTROLLER_PID, "kd_delta", kd_delta)?,
                integral_limit_nm: co.field(
                    &bounds::CONTROLLER_PID,
                    "integral_limit_nm",
                    integral_limit_nm,
                )?,
            }),
        })
    }
}

impl GainsSpec {
    fn compile(&self) -> Result<Gains, FieldError> {
        let g = Check { path: "gains" };
        Ok(Gains {
            c: g.field(&bounds::GAINS, "c", self.c)?,
            rho: g.field(&bounds::GAINS, "rho", self.rho)?,
            k1: g.field(&bounds::GAINS, "k1", self.k1)?,
            k2: g.field(&bounds::GAINS, "k2", self.k2)?,
            lambda: g.field(&bounds::GAINS, "lambda", self.lambda)?,
        })
    }
}

impl SwitchingSpec {
    fn compile(&self) -> Result<Switching, FieldError> {
        let sw = Check { path: "switching" };
        Ok(match *self {
            SwitchingSpec::Sign {} => Switching::Sign,
            SwitchingSpec::Sat { eps } => Switching::Sat {
                eps: sw.field(&bounds::SWITCHING_SAT, "eps", eps)?,
            },
            SwitchingSpec::Tanh { eps } => Switching::Tanh {
                eps: sw.field(&bounds::SWITCHING_TANH, "eps", eps)?,
            },
        })
    }
}

impl InitialStateSpec {
    fn compile(&self) -> Result<[f64; 4], FieldError> {
        let is = Check {
            path: "initial_state",
        };
        Ok([
            is.field(&bounds::INITIAL_STATE, "phi_rad", self.phi_rad)?,
            is.field(&bounds::INITIAL_STATE, "dphi_rad_s", self.dphi_rad_s)?,
            is.field(&bounds::INITIAL_STATE, "delta_m", self.delta_m)?,
            is.field(&bounds::INITIAL_STATE, "ddelta_m_s", self.ddelta_m_s)?,
        ])
    }
}

impl SolverSpec {
    fn compile(&self) -> Result<Solver, FieldError> {
        let so = Check { path: "solver" };
        Ok(match *self {
            SolverSpec::Auto { rtol, atol } => {
                let (rtol, atol, _) = so.tolerances(&bounds::SOLVER_AUTO, rtol, atol, None)?;
                Solver::Auto { rtol, atol }
            }
            SolverSpec::Rk4 { dt_s } => Solver::Rk4 {
                dt_s: dt_s
                    .map(|dt| so.field(&bounds::SOLVER_RK4, "dt_s", dt))
                    .transpose()?,
            },
            SolverSpec::Dopri5 {
                rtol,
                atol,
                max_dt_s,
            }
            | SolverSpec::Rodas5p {
                rtol,
                atol,
                max_dt_s,
            } => {
                let rodas = matches!(self, SolverSpec::Rodas5p { .. });
                let section = if rodas {
                    &bounds::SOLVER_RODAS5P
                } else {
                    &bounds::SOLVER_DOPRI5
                };
                let (rtol, atol, max_dt_s) = so.tolerances(section, rtol, atol, max_dt_s)?;
                if rodas {
                    Solver::Rodas5p {
                        rtol,
                        atol,
                        max_dt_s,
                    }
                } else {
                    Solver::Dopri5 {
                        rtol,
                        atol,
                        max_dt_s,
                    }
                }
            }
        })
    }
}

impl MetricsSpec {
    fn compile(&self) -> Result<MetricsConfig, FieldError> {
        let mc = Check { path: "metrics" };
        Ok(MetricsConfig {
            transient_s: mc.field(&bounds::METRICS, "transient_s", self.transient_s)?,
            settle_band_rad: mc.field(&bounds::METRICS, "settle_band_rad", self.settle_band_rad)?,
            rel_floor_rad: mc.field(&bounds::METRICS, "rel_floor_rad", self.rel_floor_rad)?,
        })
    }
}

impl SamplingSpec {
    fn compile(&self, seed: u64) -> Result<Sampling, FieldError> {
        let sa = Check { path: "sampling" };
        let sn = Check {
            path: "sampling.sensor_noise",
        };
        let n = &self.sensor_noise;
        Ok(Sampling {
            period_s: sa.field(&bounds::SAMPLING, "period_s", self.period_s)?,
            sensor_noise: SensorNoise {
                phi_rad: sn.field(&bounds::SENSOR_NOISE, "phi_rad", n.phi_rad)?,
                dphi_rad_s: sn.field(&bounds::SENSOR_NOISE, "dphi_rad_s", n.dphi_rad_s)?,
                delta_m: sn.field(&bounds::SENSOR_NOISE, "delta_m", n.delta_m)?,
                ddelta_m_s: sn.field(&bounds::SENSOR_NOISE, "ddelta_m_s", n.ddelta_m_s)?,
            },
            seed,
        })
    }
}

impl ReferenceSpec {
    fn compile(&self) -> Result<(Reference, Option<FourierFit>), FieldError> {
        let r = Check { path: "reference" };
        Ok(match self {
            ReferenceSpec::Gait { period_s } => {
                let period = r.field(&bounds::REFERENCE_GAIT, "period_s", *period_s)?;
                let mut gait = Reference::default_gait();
                if let Reference::Fourier(f) = &mut gait {
                    f.period_s = period;
                }
                (gait, None)
            }
            ReferenceSpec::Sinusoid {
                offset_rad,
                amplitude_rad,
                frequency_hz,
                phase_rad,
            } => (
                Reference::sinusoid(
                    r.field(&bounds::REFERENCE_SINUSOID, "offset_rad", *offset_rad)?,
                    r.field(&bounds::REFERENCE_SINUSOID, "amplitude_rad", *amplitude_rad)?,
                    r.field(&bounds::REFERENCE_SINUSOID, "frequency_hz", *frequency_hz)?,
                    r.field(&bounds::REFERENCE_SINUSOID, "phase_rad", *phase_rad)?,
                ),
                None,
            ),
            ReferenceSpec::SmoothStep {
                initial_rad,
                final_rad,
                start_s,
                rise_s,
            } => (
                Reference::SmoothStep(SmoothStep {
                    initial_rad: r.field(&bounds::REFERENCE_STEP, "initial_rad", *initial_rad)?,
                    final_rad: r.field(&bounds::REFERENCE_STEP, "final_rad", *final_rad)?,
                    start_s: r.field(&bounds::REFERENCE_STEP, "start_s", *start_s)?,
                    rise_s: r.field(&bounds::REFERENCE_STEP, "rise_s", *rise_s)?,
                }),
                None,
            ),
            ReferenceSpec::FourierFit {
                period_s,
                values_rad,
                times_s,
                harmonics,
            } => {
                let period = r.field(&bounds::REFERENCE_FIT, "period_s", *period_s)?;
                if values_rad.len() > bounds::FIT_VALUES.max {
                    return Err(FieldError::new(
                        "reference.values_rad",
                        format!(
                            "at most {} samples, got {}",
                            bounds::FIT_VALUES.max,
                            values_rad.len()
                        ),
                    ));
                }
                for (i, v) in values_rad.iter().enumerate() {
                    r.at(
                        &bounds::REFERENCE_FIT,
                        "values_rad",
                        &format!("values_rad[{i}]"),
                        *v,
                    )?;
                }
                let n = values_rad.len();
                let times: Vec<f64> = match times_s {
                    Some(t) => {
                        for (i, v) in t.iter().enumerate() {
                            // Within the table's range and the period.
                            let name = format!("times_s[{i}]");
                            r.at(&bounds::REFERENCE_FIT, "times_s", &name, *v)?;
                            r.num(&name, *v, Bound::closed(0.0, period))?;
                        }
                        t.clone()
                    }
                    None => (0..n).map(|i| period * i as f64 / n as f64).collect(),
                };
                bounds::HARMONICS.check("reference.harmonics", *harmonics as u64)?;
                let fit = fit_fourier(period, &times, values_rad, *harmonics)?;
                (Reference::Fourier(fit.series.clone()), Some(fit))
            }
        })
    }
}

impl DisturbanceSpec {
    fn compile(
        &self,
        i: usize,
        ref_period: Option<f64>,
        seed: u64,
    ) -> Result<Disturbance, FieldError> {
        let path = format!("disturbances[{i}]");
        let c = Check { path: &path };
        let shape = |s: ShapeSpec| match s {
            ShapeSpec::Rect => PulseShape::Rect,
            ShapeSpec::HalfSine => PulseShape::HalfSine,
        };
        Ok(match self {
            DisturbanceSpec::Constant { torque_nm } => Disturbance::Constant {
                torque_nm: c.field(&bounds::DISTURBANCE_CONSTANT, "torque_nm", *torque_nm)?,
            },
            DisturbanceSpec::Step { torque_nm, start_s } => Disturbance::Step {
                torque_nm: c.field(&bounds::DISTURBANCE_STEP, "torque_nm", *torque_nm)?,
                start_s: c.field(&bounds::DISTURBANCE_STEP, "start_s", *start_s)?,
            },
            DisturbanceSpec::Pulse {
                shape: s,
                torque_nm,
                start_s,
                width_s,
            } => Disturbance::Pulse {
                shape: shape(*s),
                torque_nm: c.field(&bounds::DISTURBANCE_PULSE, "torque_nm", *torque_nm)?,
                start_s: c.field(&bounds::DISTURBANCE_PULSE, "start_s", *start_s)?,
                width_s: c.field(&bounds::DISTURBANCE_PULSE, "width_s", *width_s)?,
            },
            DisturbanceSpec::Periodic {
                shape: s,
                torque_nm,
                period_s,
                start_s,
                width_s,
            } => {
                let period = match period_s.or(ref_period) {
                    Some(p) => c.field(&bounds::DISTURBANCE_PERIODIC, "period_s", p)?,
                    None => {
                        return Err(FieldError::new(
                            format!("{path}.period_s"),
                            "is required: the reference is not periodic",
                        ));
                    }
                };
                let width = c.field(&bounds::DISTURBANCE_PERIODIC, "width_s", *width_s)?;
                if width > period {
                    return Err(FieldError::new(
                        format!("{path}.width_s"),
                        format!("{width} s is longer than the period of {period} s"),
                    ));
                }
                Disturbance::Periodic {
                    shape: shape(*s),
                    torque_nm: c.field(&bounds::DISTURBANCE_PERIODIC, "torque_nm", *torque_nm)?,
                    period_s: period,
                    start_s: c.field(&bounds::DISTURBANCE_PERIODIC, "start_s", *start_s)?,
                    width_s: width,
                }
            }
            DisturbanceSpec::Sinusoid {
                amplitude_nm,
                frequency_hz,
                phase_rad,
            } => Disturbance::Sinusoid {
                amplitude_nm: c.field(
                    &bounds::DISTURBANCE_SINUSOID,
                    "amplitude_nm",
                    *amplitude_nm,
                )?,
                frequency_hz: c.field(
                    &bounds::DISTURBANCE_SINUSOID,
                    "frequency_hz",
                    *frequency_hz,
                )?,
                phase_rad: c.field(&bounds::DISTURBANCE_SINUSOID, "phase_rad", *phase_rad)?,
            },
            DisturbanceSpec::Noise {
                rms_nm,
                cutoff_hz,
                components,
            } => {
                bounds::NOISE_COMPONENTS.check(format!("{path}.components"), *components as u64)?;
                // Each noise component gets its own stream, derived from the scenario seed.
                let stream = seed ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
                Disturbance::Noise(Noise::new(
                    c.field(&bounds::DISTURBANCE_NOISE, "rms_nm", *rms_nm)?,
                    c.field(&bounds::DISTURBANCE_NOISE, "cutoff_hz", *cutoff_hz)?,
                    *components,
                    stream,
                ))
            }
        })
    }
}

impl ParamsSpec {
    fn compile(&self, path: &str) -> Result<PlantParams, FieldError> {
        let c = Check { path };
        let p = PlantParams {
            m: c.field(&bounds::PARAMS, "m", self.m)?,
            b: c.field(&bounds::PARAMS, "B", self.b)?,
            k: c.field(&bounds::PARAMS, "k", self.k)?,
            m_s: c.field(&bounds::PARAMS, "m_s", self.m_s)?,
            d1: c.field(&bounds::PARAMS, "d1", self.d1)?,
            d2: c.field(&bounds::PARAMS, "d2", self.d2)?,
            d3: c.field(&bounds::PARAMS, "d3", self.d3)?,
            d4: c.field(&bounds::PARAMS, "d4", self.d4)?,
            d5: c.field(&bounds::PARAMS, "d5", self.d5)?,
            g: c.field(&bounds::PARAMS, "g", self.g)?,
        };
        // The SEA must have a moment arm at the hanging pose, or the joint cannot be actuated.
        let geom = sim_engine::Geometry::new(p);
        let arm = geom.arm(0.0);
        if !(arm.is_finite() && arm.abs() > 1e-6) {
            return Err(FieldError::new(
                path,
                format!("this geometry gives the SEA no moment arm at phi = 0 (arm = {arm:e} m)"),
            ));
        }
        Ok(p)
    }

    /// The motor of an electromechanical plant (`None` for the reduced one).
    fn compile_motor(&self, path: &str) -> Result<Option<MotorParams>, FieldError> {
        match (self.kind, &self.motor) {
            (PlantKind::Reduced, None) => Ok(None),
            (PlantKind::Reduced, Some(_)) => Err(FieldError::new(
                format!("{path}.motor"),
                "is only for a plant of kind `electromechanical`",
            )),
            (PlantKind::Electromechanical, _) if path == "nominal" => Err(FieldError::new(
                "nominal.kind",
                "the controller's nominal model is the reduced plant; only `plant` may be \
                 electromechanical",
            )),
            (PlantKind::Electromechanical, motor) => {
                let m = motor.unwrap_or_default();
                let path = format!("{path}.motor");
                let c = Check { path: &path };
                let b = &bounds::MOTOR;
                for (field, value) in [
                    ("r_ohm", m.r_ohm),
                    ("l_h", m.l_h),
                    ("k_t", m.k_t),
                    ("k_emf", m.k_emf),
                    ("b_m", m.b_m),
                    ("j_eq", m.j_eq),
                    ("n_rad_m", m.n_rad_m),
                    ("eta", m.eta),
                ]
                .into_iter()
                .chain(m.v_max.map(|v| ("v_max", v)))
                {
                    c.field(b, field, value)?;
                }
                Ok(Some(m))
            }
        }
    }
}
