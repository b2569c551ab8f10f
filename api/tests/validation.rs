//! Validation at the boundary: every class of bad scenario input is refused with the JSON path of the
//! field at fault and a reason that says what is wrong, and good input compiles to exactly the engine
//! scenario it describes.
//!
//! Most tests check a table of cases: a bad document (or a change to the default spec) with the
//! field its error names and a substring of the error's reason, or a good document with the engine
//! value it compiles to. A failing case's message names the case. The tables of bad documents are
//! in `validation_cases.json`, beside this file.
//!
//! Tests marked `#[ignore]` state the documented contract where the current code falls short; run
//! them with `cargo test -p seasim-api --test validation -- --ignored`.

#![allow(clippy::unwrap_used)] // Tests: a failed unwrap is a failed test.

use seasim_api::{
    ControllerSpec, DisturbanceSpec, FieldError, GainSet, GainsSpec, InitialStateSpec, Limits,
    MetricsSpec, ParamsSpec, ReferenceSpec, SamplingSpec, ScenarioSpec, SensorNoiseSpec, ShapeSpec,
    SolverSpec, SwitchingSpec, parse_scenario,
};
use serde::Deserialize;
use sim_engine::{
    Gains, Law, Memo, Method, PidGains, PlantParams, Reference, Scenario, Solver, Switching,
};
use std::collections::HashMap;

// ---------------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------------

/// The tables of bad documents, by name: each case a document (`body`), the field its error names
/// (`path`) and a substring of the error's reason (`reason`). A case may carry a `note` on what it
/// shows, which no check reads.
const CASES: &str = include_str!("validation_cases.json");

/// A case of bad input from [`CASES`].
#[derive(Deserialize)]
struct Refusal {
    body: String,
    path: String,
    reason: String,
}

/// `json` must fail to parse; returns the error.
fn parse_err(json: &str) -> FieldError {
    match parse_scenario(json) {
        Ok(spec) => panic!("{json:?} parsed, but should not have: {spec:?}"),
        Err(e) => e,
    }
}

/// `json` must parse and then fail to compile; returns the error.
fn compile_err_json(json: &str) -> FieldError {
    let spec = parse_scenario(json).unwrap_or_else(|e| panic!("{json:?} does not parse: {e}"));
    compile_err(&spec)
}

/// `spec` must fail to compile; returns the error.
fn compile_err(spec: &ScenarioSpec) -> FieldError {
    match spec.compile() {
        Ok(c) => panic!("{spec:?} compiled, but should not have: {c:?}"),
        Err(e) => e,
    }
}

/// `json` must be refused, by the parser or else by `compile`; returns the error.
fn refusal(json: &str) -> FieldError {
    match parse_scenario(json) {
        Err(e) => e,
        Ok(spec) => compile_err(&spec),
    }
}

#[track_caller]
fn assert_field(e: &FieldError, field: &str, reason: &str, what: &str) {
    assert_eq!(e.field, field, "field of the error for {what} ({e})");
    assert!(
        e.reason.contains(reason),
        "reason of the error for {what} should contain {reason:?}, got {:?}",
        e.reason
    );
}

#[track_caller]
fn assert_parse_err(json: &str, field: &str, reason: &str) {
    assert_field(&parse_err(json), field, reason, json);
}

#[track_caller]
fn assert_compile_err(json: &str, field: &str, reason: &str) {
    assert_field(&compile_err_json(json), field, reason, json);
}

/// Each case of the table `table` of [`CASES`] must be refused by `refuse`, with the case's field
/// and reason. The table must hold `count` cases, so that a case lost from the file fails the test.
#[track_caller]
fn assert_cases(table: &str, count: usize, refuse: fn(&str) -> FieldError) {
    let mut tables: HashMap<String, Vec<Refusal>> =
        serde_json::from_str(CASES).unwrap_or_else(|e| panic!("validation_cases.json: {e}"));
    let cases = tables
        .remove(table)
        .unwrap_or_else(|| panic!("validation_cases.json has no table {table:?}"));
    assert_eq!(cases.len(), count, "the cases of the table {table:?}");
    for case in &cases {
        assert_field(&refuse(&case.body), &case.path, &case.reason, &case.body);
    }
}

fn compile_json(json: &str) -> sim_engine::Scenario {
    let spec = parse_scenario(json).unwrap_or_else(|e| panic!("{json:?} does not parse: {e}"));
    spec.compile()
        .unwrap_or_else(|e| panic!("{json:?} does not compile: {e}"))
        .scenario
}

fn fourier_fit(values: Vec<f64>, times: Option<Vec<f64>>, harmonics: usize) -> ScenarioSpec {
    ScenarioSpec {
        reference: ReferenceSpec::FourierFit {
            period_s: 1.2,
            values_rad: values,
            times_s: times,
            harmonics,
        },
        ..ScenarioSpec::default()
    }
}

/// One gait-like cycle of `n` samples.
fn cycle(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let x = std::f64::consts::TAU * i as f64 / n as f64;
            0.15 + 0.3 * x.cos() + 0.05 * x.sin() - 0.04 * (2.0 * x).cos()
        })
        .collect()
}

/// `values` with the one at `i` replaced by `x`.
fn replaced(mut values: Vec<f64>, i: usize, x: f64) -> Vec<f64> {
    values[i] = x;
    values
}

// ---------------------------------------------------------------------------------------------
// The error type
// ---------------------------------------------------------------------------------------------

#[test]
fn field_error_displays_as_field_colon_reason() {
    let e = FieldError::new("gains.c", "must be positive");
    assert_eq!(e.to_string(), "gains.c: must be positive");
    assert_eq!(e.field, "gains.c");
    assert_eq!(e.reason, "must be positive");
}

// ---------------------------------------------------------------------------------------------
// Parse errors
// ---------------------------------------------------------------------------------------------

/// Malformed JSON is an error of the document as a whole: its field is `$` and its reason says
/// where the JSON broke.
#[test]
fn malformed_json_names_the_document_and_where_it_broke() {
    assert_cases("malformed_documents", 13, parse_err);
}

/// Whatever the field of a malformed document is, it is never a path with a `?` in it.
#[test]
fn malformed_json_never_names_a_question_mark_path() {
    for json in [
        "{",
        "{\"duration_s\": 6,",
        "{\"gains\": {",
        "{\"gains\": {\"c\": 1",
    ] {
        let e = parse_err(json);
        assert!(!e.field.contains('?'), "{json:?} gave field {:?}", e.field);
    }
}

#[test]
fn trailing_whitespace_is_fine() {
    assert_eq!(parse_scenario(" {}\n\t ").unwrap(), ScenarioSpec::default());
}

/// Unknown fields are named by their JSON path, inside `kind`-tagged sections too, and the reason
/// names the key.
#[test]
fn unknown_fields_are_named_with_their_full_path() {
    assert_cases("unknown_fields", 10, parse_err);
}

/// Unknown fields inside `kind`-tagged sections are refused, and the reason names the key:
/// `(document, key)`.
const UNKNOWN_KEYS_IN_TAGGED_SECTIONS: &[(&str, &str)] = &[
    (r#"{"solver": {"kind": "rk4", "dtt": 1e-6}}"#, "dtt"),
    (r#"{"solver": {"kind": "dopri5", "rtoll": 1e-6}}"#, "rtoll"),
    (
        r#"{"disturbances": [{"kind": "constant", "torque_nm": 1, "foo": 2}]}"#,
        "foo",
    ),
    (
        r#"{"reference": {"kind": "gait", "period": 1.0}}"#,
        "period",
    ),
    (
        r#"{"switching": {"kind": "sat", "eps": 0.1, "width": 1}}"#,
        "width",
    ),
];

#[test]
fn unknown_fields_in_tagged_sections_are_refused() {
    for &(json, key) in UNKNOWN_KEYS_IN_TAGGED_SECTIONS {
        let e = parse_err(json);
        assert!(
            e.reason.contains(&format!("unknown field `{key}`")),
            "{json}: {e}"
        );
    }
}

/// A wrong type inside a `kind`-tagged section: serde buffers the section's content before the
/// variant is known, so the path stops at the section and the message gives only the type.
#[test]
#[ignore = "known limitation: inside kind-tagged sections a wrong type is reported on the section \
            (`disturbances[0]`), not the field"]
fn wrong_types_in_tagged_sections_have_their_full_path() {
    assert_parse_err(
        r#"{"disturbances": [{"kind": "constant", "torque_nm": "x"}]}"#,
        "disturbances[0].torque_nm",
        "invalid type: string \"x\", expected f64",
    );
}

/// `sign` has no parameters; a stray `eps` (probably meant for `sat`) must not be silently dropped.
#[test]
fn parameters_on_sign_switching_are_refused() {
    let e = parse_err(r#"{"switching": {"kind": "sign", "eps": 0.05}}"#);
    assert!(e.field.starts_with("switching"), "{e}");
    assert!(e.reason.contains("unknown field `eps`"), "{e}");
}

/// A value of the wrong type is named by its field and the type it has.
#[test]
fn wrong_types_are_named() {
    assert_cases("wrong_types", 14, parse_err);
}

/// A `kind`-tagged section without its `kind` or a field its kind requires is named by the
/// section.
#[test]
fn missing_required_variant_fields_are_named() {
    assert_cases("missing_variant_fields", 4, parse_err);
}

/// An unknown `kind` is named, and the reason lists the kinds there are.
#[test]
fn unknown_kind_tags_are_named() {
    assert_cases("unknown_kinds", 5, parse_err);
}

/// serde_json refuses numbers beyond f64 (it does not round them to infinity): the error names the
/// field, inside tagged sections too.
#[test]
fn numbers_out_of_f64_range_are_refused_with_their_field() {
    assert_cases("out_of_f64_range", 7, parse_err);
}

// ---------------------------------------------------------------------------------------------
// Non-finite values (impossible in JSON, possible for a Rust caller)
// ---------------------------------------------------------------------------------------------

/// A case of a bad spec: a change to the default spec that puts a number into one field, the
/// field its error names, and the number.
type SpecChange = (fn(&mut ScenarioSpec, f64), &'static str, f64);

/// Changes that put a non-finite number into one field of the default spec.
const NON_FINITE: &[SpecChange] = &[
    (|s, x| s.gains.c = x, "gains.c", f64::NAN),
    (|s, x| s.gains.rho = x, "gains.rho", f64::INFINITY),
    (|s, x| s.plant.k = x, "plant.k", f64::INFINITY),
    (|s, x| s.nominal.k = x, "nominal.k", f64::NEG_INFINITY),
    (|s, x| s.plant.b = x, "plant.B", f64::NAN),
    (
        |s, x| {
            s.disturbances = vec![
                DisturbanceSpec::Constant { torque_nm: 1.0 },
                DisturbanceSpec::Step {
                    torque_nm: x,
                    start_s: 1.0,
                },
            ];
        },
        "disturbances[1].torque_nm",
        f64::NAN,
    ),
    (
        |s, x| {
            s.disturbances = vec![DisturbanceSpec::Noise {
                rms_nm: 1.0,
                cutoff_hz: x,
                components: 8,
            }];
        },
        "disturbances[0].cutoff_hz",
        f64::INFINITY,
    ),
    (
        |s, x| {
            s.reference = ReferenceSpec::Sinusoid {
                offset_rad: 0.0,
                amplitude_rad: 0.2,
                frequency_hz: x,
                phase_rad: 0.0,
            };
        },
        "reference.frequency_hz",
        f64::INFINITY,
    ),
    (
        |s, x| s.reference = ReferenceSpec::Gait { period_s: x },
        "reference.period_s",
        f64::NAN,
    ),
    (
        |s, x| *s = fourier_fit(replaced(cycle(16), 3, x), None, 2),
        "reference.values_rad[3]",
        f64::NAN,
    ),
    (|s, x| s.duration_s = x, "duration_s", f64::NAN),
    (|s, x| s.telemetry_hz = x, "telemetry_hz", f64::INFINITY),
    (
        |s, x| s.initial_state.dphi_rad_s = x,
        "initial_state.dphi_rad_s",
        f64::NAN,
    ),
    (
        |s, x| {
            s.solver = SolverSpec::Rk4 { dt_s: Some(x) };
        },
        "solver.dt_s",
        f64::NAN,
    ),
    (
        |s, x| {
            s.solver = SolverSpec::Dopri5 {
                rtol: x,
                atol: 1e-9,
                max_dt_s: None,
            };
        },
        "solver.rtol",
        f64::NAN,
    ),
    (
        |s, x| s.switching = SwitchingSpec::Tanh { eps: x },
        "switching.eps",
        f64::NAN,
    ),
    (
        |s, x| s.metrics.transient_s = x,
        "metrics.transient_s",
        f64::INFINITY,
    ),
];

/// Each case's change to the default spec is refused by `compile`, naming the field and the
/// number.
#[test]
fn non_finite_numbers_are_refused_by_compile() {
    for &(change, field, x) in NON_FINITE {
        let mut spec = ScenarioSpec::default();
        change(&mut spec, x);
        let reason = format!("must be a finite number, got {x}");
        assert_field(&compile_err(&spec), field, &reason, field);
    }
}

// ---------------------------------------------------------------------------------------------
// Range checks
// ---------------------------------------------------------------------------------------------

#[test]
fn zero_and_negative_are_refused_where_positive_is_required() {
    for (section, field, range) in [
        ("gains", "c", "(0, 10000]"),
        ("gains", "k1", "(0, 1000000]"),
        ("gains", "k2", "(0, 1000000]"),
        ("gains", "lambda", "(0, 1000000]"),
        ("plant", "m", "(0, 1000]"),
        ("plant", "d3", "(0, 10]"),
        ("plant", "k", "(0, 1000000000]"),
        ("nominal", "m_s", "(0, 1000]"),
    ] {
        for v in ["0", "-1"] {
            let json = format!(r#"{{"{section}": {{"{field}": {v}}}}}"#);
            assert_compile_err(
                &json,
                &format!("{section}.{field}"),
                &format!("must be in {range}, got {v}"),
            );
        }
    }
    for kind in ["sat", "tanh"] {
        for v in ["0", "-0.1"] {
            assert_compile_err(
                &format!(r#"{{"switching": {{"kind": "{kind}", "eps": {v}}}}}"#),
                "switching.eps",
                &format!("must be in (0, 1000000], got {v}"),
            );
        }
    }
    for (v, shown) in [("0", "0"), ("-1e-6", "-0.000001")] {
        assert_compile_err(
            &format!(r#"{{"solver": {{"kind": "rk4", "dt_s": {v}}}}}"#),
            "solver.dt_s",
            &format!("must be in (0, 0.01], got {shown}"),
        );
    }
    for v in ["0", "-1000"] {
        assert_compile_err(
            &format!(r#"{{"telemetry_hz": {v}}}"#),
            "telemetry_hz",
            &format!("must be in (0, 100000], got {v}"),
        );
    }
    for v in ["0", "-6"] {
        assert_compile_err(
            &format!(r#"{{"duration_s": {v}}}"#),
            "duration_s",
            &format!("must be in (0, 3600], got {v}"),
        );
    }
    // Negative zero is not positive either.
    assert_compile_err(r#"{"duration_s": -0.0}"#, "duration_s", "got -0");
}

/// Fields that may be zero accept it (and refuse just below).
#[test]
fn zero_is_accepted_where_allowed() {
    let sc = compile_json(r#"{"gains": {"rho": 0}, "plant": {"B": 0}}"#);
    assert_eq!(sc.gains.rho, 0.0);
    assert_eq!(sc.plant.b, 0.0);
    assert_compile_err(
        r#"{"gains": {"rho": -1e-3}}"#,
        "gains.rho",
        "must be in [0, 1000000], got -0.001",
    );
    assert_compile_err(r#"{"plant": {"B": -0.5}}"#, "plant.B", "got -0.5");
}

/// Values far outside their ranges.
#[test]
fn absurd_values_are_refused() {
    assert_cases("absurd_values", 6, compile_err_json);
    let long = "x".repeat(201);
    assert_compile_err(
        &format!(r#"{{"name": "{long}"}}"#),
        "name",
        "must be at most 200 characters, got 201",
    );
    let many = vec![r#"{"kind": "constant", "torque_nm": 0}"#; 101].join(",");
    assert_compile_err(
        &format!(r#"{{"disturbances": [{many}]}}"#),
        "disturbances",
        "at most 100 components, got 101",
    );
    // 200 characters is fine, however many bytes they take (JSON Schema's `maxLength`).
    let ok = "é".repeat(200);
    compile_json(&format!(r#"{{"name": "{ok}"}}"#));
}

/// JSON Schema's `integer` is any number without a fraction: `2.0` is the integer 2.
#[test]
fn integer_fields_take_integral_numbers_in_any_notation() {
    let spec = parse_scenario(
        r#"{"seed": 18446744073709551615,
            "reference": {"kind": "fourier_fit", "period_s": 1, "values_rad": [0, 0.1, 0, -0.1, 0],
                          "harmonics": 2.0},
            "disturbances": [{"kind": "noise", "rms_nm": 1, "cutoff_hz": 10, "components": 1e1}]}"#,
    )
    .expect("integral numbers parse");
    assert_eq!(spec.seed, u64::MAX);
    assert!(matches!(
        spec.reference,
        seasim_api::ReferenceSpec::FourierFit { harmonics: 2, .. }
    ));
    assert!(matches!(
        spec.disturbances[0],
        seasim_api::DisturbanceSpec::Noise { components: 10, .. }
    ));
    spec.compile().expect("compiles");
    let spec = parse_scenario(r#"{"seed": 5e2}"#).expect("5e2 is an integer");
    assert_eq!(spec.seed, 500);
}

/// An initial state past its range.
#[test]
fn initial_state_out_of_range_is_refused() {
    assert_cases("initial_state_out_of_range", 4, compile_err_json);
    let sc = compile_json(r#"{"initial_state": {"phi_rad": 0.1, "delta_m": -0.001}}"#);
    assert_eq!(sc.initial_state, [0.1, 0.0, -0.001, 0.0]);
}

// ---------------------------------------------------------------------------------------------
// Limits: duration, steps, telemetry samples
// ---------------------------------------------------------------------------------------------

#[test]
fn too_many_steps_are_refused_on_duration() {
    assert_compile_err(
        r#"{"duration_s": 3600, "solver": {"kind": "rk4", "dt_s": 1e-9}}"#,
        "duration_s",
        "needs 3600000000000 RK4 steps of 1.0000e-9 s, over the limit of 200000000",
    );
    // The longest duration allowed at RK4's automatic step on the paper scenario is also over
    // the limit.
    assert_compile_err(
        r#"{"duration_s": 3600, "solver": {"kind": "rk4"}}"#,
        "duration_s",
        "over the limit of 200000000",
    );
    // The default solver's step count is not known before the run (a run that needs more than
    // `max_steps` ends as `failed`): the same hour compiles under it.
    let sc = compile_json(r#"{"duration_s": 3600}"#);
    assert_eq!(
        sc.chosen_solver(),
        Solver::Rodas5p {
            rtol: 1e-6,
            atol: 1e-9,
            max_dt_s: None
        }
    );
}

#[test]
fn too_many_telemetry_samples_are_refused() {
    assert_compile_err(
        r#"{"duration_s": 3600, "telemetry_hz": 1e4}"#,
        "telemetry_hz",
        "is 36000000 samples, over the limit of 10000000",
    );
    // Exactly at the limit is fine.
    let sc = compile_json(r#"{"duration_s": 1000, "telemetry_hz": 1e4}"#);
    assert_eq!(sc.duration_s * sc.telemetry_hz, 1e7);
}

#[test]
fn tightened_limits_apply() {
    let d = Limits::default();
    assert_eq!(d.max_duration_s, 3600.0);
    assert_eq!(d.max_steps, 200_000_000);
    assert_eq!(d.max_samples, 10_000_000.0);

    let spec = ScenarioSpec::default();
    let short = Limits {
        max_duration_s: 5.0,
        ..d
    };
    assert_field(
        &spec.compile_with(&short, &Memo::new()).unwrap_err(),
        "duration_s",
        "must be in (0, 5], got 6",
        "max_duration_s 5",
    );
    let six = Limits {
        max_duration_s: 6.0,
        ..d
    };
    assert!(spec.compile_with(&six, &Memo::new()).is_ok());

    // The paper scenario takes 882000 steps at RK4's automatic step.
    let rk4 = ScenarioSpec {
        solver: SolverSpec::Rk4 { dt_s: None },
        ..ScenarioSpec::default()
    };
    let few_steps = Limits {
        max_steps: 1000,
        ..d
    };
    assert_field(
        &rk4.compile_with(&few_steps, &Memo::new()).unwrap_err(),
        "duration_s",
        "over the limit of 1000",
        "max_steps 1000",
    );
    // Under the default solver the limit applies as the run goes: the paper's run takes 384
    // steps (accepted and rejected) under it.
    let hundred = Limits {
        max_steps: 100,
        ..d
    };
    let c = spec.compile_with(&hundred, &Memo::new()).unwrap();
    let out = sim_engine::simulate(&c.scenario, &mut ()).unwrap();
    assert!(
        matches!(out.status, sim_engine::Status::StepLimit { .. }),
        "{:?}",
        out.status
    );
    let enough = Limits {
        max_steps: 1_000_000,
        ..d
    };
    let c = spec.compile_with(&enough, &Memo::new()).unwrap();
    assert_eq!(
        c.scenario.max_steps, 1_000_000,
        "the step limit reaches the engine"
    );

    let few_samples = Limits {
        max_samples: 5000.0,
        ..d
    };
    assert_field(
        &spec.compile_with(&few_samples, &Memo::new()).unwrap_err(),
        "telemetry_hz",
        "is 6000 samples, over the limit of 5000",
        "max_samples 5000",
    );
    let exact = Limits {
        max_samples: 6000.0,
        ..d
    };
    assert!(spec.compile_with(&exact, &Memo::new()).is_ok());
}

// ---------------------------------------------------------------------------------------------
// The RK4 stability bound
// ---------------------------------------------------------------------------------------------

#[test]
fn rk4_step_above_the_stability_bound_is_refused() {
    let bound = Scenario::default()
        .stability_bound(Method::Rk4, &Memo::new())
        .dt_max_s;
    assert!(
        5e-6 < bound && bound < 1e-5,
        "precondition: the paper's RK4 bound {bound} lies between 5e-6 and 1e-5 s"
    );
    let e = compile_err_json(r#"{"solver": {"kind": "rk4", "dt_s": 1e-5}}"#);
    assert_field(
        &e,
        "solver.dt_s",
        &format!("1e-5 s is above the RK4 stability bound of {bound:.4e} s"),
        "dt_s 1e-5",
    );
    assert!(e.reason.contains("leave dt_s out"), "{e}");

    let sc = compile_json(r#"{"solver": {"kind": "rk4", "dt_s": 5e-6}}"#);
    assert_eq!(sc.solver, Solver::Rk4 { dt_s: Some(5e-6) });
    assert_eq!(sc.rk4_step(&Memo::new()).unwrap().0, 5e-6);

    // Dopri5 has no fixed step to check.
    compile_json(r#"{"solver": {"kind": "dopri5", "max_dt_s": 1e-3}}"#);
}

// ---------------------------------------------------------------------------------------------
// Fourier fit
// ---------------------------------------------------------------------------------------------

#[test]
fn fourier_fit_errors_are_named() {
    let ramp = |n: usize, step: f64| (0..n).map(|i| step * i as f64).collect::<Vec<_>>();
    // (what is wrong, the spec, the field, the reason)
    let cases = [
        (
            "too few samples",
            fourier_fit(cycle(4), None, 2),
            "reference.values_rad",
            "2 harmonics need at least 5 samples, got 4",
        ),
        (
            "no samples",
            fourier_fit(Vec::new(), None, 1),
            "reference.values_rad",
            "need at least 3 samples, got 0",
        ),
        (
            "0 harmonics",
            fourier_fit(cycle(16), None, 0),
            "reference.harmonics",
            "must be between 1 and 64, got 0",
        ),
        (
            "65 harmonics",
            fourier_fit(cycle(200), None, 65),
            "reference.harmonics",
            "must be between 1 and 64, got 65",
        ),
        (
            "times_s length",
            fourier_fit(cycle(16), Some(ramp(10, 0.1)), 2),
            "reference.times_s",
            "has 10 entries but values_rad has 16",
        ),
        (
            "all samples at one phase",
            fourier_fit(cycle(16), Some(vec![0.3; 16]), 2),
            "reference.times_s",
            "do not determine 2 harmonics (rank 1 of 5)",
        ),
        (
            "a time past the period",
            fourier_fit(cycle(16), Some(replaced(ramp(16, 0.075), 7, 1.3)), 2),
            "reference.times_s[7]",
            "must be in [0, 1.2], got 1.3",
        ),
        (
            "a value past pi",
            fourier_fit(replaced(cycle(16), 5, 4.0), None, 2),
            "reference.values_rad[5]",
            "got 4",
        ),
    ];
    for (what, spec, field, reason) in &cases {
        assert_field(&compile_err(spec), field, reason, what);
    }
}

#[test]
fn fourier_fit_of_the_gait_recovers_it() {
    let c = fourier_fit(cycle(48), None, 2).compile().unwrap();
    let fit = c.fit.expect("a fourier_fit reference reports its fit");
    assert!(fit.residual_max_rad < 1e-12, "{fit:?}");
    let Reference::Fourier(series) = &c.scenario.reference else {
        panic!("a fitted reference is a Fourier series");
    };
    assert_eq!(series, &fit.series);
    assert_eq!(series.period_s, 1.2);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(series.a0, 0.15), "{series:?}");
    assert!(
        close(series.cos[0], 0.3) && close(series.sin[0], 0.05),
        "{series:?}"
    );
    assert!(
        close(series.cos[1], -0.04) && close(series.sin[1], 0.0),
        "{series:?}"
    );
    // Other references report no fit.
    assert!(ScenarioSpec::default().compile().unwrap().fit.is_none());
}

// ---------------------------------------------------------------------------------------------
// Disturbances
// ---------------------------------------------------------------------------------------------

/// Disturbances whose parameters do not fit together or with the reference.
#[test]
fn bad_disturbances_are_refused_with_their_field() {
    assert_cases("bad_disturbances", 6, compile_err_json);
}

/// A periodic disturbance as wide as its period compiles, with the gait's period when it gives
/// none and its own with a step reference; noise takes 1 to 1024 components.
#[test]
fn disturbances_at_the_edges_of_their_ranges_compile() {
    let sc =
        compile_json(r#"{"disturbances": [{"kind": "periodic", "torque_nm": 5, "width_s": 1.2}]}"#);
    assert_eq!(
        sc.disturbance.parts,
        vec![sim_engine::Disturbance::Periodic {
            shape: sim_engine::PulseShape::HalfSine,
            torque_nm: 5.0,
            period_s: 1.2,
            start_s: 0.0,
            width_s: 1.2,
        }]
    );
    let sc = compile_json(
        r#"{"reference": {"kind": "smooth_step", "final_rad": 0.3, "rise_s": 0.5}, "disturbances": [{"kind": "periodic", "torque_nm": 5, "period_s": 0.8, "width_s": 0.1}]}"#,
    );
    assert!(matches!(
        sc.disturbance.parts[0],
        sim_engine::Disturbance::Periodic { period_s: 0.8, .. }
    ));
    for n in [1, 1024] {
        compile_json(&format!(
            r#"{{"disturbances": [{{"kind": "noise", "rms_nm": 1, "cutoff_hz": 20, "components": {n}}}]}}"#
        ));
    }
}

#[test]
fn noise_is_seeded() {
    let with_seed = |seed: u64| {
        let spec = ScenarioSpec {
            seed,
            disturbances: vec![
                DisturbanceSpec::Noise {
                    rms_nm: 0.5,
                    cutoff_hz: 30.0,
                    components: 16,
                },
                DisturbanceSpec::Noise {
                    rms_nm: 0.5,
                    cutoff_hz: 30.0,
                    components: 16,
                },
            ],
            ..ScenarioSpec::default()
        };
        spec.compile().unwrap().scenario.disturbance
    };
    let a = with_seed(1);
    let b = with_seed(2);
    assert_eq!(a, with_seed(1), "the same seed gives the same noise");
    assert_ne!(a, b, "another seed gives other noise");
    assert_ne!(a.parts[0], b.parts[0]);
    assert_ne!(a.parts[1], b.parts[1]);
    // Two identical components of one scenario draw from their own streams.
    assert_ne!(a.parts[0], a.parts[1]);
    // And the signals differ, not just the representation.
    let t = 0.3711;
    assert_ne!(a.eval(t), b.eval(t));
    assert_eq!(a.eval(t), with_seed(1).eval(t));
}

// ---------------------------------------------------------------------------------------------
// Geometry
// ---------------------------------------------------------------------------------------------

/// arm(0) = d6 (d5 cos(alpha) + d4 sin(alpha)) / L(0) is positive for every geometry in range, but
/// tiny d4 and d5 (the pelvis anchor B at the hip) make it vanish.
#[test]
fn a_geometry_without_moment_arm_is_refused() {
    assert_compile_err(
        r#"{"plant": {"d4": 1e-9, "d5": 1e-9}}"#,
        "plant",
        "this geometry gives the SEA no moment arm at phi = 0",
    );
    assert_compile_err(
        r#"{"nominal": {"d1": 0, "d5": 1e-8}}"#,
        "nominal",
        "no moment arm at phi = 0",
    );
    // Table I has an arm of about 8 cm.
    let g = sim_engine::Geometry::new(PlantParams::default());
    assert!((g.arm(0.0) - 0.0803).abs() < 1e-3);
}

// ---------------------------------------------------------------------------------------------
// Good input
// ---------------------------------------------------------------------------------------------

#[test]
fn empty_document_is_the_paper_scenario() {
    let spec = parse_scenario("{}").unwrap();
    assert_eq!(spec, ScenarioSpec::default());
    let c = spec.compile().unwrap();
    assert_eq!(c.scenario, Scenario::default());
    assert!(c.fit.is_none());
}

#[test]
fn partial_objects_keep_the_other_defaults() {
    let spec = parse_scenario(r#"{"gains": {"c": 20}}"#).unwrap();
    assert_eq!(spec.gains.c, 20.0);
    assert_eq!(spec.gains.rho, 3.0);
    assert_eq!(
        spec,
        ScenarioSpec {
            gains: GainsSpec {
                c: 20.0,
                ..GainsSpec::default()
            },
            ..ScenarioSpec::default()
        }
    );
    let sc = spec.compile().unwrap().scenario;
    assert_eq!(
        sc,
        Scenario {
            gains: Gains {
                c: 20.0,
                ..Gains::default()
            },
            ..Scenario::default()
        }
    );
    assert_eq!(sc.gains.rho, 3.0);

    // Tagged sections with defaulted fields.
    let sc = compile_json(r#"{"reference": {"kind": "gait"}}"#);
    assert_eq!(sc, Scenario::default());
    let sc = compile_json(r#"{"reference": {"kind": "gait", "period_s": 1.0}}"#);
    let Reference::Fourier(f) = &sc.reference else {
        panic!("the gait is a Fourier series")
    };
    assert_eq!(f.period_s, 1.0);
    let Reference::Fourier(paper) = Reference::default_gait() else {
        unreachable!()
    };
    assert_eq!((f.a0, &f.cos, &f.sin), (paper.a0, &paper.cos, &paper.sin));

    let spec = parse_scenario(r#"{"solver": {"kind": "dopri5"}}"#).unwrap();
    assert_eq!(
        spec.solver,
        SolverSpec::Dopri5 {
            rtol: 1e-6,
            atol: 1e-9,
            max_dt_s: None
        }
    );
    let spec = parse_scenario(
        r#"{"disturbances": [
            {"kind": "pulse", "torque_nm": 1, "start_s": 1, "width_s": 0.1},
            {"kind": "periodic", "torque_nm": 1, "width_s": 0.1},
            {"kind": "noise", "rms_nm": 1, "cutoff_hz": 10}
        ]}"#,
    )
    .unwrap();
    assert!(matches!(
        spec.disturbances[0],
        DisturbanceSpec::Pulse {
            shape: ShapeSpec::Rect,
            ..
        }
    ));
    assert!(matches!(
        spec.disturbances[1],
        DisturbanceSpec::Periodic {
            shape: ShapeSpec::HalfSine,
            period_s: None,
            start_s: 0.0,
            ..
        }
    ));
    assert!(matches!(
        spec.disturbances[2],
        DisturbanceSpec::Noise { components: 32, .. }
    ));
}

#[test]
fn plant_override_leaves_nominal_at_table_one() {
    let sc = compile_json(r#"{"plant": {"k": 30000, "m": 2.5, "B": 0.7}}"#);
    assert_eq!(sc.nominal, PlantParams::default());
    assert_eq!(
        sc.plant,
        PlantParams {
            k: 30_000.0,
            m: 2.5,
            b: 0.7,
            ..PlantParams::default()
        }
    );
    assert_eq!(
        sc,
        Scenario {
            plant: sc.plant,
            ..Scenario::default()
        }
    );
    // And the other way round.
    let sc = compile_json(r#"{"nominal": {"m_s": 2.2}}"#);
    assert_eq!(sc.plant, PlantParams::default());
    assert_eq!(sc.nominal.m_s, 2.2);
}

/// Each switching law and the engine form it compiles to.
const SWITCHING_LAWS: &[(&str, Switching)] = &[
    ("{}", Switching::Sign),
    (
        r#"{"switching": {"kind": "sat", "eps": 0.05}}"#,
        Switching::Sat { eps: 0.05 },
    ),
    (
        r#"{"switching": {"kind": "tanh", "eps": 0.2}}"#,
        Switching::Tanh { eps: 0.2 },
    ),
];

#[test]
fn switching_variants_compile_to_their_engine_form() {
    for &(json, switching) in SWITCHING_LAWS {
        assert_eq!(compile_json(json).switching, switching, "{json}");
    }
}

/// [`cycle`] rounded to 3 decimals: numbers with short decimal forms.
fn cycle_3dp(n: usize) -> Vec<f64> {
    cycle(n)
        .into_iter()
        .map(|v| (v * 1000.0).round() / 1000.0)
        .collect()
}

/// Scenarios that together use every variant of every tagged section.
fn every_variant() -> Vec<ScenarioSpec> {
    let all_disturbances = vec![
        DisturbanceSpec::Constant { torque_nm: 0.1 },
        DisturbanceSpec::Step {
            torque_nm: -0.2,
            start_s: 1.5,
        },
        DisturbanceSpec::Pulse {
            shape: ShapeSpec::Rect,
            torque_nm: 1.0,
            start_s: 2.0,
            width_s: 0.05,
        },
        DisturbanceSpec::Pulse {
            shape: ShapeSpec::HalfSine,
            torque_nm: -1.0,
            start_s: 3.0,
            width_s: 0.05,
        },
        DisturbanceSpec::Periodic {
            shape: ShapeSpec::HalfSine,
            torque_nm: 2.0,
            period_s: None,
            start_s: 0.1,
            width_s: 0.08,
        },
        DisturbanceSpec::Periodic {
            shape: ShapeSpec::Rect,
            torque_nm: 0.5,
            period_s: Some(0.7),
            start_s: 0.0,
            width_s: 0.02,
        },
        DisturbanceSpec::Sinusoid {
            amplitude_nm: 0.3,
            frequency_hz: 2.5,
            phase_rad: 0.25,
        },
        DisturbanceSpec::Noise {
            rms_nm: 0.1,
            cutoff_hz: 40.0,
            components: 7,
        },
    ];
    let first = ScenarioSpec {
        name: Some("every variant \u{e9} \"quoted\"".into()),
        duration_s: 2.5,
        controller: ControllerSpec::Smc {},
        gains: GainsSpec {
            set: GainSet::Paper,
            c: 12.0,
            rho: 2.5,
            k1: 1.5,
            k2: 4.0,
            lambda: 0.9,
        },
        switching: SwitchingSpec::Sat { eps: 0.05 },
        reference: ReferenceSpec::Gait { period_s: 1.1 },
        disturbances: all_disturbances.clone(),
        plant: ParamsSpec {
            k: 21_000.0,
            m: 2.1,
            ..ParamsSpec::default()
        },
        nominal: ParamsSpec {
            b: 0.45,
            ..ParamsSpec::default()
        },
        initial_state: InitialStateSpec {
            phi_rad: 0.1,
            dphi_rad_s: -0.2,
            delta_m: 1e-4,
            ddelta_m_s: 0.0,
        },
        solver: SolverSpec::Rk4 { dt_s: Some(5e-6) },
        telemetry_hz: 500.0,
        metrics: MetricsSpec {
            transient_s: 0.5,
            settle_band_rad: 0.01,
            rel_floor_rad: 0.1,
        },
        seed: u64::MAX,
        sampling: Some(SamplingSpec {
            period_s: 2e-3,
            sensor_noise: SensorNoiseSpec {
                phi_rad: 1e-4,
                dphi_rad_s: 0.05,
                delta_m: 1e-6,
                ddelta_m_s: 1e-3,
            },
        }),
    };
    vec![
        first.clone(),
        ScenarioSpec {
            name: None,
            sampling: None,
            controller: ControllerSpec::Pid {
                kp: 6.0,
                ki: 10.0,
                kd: 0.3,
                kp_delta: 7e4,
                kd_delta: 400.0,
                integral_limit_nm: 0.5,
            },
            switching: SwitchingSpec::Tanh { eps: 0.1 },
            reference: ReferenceSpec::Sinusoid {
                offset_rad: 0.1,
                amplitude_rad: 0.3,
                frequency_hz: 0.8,
                phase_rad: -0.4,
            },
            solver: SolverSpec::Rk4 { dt_s: None },
            seed: 0,
            ..first.clone()
        },
        ScenarioSpec {
            switching: SwitchingSpec::Sign {},
            reference: ReferenceSpec::SmoothStep {
                initial_rad: 0.0,
                final_rad: 0.4,
                start_s: 0.5,
                rise_s: 0.8,
            },
            disturbances: all_disturbances
                .iter()
                .filter(|d| !matches!(d, DisturbanceSpec::Periodic { period_s: None, .. }))
                .cloned()
                .collect(),
            solver: SolverSpec::Dopri5 {
                rtol: 1e-7,
                atol: 1e-10,
                max_dt_s: Some(1e-3),
            },
            ..first.clone()
        },
        ScenarioSpec {
            reference: ReferenceSpec::FourierFit {
                period_s: 1.2,
                values_rad: cycle_3dp(24),
                times_s: Some((0..24).map(|i| f64::from(i) / 20.0).collect()),
                harmonics: 3,
            },
            solver: SolverSpec::Dopri5 {
                rtol: 1e-6,
                atol: 1e-9,
                max_dt_s: None,
            },
            ..first.clone()
        },
        ScenarioSpec {
            reference: ReferenceSpec::FourierFit {
                period_s: 1.2,
                values_rad: cycle_3dp(24),
                times_s: None,
                harmonics: 2,
            },
            ..first
        },
        ScenarioSpec::default(),
    ]
}

#[test]
fn serialize_then_parse_round_trips_every_variant() {
    for spec in every_variant() {
        spec.compile()
            .unwrap_or_else(|e| panic!("the round-trip scenario should be valid: {e}\n{spec:?}"));
        let compact = serde_json::to_string(&spec).unwrap();
        assert_eq!(parse_scenario(&compact).unwrap(), spec, "{compact}");
        let pretty = serde_json::to_string_pretty(&spec).unwrap();
        assert_eq!(parse_scenario(&pretty).unwrap(), spec, "{pretty}");
        // And the parsed copy compiles to the same engine scenario.
        assert_eq!(
            parse_scenario(&compact).unwrap().compile().unwrap(),
            spec.compile().unwrap()
        );
    }
}

#[test]
fn serialized_form_uses_the_wire_names() {
    let v: serde_json::Value = serde_json::to_value(ScenarioSpec::default()).unwrap();
    assert_eq!(v["plant"]["B"], 0.5);
    assert!(v["plant"].get("b").is_none());
    assert_eq!(v["switching"], serde_json::json!({"kind": "sign"}));
    assert_eq!(
        v["solver"],
        serde_json::json!({"kind": "auto", "rtol": 1e-6, "atol": 1e-9})
    );
    assert_eq!(
        v["reference"],
        serde_json::json!({"kind": "gait", "period_s": 1.2})
    );
    assert!(v.get("name").is_none(), "no name, no key");
    assert_eq!(v["seed"], 0);
}

/// Any finite f64 survives serialize -> parse bit for bit (the same scenario and seed must give
/// bit-identical results, also after a trip through JSON).
#[test]
fn arbitrary_f64_values_round_trip_exactly() {
    let x = 0.414_807_621_135_331_65_f64;
    assert_eq!(x.to_string(), "0.41480762113533165");
    let spec = parse_scenario(&format!(r#"{{"duration_s": {x}}}"#)).unwrap();
    assert_eq!(
        spec.duration_s.to_bits(),
        x.to_bits(),
        "{} != {x}",
        spec.duration_s
    );

    let spec = ScenarioSpec {
        reference: ReferenceSpec::FourierFit {
            period_s: 1.2,
            values_rad: cycle(24),
            times_s: Some((0..24).map(|i| 0.05 * f64::from(i)).collect()),
            harmonics: 3,
        },
        ..ScenarioSpec::default()
    };
    let json = serde_json::to_string(&spec).unwrap();
    assert_eq!(parse_scenario(&json).unwrap(), spec, "{json}");
}

/// A nominal model extreme enough to overflow the closed loop's matrix (found by schemathesis:
/// validating it never returned) is refused at once, naming `nominal`.
#[test]
fn an_overflowing_nominal_model_is_refused_at_once() {
    let json = r#"{"duration_s": 1409.8, "nominal": {"k": 446932039.6, "d2": 2.107,
        "d4": 7.295e-68, "m_s": 1.175494351e-38, "B": 9486.2, "d3": 3.204e-298, "d5": 5.959,
        "g": 2.2250738585072014e-308, "m": 992.06, "d1": 2.75},
        "gains": {"rho": 996939.9, "k2": 387888.1, "c": 1.9, "lambda": 662210.1, "k1": 730268.6},
        "solver": {"kind": "rk4"}}"#;
    assert_compile_err(json, "nominal", "no stable RK4 step");
    // The default solver needs no step bound before the run: the run itself ends at once.
    let auto = json.replace(r#""solver": {"kind": "rk4"}"#, r#""seed": 0"#);
    let sc = compile_json(&auto);
    let out = sim_engine::simulate(&sc, &mut ()).unwrap();
    assert!(
        matches!(out.status, sim_engine::Status::Diverged { at_s, .. } if at_s < 1e-3),
        "{:?} after {} steps",
        out.status,
        out.stats.steps
    );
}

// ---------------------------------------------------------------------------------------------
// The sampled controller
// ---------------------------------------------------------------------------------------------

#[test]
fn sampling_compiles_to_the_engine_sampling_with_the_scenario_seed() {
    let spec = parse_scenario(
        r#"{"seed": 9, "sampling": {"period_s": 0.001,
            "sensor_noise": {"phi_rad": 1e-4, "ddelta_m_s": 2e-3}}}"#,
    )
    .unwrap();
    let sc = spec.compile().unwrap().scenario;
    let s = sc.sampling.unwrap();
    assert_eq!(s.period_s, 0.001);
    assert_eq!(s.seed, 9);
    assert_eq!(s.sensor_noise.phi_rad, 1e-4);
    assert_eq!(s.sensor_noise.dphi_rad_s, 0.0);
    assert_eq!(s.sensor_noise.ddelta_m_s, 2e-3);
    // Without noise the field may be left out; without `sampling` the controller is continuous.
    let plain = parse_scenario(r#"{"sampling": {"period_s": 0.002}}"#).unwrap();
    assert_eq!(
        plain
            .compile()
            .unwrap()
            .scenario
            .sampling
            .unwrap()
            .sensor_noise,
        sim_engine::sampling::SensorNoise::default()
    );
    assert!(
        ScenarioSpec::default()
            .compile()
            .unwrap()
            .scenario
            .sampling
            .is_none()
    );
    // It round-trips.
    let back: ScenarioSpec = serde_json::from_str(&serde_json::to_string(&spec).unwrap()).unwrap();
    assert_eq!(back, spec);
}

/// Bad `sampling` sections, refused by the parser or by `compile`.
#[test]
fn bad_sampling_input_is_refused_with_its_field() {
    assert_cases("bad_sampling", 12, refusal);
}

#[test]
fn a_sampled_run_with_more_periods_than_steps_is_refused() {
    let json = r#"{"duration_s": 100, "sampling": {"period_s": 1e-7}}"#;
    let spec = parse_scenario(json).unwrap();
    let limits = Limits {
        max_steps: 1_000_000,
        ..Limits::default()
    };
    let e = spec.compile_with(&limits, &Memo::new()).unwrap_err();
    assert_field(&e, "sampling.period_s", "controller periods", json);
    // The same with Dormand-Prince between samples.
    let json =
        r#"{"duration_s": 100, "sampling": {"period_s": 1e-7}, "solver": {"kind": "dopri5"}}"#;
    let e = parse_scenario(json)
        .unwrap()
        .compile_with(&limits, &Memo::new())
        .unwrap_err();
    assert_field(&e, "sampling.period_s", "controller periods", json);
    // A sampled run's RK4 step is bounded by the plant alone, far above the closed loop's bound.
    let ok = r#"{"sampling": {"period_s": 1e-3}, "solver": {"kind": "rk4", "dt_s": 1e-4}}"#;
    parse_scenario(ok).unwrap().compile().unwrap();
    // A stiffer spring (100 times Table I's) brings the plant's bound under the table's 0.01 s.
    let stiff = r#"{"plant": {"k": 2e6}, "sampling": {"period_s": 1e-2},
        "solver": {"kind": "rk4", "dt_s": 5e-3}}"#;
    let e = compile_err_json(stiff);
    assert_field(&e, "solver.dt_s", "plant alone", stiff);
}

#[test]
fn the_digital_gain_set_fills_the_gains_left_out() {
    // (document, the gains it compiles to)
    let cases = [
        (r#"{"gains": {"set": "digital"}}"#, Gains::digital()),
        (
            r#"{"gains": {"set": "digital", "k1": 50}}"#,
            Gains {
                k1: 50.0,
                ..Gains::digital()
            },
        ),
        (
            r#"{"gains": {"set": "paper", "rho": 4}}"#,
            Gains {
                rho: 4.0,
                ..Gains::default()
            },
        ),
        (r#"{"gains": {}}"#, Gains::default()),
    ];
    for (json, gains) in cases {
        assert_eq!(compile_json(json).gains, gains, "{json}");
    }
    // The set is written back with the resolved gains, and reads back the same.
    let spec = parse_scenario(r#"{"gains": {"set": "digital", "c": 80}}"#).unwrap();
    let text = serde_json::to_string(&spec.gains).unwrap();
    assert_eq!(
        text,
        r#"{"set":"digital","c":80.0,"rho":10.0,"k1":30.0,"k2":300.0,"lambda":3e-7}"#
    );
    assert_eq!(
        serde_json::from_str::<GainsSpec>(&text).unwrap(),
        spec.gains
    );
}

/// Bad `gains` sections, refused by the parser.
#[test]
fn bad_gains_are_refused_with_their_field() {
    assert_cases("bad_gains", 4, parse_err);
    // A gain given is checked whatever the set.
    assert_compile_err(
        r#"{"gains": {"set": "digital", "lambda": 0}}"#,
        "gains.lambda",
        "must be in (0,",
    );
}

#[test]
fn the_pid_controller_compiles_with_its_defaults_and_overrides() {
    // (document, the control law it compiles to)
    let cases = [
        ("{}", Law::Smc),
        (r#"{"controller": {"kind": "smc"}}"#, Law::Smc),
        (
            r#"{"controller": {"kind": "pid"}}"#,
            Law::Pid(PidGains::default()),
        ),
        (
            r#"{"controller": {"kind": "pid", "kp": 8, "integral_limit_nm": 0}}"#,
            Law::Pid(PidGains {
                kp: 8.0,
                integral_limit_nm: 0.0,
                ..PidGains::default()
            }),
        ),
    ];
    for (json, law) in cases {
        assert_eq!(compile_json(json).law, law, "{json}");
    }
    // Usable with sampling; written back with every gain, and read back the same.
    let spec = parse_scenario(
        r#"{"controller": {"kind": "pid", "kd": 0.5}, "sampling": {"period_s": 1e-3}}"#,
    )
    .unwrap();
    assert!(spec.compile().unwrap().scenario.sampling.is_some());
    let text = serde_json::to_string(&spec).unwrap();
    assert!(
        text.contains(r#""controller":{"kind":"pid","kp":5.0,"ki":15.0,"kd":0.5"#),
        "{text}"
    );
    assert_eq!(parse_scenario(&text).unwrap(), spec);
    // The default controller is left out when written.
    assert!(
        !serde_json::to_string(&ScenarioSpec::default())
            .unwrap()
            .contains("controller")
    );
}

/// Bad `controller` sections, refused by the parser or by `compile`.
#[test]
fn bad_controller_input_is_refused_with_its_field() {
    assert_cases("bad_controllers", 12, refusal);
}

#[test]
fn the_electromechanical_plant_compiles_with_its_motor() {
    assert_eq!(compile_json("{}").motor, None);
    let em = compile_json(r#"{"plant": {"kind": "electromechanical"}}"#);
    assert_eq!(em.motor, Some(sim_engine::plant::MotorParams::default()));
    let tuned = compile_json(
        r#"{"plant": {"kind": "electromechanical", "m": 2.4, "motor": {"l_h": 1e-4, "v_max": 24}}}"#,
    );
    let m = tuned.motor.unwrap();
    assert_eq!((m.l_h, m.v_max, m.r_ohm), (1e-4, Some(24.0), 5.56));
    assert_eq!(tuned.plant.m, 2.4);
    // Round trip; the reduced plant writes neither field.
    let spec = parse_scenario(r#"{"plant": {"kind": "electromechanical", "motor": {"eta": 0.9}}}"#)
        .unwrap();
    let text = serde_json::to_string(&spec).unwrap();
    assert_eq!(parse_scenario(&text).unwrap(), spec);
    let plain = serde_json::to_string(&ScenarioSpec::default()).unwrap();
    assert!(
        !plain.contains("kind\":\"reduced") && !plain.contains("motor"),
        "{plain}"
    );
}

#[test]
fn the_metric_keys_are_the_metrics_a_run_reports() {
    // A run on the electromechanical plant reports every metric a table can be sorted by; one
    // on the reduced plant every one but the motor's four.
    let run = |json: &str| {
        let c = parse_scenario(json).unwrap().compile().unwrap();
        let out = sim_engine::simulate(&c.scenario, &mut ()).unwrap();
        let r = seasim_api::RunResult::from_outcome(&out, c.fit.as_ref());
        let v = serde_json::to_value(r.metrics).unwrap();
        let mut keys: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        keys.sort();
        keys
    };
    let mut all: Vec<String> = seasim_api::METRIC_KEYS
        .iter()
        .map(std::string::ToString::to_string)
        .collect();
    all.sort();
    let em = r#"{"duration_s": 0.05, "plant": {"kind": "electromechanical"},
        "controller": {"kind": "pid"}, "sampling": {"period_s": 1e-3},
        "metrics": {"transient_s": 0.01}}"#;
    assert_eq!(run(em), all);
    let motor = [
        "peak_abs_v_in_v",
        "rms_v_in_v",
        "peak_abs_current_a",
        "rms_current_a",
    ];
    all.retain(|k| !motor.contains(&k.as_str()));
    assert_eq!(
        run(r#"{"duration_s": 0.05, "metrics": {"transient_s": 0.01}}"#),
        all
    );
}

/// Bad electromechanical plants and motors, refused by the parser or by `compile`.
#[test]
fn bad_electromechanical_input_is_refused_with_its_field() {
    assert_cases("bad_electromechanical", 10, refusal);
}
