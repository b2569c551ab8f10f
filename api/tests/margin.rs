//! A margin request as the server reads it: each run's scenario is the engine's scaled
//! disturbance, `max_scale` stays where a job accepts the scaled amplitude, and bad criteria are
//! refused by name.

use seasim_api::Limits;
use seasim_api::margin::parse_margin;
use serde_json::json;

fn request(disturbances: serde_json::Value, criterion: serde_json::Value) -> String {
    json!({"scenario": {"duration_s": 1.0, "disturbances": disturbances}, "criterion": criterion})
        .to_string()
}

#[test]
fn each_runs_scenario_is_the_engines_scaled_disturbance() {
    let kinds = json!([
        {"kind": "constant", "torque_nm": 0.7},
        {"kind": "step", "torque_nm": -1.3, "start_s": 0.2},
        {"kind": "pulse", "torque_nm": 2.0, "start_s": 0.1, "width_s": 0.05},
        {"kind": "periodic", "torque_nm": 1.1, "period_s": 0.5, "width_s": 0.02},
        {"kind": "sinusoid", "amplitude_nm": 0.9, "frequency_hz": 3.0},
        {"kind": "noise", "rms_nm": 0.4, "cutoff_hz": 20.0}
    ]);
    for i in 0..6 {
        let text = request(
            kinds.clone(),
            json!({"disturbance": i, "tolerance_rad": 0.02}),
        );
        let plan = parse_margin(&text)
            .expect("parses")
            .plan(&Limits::default())
            .expect("valid");
        let base = plan.scenario.compile().expect("compiles").scenario;
        for k in [0.0, 0.5, 3.0, 250.0] {
            let run = plan.scenario_at(k).compile().expect("compiles").scenario;
            let engine = sim_engine::margin::with_scaled(&base, i, k).expect("index");
            let t: Vec<f64> = (0..200).map(|n| f64::from(n) * 5e-3).collect();
            let wire: Vec<f64> = t.iter().map(|&t| run.disturbance.eval(t)).collect();
            let eng: Vec<f64> = t.iter().map(|&t| engine.disturbance.eval(t)).collect();
            for (a, b) in wire.iter().zip(&eng) {
                // The noise's amplitude is RMS times a factor, multiplied in another order.
                assert!(
                    (a - b).abs() <= 1e-15 * b.abs().max(1.0),
                    "disturbance {i} at {k}: {a} vs {b}"
                );
            }
            if i != 5 {
                assert_eq!(wire, eng, "disturbance {i} at scale {k}: the same numbers");
            }
        }
    }
}

#[test]
fn max_scale_stops_where_the_amplitude_reaches_its_bound() {
    let text = request(
        json!([{"kind": "constant", "torque_nm": 50.0}]),
        json!({"disturbance": 0, "tolerance_rad": 0.02, "max_scale": 1000}),
    );
    let plan = parse_margin(&text)
        .expect("parses")
        .plan(&Limits::default())
        .expect("valid");
    assert_eq!(plan.criterion.max_scale, 200.0);
    // The largest run a search makes is a scenario a job accepts.
    plan.scenario_at(plan.criterion.max_scale)
        .compile()
        .expect("the largest scale compiles");
    let text = request(
        json!([{"kind": "constant", "torque_nm": 0.5}]),
        json!({"disturbance": 0, "tolerance_rad": 0.02, "max_scale": 1000}),
    );
    let plan = parse_margin(&text)
        .expect("parses")
        .plan(&Limits::default())
        .expect("valid");
    assert_eq!(plan.criterion.max_scale, 1000.0);
    // The stored form reads back to the same plan.
    let stored = serde_json::to_string(&plan.request()).expect("json");
    let back = parse_margin(&stored)
        .expect("parses")
        .checked()
        .expect("valid");
    assert_eq!(back, plan);
}

#[test]
fn bad_criteria_are_refused_naming_the_field() {
    let one = json!([{"kind": "constant", "torque_nm": 1.0}]);
    for (criterion, field) in [
        (
            json!({"disturbance": 1, "tolerance_rad": 0.02}),
            "criterion.disturbance",
        ),
        (
            json!({"disturbance": 0, "tolerance_rad": -1}),
            "criterion.tolerance_rad",
        ),
        (
            json!({"disturbance": 0, "tolerance_rad": 0.02, "rel_tol": 0}),
            "criterion.rel_tol",
        ),
        (
            json!({"disturbance": 0, "tolerance_rad": 0.02, "max_scale": 1e7}),
            "criterion.max_scale",
        ),
    ] {
        let e = parse_margin(&request(one.clone(), criterion))
            .expect("parses")
            .plan(&Limits::default())
            .expect_err("refused");
        assert_eq!(e.field, field, "{e}");
    }
    let zero = json!([{"kind": "step", "torque_nm": 0.0, "start_s": 0.1}]);
    let e = parse_margin(&request(
        zero,
        json!({"disturbance": 0, "tolerance_rad": 0.02}),
    ))
    .expect("parses")
    .plan(&Limits::default())
    .expect_err("refused");
    assert_eq!(e.field, "criterion.disturbance");
    assert!(e.reason.contains("amplitude of 0"), "{e}");
    let e = parse_margin(
        r#"{"criterion": {"disturbance": 0, "tolerance_rad": 1}, "scenario": {"gains": {"q": 1}}}"#,
    )
    .expect("the request's own shape is right")
    .plan(&Limits::default())
    .expect_err("refused");
    assert_eq!(e.field, "scenario.gains.q");
}
