//! `report.md` and `runs.json`.

use super::claims::{
    ABOUT_FACTOR, Claim, FAR_BETTER_FACTOR, OVERSHOOT_RATIO, PAPER_REL_ERROR, REL_TOL,
};
use super::runs::{
    FIG2_WINDOW_S, Knob, RunMetrics, RunRecord, STEADY_WINDOW_S, spread, sweep_runs,
};
use serde::Serialize;
use sim_engine::{MetricsConfig, Scenario};
use std::fmt::Write;

/// The top level of `runs.json`.
#[derive(Debug, Serialize)]
pub struct RunsFile<'a> {
    /// How the numbers are defined.
    pub definitions: Definitions,
    /// One entry per distinct gain set (the base gains once, shared by Fig. 2 and all four sweeps).
    pub runs: &'a [RunRecord],
    /// The judged claims.
    pub claims: &'a [Claim],
}

/// The definitions behind the numbers, repeated in `runs.json` so that it stands on its own.
#[derive(Debug, Serialize)]
pub struct Definitions {
    /// Simulated time of every run (s).
    pub duration_s: f64,
    /// Half-width of the settling band (rad).
    pub settle_band_rad: f64,
    /// Window start of the Fig. 2 claims (s).
    pub fig2_window_from_s: f64,
    /// Window start of the steady-state metrics (s).
    pub steady_window_from_s: f64,
    /// `|phi_d|` floor of the relative error (rad).
    pub rel_floor_rad: f64,
    /// Relative change that counts as a change in the trend rules.
    pub trend_rel_tol: f64,
    /// Overshoot ratio above which a run counts as overshooting.
    pub overshoot_ratio_threshold: f64,
}

impl Definitions {
    /// The definitions in force.
    pub fn current() -> Self {
        let cfg = MetricsConfig::default();
        Self {
            duration_s: Scenario::default().duration_s,
            settle_band_rad: cfg.settle_band_rad,
            fig2_window_from_s: FIG2_WINDOW_S,
            steady_window_from_s: STEADY_WINDOW_S,
            rel_floor_rad: cfg.rel_floor_rad,
            trend_rel_tol: REL_TOL,
            overshoot_ratio_threshold: OVERSHOOT_RATIO,
        }
    }
}

/// Escape a Markdown table cell (`|e|` would otherwise split the cell).
fn cell(s: &str) -> String {
    s.replace('|', "\\|")
}

fn sci(v: f64) -> String {
    format!("{v:.3e}")
}

fn opt(v: Option<f64>, f: impl Fn(f64) -> String, none: &str) -> String {
    v.map_or_else(|| none.to_string(), f)
}

/// The Markdown report.
pub fn markdown(runs: &[RunRecord], claims: &[Claim]) -> String {
    let d = Definitions::current();
    let mut md = String::new();
    // Each section appends to `md`. Writing to a String cannot fail; `let _ =` keeps the
    // formatting calls terse.
    header(&mut md, d.duration_s, runs.len());
    definitions(&mut md, &d);
    runs_table(&mut md, &d, runs);
    observations(&mut md, runs);
    claims_table(&mut md, claims);
    md
}

/// The title, what the runs are (`n_runs` of them, `duration_s` each) and the two figures.
fn header(md: &mut String, duration_s: f64, n_runs: usize) {
    let _ = writeln!(md, "# Reproduction of the paper's Figs 2 and 3\n");
    let _ = writeln!(
        md,
        "Written by `seasim reproduce`. Every run is the paper's Fig. 2 scenario (reduced plant, \
         Table I parameters, nominal model = plant, no disturbance, sign switching, default gait, \
         {duration_s} s from rest, RK4 with the engine's automatic step) with one gain changed at \
         a time. The base gains (c = 10, rho = 3, k1 = 1, k2 = 5) are run once and shared by \
         Fig. 2 and all four Fig. 3 sweeps: {n_runs} distinct runs.\n"
    );
    let _ = writeln!(md, "![Fig. 2](fig2.png)\n\n![Fig. 3](fig3.png)\n");
}

/// The "Definitions" section: how each metric is measured and the rules behind the verdicts.
fn definitions(md: &mut String, d: &Definitions) {
    let _ = writeln!(md, "## Definitions\n");
    let _ = writeln!(
        md,
        "- **Transient time**: the settling time, the first instant after which |e| stays within \
         {} rad to the end of the run; \"never\" if the run ends outside the band (a never-settling \
         run counts as having the longest transient, a diverged run as never settling and as having \
         an infinite steady-state error).",
        d.settle_band_rad
    );
    let _ = writeln!(
        md,
        "- **Steady-state error**: max |e| and RMS e over the window [{} s, {} s].",
        d.steady_window_from_s, d.duration_s
    );
    let _ = writeln!(
        md,
        "- **After the transient** (claims a, j): the window [{} s, {} s], docs/model.md expecting the \
         transient to be over within a second.",
        d.fig2_window_from_s, d.duration_s
    );
    let _ = writeln!(
        md,
        "- **Relative error**: max |e| / |phi_d| over the window, where |phi_d| >= {} rad (near \
         the reference's zero crossings the ratio says nothing about tracking).",
        d.rel_floor_rad
    );
    let _ = writeln!(
        md,
        "- **Overshoot**: how far e swings past zero against the sign of e(0) (rad; e(0) = \
         phi_d(0) = 0.41 rad), also as a fraction of |e(0)|; a run *overshoots* when that \
         fraction is above {} %.",
        100.0 * d.overshoot_ratio_threshold
    );
    let _ = writeln!(
        md,
        "- **Trend claims** (\"raising X shortens ...\"): over the sweep's four values in \
         increasing order, every consecutive step moves the metric the claimed way by more than \
         {} % => *holds*; only the first-to-last change does => *partly*; otherwise *does not \
         hold*. Claims f and i apply the rule to both max |e| and RMS e: both hold => holds, \
         neither holds even partly => does not hold, else partly.",
        100.0 * d.trend_rel_tol
    );
    let _ = writeln!(
        md,
        "- **About 0.02 rad** (claim a): within a factor {ABOUT_FACTOR} of it; **under 10 %**: \
         relative error below {} %; **far better than 0.02 rad** (claim j): at least \
         {FAR_BETTER_FACTOR} x smaller. Claims a, g, j with two conditions: both met => holds, \
         one => partly, none => does not hold.",
        100.0 * PAPER_REL_ERROR
    );
    let _ = writeln!(
        md,
        "- U_eq is in m/s^2; its total variation (TV, sum of |change| between integrator steps) \
         over the steady-state window measures chattering.\n"
    );
}

/// The "Runs" section: a table with one row per run.
fn runs_table(md: &mut String, d: &Definitions, runs: &[RunRecord]) {
    let _ = writeln!(md, "## Runs\n");
    let _ = writeln!(
        md,
        "| run | c | rho | k1 | k2 | status | settling time (s) | overshoot (rad) | overshoot / \
         \\|e(0)\\| | max \\|e\\| after {f2} s (rad) | max \\|e\\| after {ss} s (rad) | RMS e \
         after {ss} s (rad) | max \\|e\\|/\\|phi_d\\| after {ss} s | peak \\|U_eq\\| (m/s^2) | TV \
         of U_eq after {ss} s (m/s^2) | max \\|e\\| over the last gait cycle (rad) |",
        f2 = d.fig2_window_from_s,
        ss = d.steady_window_from_s
    );
    let _ = writeln!(md, "|{}", "---|".repeat(16));
    for r in runs {
        run_row(md, r);
    }
}

/// The row of run `r`: its gains and status, then its metrics ("-" in each cell if it has none).
fn run_row(md: &mut String, r: &RunRecord) {
    let status = match &r.detail {
        None => r.status.clone(),
        Some(why) => format!("{} ({})", r.failure_note(), why),
    };
    let _ = write!(
        md,
        "| {} | {} | {} | {} | {} | {} |",
        r.id,
        r.c,
        r.rho,
        r.k1,
        r.k2,
        cell(&status)
    );
    match &r.metrics {
        None => {
            let _ = writeln!(md, "{}", " - |".repeat(11));
        }
        Some(m) => metric_cells(md, m),
    }
}

/// The metric cells of a run's row, ending the row.
fn metric_cells(md: &mut String, m: &RunMetrics) {
    let _ = writeln!(
        md,
        " {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
        opt(m.settling_time_s, |v| format!("{v:.3}"), "never"),
        opt(m.overshoot_rad, sci, "-"),
        opt(m.overshoot_ratio, |v| format!("{:.3} %", 100.0 * v), "-"),
        sci(m.after_1s.max_abs_error_rad),
        sci(m.after_2s.max_abs_error_rad),
        sci(m.after_2s.rms_error_rad),
        opt(
            m.after_2s.max_rel_error,
            |v| format!("{:.3} %", 100.0 * v),
            "-"
        ),
        sci(m.peak_abs_u_eq_m_s2),
        sci(m.after_2s.total_variation_u_eq_m_s2),
        sci(m.max_abs_error_last_cycle_rad),
    );
}

/// The "Claims" section: a table with one row per judged claim.
fn claims_table(md: &mut String, claims: &[Claim]) {
    let _ = writeln!(md, "\n## Claims\n");
    let _ = writeln!(
        md,
        "docs/model.md section 7, one row per claim; the verdicts are computed from the runs above by \
         the rules under Definitions.\n"
    );
    let _ = writeln!(md, "| id | claim | measured | verdict |");
    let _ = writeln!(md, "|---|---|---|---|");
    for c in claims {
        let _ = writeln!(
            md,
            "| ({}) | {} | {} | **{}** |",
            c.id,
            cell(&c.text),
            cell(&c.measured),
            c.verdict.as_str()
        );
    }
}

/// Facts about the runs that the claims do not ask for but that explain their verdicts.
fn observations(md: &mut String, runs: &[RunRecord]) {
    let _ = writeln!(md, "\n## Observations\n");
    for knob in Knob::ALL {
        let present: Vec<&RunRecord> = sweep_runs(runs, knob)
            .into_iter()
            .filter_map(|(_, r)| r)
            .collect();
        let tv: Vec<String> = present
            .iter()
            .filter_map(|r| r.metrics.as_ref())
            .map(|m| format!("{:.3e}", m.after_2s.total_variation_u_eq_m_s2))
            .collect();
        let _ = writeln!(
            md,
            "- Sweep of {}: phi(t) of its {} runs differs by at most {:.3e} rad at any instant; \
             TV of U_eq after {STEADY_WINDOW_S} s: {} m/s^2.",
            knob.name(),
            present.len(),
            spread(&present),
            tv.join(", ")
        );
    }
    let ratios: Vec<(&str, f64, f64)> = runs
        .iter()
        .filter(|r| r.succeeded())
        .filter_map(|r| {
            r.metrics.as_ref().map(|m| {
                (
                    r.id.as_str(),
                    m.max_abs_error_last_cycle_rad,
                    m.max_abs_error_last_cycle_rad / m.after_2s.max_abs_error_rad,
                )
            })
        })
        .collect();
    if let Some(worst) = ratios.iter().copied().max_by(|a, b| a.2.total_cmp(&b.2)) {
        let from = runs
            .iter()
            .find_map(|r| r.metrics.as_ref().map(|m| m.last_cycle_from_s))
            .unwrap_or(f64::NAN);
        let decays = worst.2 < 0.5;
        let _ = writeln!(
            md,
            "- Error floor: max |e| over the last gait cycle (t >= {from:.1} s) is at most {:.3e} times \
             max |e| after {STEADY_WINDOW_S} s in every succeeded run (largest ratio: run {}, \
             last-cycle max |e| {:.3e} rad). {}",
            worst.2,
            worst.0,
            worst.1,
            if decays {
                "The error keeps decaying instead of settling on a floor, so the \"steady-state \
                 error\" after 2 s measures how far the transient's tail has decayed by then."
            } else {
                "At least one run's error settles on a floor rather than decaying."
            }
        );
    }
}
