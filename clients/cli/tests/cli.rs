//! The `seasim` binary end to end: `run` (file, stdin, default, trace, exit codes) and `bench`.

#![allow(clippy::unwrap_used)] // Tests: a failed unwrap is a failed test.

use serde_json::Value;
use std::io::Write;
use std::os::unix::process::ExitStatusExt as _;
use std::path::Path;
use std::process::{Command, Output, Stdio};

mod common;

use common::{BIN, assert_exit, text};

use seasim_api::{METRIC_KEYS, MOTOR_METRIC_KEYS};

fn seasim(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run seasim")
}

fn seasim_stdin(args: &[&str], input: &str) -> Output {
    let mut child = Command::new(BIN)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn seasim");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(input.as_bytes())
        .expect("write stdin");
    child.wait_with_output().expect("wait for seasim")
}

/// A successful command's stdout as JSON.
#[track_caller]
fn json_out(out: &Output) -> Value {
    assert_exit(out, 0);
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {}", text(&out.stdout)))
}

fn write_file(dir: &Path, name: &str, content: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, content).expect("write scenario file");
    p.to_str().expect("UTF-8 path").to_string()
}

#[test]
fn run_without_file_is_the_empty_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let empty = write_file(dir.path(), "empty.json", "{}");
    let default = seasim(&["run"]);
    let from_file = seasim(&["run", &empty]);
    assert_exit(&default, 0);
    assert_exit(&from_file, 0);
    assert_eq!(
        text(&default.stdout),
        text(&from_file.stdout),
        "`seasim run` and `seasim run {{}}` print the same bytes"
    );
    assert!(default.stderr.is_empty(), "{}", text(&default.stderr));
    assert!(text(&default.stdout).ends_with("}\n"), "one JSON line");
    assert_eq!(
        text(&default.stdout).lines().count(),
        1,
        "compact by default"
    );

    let v = json_out(&default);
    assert_eq!(v["status"], "succeeded");
    assert!(v.get("message").is_none(), "no message on success: {v}");
    assert!(v.get("diverged_at_s").is_none(), "{v}");
    assert_eq!(v["end_time_s"], 6.0);
    let m = v["metrics"].as_object().expect("metrics object");
    // Every metric but the motor's, which the reduced plant does not have.
    for key in METRIC_KEYS {
        let motor = MOTOR_METRIC_KEYS.contains(&key);
        assert_eq!(m.contains_key(key), !motor, "metrics.{key}: {v}");
    }
    assert_eq!(
        m.len(),
        METRIC_KEYS.len() - MOTOR_METRIC_KEYS.len(),
        "no other metric keys: {v}"
    );
    // The paper scenario tracks: small error after the transient, a finite step count.
    let after = m["max_abs_error_after_transient_rad"].as_f64().unwrap();
    assert!(after > 0.0 && after < 0.05, "{after}");
    let steps = m["steps"].as_u64().unwrap();
    assert!(steps > 0);
    assert!(m["rhs_evals"].as_u64().unwrap() >= 4 * steps);
    // The default solver, `auto`, runs Rodas5P here: a few hundred steps, far longer than the
    // explicit stability bound, each with a Jacobian at its end and a few inside it where the
    // internal mode's ringing is carried.
    assert_eq!(v["solver"]["kind"], "rodas5p");
    assert!(steps < 1000, "{steps} steps");
    let jacobians = v["solver"]["jacobians"].as_u64().unwrap();
    assert!(
        jacobians > steps && jacobians < 8 * (steps + 1),
        "{jacobians} Jacobians"
    );
    let max_dt = v["solver"]["max_dt_s"].as_f64().unwrap();
    let bound = v["solver"]["stability_bound_s"].as_f64().unwrap();
    assert!(
        max_dt > 1000.0 * bound,
        "largest step {max_dt}, bound {bound}"
    );
    assert!(v.get("reference_fit").is_none());
}

#[test]
fn stdin_and_pretty() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = r#"{"duration_s": 0.5, "gains": {"c": 12}}"#;
    let file = write_file(dir.path(), "short.json", scenario);
    let from_stdin = seasim_stdin(&["run", "-"], scenario);
    let from_file = seasim(&["run", &file]);
    assert_exit(&from_stdin, 0);
    assert_exit(&from_file, 0);
    assert_eq!(text(&from_stdin.stdout), text(&from_file.stdout));
    let v = json_out(&from_stdin);
    assert_eq!(v["status"], "succeeded");
    assert_eq!(v["end_time_s"], 0.5);

    let pretty = seasim(&["run", &file, "--pretty"]);
    assert!(
        text(&pretty.stdout).lines().count() > 10,
        "--pretty indents: {}",
        text(&pretty.stdout)
    );
    assert_eq!(json_out(&pretty), v, "--pretty prints the same result");

    // Bad input on stdin is bad input too.
    let bad = seasim_stdin(&["run", "-"], r#"{"gains": {"k1": 0}}"#);
    assert_exit(&bad, 2);
    assert!(
        text(&bad.stderr).contains("gains.k1"),
        "{}",
        text(&bad.stderr)
    );
}

#[test]
fn bad_input_exits_2_and_names_the_field() {
    let dir = tempfile::tempdir().unwrap();
    for (name, content, message) in [
        (
            "range.json",
            r#"{"gains": {"c": -1}}"#,
            "seasim: invalid scenario: gains.c: must be in (0, 10000], got -1",
        ),
        (
            "unknown.json",
            r#"{"gains": {"cc": 1}}"#,
            "seasim: invalid scenario: gains.cc: unknown field `cc`",
        ),
        (
            "type.json",
            r#"{"duration_s": "six"}"#,
            "seasim: invalid scenario: duration_s: invalid type: string \"six\"",
        ),
        (
            "malformed.json",
            "not json",
            "seasim: invalid scenario: $: expected ident at line 1 column 2",
        ),
        (
            "step.json",
            r#"{"solver": {"kind": "rk4", "dt_s": 1e-5}}"#,
            "seasim: invalid scenario: solver.dt_s: 1e-5 s is above the RK4 stability bound",
        ),
        (
            "kind.json",
            r#"{"disturbances": [{"kind": "impulse"}]}"#,
            "seasim: invalid scenario: disturbances[0].kind: unknown variant `impulse`",
        ),
    ] {
        let path = write_file(dir.path(), name, content);
        let out = seasim(&["run", &path]);
        assert_exit(&out, 2);
        let err = text(&out.stderr);
        assert!(
            err.starts_with(message),
            "{name}: stderr should start with {message:?}, got {err:?}"
        );
        assert_eq!(err.lines().count(), 1, "one line: {err:?}");
        assert!(out.stdout.is_empty(), "{name}: no result on stdout");
    }
}

#[test]
fn missing_file_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-scenario.json");
    let missing = missing.to_str().unwrap();
    let out = seasim(&["run", missing]);
    assert_exit(&out, 1);
    let err = text(&out.stderr);
    assert!(
        err.starts_with(&format!("seasim: {missing}: ")),
        "stderr names the file: {err:?}"
    );
    assert!(!err.contains("invalid scenario"), "{err:?}");
    assert!(out.stdout.is_empty());

    // An unwritable trace file is an I/O error as well.
    let ok = write_file(dir.path(), "short.json", r#"{"duration_s": 0.01}"#);
    let trace = dir.path().join("no-such-dir").join("trace.csv");
    let out = seasim(&["run", &ok, "--trace", trace.to_str().unwrap()]);
    assert_exit(&out, 1);
    assert!(
        text(&out.stderr).contains("trace.csv"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn trace_csv_of_the_paper_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("trace.csv");
    let with_trace = seasim(&["run", "--trace", csv.to_str().unwrap()]);
    let without = seasim(&["run"]);
    assert_exit(&with_trace, 0);
    assert_eq!(
        text(&with_trace.stdout),
        text(&without.stdout),
        "tracing does not change the result"
    );
    let v = json_out(&with_trace);
    assert_eq!(v["solver"]["telemetry_evals"], 6001);

    let body = std::fs::read_to_string(&csv).unwrap();
    assert!(body.ends_with('\n'));
    let mut lines = body.lines();
    assert_eq!(
        lines.next(),
        Some("t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d")
    );
    let rows: Vec<Vec<f64>> = lines
        .enumerate()
        .map(|(i, line)| {
            let cols: Vec<f64> = line
                .split(',')
                .map(|c| {
                    c.parse::<f64>()
                        .unwrap_or_else(|e| panic!("row {i}: {c:?} is not a number ({e})"))
                })
                .collect();
            assert_eq!(cols.len(), 10, "row {i}: {line}");
            assert!(cols.iter().all(|c| c.is_finite()), "row {i}: {line}");
            cols
        })
        .collect();
    assert_eq!(rows.len(), 6001, "6 s at 1 kHz, both ends included");
    assert_eq!(rows[0][0], 0.0);
    assert_eq!(rows[6000][0], 6.0);
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r[0], k as f64 / 1000.0, "sample {k} at k / 1 kHz");
        let (phi_d, phi, e) = (r[1], r[2], r[3]);
        assert!(
            (e - (phi_d - phi)).abs() <= 1e-15,
            "row {k}: e = {e}, phi_d - phi = {}",
            phi_d - phi
        );
        assert_eq!(r[9], 0.0, "row {k}: no disturbance in the paper scenario");
    }
    // The first row is the initial state under the gait reference: phi_d(0) = 0.15 + 0.30 - 0.04.
    assert!((rows[0][1] - 0.41).abs() < 1e-12, "{:?}", rows[0]);
    assert_eq!(&rows[0][2..3], &[0.0]);
    assert_eq!(&rows[0][4..7], &[0.0, 0.0, 0.0]);
    // The largest |e| over the 1 kHz samples agrees with the metric taken over every step (samples
    // are interpolated between steps, so allow a hair above it).
    let max_e = rows.iter().map(|r| r[3].abs()).fold(0.0, f64::max);
    let metric = v["metrics"]["max_abs_error_rad"].as_f64().unwrap();
    assert!(
        max_e <= metric * (1.0 + 1e-6) && max_e >= 0.99 * metric,
        "{max_e} vs {metric}"
    );
}

#[test]
fn diverging_run_exits_0_with_status_diverged() {
    let dir = tempfile::tempdir().unwrap();
    // A stiffer true spring than the controller's nominal model: the auto step (chosen from the
    // nominal model) is then above the plant's own stability limit.
    let file = write_file(dir.path(), "stiff.json", r#"{"plant": {"k": 60000}}"#);
    let csv = dir.path().join("stiff.csv");
    let out = seasim(&["run", &file, "--trace", csv.to_str().unwrap()]);
    let v = json_out(&out);
    assert_eq!(v["status"], "diverged", "{v}");
    let at = v["diverged_at_s"].as_f64().expect("diverged_at_s");
    assert!(at > 0.0 && at < 6.0, "diverged_at_s {at}");
    assert_eq!(v["end_time_s"].as_f64().unwrap(), at);
    let message = v["message"].as_str().expect("message");
    assert!(message.starts_with("diverged at t ="), "{message}");
    assert!(
        message.contains(&format!("{at:.6} s")),
        "{message} names {at}"
    );
    for key in METRIC_KEYS
        .iter()
        .filter(|k| !MOTOR_METRIC_KEYS.contains(k))
    {
        assert!(
            v["metrics"].get(key).is_some(),
            "metrics.{key} missing: {v}"
        );
    }
    // The trace stops where the run did.
    let body = std::fs::read_to_string(&csv).unwrap();
    let last_t: f64 = body
        .lines()
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        last_t <= at,
        "last sample {last_t} after divergence at {at}"
    );
    assert!(body.lines().count() > 1, "samples before the divergence");
}

#[test]
fn bench_reports_the_run_steps() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_file(dir.path(), "short.json", r#"{"duration_s": 0.5}"#);
    let run = json_out(&seasim(&["run", &file]));
    let bench = json_out(&seasim(&["bench", &file, "--repeat", "1"]));
    let steps = bench["steps"].as_u64().expect("steps");
    assert_eq!(steps, run["metrics"]["steps"].as_u64().unwrap());
    assert_eq!(bench["rhs_evals"], run["metrics"]["rhs_evals"]);
    assert_eq!(bench["repeat"], 1);
    assert_eq!(bench["solver"], "rodas5p");
    // `--solver` runs another one at its defaults.
    let rk4 = json_out(&seasim(&[
        "bench", &file, "--repeat", "1", "--solver", "rk4",
    ]));
    assert_eq!(rk4["solver"], "rk4");
    assert!(rk4["steps"].as_u64().unwrap() > 100 * steps, "{rk4}");
    let wall = bench["wall_s"].as_f64().expect("wall_s");
    assert!(wall > 0.0, "{bench}");
    let rate = bench["steps_per_s"].as_f64().expect("steps_per_s");
    assert!(rate > 0.0, "{bench}");
    assert!(
        (rate - steps as f64 / wall).abs() <= 1e-9 * rate,
        "steps_per_s = steps / wall_s: {bench}"
    );
}

#[test]
fn rrd_recording_is_written_next_to_an_unchanged_result() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = write_file(dir.path(), "s.json", r#"{"duration_s": 0.5}"#);
    let rrd = dir.path().join("run.rrd");
    let with = seasim(&["run", &scenario, "--rrd", rrd.to_str().unwrap()]);
    assert_exit(&with, 0);
    let without = seasim(&["run", &scenario]);
    assert_eq!(
        with.stdout, without.stdout,
        "recording does not change the result"
    );
    let bytes = std::fs::read(&rrd).unwrap();
    // An .rrd starts with the RRF2 magic.
    assert_eq!(&bytes[..4], b"RRF2", "{:?}", &bytes[..8.min(bytes.len())]);
    assert!(bytes.len() > 20_000);
    let bad = seasim(&["run", &scenario, "--rrd", "/no/such/dir/run.rrd"]);
    assert_exit(&bad, 1);
}

/// A 1 kHz digital controller (the `digital` gain set) under heel strikes of 1 N m.
const HEEL_STRIKES: &str = r#"{"gains": {"set": "digital"}, "duration_s": 3,
    "sampling": {"period_s": 0.001},
    "disturbances": [{"kind": "periodic", "shape": "half_sine", "torque_nm": 1.0,
                      "start_s": 0.3, "width_s": 0.03}]}"#;

#[test]
fn margin_brackets_the_largest_scale_and_runs_confirm_it() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_file(dir.path(), "heel.json", HEEL_STRIKES);
    let v = json_out(&seasim(&[
        "margin",
        &file,
        "--disturbance",
        "0",
        "--tolerance-rad",
        "0.02",
    ]));
    let margin = v["margin"].as_f64().unwrap();
    let lo = v["bracket"][0].as_f64().unwrap();
    let hi = v["bracket"][1].as_f64().unwrap();
    assert_eq!(margin, lo);
    assert!(lo > 0.0 && hi > lo && hi <= lo * 1.01, "{v}");
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs[0]["scale"], 0.0);
    assert!(
        runs.iter()
            .all(|r| r["passed"].is_boolean() && r["status"].is_string())
    );
    // `seasim run` at both ends of the bracket agrees with it.
    let at = |scale: f64| {
        let mut sc: Value = serde_json::from_str(HEEL_STRIKES).unwrap();
        sc["disturbances"][0]["torque_nm"] = scale.into();
        let out = json_out(&seasim_stdin(&["run", "-"], &sc.to_string()));
        out["status"] == "succeeded"
            && out["metrics"]["max_abs_error_after_transient_rad"]
                .as_f64()
                .unwrap()
                <= 0.02
    };
    assert!(at(lo));
    assert!(!at(hi));
}

#[test]
fn margin_refuses_bad_options_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_file(dir.path(), "heel.json", HEEL_STRIKES);
    for (args, needle) in [
        (
            vec!["--disturbance", "2", "--tolerance-rad", "0.02"],
            "--disturbance",
        ),
        (
            vec!["--disturbance", "0", "--tolerance-rad=-1"],
            "--tolerance-rad",
        ),
        (
            vec![
                "--disturbance",
                "0",
                "--tolerance-rad",
                "0.02",
                "--rel-tol",
                "0",
            ],
            "--rel-tol",
        ),
        (
            vec![
                "--disturbance",
                "0",
                "--tolerance-rad",
                "0.02",
                "--max-scale",
                "0.5",
            ],
            "--max-scale",
        ),
    ] {
        let mut all = vec!["margin", file.as_str()];
        all.extend(args);
        let out = seasim(&all);
        assert_exit(&out, 2);
        assert!(text(&out.stderr).contains(needle), "{}", text(&out.stderr));
    }
}

#[test]
fn a_run_on_the_electromechanical_plant_traces_voltage_and_current() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("t.csv");
    let out = seasim_stdin(
        &["run", "-", "--trace", trace.to_str().unwrap()],
        r#"{"gains": {"set": "digital"}, "duration_s": 0.2,
            "plant": {"kind": "electromechanical", "motor": {"v_max": 24}}}"#,
    );
    let v = json_out(&out);
    assert_eq!(v["status"], "succeeded");
    let peak = v["metrics"]["peak_abs_v_in_v"].as_f64().unwrap();
    assert!(peak > 0.0 && peak <= 24.0, "{v}");
    // RMS values are over the window after the transient (empty here); peaks over the run.
    assert!(v["metrics"]["peak_abs_current_a"].as_f64().unwrap() > 0.0);
    let csv = std::fs::read_to_string(&trace).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("t,phi_d,phi,e,dphi,delta,ddelta,u_eq,s,tau_d,v_in_v,current_a")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 201);
    assert!(rows.iter().all(|r| r.len() == 12 && r[10].abs() <= 24.0));
}

/// Two gains of a 0.6 s run with the digital gain set, searched by 12 random candidates under a
/// bound on `U_eq`.
const SMALL_DESIGN: &str = r#"{
    "base": {"duration_s": 0.6, "metrics": {"transient_s": 0.2}, "gains": {"set": "digital"}},
    "parameters": [{"path": "gains.c", "range": [3, 300], "log": true},
                   {"path": "gains.k2", "range": [3, 3000], "log": true}],
    "constraints": ["peak_abs_u_eq_m_s2 <= 2000"],
    "budget": {"evaluations": 12},
    "optimizer": {"kind": "random", "seed": 3}
}"#;

#[test]
fn design_searches_locally_and_its_best_scenario_runs() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_file(dir.path(), "design.json", SMALL_DESIGN);
    let out = seasim(&["design", &file]);
    let v = json_out(&out);
    assert_eq!(v["evaluations"], 12);
    assert_eq!(v["stopped"], "budget");
    assert_eq!(v["parameters"], serde_json::json!(["gains.c", "gains.k2"]));
    let history = v["history"].as_array().unwrap();
    assert_eq!(history.len(), 12);
    assert_eq!(history[0]["values"], serde_json::json!([100.0, 300.0]));
    let best = &v["best"];
    assert_eq!(best["feasible"], true, "{best}");
    let objective = best["objective"].as_f64().unwrap();
    let smallest = history
        .iter()
        .filter(|h| h["feasible"] == true)
        .map(|h| h["objective"].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    assert_eq!(objective, smallest);
    assert!(objective <= history[0]["objective"].as_f64().unwrap());
    let err = text(&out.stderr);
    assert!(
        err.starts_with("seasim: design: 12 evaluations (budget), best #")
            && err.contains("feasible"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    // The best design's scenario is a job: `seasim run` gives it the same error.
    let run = json_out(&seasim_stdin(&["run", "-"], &best["scenario"].to_string()));
    assert_eq!(
        run["metrics"]["max_abs_error_after_transient_rad"].as_f64(),
        Some(objective)
    );
}

#[test]
fn design_refuses_a_bad_field_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let bad = SMALL_DESIGN.replace("[3, 3000]", "[3000, 3]");
    let file = write_file(dir.path(), "bad.json", &bad);
    let out = seasim(&["design", &file]);
    assert_exit(&out, 2);
    let err = text(&out.stderr);
    assert!(
        err.starts_with("seasim: invalid design: parameters[1].range: needs lo < hi"),
        "{err}"
    );
    assert!(out.stdout.is_empty());
    let file = write_file(
        dir.path(),
        "kind.json",
        &SMALL_DESIGN.replace("random", "annealing"),
    );
    let out = seasim(&["design", &file]);
    assert_exit(&out, 2);
    assert!(
        text(&out.stderr)
            .starts_with("seasim: invalid design: optimizer.kind: unknown variant `annealing`"),
        "{}",
        text(&out.stderr)
    );
}

/// The server options belong to the server commands: a local command's help does not list them,
/// a server command's does.
#[test]
fn only_server_commands_take_server_options() {
    for local in ["run", "bench", "margin", "design", "reproduce"] {
        let out = seasim(&[local, "--help"]);
        assert_exit(&out, 0);
        let help = text(&out.stdout);
        assert!(
            !help.contains("--server") && !help.contains("--token"),
            "seasim {local} --help:\n{help}"
        );
    }
    for remote in [
        "submit", "status", "watch", "cancel", "trace", "sweep", "jobs",
    ] {
        let out = seasim(&[remote, "--help"]);
        assert_exit(&out, 0);
        let help = text(&out.stdout);
        assert!(
            help.contains("--server") && help.contains("--token"),
            "seasim {remote} --help:\n{help}"
        );
    }
    // A server command missing its required option names that option, not the server.
    let out = seasim(&["trace", "00000000-0000-0000-0000-000000000000"]);
    assert_exit(&out, 2);
    let err = text(&out.stderr);
    assert!(
        err.contains("--out <OUT>") && !err.contains("--server"),
        "{err}"
    );
}

/// Output piped into a reader that stops early ends the command quietly: no panic, no backtrace.
#[test]
fn a_closed_pipe_ends_quietly() {
    let mut child = Command::new(BIN)
        .args(["run", "--pretty"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn seasim");
    // Close the reading end before the result is written, as `| head -c 0` would.
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait for seasim");
    let err = text(&out.stderr);
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
    // Ended by SIGPIPE, as any Unix tool writing to a closed pipe is.
    assert_eq!(out.status.signal(), Some(13), "{:?}", out.status);
}
