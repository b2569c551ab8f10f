//! Results kept bit for bit: a dozen scenarios that together use every solver, plant, controller,
//! switching function, reference kind, digital controller and disturbance kind, each run as
//! `seasim run` runs it, compared with the result JSON and the SHA-256 of the telemetry stored in
//! `tests/golden/results.json`. A restructuring of the engine, the wire types or the server
//! must leave these unchanged; a change that means to change a result says so by re-blessing
//! (`SEASIM_BLESS=1 cargo test -p seasim-api --test golden`) in the same commit.

use serde_json::{Map, Value, json};
use sha2::{Digest, Sha256};
use sim_engine::{Recorder, simulate};
use std::fmt::Write as _;

/// Name and scenario.
const SCENARIOS: [(&str, &str); 14] = [
    (
        "default",
        r#"{"duration_s": 1.5, "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "rk4_smooth_step_sat",
        r#"{"duration_s": 1.2, "solver": {"kind": "rk4"}, "switching": {"kind": "sat", "eps": 0.05},
            "reference": {"kind": "smooth_step", "initial_rad": 0.0, "final_rad": 0.3, "start_s": 0.1, "rise_s": 0.4},
            "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "dopri5_sinusoid_tanh",
        r#"{"duration_s": 1.5, "solver": {"kind": "dopri5"}, "switching": {"kind": "tanh", "eps": 0.05},
            "reference": {"kind": "sinusoid", "offset_rad": 0.1, "amplitude_rad": 0.2, "frequency_hz": 0.8, "phase_rad": 0.3},
            "disturbances": [{"kind": "sinusoid", "amplitude_nm": 0.2, "frequency_hz": 3, "phase_rad": 0}],
            "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "rodas5p_fourier_heel_strikes",
        r#"{"duration_s": 1.5, "solver": {"kind": "rodas5p"},
            "reference": {"kind": "fourier_fit", "period_s": 1.2, "harmonics": 3,
                          "values_rad": [0.1, 0.25, 0.4, 0.3, 0.1, -0.1, -0.15, -0.05]},
            "disturbances": [{"kind": "constant", "torque_nm": 0.05},
                             {"kind": "periodic", "shape": "half_sine", "torque_nm": 0.5, "start_s": 0.3, "width_s": 0.03}],
            "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "digital_1khz_noise",
        r#"{"duration_s": 1.5, "gains": {"set": "digital"}, "seed": 7,
            "sampling": {"period_s": 1e-3, "sensor_noise": {"phi_rad": 1e-4, "dphi_rad_s": 0.05, "delta_m": 1e-6, "ddelta_m_s": 1e-3}},
            "disturbances": [{"kind": "noise", "rms_nm": 0.05, "cutoff_hz": 20}],
            "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "digital_1khz_rk4_between_samples",
        r#"{"duration_s": 1.2, "gains": {"set": "digital"}, "solver": {"kind": "rk4"},
            "sampling": {"period_s": 1e-3}, "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "digital_1khz_dopri5_between_samples",
        r#"{"duration_s": 1.2, "gains": {"set": "digital"}, "solver": {"kind": "dopri5"},
            "sampling": {"period_s": 1e-3}, "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "pid_continuous",
        r#"{"duration_s": 1.5, "controller": {"kind": "pid"}, "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "pid_1khz",
        r#"{"duration_s": 1.5, "controller": {"kind": "pid"}, "sampling": {"period_s": 1e-3},
            "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "electromechanical_1khz_v_max",
        r#"{"duration_s": 1.5, "gains": {"set": "digital"}, "sampling": {"period_s": 1e-3},
            "plant": {"kind": "electromechanical", "motor": {"v_max": 24}}, "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "electromechanical_continuous",
        r#"{"duration_s": 1.0, "gains": {"set": "digital"}, "plant": {"kind": "electromechanical"},
            "metrics": {"transient_s": 0.5}}"#,
    ),
    (
        "rk4_mismatch_step_pulse",
        r#"{"duration_s": 1.2, "solver": {"kind": "rk4"}, "plant": {"B": 0.6, "m": 2.4},
            "disturbances": [{"kind": "step", "torque_nm": 0.1, "start_s": 0.6},
                             {"kind": "pulse", "shape": "rect", "torque_nm": 0.3, "start_s": 0.8, "width_s": 0.05}],
            "metrics": {"transient_s": 0.5}}"#,
    ),
    ("diverges", r#"{"duration_s": 0.2, "plant": {"k": 60000}}"#),
    ("empty_window", r#"{"duration_s": 0.5}"#),
];

/// The result JSON and the telemetry's digest of one scenario.
fn run(scenario: &str) -> Value {
    let spec = seasim_api::parse_scenario(scenario).expect("parses");
    let c = spec.compile().expect("compiles");
    let mut rec = Recorder::default();
    let out = simulate(&c.scenario, &mut rec).expect("runs");
    let result = seasim_api::RunResult::from_outcome(&out, c.fit.as_ref());
    let mut h = Sha256::new();
    for s in &rec.samples {
        let motor = s.motor.map(|m| [m.v_in, m.current_a]);
        for v in s.fields().iter().chain(motor.iter().flatten()) {
            h.update(v.to_bits().to_le_bytes());
        }
    }
    let digest = h.finalize().iter().fold(String::new(), |mut hex, b| {
        let _ = write!(hex, "{b:02x}");
        hex
    });
    json!({
        "result": serde_json::to_value(&result).expect("json"),
        "samples": rec.samples.len(),
        "trace_sha256": digest,
    })
}

#[test]
fn results_are_bit_identical_to_the_blessed_ones() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/results.json");
    let now: Map<String, Value> = SCENARIOS
        .iter()
        .map(|(name, sc)| (name.to_string(), run(sc)))
        .collect();
    if std::env::var("SEASIM_BLESS").is_ok_and(|v| v == "1") {
        let text = serde_json::to_string_pretty(&now).expect("json") + "\n";
        std::fs::write(&path, text).expect("write the blessed results");
        eprintln!("blessed {}", path.display());
        return;
    }
    let blessed: Map<String, Value> =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("the blessed results"))
            .expect("json");
    assert_eq!(
        blessed.keys().collect::<Vec<_>>(),
        now.keys().collect::<Vec<_>>(),
        "the scenarios"
    );
    for (name, v) in &now {
        // serde_json parses floats exactly (float_roundtrip): equal values are equal bits.
        assert_eq!(&blessed[name], v, "{name} differs from its blessed result");
    }
}

/// The set covers what it says it does.
#[test]
fn the_scenarios_cover_every_solver_plant_controller_and_disturbance() {
    let all: String = SCENARIOS.iter().map(|(_, s)| *s).collect();
    for kind in [
        "rk4",
        "dopri5",
        "rodas5p",
        "electromechanical",
        "pid",
        "sampling",
        "sat",
        "tanh",
        "smooth_step",
        "sinusoid",
        "fourier_fit",
        "constant",
        "step",
        "pulse",
        "periodic",
        "noise",
    ] {
        assert!(all.contains(&format!("\"{kind}\"")), "{kind}");
    }
    let ran: Vec<Value> = SCENARIOS.iter().map(|(_, s)| run(s)).collect();
    let kinds: Vec<&str> = ran
        .iter()
        .filter_map(|v| v["result"]["solver"]["kind"].as_str())
        .collect();
    for solver in ["rk4", "dopri5", "rodas5p"] {
        assert!(kinds.contains(&solver), "{solver} ran: {kinds:?}");
    }
    let statuses: Vec<&str> = ran
        .iter()
        .filter_map(|v| v["result"]["status"].as_str())
        .collect();
    assert!(statuses.contains(&"diverged") && statuses.contains(&"succeeded"));
}
