//! The runs behind Figs 2 and 3: which gain sets, how each is simulated and what is kept of it.

use serde::Serialize;
use sim_engine::{Gains, Metrics, Recorder, Sample, Scenario, Solver, Status, simulate};

/// Start of the window the Fig. 2 claims look at (s): the engine's default, since docs/model.md expects
/// the transient to be over within a second.
pub const FIG2_WINDOW_S: f64 = 1.0;
/// Start of the "steady-state" window the Fig. 3 claims look at (s): late enough that even the
/// slowest gain set of the sweeps has left its initial transient.
pub const STEADY_WINDOW_S: f64 = 2.0;

/// The gain being swept in one Fig. 3 panel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Knob {
    /// Sliding-surface slope `c`.
    C,
    /// Switching gain `rho`.
    Rho,
    /// First backstepping gain `k1`.
    K1,
    /// Second backstepping gain `k2`.
    K2,
}

impl Knob {
    /// All four, in the paper's order.
    pub const ALL: [Knob; 4] = [Knob::C, Knob::Rho, Knob::K1, Knob::K2];

    /// The symbol as plain text (`rho`, not a Greek letter: fonts and Markdown stay simple).
    pub fn name(self) -> &'static str {
        match self {
            Knob::C => "c",
            Knob::Rho => "rho",
            Knob::K1 => "k1",
            Knob::K2 => "k2",
        }
    }

    /// The values the sweep visits, increasing; the Fig. 2 value is among them.
    pub fn values(self) -> [f64; 4] {
        match self {
            Knob::C => [5.0, 10.0, 20.0, 40.0],
            Knob::Rho => [1.0, 3.0, 10.0, 30.0],
            Knob::K1 => [0.5, 1.0, 5.0, 20.0],
            Knob::K2 => [1.0, 5.0, 25.0, 100.0],
        }
    }

    /// This gain's value in `g`.
    pub fn get(self, g: &Gains) -> f64 {
        match self {
            Knob::C => g.c,
            Knob::Rho => g.rho,
            Knob::K1 => g.k1,
            Knob::K2 => g.k2,
        }
    }

    /// `g` with this gain set to `v`.
    pub fn with(self, mut g: Gains, v: f64) -> Gains {
        match self {
            Knob::C => g.c = v,
            Knob::Rho => g.rho = v,
            Knob::K1 => g.k1 = v,
            Knob::K2 => g.k2 = v,
        }
        g
    }
}

/// The window-dependent metrics of one run, for one window start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowMetrics {
    /// Window start (s); the window ends with the run.
    pub from_s: f64,
    /// Largest `|e|` in the window (rad).
    pub max_abs_error_rad: f64,
    /// RMS of `e` over the window (rad).
    pub rms_error_rad: f64,
    /// Largest `|e| / |phi_d|` in the window where `|phi_d| >= 0.05` rad.
    pub max_rel_error: Option<f64>,
    /// RMS of `U_eq` over the window (m/s^2).
    pub rms_u_eq_m_s2: f64,
    /// Total variation of `U_eq` over the window (m/s^2).
    pub total_variation_u_eq_m_s2: f64,
}

impl WindowMetrics {
    /// The window metrics of a run; NaN (printed as such) where its window was empty, which the
    /// report's runs, all longer than their windows' starts, do not meet.
    fn new(from_s: f64, m: &Metrics) -> Self {
        let w = |x: Option<f64>| x.unwrap_or(f64::NAN);
        Self {
            from_s,
            max_abs_error_rad: w(m.max_abs_error_after_transient_rad),
            rms_error_rad: w(m.rms_error_rad),
            max_rel_error: m.max_rel_error_after_transient,
            rms_u_eq_m_s2: w(m.rms_u_eq_m_s2),
            total_variation_u_eq_m_s2: w(m.total_variation_u_eq_m_s2),
        }
    }
}

/// What one simulated run measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunMetrics {
    /// First time after which `|e|` stays within 0.02 rad to the end (s); `None`: never.
    pub settling_time_s: Option<f64>,
    /// How far `e` swings past zero against its initial sign (rad).
    pub overshoot_rad: Option<f64>,
    /// `overshoot_rad / |e(0)|`.
    pub overshoot_ratio: Option<f64>,
    /// Largest `|e|` over the whole run (rad).
    pub max_abs_error_rad: f64,
    /// Largest `|U_eq|` over the whole run (m/s^2).
    pub peak_abs_u_eq_m_s2: f64,
    /// Largest `|Delta|` over the whole run (m).
    pub peak_abs_delta_m: f64,
    /// Window metrics from [`FIG2_WINDOW_S`].
    pub after_1s: WindowMetrics,
    /// Window metrics from [`STEADY_WINDOW_S`] (the Fig. 3 "steady state").
    pub after_2s: WindowMetrics,
    /// Largest `|e|` over the last gait cycle of the run, from the 1 kHz telemetry (rad): whether
    /// the error reaches a floor or keeps decaying.
    pub max_abs_error_last_cycle_rad: f64,
    /// Start of that last cycle (s).
    pub last_cycle_from_s: f64,
    /// The RK4 step the engine chose (s).
    pub rk4_dt_s: f64,
}

/// One distinct gain set and what became of it: an entry of `runs.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRecord {
    /// Short stable name: `base` for the Fig. 2 gains, else e.g. `k1=20`.
    pub id: String,
    /// Which gain this run changes from Fig. 2 (`None` for the base run).
    pub knob: Option<Knob>,
    /// The gains.
    pub c: f64,
    /// The gains.
    pub rho: f64,
    /// The gains.
    pub k1: f64,
    /// The gains.
    pub k2: f64,
    /// The gains.
    pub lambda: f64,
    /// `succeeded`, `diverged`, `cancelled`, `failed` (step limit) or `refused` (the engine would
    /// not run the scenario).
    pub status: String,
    /// Why it diverged, failed or was refused.
    pub detail: Option<String>,
    /// Simulated time reached (s); `None` when refused.
    pub end_time_s: Option<f64>,
    /// The metrics; `None` when refused.
    pub metrics: Option<RunMetrics>,
    /// The telemetry, for plotting only (1 kHz).
    #[serde(skip)]
    pub samples: Vec<Sample>,
}

impl RunRecord {
    /// The gains of this run.
    pub fn gains(&self) -> Gains {
        Gains {
            c: self.c,
            rho: self.rho,
            k1: self.k1,
            k2: self.k2,
            lambda: self.lambda,
        }
    }

    /// Whether the run reached the end of its scenario.
    pub fn succeeded(&self) -> bool {
        self.status == "succeeded"
    }

    /// A short human note for diverged or refused runs (legend text), empty when it succeeded.
    pub fn failure_note(&self) -> String {
        match (self.status.as_str(), self.end_time_s) {
            ("succeeded", _) => String::new(),
            ("refused", _) => "refused by the engine".into(),
            (s, Some(t)) => format!("{s} at {t:.3} s"),
            (s, None) => s.to_string(),
        }
    }
}

/// The Fig. 2 scenario with `gains`, metrics windowed from `window_s`, by RK4 at its automatic
/// step: the figures show `U_eq` and `Delta` with the internal mode's ringing, which RK4 resolves
/// and the default solver (Rodas5P here) damps.
pub fn scenario(gains: Gains, window_s: f64) -> Scenario {
    let mut sc = Scenario {
        gains,
        solver: Solver::Rk4 { dt_s: None },
        ..Scenario::default()
    };
    sc.metrics.transient_s = window_s;
    sc
}

/// The distinct gain sets: the Fig. 2 base first, then each sweep's values other than the base's,
/// in sweep order. The four sweeps share the base run, so 1 + 4 x 3 = 13 runs.
pub fn gain_sets() -> Vec<(String, Option<Knob>, Gains)> {
    let base = Gains::default();
    let mut sets = vec![("base".to_string(), None, base)];
    for knob in Knob::ALL {
        for v in knob.values() {
            if v != knob.get(&base) {
                sets.push((
                    format!("{}={v}", knob.name()),
                    Some(knob),
                    knob.with(base, v),
                ));
            }
        }
    }
    sets
}

/// Simulate one gain set: once with telemetry and the steady-state window, once more (metrics only)
/// with the Fig. 2 window. The engine windows its metrics on the integrator's own nodes; running it
/// twice is cheaper and more exact than re-deriving window metrics from the 1 kHz telemetry.
pub fn run_one(id: String, knob: Option<Knob>, gains: Gains) -> RunRecord {
    let mut rec = RunRecord {
        id,
        knob,
        c: gains.c,
        rho: gains.rho,
        k1: gains.k1,
        k2: gains.k2,
        lambda: gains.lambda,
        status: "refused".into(),
        detail: None,
        end_time_s: None,
        metrics: None,
        samples: Vec::new(),
    };
    let mut recorder = Recorder::default();
    let sc = scenario(gains, STEADY_WINDOW_S);
    let steady = match simulate(&sc, &mut recorder) {
        Ok(o) => o,
        Err(e) => {
            rec.detail = Some(e.to_string());
            return rec;
        }
    };
    let fig2 = match simulate(&scenario(gains, FIG2_WINDOW_S), &mut ()) {
        Ok(o) => o,
        Err(e) => {
            rec.detail = Some(e.to_string());
            return rec;
        }
    };
    rec.status = steady.status.as_str().to_string();
    rec.detail = match &steady.status {
        Status::Succeeded => None,
        Status::Diverged { reason, .. } => Some(reason.clone()),
        Status::Cancelled { .. } => Some("cancelled".into()),
        Status::StepLimit { .. } => Some("step limit reached".into()),
    };
    rec.end_time_s = Some(steady.end_time_s);
    let m = &steady.metrics;
    let last_cycle_from_s = sc.duration_s - sc.reference.period_s().unwrap_or(sc.duration_s);
    let max_abs_error_last_cycle_rad = recorder
        .samples
        .iter()
        .filter(|x| x.t >= last_cycle_from_s)
        .map(|x| x.e.abs())
        .fold(0.0, f64::max);
    rec.metrics = Some(RunMetrics {
        settling_time_s: m.settling_time_s,
        overshoot_rad: m.overshoot_rad,
        overshoot_ratio: m.overshoot_ratio,
        max_abs_error_rad: m.max_abs_error_rad,
        peak_abs_u_eq_m_s2: m.peak_abs_u_eq_m_s2,
        peak_abs_delta_m: m.peak_abs_delta_m,
        after_1s: WindowMetrics::new(FIG2_WINDOW_S, &fig2.metrics),
        after_2s: WindowMetrics::new(STEADY_WINDOW_S, m),
        max_abs_error_last_cycle_rad,
        last_cycle_from_s,
        rk4_dt_s: steady.stats.dt_s,
    });
    rec.samples = recorder.samples;
    rec
}

/// Run every gain set of [`gain_sets`], spread over the machine's cores, in their order.
pub fn run_all() -> Vec<RunRecord> {
    let sets = gain_sets();
    let workers = std::thread::available_parallelism()
        .map_or(1, usize::from)
        .clamp(1, sets.len());
    let mut slots: Vec<Option<RunRecord>> = vec![None; sets.len()];
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                let sets = &sets;
                scope.spawn(move || {
                    sets.iter()
                        .enumerate()
                        .skip(w)
                        .step_by(workers)
                        .map(|(i, (id, knob, g))| (i, run_one(id.clone(), *knob, *g)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            // A worker only panics if the engine does; let that panic surface here.
            let done = match h.join() {
                Ok(done) => done,
                Err(p) => std::panic::resume_unwind(p),
            };
            for (i, rec) in done {
                slots[i] = Some(rec);
            }
        }
    });
    slots.into_iter().flatten().collect()
}

/// Largest difference in `phi` between any two of `runs` at the same telemetry instant (rad):
/// how much a sweep's gain actually changes the response.
pub fn spread(runs: &[&RunRecord]) -> f64 {
    let n = runs.iter().map(|r| r.samples.len()).min().unwrap_or(0);
    (0..n)
        .map(|i| {
            let (lo, hi) = runs
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                    (lo.min(r.samples[i].phi), hi.max(r.samples[i].phi))
                });
            hi - lo
        })
        .fold(0.0, f64::max)
}

/// The runs of `knob`'s sweep, in value order (`None` where the gain set is missing).
pub fn sweep_runs(runs: &[RunRecord], knob: Knob) -> Vec<(f64, Option<&RunRecord>)> {
    let base = Gains::default();
    knob.values()
        .iter()
        .map(|&v| {
            let g = knob.with(base, v);
            (v, runs.iter().find(|r| r.gains() == g))
        })
        .collect()
}
