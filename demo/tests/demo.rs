//! `seasim-demo`, the README's main command: it runs the paper's scenario through its own
//! HTTP API on a free loopback port of its choosing (so that a server already on 8080 does not
//! stop it), prints the result and exits 0.

use std::process::Command;

#[test]
fn demo_runs_the_paper_scenario_on_a_port_of_its_own() {
    let dir = tempfile::tempdir().expect("dir");
    let out = Command::new(env!("CARGO_BIN_EXE_seasim-demo"))
        .arg("--data-dir")
        .arg(dir.path())
        .env("RUST_LOG", "info")
        .env_remove("SEASIM_ADDR")
        .output()
        .expect("demo runs");
    let stderr = plain(&String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    let result: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a JSON result");
    assert_eq!(result["status"], "succeeded", "{result}");
    assert!(
        result["metrics"]["max_abs_error_after_transient_rad"]
            .as_f64()
            .is_some()
    );
    // It listened on loopback, on a port the system chose, not the default 8080.
    let addr = stderr
        .lines()
        .filter(|l| l.contains("listening"))
        .find_map(|l| l.split("addr=").nth(1))
        .and_then(|a| a.split_whitespace().next())
        .unwrap_or_else(|| panic!("no address logged:\n{stderr}"));
    let addr: std::net::SocketAddr = addr.parse().expect("an address");
    assert!(addr.ip().is_loopback() && addr.port() != 8080, "{addr}");
}

/// `s` without ANSI colour sequences (`ESC [ ... m`).
fn plain(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d == 'm' {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}
