//! The commands that talk to a seasim server: `submit`, `status`, `watch`, `cancel`, `trace`,
//! `sweep` and `jobs`.
//!
//! Each prints a human table by default and, with `--json`, exactly the JSON the server sent.
//! Exit codes: 0 the job succeeded (or was accepted, without `--wait`), 2 the server refused the
//! input, 3 the server could not be reached, failed or refused the token, 4 the job ended
//! diverged, failed or cancelled.

use crate::CliError;
use comfy_table::{Table, presets::UTF8_FULL_CONDENSED};
use indicatif::{ProgressBar, ProgressStyle};
use seasim_api::{JobStatus, JobView, LiveMsg, METRIC_KEYS, MOTOR_METRIC_KEYS, SweepView};
use seasim_client::{Client, ClientError};
use std::path::Path;
use uuid::Uuid;

/// What a server command is asked to do.
#[derive(Debug)]
pub enum Remote<'a> {
    /// Submit a scenario; with `wait`, wait for its end.
    Submit {
        /// The scenario file (`-`: standard input; none: the paper's scenario).
        file: Option<&'a Path>,
        /// Wait for the job's end.
        wait: bool,
    },
    /// Show a job.
    Status(&'a str),
    /// Follow a job's stream to its end.
    Watch(&'a str),
    /// Cancel a job.
    Cancel(&'a str),
    /// Save a job's trace as CSV.
    Trace {
        /// The job.
        id: &'a str,
        /// The CSV file.
        out: &'a Path,
    },
    /// Submit a sweep; with `wait`, wait for its end and show its best rows.
    Sweep {
        /// The sweep file (`-`: standard input).
        file: &'a Path,
        /// Wait for every point.
        wait: bool,
        /// Sort by this metric (default: `max_abs_error_after_transient_rad`).
        sort: Option<&'a str>,
        /// Largest first.
        desc: bool,
        /// Rows shown.
        top: usize,
    },
    /// List the newest jobs.
    Jobs {
        /// Only this status.
        status: Option<&'a str>,
        /// How many.
        limit: u32,
    },
}

/// The metric a sweep's table is sorted by unless told otherwise.
pub const DEFAULT_SORT: &str = "max_abs_error_after_transient_rad";

/// The metrics a table of jobs shows beside the status.
const KEY_METRICS: [&str; 3] = [
    "max_abs_error_after_transient_rad",
    "rms_error_rad",
    "peak_abs_u_eq_m_s2",
];

impl From<ClientError> for CliError {
    fn from(e: ClientError) -> Self {
        match e {
            ClientError::Refused { .. } => CliError::Refused(e.to_string()),
            _ => CliError::Server(e.to_string()),
        }
    }
}

/// Run a server command against `client`. `json`: print the server's JSON instead of a table.
pub fn run(client: &Client, cmd: Remote<'_>, json: bool) -> Result<(), CliError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Other(format!("starting the runtime: {e}")))?;
    rt.block_on(dispatch(client, cmd, json))
}

async fn dispatch(client: &Client, cmd: Remote<'_>, json: bool) -> Result<(), CliError> {
    match cmd {
        Remote::Submit { file, wait } => submit(client, file, wait, json).await,
        Remote::Status(id) => status(client, parse_id(id)?, json).await,
        Remote::Watch(id) => watch_job(client, parse_id(id)?, json).await,
        Remote::Cancel(id) => cancel(client, parse_id(id)?, json).await,
        Remote::Trace { id, out } => trace(client, parse_id(id)?, out).await,
        Remote::Sweep {
            file,
            wait,
            sort,
            desc,
            top,
        } => {
            sweep(
                client,
                file,
                wait,
                (sort.unwrap_or(DEFAULT_SORT), desc),
                top,
                json,
            )
            .await
        }
        Remote::Jobs { status, limit } => jobs(client, status, limit, json).await,
    }
}

/// `seasim submit`: the job's acceptance, or with `wait` its end.
async fn submit(
    client: &Client,
    file: Option<&Path>,
    wait: bool,
    json: bool,
) -> Result<(), CliError> {
    let text = crate::run::read_text(file)?;
    let accepted = client.submit(text).await?;
    if !wait {
        print_accepted(&accepted.body, accepted.value.id, json);
        return Ok(());
    }
    let id = accepted.value.id;
    eprintln!("job {id} accepted");
    let bar = fraction_bar();
    let job = client
        .wait_job(id, |j| {
            bar.set_position(permille(j.progress));
            bar.set_message(j.status.as_str());
        })
        .await?;
    bar.finish_and_clear();
    print_job(&job.value, &job.body, json);
    ended(&job.value)
}

/// `seasim status`: the job as it stands; an ended job's exit code says how it ended.
async fn status(client: &Client, id: Uuid, json: bool) -> Result<(), CliError> {
    let job = client.job(id).await?;
    print_job(&job.value, &job.body, json);
    if job.value.status.is_final() {
        ended(&job.value)
    } else {
        Ok(())
    }
}

/// `seasim watch`: the job's live stream, then the job.
async fn watch_job(client: &Client, id: Uuid, json: bool) -> Result<(), CliError> {
    watch(client, id).await?;
    let job = client.job(id).await?;
    print_job(&job.value, &job.body, json);
    if !job.value.status.is_final() {
        // The server closed the stream without a final message (it is shutting down).
        return Err(CliError::Server(format!(
            "the stream of job {id} ended while the job is {}",
            job.value.status
        )));
    }
    ended(&job.value)
}

/// `seasim cancel`.
async fn cancel(client: &Client, id: Uuid, json: bool) -> Result<(), CliError> {
    let answer = client.cancel(id).await?;
    if json {
        println!("{}", answer.body);
    } else {
        println!("{} {}", answer.value.id, answer.value.status);
    }
    Ok(())
}

/// `seasim trace`: the job's trace as CSV in `out`. It goes to a file beside `out` first, so
/// that a failed download leaves no partial file under the name asked for.
async fn trace(client: &Client, id: Uuid, out: &Path) -> Result<(), CliError> {
    let part = out.with_extension("csv.part");
    let mut file = tokio::fs::File::create(&part)
        .await
        .map_err(|e| CliError::io(&part, e))?;
    let written = client.trace_csv(id, &mut file).await;
    drop(file);
    match written {
        Ok(n) => {
            tokio::fs::rename(&part, out)
                .await
                .map_err(|e| CliError::io(out, e))?;
            eprintln!("wrote {n} bytes to {}", out.display());
            Ok(())
        }
        Err(e) => {
            let _ = tokio::fs::remove_file(&part).await;
            Err(e.into())
        }
    }
}

/// `seasim sweep`: the sweep's acceptance, or with `wait` its table sorted by `sort` (a metric;
/// with `desc`, largest first), its `top` rows.
async fn sweep(
    client: &Client,
    file: &Path,
    wait: bool,
    (sort, desc): (&str, bool),
    top: usize,
    json: bool,
) -> Result<(), CliError> {
    if !METRIC_KEYS.contains(&sort) {
        return Err(CliError::Usage(format!(
            "--sort: unknown metric `{sort}`; one of {}",
            METRIC_KEYS.join(", ")
        )));
    }
    let text = crate::run::read_text(Some(file))?;
    let accepted = client.submit_sweep(text).await?;
    if !wait {
        print_accepted(&accepted.body, accepted.value.id, json);
        return Ok(());
    }
    let a = &accepted.value;
    eprintln!(
        "sweep {} accepted: {} points, {} distinct",
        a.id, a.points, a.unique_points
    );
    let bar = ProgressBar::new(a.points as u64).with_style(style(
        "{bar:40} {pos}/{len} points {msg} [{elapsed_precise}]",
    ));
    let sweep = client
        .wait_sweep(a.id, Some(sort), desc, |s| {
            bar.set_position(s.done as u64);
        })
        .await?;
    bar.finish_and_clear();
    if json {
        println!("{}", sweep.body);
    } else {
        print_sweep(&sweep.value, sort, top);
    }
    Ok(())
}

/// `seasim jobs`: the newest `limit` jobs, of one `status` if given.
async fn jobs(
    client: &Client,
    status: Option<&str>,
    limit: u32,
    json: bool,
) -> Result<(), CliError> {
    let status = status
        .map(|s| {
            JobStatus::parse(s).ok_or_else(|| {
                CliError::Usage(format!(
                    "--status: unknown status `{s}`; one of {}",
                    JobStatus::ALL.map(JobStatus::as_str).join(", ")
                ))
            })
        })
        .transpose()?;
    let page = client.jobs(status, limit).await?;
    if json {
        println!("{}", page.body);
        return Ok(());
    }
    let mut t = table();
    t.set_header(
        ["id", "name", "status", "progress", "created (UTC)"]
            .into_iter()
            .chain(KEY_METRICS),
    );
    for j in &page.value.jobs {
        let m = j.result.as_ref().map(|r| r.metrics);
        let mut row = vec![
            j.id.to_string(),
            j.name.clone().unwrap_or_default(),
            j.status.to_string(),
            format!("{:.0} %", j.progress * 100.0),
            created(j.created_ms),
        ];
        row.extend(
            KEY_METRICS
                .iter()
                .map(|k| metric_text(m.and_then(|m| m.get(k)))),
        );
        t.add_row(row);
    }
    println!("{t}");
    println!(
        "{} of {} jobs{}",
        page.value.jobs.len(),
        page.value.total,
        status.map_or(String::new(), |s| format!(" {s}"))
    );
    Ok(())
}

/// Follow job `id`'s stream to its final message, with a progress bar of simulated time and the
/// current |e|.
async fn watch(client: &Client, id: Uuid) -> Result<(), CliError> {
    let mut stream = client.stream(id, 20.0).await?;
    let bar = fraction_bar();
    let mut abs_e = f64::NAN;
    let mut t_s = 0.0;
    loop {
        let msg = stream.next().await?;
        match msg {
            None | Some(LiveMsg::Final { .. }) => break,
            Some(LiveMsg::State {
                status,
                progress,
                t_s: t,
                sample,
            }) => {
                bar.set_position(permille(progress));
                t_s = t;
                if let Some(s) = sample {
                    abs_e = s.e.abs();
                }
                bar.set_prefix(status.as_str());
            }
            Some(LiveMsg::Sample(s)) => {
                abs_e = s.e.abs();
                t_s = s.t;
            }
            Some(LiveMsg::Progress {
                t_s: t, fraction, ..
            }) => {
                t_s = t;
                bar.set_position(permille(fraction));
            }
            Some(LiveMsg::Status { status }) => bar.set_prefix(status.as_str()),
            Some(LiveMsg::Lagged { .. } | LiveMsg::Error { .. }) => {}
        }
        bar.set_message(format!("t = {t_s:.3} s  |e| = {abs_e:.3e} rad"));
    }
    bar.finish_and_clear();
    Ok(())
}

/// An accepted submission: the server's JSON, or the id alone (for scripts: `id=$(seasim submit)`).
fn print_accepted(body: &str, id: Uuid, json: bool) {
    if json {
        println!("{body}");
    } else {
        println!("{id}");
    }
}

fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar())
}

/// A bar over a fraction, in thousandths.
fn fraction_bar() -> ProgressBar {
    ProgressBar::new(1000).with_style(style(
        "{prefix:>9} {bar:40} {percent:>3} % {msg} [{elapsed_precise}]",
    ))
}

fn permille(fraction: f64) -> u64 {
    (fraction.clamp(0.0, 1.0) * 1000.0).round() as u64
}

fn parse_id(id: &str) -> Result<Uuid, CliError> {
    Uuid::parse_str(id).map_err(|_| CliError::Usage(format!("`{id}` is not a job id (a UUID)")))
}

/// Exit 4 unless the job succeeded.
fn ended(job: &JobView) -> Result<(), CliError> {
    match job.status {
        JobStatus::Succeeded | JobStatus::Queued | JobStatus::Running => Ok(()),
        s => Err(CliError::JobEnded {
            id: job.id,
            status: s,
            message: job
                .result
                .as_ref()
                .and_then(|r| r.message.clone())
                .or_else(|| job.error.clone()),
        }),
    }
}

fn table() -> Table {
    let mut t = Table::new();
    t.load_preset(UTF8_FULL_CONDENSED);
    t
}

/// A metric for a table: whole numbers (step counts) as they are, others to 7 significant digits.
fn metric_text(value: Option<f64>) -> String {
    match value {
        Some(x) if x.fract() == 0.0 && x.abs() < 1e15 => format!("{x}"),
        Some(x) => format!("{x:.6e}"),
        None => String::new(),
    }
}

fn created(ms: i64) -> String {
    let t = std::time::UNIX_EPOCH + std::time::Duration::from_millis(ms.max(0) as u64);
    humantime::format_rfc3339_seconds(t).to_string()
}

fn print_job(job: &JobView, body: &str, json: bool) {
    if json {
        println!("{body}");
        return;
    }
    let mut t = table();
    t.set_header(["job", &job.id.to_string()]);
    if let Some(n) = &job.name {
        t.add_row(["name", n]);
    }
    t.add_row(["status", job.status.as_str()]);
    t.add_row(["progress", &format!("{:.1} %", job.progress * 100.0)]);
    t.add_row(["created (UTC)", &created(job.created_ms)]);
    if let Some(w) = job.wall_s {
        t.add_row(["wall time", &format!("{w:.3} s")]);
    }
    t.add_row(["attempts", &job.attempts.to_string()]);
    if let Some(s) = job.sweep_id {
        t.add_row(["sweep", &s.to_string()]);
    }
    if let Some(r) = &job.result {
        t.add_row(["run status", &format!("{:?}", r.status).to_lowercase()]);
        if let Some(m) = &r.message {
            t.add_row(["message", m]);
        }
        for w in &r.warnings {
            t.add_row(["warning", w]);
        }
        // A reduced-plant run has no motor: no rows for its voltage and current.
        let motor = r.metrics.tracking.motor.is_some();
        for (k, v) in r.metrics.values() {
            if motor || !MOTOR_METRIC_KEYS.contains(&k) {
                t.add_row([k, &metric_text(v)]);
            }
        }
    }
    if let Some(e) = &job.error {
        t.add_row(["error", e]);
    }
    println!("{t}");
}

fn print_sweep(sweep: &SweepView, sort: &str, top: usize) {
    let mut columns: Vec<String> = vec!["index".into()];
    columns.extend(sweep.axes.iter().cloned());
    columns.push("status".into());
    let mut metrics: Vec<&str> = vec![sort];
    metrics.extend(KEY_METRICS.iter().filter(|k| **k != sort));
    columns.extend(metrics.iter().map(std::string::ToString::to_string));
    let mut t = table();
    t.set_header(columns);
    for r in sweep.rows.iter().take(top) {
        let m = r.metrics.as_ref();
        let mut row = vec![r.index.to_string()];
        row.extend(sweep.axes.iter().map(|a| {
            r.values
                .get(a)
                .and_then(serde_json::Value::as_f64)
                .map_or(String::new(), |v| v.to_string())
        }));
        row.push(r.status.to_string());
        row.extend(
            metrics
                .iter()
                .map(|k| metric_text(m.and_then(|m| m.get(k)))),
        );
        t.add_row(row);
    }
    println!("{t}");
    let by: Vec<String> = JobStatus::ALL
        .iter()
        .filter_map(|s| {
            sweep
                .by_status
                .get(s.as_str())
                .map(|n| format!("{n} {}", s.as_str()))
        })
        .collect();
    println!(
        "sweep {}: {} points ({} distinct), {}; the best {} by {sort} shown",
        sweep.id,
        sweep.points,
        sweep.unique_points,
        by.join(", "),
        top.min(sweep.rows.len())
    );
}
