//! Tracking metrics, accumulated node by node as the integrator advances.
//!
//! Integrals are trapezoidal over the integrator's own nodes (every accepted step), which for a
//! piecewise-linear signal is exact. The *evaluation window* is `[transient_s, end]`: an interval that
//! straddles its start is cut there, with the signal linearly interpolated, so window integrals do not
//! depend on where the steps happen to fall.

/// What the metrics look at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsConfig {
    /// Start of the evaluation window (s); the transient before it is excluded from the window metrics.
    pub transient_s: f64,
    /// Half-width of the settling band on `|e|` (rad).
    pub settle_band_rad: f64,
    /// `|e| / |phi_d|` is only taken where `|phi_d|` is at least this (rad): near the reference's zero
    /// crossings the ratio says nothing about tracking.
    pub rel_floor_rad: f64,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self {
            transient_s: 1.0,
            settle_band_rad: 0.02,
            rel_floor_rad: 0.05,
        }
    }
}

/// One node's worth of signals.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Node {
    /// Time (s).
    pub t: f64,
    /// Tracking error `e = phi_d - phi` (rad).
    pub e: f64,
    /// Reference (rad).
    pub phi_d: f64,
    /// Spring deflection `Delta` (m).
    pub delta: f64,
    /// Control input `U_eq` (m/s^2).
    pub u_eq: f64,
    /// The motor's voltage and current, on the electromechanical plant.
    pub motor: Option<MotorSample>,
}

/// The motor's input voltage and armature current at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MotorSample {
    /// `V_in` (V).
    #[cfg_attr(feature = "serde", serde(rename = "v_in_v"))]
    pub v_in: f64,
    /// `I` (A).
    pub current_a: f64,
}

/// Voltage and current metrics of a run on the electromechanical plant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct MotorMetrics {
    /// Largest `|V_in|` over the whole run (V); absent on the reduced plant.
    #[cfg_attr(feature = "utoipa", schema(required = false))]
    pub peak_abs_v_in_v: f64,
    /// RMS of `V_in` over the window (V); `None` (absent) when the window is empty.
    #[cfg_attr(
        feature = "serde",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub rms_v_in_v: Option<f64>,
    /// Largest `|I|` over the whole run (A); absent on the reduced plant.
    #[cfg_attr(feature = "utoipa", schema(required = false))]
    pub peak_abs_current_a: f64,
    /// RMS of `I` over the window (A); `None` (absent) when the window is empty.
    #[cfg_attr(
        feature = "serde",
        serde(default, skip_serializing_if = "Option::is_none")
    )]
    pub rms_current_a: Option<f64>,
}

/// The metrics of a run. Units are in the names: `_rad`, `_s`, `_m`, `_m_s2` (m/s^2).
///
/// The window metrics cover `[transient_s, end]`, where the end is where the run stopped: a run
/// that diverged or was cancelled has the metrics of the time it ran, over the `window_s` it
/// reached. A window that is empty (the run ended at or before `transient_s`) measured nothing:
/// its metrics are `None` (null), never a zero that would read as perfect tracking. With the
/// `serde` feature the motor's metrics are fields of the same object, absent for the reduced plant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct Metrics {
    /// Largest `|e|` over the whole run (rad).
    pub max_abs_error_rad: f64,
    /// Largest `|e|` in the evaluation window (rad).
    pub max_abs_error_after_transient_rad: Option<f64>,
    /// RMS of `e` over the window (rad).
    pub rms_error_rad: Option<f64>,
    /// `int |e| dt` over the window (rad s).
    pub iae_rad_s: Option<f64>,
    /// `int e^2 dt` over the window (rad^2 s).
    pub ise_rad2_s: Option<f64>,
    /// `int t |e| dt` over the window, `t` from the start of the run (rad s^2).
    pub itae_rad_s2: Option<f64>,
    /// First time after which `|e|` stays within the settling band to the end (s); `None` if the run
    /// ends outside it.
    pub settling_time_s: Option<f64>,
    /// How far `e` swings past zero to the side opposite its initial sign, over the whole run (rad);
    /// `None` when the run starts with zero error.
    pub overshoot_rad: Option<f64>,
    /// `overshoot_rad / |e(0)|` (dimensionless).
    pub overshoot_ratio: Option<f64>,
    /// Largest `|e| / |phi_d|` in the window where `|phi_d| >= rel_floor_rad` (dimensionless).
    pub max_rel_error_after_transient: Option<f64>,
    /// Largest `|Delta|` over the whole run (m).
    pub peak_abs_delta_m: f64,
    /// Largest `|U_eq|` over the whole run (m/s^2).
    pub peak_abs_u_eq_m_s2: f64,
    /// RMS of `U_eq` over the window (m/s^2).
    pub rms_u_eq_m_s2: Option<f64>,
    /// Total variation `sum |U_eq(n+1) - U_eq(n)|` over the window's nodes (m/s^2): chattering.
    pub total_variation_u_eq_m_s2: Option<f64>,
    /// Length of the evaluation window (s).
    pub window_s: f64,
    /// Voltage and current, on the electromechanical plant: with the `serde` feature, fields of
    /// the metrics' own object, absent on the reduced plant.
    #[cfg_attr(feature = "serde", serde(flatten))]
    #[cfg_attr(feature = "utoipa", schema(nullable = false))]
    pub motor: Option<MotorMetrics>,
}

/// Accumulates [`Metrics`] from successive nodes. Holds no buffers: constant memory, no allocation.
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    cfg: MetricsConfig,
    prev: Option<Node>,
    e0: f64,
    max_abs_e: f64,
    max_abs_e_win: f64,
    iae: f64,
    ise: f64,
    itae: f64,
    int_u2: f64,
    tv_u: f64,
    settle: Option<f64>,
    overshoot: f64,
    max_rel: Option<f64>,
    peak_delta: f64,
    peak_u: f64,
    window: f64,
    /// Peaks of `|V_in|`, `|I|` and the window's integrals of their squares.
    motor: Option<[f64; 4]>,
}

impl MetricsAccumulator {
    /// An empty accumulator.
    pub fn new(cfg: MetricsConfig) -> Self {
        Self {
            cfg,
            prev: None,
            e0: 0.0,
            max_abs_e: 0.0,
            max_abs_e_win: 0.0,
            iae: 0.0,
            ise: 0.0,
            itae: 0.0,
            int_u2: 0.0,
            tv_u: 0.0,
            settle: None,
            overshoot: 0.0,
            max_rel: None,
            peak_delta: 0.0,
            peak_u: 0.0,
            window: 0.0,
            motor: None,
        }
    }

    /// Add the next node (times must increase).
    #[inline]
    pub fn push(&mut self, n: Node) {
        let ae = n.e.abs();
        self.max_abs_e = self.max_abs_e.max(ae);
        self.peak_delta = self.peak_delta.max(n.delta.abs());
        self.peak_u = self.peak_u.max(n.u_eq.abs());
        if let Some(m) = n.motor {
            let acc = self.motor.get_or_insert([0.0; 4]);
            acc[0] = acc[0].max(m.v_in.abs());
            acc[1] = acc[1].max(m.current_a.abs());
        }
        if ae > self.cfg.settle_band_rad {
            self.settle = None;
        } else if self.settle.is_none() {
            self.settle = Some(n.t);
        }
        let tw = self.cfg.transient_s;
        if n.t >= tw {
            self.max_abs_e_win = self.max_abs_e_win.max(ae);
            let ar = n.phi_d.abs();
            if ar >= self.cfg.rel_floor_rad {
                let r = ae / ar;
                self.max_rel = Some(self.max_rel.map_or(r, |m: f64| m.max(r)));
            }
        }
        match self.prev {
            None => self.e0 = n.e,
            Some(p) => {
                self.overshoot = self.overshoot.max(-self.e0.signum() * n.e);
                if n.t > tw {
                    // The part of [p.t, n.t] inside the window, with p interpolated to the window start.
                    let a = if p.t >= tw { p } else { lerp(&p, &n, tw) };
                    let h = n.t - a.t;
                    let t_abs = |x: &Node| x.t * x.e.abs();
                    self.iae += 0.5 * h * (a.e.abs() + n.e.abs());
                    self.ise += 0.5 * h * (a.e * a.e + n.e * n.e);
                    self.itae += 0.5 * h * (t_abs(&a) + t_abs(&n));
                    self.int_u2 += 0.5 * h * (a.u_eq * a.u_eq + n.u_eq * n.u_eq);
                    if let (Some(acc), Some(ma), Some(mn)) = (&mut self.motor, a.motor, n.motor) {
                        acc[2] += 0.5 * h * (ma.v_in * ma.v_in + mn.v_in * mn.v_in);
                        acc[3] +=
                            0.5 * h * (ma.current_a * ma.current_a + mn.current_a * mn.current_a);
                    }
                    self.window += h;
                    if p.t >= tw {
                        self.tv_u += (n.u_eq - p.u_eq).abs();
                    }
                }
            }
        }
        self.prev = Some(n);
    }

    /// The metrics of the nodes so far.
    pub fn finish(&self) -> Metrics {
        let measured = self.window > 0.0;
        let win = |x: f64| measured.then_some(x);
        let rms = |int: f64| win((int / self.window).sqrt());
        let (overshoot_rad, overshoot_ratio) = if self.e0 == 0.0 {
            (None, None)
        } else {
            (Some(self.overshoot), Some(self.overshoot / self.e0.abs()))
        };
        Metrics {
            max_abs_error_rad: self.max_abs_e,
            max_abs_error_after_transient_rad: win(self.max_abs_e_win),
            rms_error_rad: rms(self.ise),
            iae_rad_s: win(self.iae),
            ise_rad2_s: win(self.ise),
            itae_rad_s2: win(self.itae),
            settling_time_s: self.settle,
            overshoot_rad,
            overshoot_ratio,
            max_rel_error_after_transient: self.max_rel.filter(|_| measured),
            peak_abs_delta_m: self.peak_delta,
            peak_abs_u_eq_m_s2: self.peak_u,
            rms_u_eq_m_s2: rms(self.int_u2),
            total_variation_u_eq_m_s2: win(self.tv_u),
            window_s: self.window,
            motor: self.motor.map(|acc| MotorMetrics {
                peak_abs_v_in_v: acc[0],
                rms_v_in_v: rms(acc[2]),
                peak_abs_current_a: acc[1],
                rms_current_a: rms(acc[3]),
            }),
        }
    }
}

fn lerp(a: &Node, b: &Node, t: f64) -> Node {
    let w = (t - a.t) / (b.t - a.t);
    let l = |x: f64, y: f64| x + w * (y - x);
    Node {
        t,
        e: l(a.e, b.e),
        phi_d: l(a.phi_d, b.phi_d),
        delta: l(a.delta, b.delta),
        u_eq: l(a.u_eq, b.u_eq),
        motor: a.motor.zip(b.motor).map(|(ma, mb)| MotorSample {
            v_in: l(ma.v_in, mb.v_in),
            current_a: l(ma.current_a, mb.current_a),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cfg: MetricsConfig, n: usize, t_end: f64, sig: impl Fn(f64) -> Node) -> Metrics {
        let mut acc = MetricsAccumulator::new(cfg);
        for i in 0..=n {
            acc.push(sig(t_end * i as f64 / n as f64));
        }
        acc.finish()
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * (1.0 + b.abs())
    }

    /// The window from `transient_s` on, the settling band at 0.02 rad and the relative error's
    /// floor at 0.05 rad, which the closed forms below assume.
    fn window_from(transient_s: f64) -> MetricsConfig {
        MetricsConfig {
            transient_s,
            settle_band_rad: 0.02,
            rel_floor_rad: 0.05,
        }
    }

    /// `e = 0.5 e^{-t}` over [0, 4] with the window from 1 s: every integral in closed form.
    #[test]
    fn exponential_decay_in_closed_form() {
        let m = run(window_from(1.0), 400_000, 4.0, |t| Node {
            t,
            e: 0.5 * (-t).exp(),
            phi_d: 1.0,
            delta: -0.001 * t,
            u_eq: 2.0 * t,
            motor: Some(MotorSample {
                v_in: 3.0 * t,
                current_a: -2.0,
            }),
        });
        // The motor's peaks over the run, RMS over the window [1, 4]:
        // sqrt(int_1^4 9 t^2 dt / 3) = sqrt(63).
        let motor = m.motor.expect("motor metrics");
        assert!(close(motor.peak_abs_v_in_v, 12.0, 1e-9));
        assert!(close(motor.rms_v_in_v.expect("window"), 63f64.sqrt(), 1e-6));
        assert!(close(motor.peak_abs_current_a, 2.0, 1e-12));
        assert!(close(motor.rms_current_a.expect("window"), 2.0, 1e-9));
        let (a, b) = (1.0f64, 4.0f64);
        let iae = 0.5 * ((-a).exp() - (-b).exp());
        let ise = 0.125 * ((-2.0 * a).exp() - (-2.0 * b).exp());
        // int t e^{-t} = -(t + 1) e^{-t}
        let itae = 0.5 * ((a + 1.0) * (-a).exp() - (b + 1.0) * (-b).exp());
        assert!(close(m.max_abs_error_rad, 0.5, 1e-12));
        let w = |x: Option<f64>| x.expect("a window of 3 s");
        assert!(close(
            w(m.max_abs_error_after_transient_rad),
            0.5 * (-1.0f64).exp(),
            1e-9
        ));
        assert!(
            close(w(m.iae_rad_s), iae, 1e-9),
            "{:?} {}",
            m.iae_rad_s,
            iae
        );
        assert!(close(w(m.ise_rad2_s), ise, 1e-9));
        assert!(close(w(m.itae_rad_s2), itae, 1e-9));
        assert!(close(w(m.rms_error_rad), (ise / 3.0).sqrt(), 1e-9));
        assert!(close(m.window_s, 3.0, 1e-12));
        // |e| = 0.02 at t = ln 25.
        let ts = m.settling_time_s.expect("settles");
        assert!((ts - 25f64.ln()).abs() < 2e-5, "{ts}");
        assert_eq!(m.overshoot_rad, Some(0.0));
        assert!(close(
            m.max_rel_error_after_transient.expect("rel"),
            0.5 * (-1.0f64).exp(),
            1e-9
        ));
        assert!(close(m.peak_abs_delta_m, 0.004, 1e-12));
        assert!(close(m.peak_abs_u_eq_m_s2, 8.0, 1e-12));
        // U = 2t: int_1^4 4 t^2 = 4/3 (64 - 1) = 84; RMS = sqrt(84 / 3); TV = 2 (4 - 1) = 6.
        assert!(close(w(m.rms_u_eq_m_s2), 28f64.sqrt(), 1e-9));
        assert!(close(w(m.total_variation_u_eq_m_s2), 6.0, 1e-6));
    }

    /// A run that ends at the transient's end (or diverges before it) measured nothing in its
    /// window: every window metric is `None`, the whole-run ones are still there.
    #[test]
    fn an_empty_window_measures_nothing() {
        let cfg = MetricsConfig::default();
        for t_end in [0.5, 1.0] {
            let m = run(cfg, 100, t_end, |t| Node {
                t,
                e: 0.1,
                phi_d: 1.0,
                u_eq: t,
                motor: Some(MotorSample {
                    v_in: 1.0,
                    current_a: 1.0,
                }),
                ..Node::default()
            });
            assert_eq!(m.window_s, 0.0);
            for (name, v) in [
                (
                    "max_abs_error_after_transient_rad",
                    m.max_abs_error_after_transient_rad,
                ),
                ("rms_error_rad", m.rms_error_rad),
                ("iae_rad_s", m.iae_rad_s),
                ("ise_rad2_s", m.ise_rad2_s),
                ("itae_rad_s2", m.itae_rad_s2),
                (
                    "max_rel_error_after_transient",
                    m.max_rel_error_after_transient,
                ),
                ("rms_u_eq_m_s2", m.rms_u_eq_m_s2),
                ("total_variation_u_eq_m_s2", m.total_variation_u_eq_m_s2),
            ] {
                assert_eq!(v, None, "{name} of an empty window ending at {t_end} s");
            }
            let motor = m.motor.expect("motor");
            assert_eq!((motor.rms_v_in_v, motor.rms_current_a), (None, None));
            assert_eq!((m.max_abs_error_rad, motor.peak_abs_v_in_v), (0.1, 1.0));
        }
    }

    /// A damped oscillation: overshoot, relative error floor and an unsettled end.
    #[test]
    fn overshoot_and_unsettled_runs() {
        let cfg = window_from(0.0);
        // e = 0.4 cos(pi t): swings to -0.4 at t = 1.
        let m = run(cfg, 15_000, 1.5, |t| Node {
            t,
            e: 0.4 * (std::f64::consts::PI * t).cos(),
            phi_d: if t < 0.5 { 0.01 } else { 2.0 },
            delta: 0.0,
            u_eq: (std::f64::consts::PI * t).sin(),
            motor: None,
        });
        assert!(m.motor.is_none());
        assert!(close(m.overshoot_rad.expect("defined"), 0.4, 1e-9));
        assert!(close(m.overshoot_ratio.expect("defined"), 1.0, 1e-9));
        // Only samples with |phi_d| = 2 count: max |e| there is 0.4 (at t = 1), so ratio 0.2.
        assert!(close(
            m.max_rel_error_after_transient.expect("rel"),
            0.2,
            1e-6
        ));
        // |e| <= 0.02 iff |cos(pi t)| <= 0.05: from t = 1.5 - asin(0.05) / pi on, to the end.
        let ts = m.settling_time_s.expect("settles at the end");
        let expect = 1.5 - 0.05f64.asin() / std::f64::consts::PI;
        assert!(ts >= expect && ts - expect < 2e-4, "{ts} vs {expect}");
        // Total variation of sin(pi t) on [0, 1.5]: up 1, down 2 = 3.
        assert!(close(
            m.total_variation_u_eq_m_s2.expect("window"),
            3.0,
            1e-6
        ));
        // A run that ends outside the band has no settling time; zero initial error, no overshoot.
        let m = run(cfg, 100, 1.0, |t| Node {
            t,
            e: t,
            ..Node::default()
        });
        assert_eq!(m.settling_time_s, None);
        assert_eq!(m.overshoot_rad, None);
        assert_eq!(m.max_rel_error_after_transient, None);
    }
}
