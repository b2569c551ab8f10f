//! The `seasim` server commands end to end, against a real server on a loopback port 0: every
//! command's output and exit code, and each failure mode (server down, bad scenario, unknown id,
//! token missing or wrong, a job that diverges or is cancelled).

#![allow(clippy::unwrap_used)] // Tests: a failed unwrap is a failed test.

use seasim_server::{Config, RunningServer, engine_runner, start};
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output, Stdio};

mod common;

use common::{BIN, assert_exit, text};

/// A short run of the paper's scenario, its metrics taken after 0.1 s.
const SHORT: &str = r#"{"duration_s": 0.5, "name": "short", "metrics": {"transient_s": 0.1}}"#;

struct App {
    server: RunningServer,
    url: String,
    http: reqwest::Client,
    dir: tempfile::TempDir,
}

/// Runs `test` against a fresh server (requiring `token`, if given) and stops the server after
/// it, on the runtime every server test needs: two worker threads, the server's and the test's.
fn with_app(token: Option<&str>, test: impl AsyncFnOnce(&App)) {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a runtime")
        .block_on(async {
            let app = spawn_app(token).await;
            test(&app).await;
            app.stop().await;
        });
}

async fn spawn_app(token: Option<&str>) -> App {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = Config::local(dir.path().join("data"));
    cfg.workers = Some(2);
    cfg.token = token.map(String::from);
    let server = start(cfg, engine_runner()).await.unwrap();
    let url = server.url();
    App {
        server,
        url,
        http: reqwest::Client::new(),
        dir,
    }
}

/// `COMMAND --server URL ARGS...`: a server command's arguments with the server named.
fn at_server(url: &str, args: &[&str]) -> Vec<String> {
    let (command, rest) = args.split_first().expect("a command");
    [*command, "--server", url]
        .into_iter()
        .chain(rest.iter().copied())
        .map(str::to_string)
        .collect()
}

impl App {
    /// `seasim COMMAND --server URL ARGS...` with no token in the environment.
    async fn seasim(&self, args: &[&str]) -> Output {
        self.seasim_env(args, &[]).await
    }

    async fn seasim_env(&self, args: &[&str], env: &[(&str, &str)]) -> Output {
        run(at_server(&self.url, args), env).await
    }

    /// `seasim sweep FILE --wait --sort rms_error_rad ARGS...`: a sweep waited for, its rows
    /// sorted by RMS error.
    async fn sweep_by_rms(&self, file: &str, args: &[&str]) -> Output {
        let mut all = vec!["sweep", file, "--wait", "--sort", "rms_error_rad"];
        all.extend_from_slice(args);
        self.seasim(&all).await
    }

    fn file(&self, name: &str, text: &str) -> String {
        let p = self.dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    }

    /// `GET path` as raw text, with an optional token.
    async fn get(&self, path: &str, token: Option<&str>) -> String {
        let mut r = self.http.get(format!("{}{path}", self.url));
        if let Some(t) = token {
            r = r.bearer_auth(t);
        }
        let r = r.send().await.unwrap();
        assert!(r.status().is_success(), "GET {path}: {}", r.status());
        r.text().await.unwrap()
    }

    async fn stop(self) {
        self.server.shutdown().await;
    }
}

/// The command must have exited with `code`, saying `needle` on stderr.
#[track_caller]
fn assert_failed(out: &Output, code: i32, needle: &str) {
    assert_exit(out, code);
    let err = text(&out.stderr);
    assert!(
        err.contains(needle),
        "stderr should contain {needle:?}: {err}"
    );
}

/// Run the binary off the runtime's threads (the server runs on them).
async fn run(args: Vec<String>, env: &[(&str, &str)]) -> Output {
    let env: Vec<(String, String)> = env
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    tokio::task::spawn_blocking(move || {
        Command::new(BIN)
            .args(&args)
            .env_remove("SEASIM_URL")
            .env_remove("SEASIM_TOKEN")
            .envs(env)
            .stdin(Stdio::null())
            .output()
            .unwrap()
    })
    .await
    .unwrap()
}

fn json(out: &Output) -> Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {}", text(&out.stdout)))
}

/// The id `submit` printed (its only line without `--json`).
fn id_of(out: &Output) -> String {
    assert_exit(out, 0);
    let id = text(&out.stdout).trim().to_string();
    uuid::Uuid::parse_str(&id).unwrap_or_else(|_| panic!("not an id: {id}"));
    id
}

#[test]
fn submit_wait_json_prints_the_job_as_the_server_returns_it() {
    with_app(None, async |app| {
        let f = app.file("short.json", SHORT);
        let out = app.seasim(&["submit", &f, "--wait", "--json"]).await;
        assert_exit(&out, 0);
        let job = json(&out);
        assert_eq!(job["status"], "succeeded", "{job}");
        assert!(job["result"]["metrics"]["rms_error_rad"].as_f64().unwrap() > 0.0);
        let id = job["id"].as_str().unwrap();
        // Exactly the server's JSON: the same text as `GET /v1/jobs/{id}` gives now.
        let served = app.get(&format!("/v1/jobs/{id}"), None).await;
        assert_eq!(text(&out.stdout).trim_end(), served);

        // Standard input, and the default (the paper's scenario) without `--wait`: the id only.
        let out = run_stdin(app, &["submit", "-"], SHORT).await;
        let id2 = id_of(&out);
        let out = app.seasim(&["submit", "--json"]).await;
        assert_exit(&out, 0);
        let acc = json(&out);
        assert_eq!(acc["status"], "queued");
        assert_ne!(acc["id"], id2.as_str());
    });
}

async fn run_stdin(app: &App, args: &[&str], input: &str) -> Output {
    use std::io::Write;
    let all = at_server(&app.url, args);
    let input = input.to_string();
    tokio::task::spawn_blocking(move || {
        let mut child = Command::new(BIN)
            .args(&all)
            .env_remove("SEASIM_TOKEN")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        child
            .stdin
            .take()
            .unwrap()
            .write_all(input.as_bytes())
            .unwrap();
        child.wait_with_output().unwrap()
    })
    .await
    .unwrap()
}

#[test]
fn status_watch_and_trace_of_a_job() {
    with_app(None, async |app| {
        let f = app.file("short.json", SHORT);
        let id = id_of(&app.seasim(&["submit", &f]).await);

        // `watch` follows the stream to the end, then shows the metrics.
        let out = app.seasim(&["watch", &id]).await;
        assert_exit(&out, 0);
        let shown = text(&out.stdout);
        for word in [
            id.as_str(),
            "succeeded",
            "max_abs_error_after_transient_rad",
        ] {
            assert!(shown.contains(word), "{word} in {shown}");
        }
        let out = app.seasim(&["watch", &id, "--json"]).await;
        assert_exit(&out, 0);
        assert_eq!(json(&out)["status"], "succeeded");

        let out = app.seasim(&["status", &id, "--json"]).await;
        assert_exit(&out, 0);
        let served = app.get(&format!("/v1/jobs/{id}"), None).await;
        assert_eq!(text(&out.stdout).trim_end(), served);
        let v: Value = serde_json::from_str(&served).unwrap();
        let out = app.seasim(&["status", &id]).await;
        assert_exit(&out, 0);
        let shown = text(&out.stdout);
        // The table shows the metric as the server gave it, to 7 significant digits.
        let rms = v["result"]["metrics"]["rms_error_rad"].as_f64().unwrap();
        assert!(shown.contains(&format!("{rms:.6e}")), "{rms} in {shown}");
        // A reduced-plant run has no motor: no rows for it.
        assert!(
            !shown.contains("v_in_v") && !shown.contains("current_a"),
            "{shown}"
        );

        // `trace` writes the server's CSV byte for byte.
        let csv = app.dir.path().join("trace.csv");
        let out = app
            .seasim(&["trace", &id, "--out", csv.to_str().unwrap()])
            .await;
        assert_exit(&out, 0);
        let written = std::fs::read_to_string(&csv).unwrap();
        let served = app
            .get(&format!("/v1/jobs/{id}/trace?format=csv"), None)
            .await;
        assert_eq!(written, served);
        assert!(written.starts_with("t,"), "{}", &written[..40]);
        assert!(written.lines().count() > 100);
        assert!(!Path::new(&format!("{}.part", csv.display())).exists());
    });
}

#[test]
fn a_job_that_diverges_or_is_cancelled_exits_4() {
    with_app(None, async |app| {
        let stiff = app.file(
            "stiff.json",
            r#"{"duration_s": 0.2, "plant": {"k": 60000}}"#,
        );
        let out = app.seasim(&["submit", &stiff, "--wait"]).await;
        assert_exit(&out, 4);
        let err = text(&out.stderr);
        assert!(err.contains("ended diverged: diverged at t ="), "{err}");
        assert!(text(&out.stdout).contains("diverged"));

        // A long job, cancelled while it runs (or still queued).
        let long = app.file(
            "long.json",
            r#"{"duration_s": 600, "solver": {"kind": "rk4"}}"#,
        );
        let id = id_of(&app.seasim(&["submit", &long]).await);
        let out = app.seasim(&["cancel", &id, "--json"]).await;
        assert_exit(&out, 0);
        let answer = json(&out);
        assert!(
            matches!(answer["status"].as_str(), Some("cancelled" | "cancelling")),
            "{answer}"
        );
        let out = app.seasim(&["watch", &id]).await;
        assert_failed(&out, 4, "ended cancelled");
        let out = app.seasim(&["status", &id]).await;
        assert_exit(&out, 4);
        // The progress row shows the fraction it simulated before the cancel, not 100 %.
        let job: Value =
            serde_json::from_str(&app.get(&format!("/v1/jobs/{id}"), None).await).unwrap();
        let progress = job["progress"].as_f64().expect("progress");
        assert!(progress < 1.0, "{job}");
        let shown = format!(" {:.1} %", progress * 100.0);
        let table = text(&out.stdout);
        assert!(
            table.contains(&shown) && !table.contains("100.0 %"),
            "{shown:?} in\n{table}"
        );
        // Cancelling an ended job is refused by the server: exit 2 with its reason.
        let out = app.seasim(&["cancel", &id]).await;
        assert_failed(&out, 2, "already ended");
    });
}

#[test]
fn refused_input_and_unknown_ids_exit_2_naming_the_field() {
    with_app(None, async |app| {
        let bad = app.file("bad.json", r#"{"gains": {"c": -1}}"#);
        let out = app.seasim(&["submit", &bad]).await;
        assert_exit(&out, 2);
        let err = text(&out.stderr);
        assert!(
            err.contains("422") && err.contains("gains.c: must be in"),
            "{err}"
        );
        let unknown = app.file("unknown.json", r#"{"gains": {"bogus": 1}}"#);
        let out = app.seasim(&["submit", &unknown, "--wait"]).await;
        assert_failed(&out, 2, "gains");

        let nobody = uuid::Uuid::new_v4().to_string();
        for cmd in ["status", "watch", "cancel"] {
            let out = app.seasim(&[cmd, &nobody]).await;
            assert_exit(&out, 2);
            assert!(
                text(&out.stderr).contains("not found"),
                "{cmd}: {}",
                text(&out.stderr)
            );
        }
        let csv = app.dir.path().join("nobody.csv");
        let out = app
            .seasim(&["trace", &nobody, "--out", csv.to_str().unwrap()])
            .await;
        assert_exit(&out, 2);
        assert!(!csv.exists());
        assert_eq!(
            std::fs::read_dir(app.dir.path()).unwrap().count(),
            3,
            "no partial file left"
        );
        let out = app.seasim(&["status", "not-a-uuid"]).await;
        assert_exit(&out, 2);
        let out = app.seasim(&["jobs", "--status", "sleeping"]).await;
        assert_failed(&out, 2, "--status");
        let out = app.seasim(&["jobs", "--limit", "5000"]).await;
        assert_failed(&out, 2, "limit");
        let missing = app.dir.path().join("missing.json");
        let out = app.seasim(&["submit", missing.to_str().unwrap()]).await;
        assert_exit(&out, 1);
    });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_that_is_down_exits_3() {
    // A port that was just free: nothing listens on it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("http://127.0.0.1:{port}");
    let id = uuid::Uuid::new_v4().to_string();
    for args in [
        vec!["submit"],
        vec!["status", id.as_str()],
        vec!["watch", id.as_str()],
        vec!["jobs"],
    ] {
        let out = run(at_server(&url, &args), &[]).await;
        assert_exit(&out, 3);
        assert!(
            text(&out.stderr).contains("cannot reach"),
            "{args:?}: {}",
            text(&out.stderr)
        );
    }
    // `SEASIM_URL` names the server when `--server` is not given.
    let out = run(vec!["jobs".into()], &[("SEASIM_URL", &url)]).await;
    assert_failed(&out, 3, &url);
}

#[test]
fn a_missing_or_wrong_token_exits_3_and_the_right_one_is_admitted() {
    with_app(Some("s3cret-token"), async |app| {
        let f = app.file("short.json", SHORT);
        let out = app.seasim(&["submit", &f]).await;
        assert_failed(&out, 3, "token");
        let out = app.seasim(&["jobs", "--token", "wrong"]).await;
        assert_exit(&out, 3);
        let out = app
            .seasim_env(&["submit", &f], &[("SEASIM_TOKEN", "s3cret-token")])
            .await;
        let id = id_of(&out);
        let out = app.seasim(&["watch", "--token", "wrong", &id]).await;
        assert_exit(&out, 3);
        let out = app
            .seasim(&["watch", "--token", "s3cret-token", &id, "--json"])
            .await;
        assert_exit(&out, 0);
        assert_eq!(json(&out)["status"], "succeeded");
    });
}

#[test]
fn sweep_wait_shows_the_best_rows_and_jobs_lists_them() {
    with_app(None, async |app| {
        let spec = r#"{"name": "k1 x k2", "base": {"duration_s": 0.5, "metrics": {"transient_s": 0.1}},
        "axes": [{"path": "gains.k1", "values": [0.5, 2]},
                 {"path": "gains.k2", "values": [5, 20]}]}"#;
        let f = app.file("sweep.json", spec);
        let out = app.sweep_by_rms(&f, &["--json"]).await;
        assert_exit(&out, 0);
        let v = json(&out);
        let id = v["id"].as_str().unwrap();
        assert_eq!(v["done"], 4);
        let served = app
            .get(
                &format!("/v1/sweeps/{id}?sort=rms_error_rad&order=asc"),
                None,
            )
            .await;
        assert_eq!(text(&out.stdout).trim_end(), served);
        let rms: Vec<f64> = v["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["metrics"]["rms_error_rad"].as_f64().unwrap())
            .collect();
        assert!(rms.windows(2).all(|w| w[0] <= w[1]), "{rms:?}");

        // The human table: the best two rows, best first, largest first with --desc.
        let out = app.sweep_by_rms(&f, &["--top", "2"]).await;
        assert_exit(&out, 0);
        let shown = text(&out.stdout);
        assert!(
            shown.contains("gains.k1") && shown.contains("rms_error_rad"),
            "{shown}"
        );
        assert!(shown.contains(&format!("{:.6e}", rms[0])), "{shown}");
        assert!(!shown.contains(&format!("{:.6e}", rms[3])), "{shown}");
        assert!(shown.contains("the best 2 by rms_error_rad"), "{shown}");
        let out = app.sweep_by_rms(&f, &["--desc", "--top", "1"]).await;
        assert_exit(&out, 0);
        assert!(text(&out.stdout).contains(&format!("{:.6e}", rms[3])));

        // Without --wait: the id; a bad metric is refused before anything is submitted.
        let out = app.seasim(&["sweep", &f]).await;
        id_of(&out);
        let out = app
            .seasim(&["sweep", &f, "--wait", "--sort", "speed"])
            .await;
        assert_failed(&out, 2, "--sort");
        let bad = app.file("bad_sweep.json", r#"{"axes": []}"#);
        let out = app.seasim(&["sweep", &bad]).await;
        assert_failed(&out, 2, "axes");

        // `jobs`: 16 jobs (four sweeps of 4; the same points in each sweep are new jobs).
        let out = app.seasim(&["jobs", "--limit", "50", "--json"]).await;
        assert_exit(&out, 0);
        let page = json(&out);
        assert_eq!(page["total"], 16, "{page}");
        let served: Value =
            serde_json::from_str(&app.get("/v1/jobs?limit=50", None).await).unwrap();
        assert_eq!(page["total"], served["total"]);
        let out = app.seasim(&["jobs", "--status", "queued"]).await;
        assert_exit(&out, 0);
        let out = app
            .seasim(&["jobs", "--status", "succeeded", "--limit", "3"])
            .await;
        assert_exit(&out, 0);
        let shown = text(&out.stdout);
        assert!(shown.contains("k1 x k2 #"), "{shown}");
        assert!(shown.contains("of "), "{shown}");
    });
}

/// `seasim sweep --wait --sort`: the points that diverged come last in either order, with no
/// error figure.
#[test]
fn a_sweep_table_lists_diverged_points_last() {
    with_app(None, async |app| {
        let f = app.file(
            "periods.json",
            r#"{"base": {"duration_s": 2, "gains": {"set": "digital"}},
            "axes": [{"path": "sampling.period_s", "values": [0.02, 0.001, 0.05, 0.003]}]}"#,
        );
        for order in [&[][..], &["--desc"][..]] {
            let out = app.sweep_by_rms(&f, order).await;
            assert_exit(&out, 0);
            let table = text(&out.stdout);
            let rows: Vec<&str> = table
                .lines()
                .filter(|l| l.contains("succeeded") || l.contains("diverged"))
                .filter(|l| !l.starts_with("sweep "))
                .collect();
            let statuses: Vec<&str> = rows
                .iter()
                .map(|l| {
                    if l.contains("succeeded") {
                        "succeeded"
                    } else {
                        "diverged"
                    }
                })
                .collect();
            assert_eq!(
                statuses,
                ["succeeded", "succeeded", "diverged", "diverged"],
                "{order:?}\n{table}"
            );
            for r in &rows[2..] {
                assert!(
                    !r.contains("e-") && !r.contains("0.000000e0"),
                    "a figure in {r}"
                );
            }
        }
    });
}
