//! The qualitative claims of docs/model.md section 7, judged from the runs.
//!
//! Every verdict is computed here from the measured metrics; nothing is assumed. The rules are
//! deliberately simple and written out in the report so that a reader can redo them by hand:
//!
//! - *trend* claims ("raising X shortens the transient") look at the sweep's four values in
//!   increasing order: every consecutive step moves the metric the claimed way by more than
//!   [`REL_TOL`] => holds; only the first-to-last change does => partly; otherwise does not hold;
//! - a run that never settles has an infinite transient time, which compares as longer than any
//!   finite one; a run that diverges counts as never settling and as having an infinite
//!   steady-state error;
//! - "overshoot" means the error swinging past zero, against its initial sign, by more than
//!   [`OVERSHOOT_RATIO`] of the initial error.

use super::runs::{FIG2_WINDOW_S, Knob, RunMetrics, RunRecord, STEADY_WINDOW_S};
use serde::Serialize;
use sim_engine::Gains;

/// Relative change below which two values count as equal (1 %).
pub const REL_TOL: f64 = 0.01;
/// Overshoot, as a fraction of `|e(0)|`, above which a run counts as overshooting (5 %).
pub const OVERSHOOT_RATIO: f64 = 0.05;
/// The paper's Fig. 2 error level after the transient (rad).
pub const PAPER_ERROR_RAD: f64 = 0.02;
/// "About 0.02 rad": within this factor of it (0.01 to 0.04 rad).
pub const ABOUT_FACTOR: f64 = 2.0;
/// The paper's relative-error bound (10 %).
pub const PAPER_REL_ERROR: f64 = 0.10;
/// "Far better than 0.02 rad": at least this factor below it (so under 0.002 rad).
pub const FAR_BETTER_FACTOR: f64 = 10.0;
/// docs/model.md's transient duration (s).
pub const MODEL_TRANSIENT_S: f64 = 1.0;

/// A claim's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Our runs agree.
    Holds,
    /// Our runs agree with part of it.
    Partly,
    /// Our runs disagree.
    DoesNotHold,
    /// A run the claim needs was refused or never produced metrics.
    NotMeasurable,
}

impl Verdict {
    /// The words used in the report.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::Partly => "partly",
            Verdict::DoesNotHold => "does not hold",
            Verdict::NotMeasurable => "not measurable",
        }
    }

    /// Holds if both do, does not hold if neither holds even partly, partly otherwise.
    fn and(self, other: Verdict) -> Verdict {
        use Verdict::{DoesNotHold, Holds, NotMeasurable, Partly};
        match (self, other) {
            (NotMeasurable, _) | (_, NotMeasurable) => NotMeasurable,
            (Holds, Holds) => Holds,
            (DoesNotHold, DoesNotHold) => DoesNotHold,
            _ => Partly,
        }
    }

    /// From how many of `n` conditions are met: all => holds, none => does not hold.
    fn from_count(met: usize, n: usize) -> Verdict {
        if met == n {
            Verdict::Holds
        } else if met == 0 {
            Verdict::DoesNotHold
        } else {
            Verdict::Partly
        }
    }
}

/// One judged claim.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim {
    /// `a` to `j`.
    pub id: char,
    /// The claim, as docs/model.md section 7 states it.
    #[serde(rename = "claim")]
    pub text: String,
    /// What we measured, with the numbers.
    pub measured: String,
    /// The verdict.
    pub verdict: Verdict,
}

/// Which way a trend claim says the metric moves as the gain rises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dir {
    Up,
    Down,
}

/// The direction of the change from `a` to `b`, `None` when it is within [`REL_TOL`] (infinite
/// values, for runs that never settle, compare as larger than any finite one and equal to each
/// other).
fn step(a: f64, b: f64) -> Option<Dir> {
    match (a.is_infinite(), b.is_infinite()) {
        (true, true) => None,
        (true, false) => Some(Dir::Down),
        (false, true) => Some(Dir::Up),
        (false, false) => {
            let scale = a.abs().max(b.abs());
            if scale == 0.0 || (b - a).abs() <= REL_TOL * scale {
                None
            } else if b > a {
                Some(Dir::Up)
            } else {
                Some(Dir::Down)
            }
        }
    }
}

/// The trend rule of the module docs.
fn trend(values: &[f64], want: Dir) -> Verdict {
    let (Some(first), Some(last)) = (values.first(), values.last()) else {
        return Verdict::NotMeasurable;
    };
    if values.windows(2).all(|w| step(w[0], w[1]) == Some(want)) {
        Verdict::Holds
    } else if step(*first, *last) == Some(want) {
        Verdict::Partly
    } else {
        Verdict::DoesNotHold
    }
}

/// Format an error with 3 significant digits in scientific notation; `inf` (a run that did not
/// finish) as "diverged".
fn sci(v: f64) -> String {
    if v.is_infinite() {
        "diverged".into()
    } else {
        format!("{v:.2e}")
    }
}

/// Format a list of values.
fn list(values: &[f64], f: fn(f64) -> String) -> String {
    values.iter().map(|v| f(*v)).collect::<Vec<_>>().join(", ")
}

/// Settling time in seconds with 3 decimals, "never" when the run did not settle (or diverged).
fn secs(v: f64) -> String {
    if v.is_infinite() {
        "never".into()
    } else {
        format!("{v:.3}")
    }
}

/// One sweep: the gain values and each run's metrics, in increasing gain order.
struct Sweep<'a> {
    knob: Knob,
    values: Vec<f64>,
    metrics: Vec<&'a RunMetrics>,
    /// Whether each run reached the end. One that did not (diverged) never settled and has no
    /// steady state: its transient time and steady-state errors count as infinite.
    finished: Vec<bool>,
}

impl<'a> Sweep<'a> {
    /// The sweep of `knob` from `runs`, or `None` if one of its runs is missing or was refused.
    fn find(runs: &'a [RunRecord], knob: Knob) -> Option<Self> {
        let base = Gains::default();
        let mut metrics = Vec::new();
        let mut finished = Vec::new();
        let values = knob.values().to_vec();
        for v in &values {
            let want = knob.with(base, *v);
            let run = runs.iter().find(|r| r.gains() == want)?;
            metrics.push(run.metrics.as_ref()?);
            finished.push(run.succeeded());
        }
        Some(Self {
            knob,
            values,
            metrics,
            finished,
        })
    }

    /// `f` of each run that finished, infinity for the others.
    fn finished_or_inf(&self, f: impl Fn(&RunMetrics) -> Option<f64>) -> Vec<f64> {
        self.metrics
            .iter()
            .zip(&self.finished)
            .map(|(m, ok)| if *ok { f(m) } else { None }.unwrap_or(f64::INFINITY))
            .collect()
    }

    fn settling(&self) -> Vec<f64> {
        self.finished_or_inf(|m| m.settling_time_s)
    }

    fn steady_max(&self) -> Vec<f64> {
        self.finished_or_inf(|m| Some(m.after_2s.max_abs_error_rad))
    }

    fn steady_rms(&self) -> Vec<f64> {
        self.finished_or_inf(|m| Some(m.after_2s.rms_error_rad))
    }

    fn overshoot(&self) -> Vec<f64> {
        self.metrics
            .iter()
            .map(|m| m.overshoot_ratio.unwrap_or(0.0))
            .collect()
    }

    fn head(&self) -> String {
        let vals = self
            .values
            .iter()
            .map(std::string::ToString::to_string)
            .collect::<Vec<_>>()
            .join(", ");
        format!("{} = {vals}", self.knob.name())
    }
}

fn not_measurable(id: char, claim: &str, what: &str) -> Claim {
    Claim {
        id,
        text: claim.into(),
        measured: format!("{what}: a run it needs is missing or was refused by the engine"),
        verdict: Verdict::NotMeasurable,
    }
}

/// Claims (b)-(e): a gain's effect on the transient (settling) time.
fn transient_claim(runs: &[RunRecord], id: char, knob: Knob, want: Dir) -> Claim {
    let verb = if want == Dir::Down {
        "shortens"
    } else {
        "lengthens"
    };
    let claim = format!("Raising {} {verb} the transient (Fig. 3)", knob.name());
    let Some(sw) = Sweep::find(runs, knob) else {
        return not_measurable(id, &claim, knob.name());
    };
    let ts = sw.settling();
    Claim {
        id,
        text: claim,
        measured: format!("settling time for {}: {} s", sw.head(), list(&ts, secs)),
        verdict: trend(&ts, want),
    }
}

/// Claims (f) and (i): a gain's effect on the steady-state error (max |e| and RMS e after 2 s).
fn steady_claim(runs: &[RunRecord], id: char, knob: Knob, want: Dir, claim: &str) -> Claim {
    let Some(sw) = Sweep::find(runs, knob) else {
        return not_measurable(id, claim, knob.name());
    };
    let (mx, rms) = (sw.steady_max(), sw.steady_rms());
    Claim {
        id,
        text: claim.into(),
        measured: format!(
            "after {STEADY_WINDOW_S} s, for {}: max |e| = {} rad; RMS e = {} rad",
            sw.head(),
            list(&mx, sci),
            list(&rms, sci)
        ),
        verdict: trend(&mx, want).and(trend(&rms, want)),
    }
}

/// Judge all ten claims (a)-(j) from `runs`.
pub fn judge(runs: &[RunRecord]) -> Vec<Claim> {
    let fig2 = runs.iter().find(|r| r.knob.is_none());
    let (k1, k2) = (Sweep::find(runs, Knob::K1), Sweep::find(runs, Knob::K2));
    let rho = Sweep::find(runs, Knob::Rho);
    vec![
        fig2_error_claim(fig2),
        transient_claim(runs, 'b', Knob::K1, Dir::Down),
        transient_claim(runs, 'c', Knob::K2, Dir::Down),
        transient_claim(runs, 'd', Knob::Rho, Dir::Down),
        transient_claim(runs, 'e', Knob::C, Dir::Up),
        steady_claim(
            runs,
            'f',
            Knob::C,
            Dir::Down,
            "Raising c lowers the steady-state error (Fig. 3)",
        ),
        gain_overshoot_claim(fig2, k1.as_ref(), k2.as_ref()),
        rho_overshoot_claim(rho.as_ref(), k1.as_ref(), k2.as_ref()),
        steady_claim(
            runs,
            'i',
            Knob::Rho,
            Dir::Up,
            "High rho leaves a larger steady-state error (Fig. 3)",
        ),
        model_claim(fig2),
    ]
}

/// A claim about the Fig. 2 run (`fig2`): when the run finished, `measure` gives what was measured
/// and the verdict from its metrics. The claim cannot hold for a Fig. 2 run that diverged; only a
/// refused or missing one leaves it unmeasurable.
fn fig2_claim(
    fig2: Option<&RunRecord>,
    id: char,
    claim: &str,
    measure: impl FnOnce(&RunMetrics) -> (String, Verdict),
) -> Claim {
    let Some((run, m)) = fig2.and_then(|r| Some((r, r.metrics.as_ref()?))) else {
        return not_measurable(id, claim, "the Fig. 2 run");
    };
    let (measured, verdict) = if run.succeeded() {
        measure(m)
    } else {
        (
            format!("the Fig. 2 run {}", run.failure_note()),
            Verdict::DoesNotHold,
        )
    };
    Claim {
        id,
        text: claim.into(),
        measured,
        verdict,
    }
}

/// Claim (a): after the transient the Fig. 2 run's largest |e| is about 0.02 rad (within
/// [`ABOUT_FACTOR`]) and its relative error under [`PAPER_REL_ERROR`].
fn fig2_error_claim(fig2: Option<&RunRecord>) -> Claim {
    let claim = "With c = 10, rho = 3, k1 = 1, k2 = 5, after the initial transient the largest \
                 |e| is about 0.02 rad and under 10 % of the reference at every instant (Fig. 2)";
    fig2_claim(fig2, 'a', claim, |m| {
        let w = &m.after_1s;
        let about = w.max_abs_error_rad >= PAPER_ERROR_RAD / ABOUT_FACTOR
            && w.max_abs_error_rad <= PAPER_ERROR_RAD * ABOUT_FACTOR;
        let rel = w.max_rel_error.unwrap_or(f64::INFINITY);
        let under = rel < PAPER_REL_ERROR;
        let measured = format!(
            "after {FIG2_WINDOW_S} s: max |e| = {} rad ({:.2} x 0.02 rad; \"about\" = \
             within a factor {ABOUT_FACTOR}: {}); max |e|/|phi_d| = {:.2} % (under 10 %: {})",
            sci(w.max_abs_error_rad),
            w.max_abs_error_rad / PAPER_ERROR_RAD,
            yes(about),
            100.0 * rel,
            yes(under)
        );
        let verdict = Verdict::from_count(usize::from(about) + usize::from(under), 2);
        (measured, verdict)
    })
}

/// Claim (g): the runs with the largest k1 and the largest k2 each overshoot, by more than
/// [`OVERSHOOT_RATIO`] and by more than the Fig. 2 run (`fig2`).
fn gain_overshoot_claim(
    fig2: Option<&RunRecord>,
    k1: Option<&Sweep<'_>>,
    k2: Option<&Sweep<'_>>,
) -> Claim {
    let claim = "High k1 and k2 overshoot (Fig. 3)";
    let (Some(k1), Some(k2), Some(b)) = (k1, k2, fig2.and_then(|r| r.metrics.as_ref())) else {
        return not_measurable('g', claim, "k1, k2");
    };
    let b_ratio = b.overshoot_ratio.unwrap_or(0.0);
    let overshoots = |sw: &Sweep<'_>| {
        let top = sw.overshoot().last().copied().unwrap_or(0.0);
        top > OVERSHOOT_RATIO && top > b_ratio
    };
    let met = usize::from(overshoots(k1)) + usize::from(overshoots(k2));
    Claim {
        id: 'g',
        text: claim.into(),
        measured: format!(
            "overshoot / |e(0)| for {}: {} %; for {}: {} % (overshoot = over {} %)",
            k1.head(),
            list(&k1.overshoot(), pct),
            k2.head(),
            list(&k2.overshoot(), pct),
            100.0 * OVERSHOOT_RATIO
        ),
        verdict: Verdict::from_count(met, 2),
    }
}

/// Claim (h): the rho sweep's largest overshoot is at most [`OVERSHOOT_RATIO`] (holds), or at
/// least below the largest of the k1 and k2 sweeps (partly).
fn rho_overshoot_claim(
    rho: Option<&Sweep<'_>>,
    k1: Option<&Sweep<'_>>,
    k2: Option<&Sweep<'_>>,
) -> Claim {
    let claim = "Raising rho hardly creates overshoot (Fig. 3)";
    let (Some(rho), Some(k1), Some(k2)) = (rho, k1, k2) else {
        return not_measurable('h', claim, "rho, k1, k2");
    };
    let top = |v: Vec<f64>| v.into_iter().fold(0.0, f64::max);
    let r = top(rho.overshoot());
    let k = top(k1.overshoot()).max(top(k2.overshoot()));
    let verdict = if r <= OVERSHOOT_RATIO {
        Verdict::Holds
    } else if r < k {
        Verdict::Partly
    } else {
        Verdict::DoesNotHold
    };
    Claim {
        id: 'h',
        text: claim.into(),
        measured: format!(
            "overshoot / |e(0)| for {}: {} % (largest of the k1 and k2 sweeps: {} %)",
            rho.head(),
            list(&rho.overshoot(), pct),
            pct(k)
        ),
        verdict,
    }
}

/// Claim (j), from docs/model.md: the Fig. 2 run settles within [`MODEL_TRANSIENT_S`] and its
/// largest |e| after the transient is at least [`FAR_BETTER_FACTOR`] below 0.02 rad.
fn model_claim(fig2: Option<&RunRecord>) -> Claim {
    let claim = "docs/model.md: on the reduced plant the transient lasts under a second and tracking \
                 after it is far better than 0.02 rad";
    fig2_claim(fig2, 'j', claim, |m| {
        let ts = m.settling_time_s.unwrap_or(f64::INFINITY);
        let short = ts < MODEL_TRANSIENT_S;
        let w = &m.after_1s;
        let far = w.max_abs_error_rad <= PAPER_ERROR_RAD / FAR_BETTER_FACTOR;
        let measured = format!(
            "settling time {} s (under {MODEL_TRANSIENT_S} s: {}); max |e| after {} s = {} \
             rad, {:.1} x below 0.02 rad (far better = {FAR_BETTER_FACTOR} x or more: {}); \
             RMS e after {} s = {} rad; max |e| after {} s = {} rad",
            secs(ts),
            yes(short),
            w.from_s,
            sci(w.max_abs_error_rad),
            PAPER_ERROR_RAD / w.max_abs_error_rad,
            yes(far),
            w.from_s,
            sci(w.rms_error_rad),
            m.after_2s.from_s,
            sci(m.after_2s.max_abs_error_rad)
        );
        let verdict = Verdict::from_count(usize::from(short) + usize::from(far), 2);
        (measured, verdict)
    })
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

/// A ratio as a percentage with 3 significant digits.
fn pct(r: f64) -> String {
    format!("{:.3}", 100.0 * r)
}

#[cfg(test)]
mod tests {
    use super::super::runs::{WindowMetrics, gain_sets};
    use super::*;

    fn window(from_s: f64, e: f64) -> WindowMetrics {
        WindowMetrics {
            from_s,
            max_abs_error_rad: e,
            rms_error_rad: 0.2 * e,
            max_rel_error: Some(2.0 * e),
            rms_u_eq_m_s2: 1.0,
            total_variation_u_eq_m_s2: 1.0,
        }
    }

    /// Synthetic runs of all 13 gain sets: settling time `settle(gains)`, steady-state error
    /// `steady(gains)`, no overshoot, all succeeded.
    fn synthetic(settle: impl Fn(&Gains) -> f64, steady: impl Fn(&Gains) -> f64) -> Vec<RunRecord> {
        gain_sets()
            .into_iter()
            .map(|(id, knob, g)| RunRecord {
                id,
                knob,
                c: g.c,
                rho: g.rho,
                k1: g.k1,
                k2: g.k2,
                lambda: g.lambda,
                status: "succeeded".into(),
                detail: None,
                end_time_s: Some(6.0),
                metrics: Some(RunMetrics {
                    settling_time_s: Some(settle(&g)),
                    overshoot_rad: Some(0.0),
                    overshoot_ratio: Some(0.0),
                    max_abs_error_rad: 0.41,
                    peak_abs_u_eq_m_s2: 1.0,
                    peak_abs_delta_m: 1e-3,
                    after_1s: window(1.0, 0.015),
                    after_2s: window(2.0, steady(&g)),
                    max_abs_error_last_cycle_rad: 0.0,
                    last_cycle_from_s: 4.8,
                    rk4_dt_s: 1e-6,
                }),
                samples: Vec::new(),
            })
            .collect()
    }

    fn verdict(claims: &[Claim], id: char) -> Verdict {
        claims
            .iter()
            .find(|c| c.id == id)
            .map(|c| c.verdict)
            .expect("claim present")
    }

    /// A world where the paper is right about the transients and the steady state: the verdicts
    /// follow the data, not a fixed table.
    #[test]
    fn verdicts_follow_the_data() {
        let runs = synthetic(
            |g| 0.5 / g.k1 + 0.5 / g.k2 + 0.3 / g.rho + 0.01 * g.c,
            |g| 1e-3 * g.rho / g.c,
        );
        let claims = judge(&runs);
        let ids: String = claims.iter().map(|c| c.id).collect();
        assert_eq!(ids, "abcdefghij");
        for id in ['a', 'b', 'c', 'd', 'e', 'f', 'h', 'i'] {
            assert_eq!(verdict(&claims, id), Verdict::Holds, "claim {id}");
        }
        // No overshoot anywhere: (g) fails; (j): settles under 1 s, but 0.015 rad is not far
        // better than 0.02.
        assert_eq!(verdict(&claims, 'g'), Verdict::DoesNotHold);
        assert_eq!(verdict(&claims, 'j'), Verdict::Partly);

        // Flat settling times and errors: every trend claim fails.
        let claims = judge(&synthetic(|_| 0.5, |_| 1e-4));
        for id in ['b', 'c', 'd', 'e', 'f', 'i'] {
            assert_eq!(verdict(&claims, id), Verdict::DoesNotHold, "claim {id}");
        }
    }

    /// A diverged run never settles: the largest k1 diverging turns "raising k1 shortens the
    /// transient" into "does not hold" (first-to-last goes from 2 s to never) rather than leaving it
    /// unmeasurable; a refused one makes it unmeasurable.
    #[test]
    fn diverged_and_refused_runs() {
        let mut runs = synthetic(|g| 1.0 / g.k1, |_| 1e-4);
        let top = runs
            .iter_mut()
            .find(|r| r.id == "k1=20")
            .expect("k1=20 run");
        top.status = "diverged".into();
        let claims = judge(&runs);
        assert_eq!(verdict(&claims, 'b'), Verdict::DoesNotHold);
        assert!(
            claims[1].measured.contains("never"),
            "{}",
            claims[1].measured
        );
        let top = runs
            .iter_mut()
            .find(|r| r.id == "k1=20")
            .expect("k1=20 run");
        top.status = "refused".into();
        top.metrics = None;
        assert_eq!(verdict(&judge(&runs), 'b'), Verdict::NotMeasurable);
        // The Fig. 2 run diverging: (a) and (j) do not hold.
        let mut runs = synthetic(|_| 0.5, |_| 1e-4);
        runs[0].status = "diverged".into();
        let claims = judge(&runs);
        assert_eq!(verdict(&claims, 'a'), Verdict::DoesNotHold);
        assert_eq!(verdict(&claims, 'j'), Verdict::DoesNotHold);
    }

    #[test]
    fn trend_rule() {
        assert_eq!(trend(&[4.0, 3.0, 2.0, 1.0], Dir::Down), Verdict::Holds);
        assert_eq!(trend(&[4.0, 3.0, 3.0, 1.0], Dir::Down), Verdict::Partly);
        assert_eq!(trend(&[4.0, 5.0, 2.0, 1.0], Dir::Down), Verdict::Partly);
        assert_eq!(
            trend(&[1.0, 1.001, 1.0, 1.002], Dir::Down),
            Verdict::DoesNotHold
        );
        assert_eq!(
            trend(&[1.0, 1.001, 1.0, 1.002], Dir::Up),
            Verdict::DoesNotHold
        );
        assert_eq!(
            trend(&[1.0, 2.0, 3.0, 4.0], Dir::Down),
            Verdict::DoesNotHold
        );
        assert_eq!(trend(&[f64::INFINITY, 2.0, 1.0], Dir::Down), Verdict::Holds);
        assert_eq!(trend(&[1.0, 2.0, f64::INFINITY], Dir::Up), Verdict::Holds);
        assert_eq!(
            trend(&[f64::INFINITY, f64::INFINITY], Dir::Down),
            Verdict::DoesNotHold
        );
    }

    #[test]
    fn verdict_combination() {
        assert_eq!(Verdict::Holds.and(Verdict::Holds), Verdict::Holds);
        assert_eq!(Verdict::Holds.and(Verdict::DoesNotHold), Verdict::Partly);
        assert_eq!(
            Verdict::DoesNotHold.and(Verdict::DoesNotHold),
            Verdict::DoesNotHold
        );
        assert_eq!(Verdict::from_count(1, 2), Verdict::Partly);
    }
}
