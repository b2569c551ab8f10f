//! `seasim reproduce --out DIR` end to end: the binary runs the 13 distinct gain sets, writes both
//! figures as PNG and SVG, `report.md` with a verdict for every claim and `runs.json` with every
//! run's metrics, and the verdicts follow from the metrics it wrote.

use serde_json::Value;
use std::collections::HashSet;
use std::path::Path;
use std::process::Command;

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
const CLAIM_IDS: [char; 10] = ['a', 'b', 'c', 'd', 'e', 'f', 'g', 'h', 'i', 'j'];
const VERDICTS: [&str; 4] = ["holds", "partly", "does not hold", "not measurable"];

/// The Fig. 2 gains and the four sweeps (docs/model.md section 7, the brief's values).
const BASE: [f64; 4] = [10.0, 3.0, 1.0, 5.0];
const SWEEPS: [(&str, usize, [f64; 4]); 4] = [
    ("c", 0, [5.0, 10.0, 20.0, 40.0]),
    ("rho", 1, [1.0, 3.0, 10.0, 30.0]),
    ("k1", 2, [0.5, 1.0, 5.0, 20.0]),
    ("k2", 3, [1.0, 5.0, 25.0, 100.0]),
];

fn gains(run: &Value) -> [f64; 4] {
    ["c", "rho", "k1", "k2"].map(|k| run[k].as_f64().expect("gain is a number"))
}

fn find(runs: &[Value], g: [f64; 4]) -> &Value {
    runs.iter()
        .find(|r| gains(r) == g)
        .unwrap_or_else(|| panic!("no run with gains {g:?}"))
}

fn finite(v: &Value, what: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite(), "{what} = {x}");
    x
}

/// The report's trend rule, restated independently: every step of the claimed sign by more than
/// 1 % => holds; only first-to-last => partly; else does not hold. `None` (never settled) is +inf.
fn trend(values: &[Option<f64>], down: bool) -> &'static str {
    let v: Vec<f64> = values.iter().map(|x| x.unwrap_or(f64::INFINITY)).collect();
    let moves = |a: f64, b: f64| {
        if a.is_infinite() && b.is_infinite() {
            false
        } else if a.is_infinite() || b.is_infinite() {
            (b < a) == down
        } else {
            let d = b - a;
            d.abs() > 0.01 * a.abs().max(b.abs()) && (d < 0.0) == down
        }
    };
    if v.windows(2).all(|w| moves(w[0], w[1])) {
        "holds"
    } else if moves(v[0], v[3]) {
        "partly"
    } else {
        "does not hold"
    }
}

fn check_images(dir: &Path) {
    for stem in ["fig2", "fig3"] {
        let png = std::fs::read(dir.join(format!("{stem}.png"))).expect("PNG written");
        assert!(png.starts_with(PNG_SIGNATURE), "{stem}.png is not a PNG");
        // A blank 1600x1150 PNG compresses to a few kB; curves, grid and text make it far larger.
        assert!(png.len() > 50_000, "{stem}.png is only {} bytes", png.len());
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).expect("SVG written");
        assert!(svg.contains("<svg"), "{stem}.svg has no <svg");
        assert!(
            svg.trim_end().ends_with("</svg>"),
            "{stem}.svg is truncated"
        );
        assert!(svg.contains("<polyline"), "{stem}.svg has no curves");
        assert!(svg.contains("t (s)"), "{stem}.svg has no time axis label");
    }
    let svg2 = std::fs::read_to_string(dir.join("fig2.svg")).expect("fig2.svg");
    for label in ["phi_d", "e (rad)", "e (mrad)", "|e| (rad)"] {
        assert!(svg2.contains(label), "fig2.svg lacks {label:?}");
    }
    let svg3 = std::fs::read_to_string(dir.join("fig3.svg")).expect("fig3.svg");
    for (name, _, values) in SWEEPS {
        for v in values {
            let label = format!("{name} = {v}");
            assert!(
                svg3.contains(&label),
                "fig3.svg lacks legend entry {label:?}"
            );
        }
    }
}

/// `runs.json`: 13 distinct runs (the base gains once, shared by Fig. 2 and the four sweeps), each
/// sweep complete, finite metrics. Returns the runs and the claims.
fn check_runs_json(dir: &Path) -> (Vec<Value>, Vec<Value>) {
    let text = std::fs::read_to_string(dir.join("runs.json")).expect("runs.json written");
    let doc: Value = serde_json::from_str(&text).expect("runs.json parses");
    let runs = doc["runs"].as_array().expect("runs is an array").clone();
    assert_eq!(
        runs.len(),
        13,
        "13 distinct runs (duplicates of the base gains merged)"
    );
    let ids: HashSet<&str> = runs.iter().map(|r| r["id"].as_str().expect("id")).collect();
    assert_eq!(ids.len(), 13, "run ids are distinct");
    let sets: HashSet<[u64; 4]> = runs.iter().map(|r| gains(r).map(f64::to_bits)).collect();
    assert_eq!(sets.len(), 13, "gain sets are distinct");
    for (_, idx, values) in SWEEPS {
        for v in values {
            let mut g = BASE;
            g[idx] = v;
            find(&runs, g);
        }
    }
    for r in &runs {
        let id = r["id"].as_str().expect("id");
        assert_eq!(r["status"], "succeeded", "run {id}: {}", r["detail"]);
        let m = &r["metrics"];
        let max_e = finite(&m["max_abs_error_rad"], "max |e|");
        // Every run starts from rest with phi_d(0) = 0.41 rad: the whole-run max |e| is at least that.
        assert!((0.40..1.0).contains(&max_e), "run {id}: max |e| = {max_e}");
        for w in ["after_1s", "after_2s"] {
            for k in [
                "max_abs_error_rad",
                "rms_error_rad",
                "rms_u_eq_m_s2",
                "total_variation_u_eq_m_s2",
            ] {
                let x = finite(&m[w][k], &format!("run {id} {w}.{k}"));
                assert!(x >= 0.0, "run {id} {w}.{k} = {x}");
            }
        }
        let e1 = finite(&m["after_1s"]["max_abs_error_rad"], "after 1 s");
        let e2 = finite(&m["after_2s"]["max_abs_error_rad"], "after 2 s");
        assert!(
            e2 <= e1 && e1 <= max_e,
            "run {id}: windows nest: {e2} <= {e1} <= {max_e}"
        );
        assert!(finite(&m["peak_abs_u_eq_m_s2"], "peak U_eq") > 0.0);
        assert!(finite(&m["rk4_dt_s"], "dt") > 0.0);
        finite(&m["max_abs_error_last_cycle_rad"], "last cycle");
    }
    // The Fig. 2 run: the transient dies out well within the run, tracking is far inside 0.1 rad.
    let base = find(&runs, BASE);
    let ts = finite(&base["metrics"]["settling_time_s"], "base settling time");
    assert!(ts > 0.0 && ts < 3.0, "base settling time {ts}");
    let e1 = finite(
        &base["metrics"]["after_1s"]["max_abs_error_rad"],
        "base after 1 s",
    );
    assert!(e1 < 0.05, "base max |e| after 1 s = {e1}");
    let claims = doc["claims"]
        .as_array()
        .expect("claims is an array")
        .clone();
    (runs, claims)
}

/// The verdicts of the transient-time claims follow from the settling times in `runs.json`.
fn check_trend_verdicts(runs: &[Value], claims: &[Value]) {
    let verdict = |id: &str| -> String {
        let c = claims
            .iter()
            .find(|c| c["id"] == id)
            .unwrap_or_else(|| panic!("claim {id} in runs.json"));
        c["verdict"].as_str().expect("verdict").replace('_', " ")
    };
    for (id, sweep, down) in [
        ("b", 2, true),
        ("c", 3, true),
        ("d", 1, true),
        ("e", 0, false),
    ] {
        let (_, idx, values) = SWEEPS[sweep];
        let ts: Vec<Option<f64>> = values
            .iter()
            .map(|&v| {
                let mut g = BASE;
                g[idx] = v;
                find(runs, g)["metrics"]["settling_time_s"].as_f64()
            })
            .collect();
        assert_eq!(
            verdict(id),
            trend(&ts, down),
            "claim ({id}) from settling times {ts:?}"
        );
    }
}

/// `report.md`: one row per run, a verdict row per claim that agrees with `runs.json`.
fn check_report(dir: &Path, claims: &[Value]) {
    let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md written");
    assert!(md.contains("## Claims"), "no Claims section");
    assert!(md.contains("## Definitions"), "no Definitions section");
    assert!(md.contains("settling time"), "transient time not defined");
    let run_rows = md
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains("| succeeded |"))
        .count();
    assert_eq!(run_rows, 13, "one table row per run");
    assert_eq!(claims.len(), 10, "ten claims in runs.json");
    for id in CLAIM_IDS {
        let prefix = format!("| ({id}) |");
        let rows: Vec<&str> = md.lines().filter(|l| l.starts_with(&prefix)).collect();
        assert_eq!(rows.len(), 1, "claim ({id}) has exactly one row");
        let last = rows[0]
            .trim_end_matches('|')
            .rsplit('|')
            .next()
            .expect("a last cell")
            .trim()
            .trim_matches('*')
            .to_string();
        assert!(
            VERDICTS.contains(&last.as_str()),
            "claim ({id}) verdict {last:?}"
        );
        let json = claims
            .iter()
            .find(|c| c["id"] == id.to_string())
            .unwrap_or_else(|| panic!("claim {id} in runs.json"));
        assert_eq!(
            json["verdict"].as_str().map(|v| v.replace('_', " ")),
            Some(last)
        );
        // The measured cell carries numbers.
        assert!(
            rows[0].chars().filter(char::is_ascii_digit).count() > 8,
            "claim ({id}) has no numbers: {}",
            rows[0]
        );
    }
}

#[test]
fn reproduce_writes_figures_report_and_runs() {
    let tmp = tempfile::tempdir().expect("tempdir");
    // A directory that does not exist yet, two levels deep: reproduce must create it.
    let out = tmp.path().join("nested").join("out");
    let res = Command::new(env!("CARGO_BIN_EXE_seasim"))
        .args(["reproduce", "--out"])
        .arg(&out)
        .output()
        .expect("run seasim");
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success(),
        "exit {:?}\nstdout:\n{stdout}\nstderr:\n{}",
        res.status,
        String::from_utf8_lossy(&res.stderr)
    );
    for id in CLAIM_IDS {
        let prefix = format!("({id}) ");
        let lines: Vec<&str> = stdout.lines().filter(|l| l.starts_with(&prefix)).collect();
        assert_eq!(
            lines.len(),
            1,
            "one stdout line for claim ({id}):\n{stdout}"
        );
        assert!(
            VERDICTS
                .iter()
                .any(|v| lines[0].starts_with(&format!("{prefix}{v}:"))),
            "claim line {:?}",
            lines[0]
        );
    }
    check_images(&out);
    let (runs, claims) = check_runs_json(&out);
    check_trend_verdicts(&runs, &claims);
    check_report(&out, &claims);
    check_hardware(&out);
}

/// The before-hardware section: every configuration on both plants (the continuous PID is not
/// run on the electromechanical one, the sampled one is), its figure, and verdicts that follow
/// from the runs: the paper's law diverges when sampled, the digital gain set tracks at 1 kHz and
/// at its largest tracking period, each margin is a scale the configuration takes.
fn check_hardware(dir: &Path) {
    let text = std::fs::read_to_string(dir.join("hardware.json")).expect("hardware.json written");
    let rows: Vec<Value> = serde_json::from_str(&text).expect("hardware.json parses");
    assert_eq!(rows.len(), 12, "six configurations on two plants");
    let row = |controller: &str, plant: &str| {
        rows.iter()
            .find(|r| r["controller"] == controller && r["plant"] == plant)
            .unwrap_or_else(|| panic!("no row {controller} on {plant}"))
    };
    for plant in ["reduced", "electromechanical"] {
        for period in ["100 kHz", "10 kHz", "1 kHz"] {
            let r = row(&format!("paper's law, {period}"), plant);
            for case in ["nominal", "mismatch", "heel_strikes"] {
                assert_eq!(r[case]["status"], "diverged", "{r}");
            }
            assert_eq!(r["heel_strike_margin"], 0.0);
        }
        let d = row("digital gain set, 1 kHz", plant);
        for case in ["nominal", "mismatch", "heel_strikes"] {
            let e = finite(&d[case]["error_after_transient_rad"], case);
            assert!(e <= 0.02, "{plant} {case}: {e}");
        }
        let largest = finite(&d["largest_period_tracking_s"], "largest period");
        assert!(largest >= 1e-3, "{plant}: {largest}");
        assert!(finite(&d["heel_strike_margin"], "margin") >= 1.0);
    }
    let md = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
    assert!(md.contains("## Before hardware"));
    assert_eq!(md.matches("| digital gain set, 1 kHz |").count(), 2);
    let png = std::fs::read(dir.join("hardware.png")).expect("hardware.png written");
    assert!(png.starts_with(PNG_SIGNATURE));
    let svg = std::fs::read_to_string(dir.join("hardware.svg")).expect("hardware.svg written");
    for label in [
        "reduced plant",
        "electromechanical plant",
        "digital gain set, 1 kHz",
    ] {
        assert!(svg.contains(label), "hardware.svg lacks {label:?}");
    }
}

#[test]
fn reproduce_reports_an_unwritable_out_dir() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = tmp.path().join("not-a-dir");
    std::fs::write(&file, "x").expect("write file");
    let res = Command::new(env!("CARGO_BIN_EXE_seasim"))
        .args(["reproduce", "--out"])
        .arg(&file)
        .output()
        .expect("run seasim");
    assert_eq!(res.status.code(), Some(1), "I/O failure exits 1");
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(
        stderr.contains("not-a-dir"),
        "error names the path: {stderr}"
    );
}
