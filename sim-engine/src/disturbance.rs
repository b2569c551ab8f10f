//! Disturbance torques `tau_D(t)` acting on the link (docs/model.md section 6): a sum of simple profiles.
//!
//! Every profile is a deterministic function of time, so the stages of a Runge-Kutta step, the
//! re-evaluation after a rejected step and a rerun with the same seed all see the same torque.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use std::f64::consts::{PI, TAU};

/// Shape of a single pulse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PulseShape {
    /// Constant torque over the pulse width.
    Rect,
    /// `torque sin(pi (t - start) / width)` over the pulse width.
    HalfSine,
}

impl PulseShape {
    /// The unit pulse at `x = (t - start) / width` and its slope `d / dx` there, both zero outside
    /// `[0, 1)` (`Rect`'s slope is zero everywhere but its edges, which are breakpoints).
    #[inline]
    fn unit(self, x: f64) -> (f64, f64) {
        if !(0.0..1.0).contains(&x) {
            return (0.0, 0.0);
        }
        match self {
            PulseShape::Rect => (1.0, 0.0),
            PulseShape::HalfSine => {
                let (sin, cos) = (PI * x).sin_cos();
                (sin, PI * cos)
            }
        }
    }
}

/// One component of the disturbance profile. Torques in N m, times in s.
#[derive(Debug, Clone, PartialEq)]
pub enum Disturbance {
    /// `torque_nm` at all times.
    Constant {
        /// Torque (N m).
        torque_nm: f64,
    },
    /// `torque_nm` from `start_s` on.
    Step {
        /// Torque after the step (N m).
        torque_nm: f64,
        /// Step time (s).
        start_s: f64,
    },
    /// One pulse of `width_s` starting at `start_s`.
    Pulse {
        /// Pulse shape.
        shape: PulseShape,
        /// Peak torque (N m).
        torque_nm: f64,
        /// Start (s).
        start_s: f64,
        /// Width (s), > 0.
        width_s: f64,
    },
    /// A pulse every `period_s` from `start_s` on: heel strikes once per gait cycle.
    Periodic {
        /// Pulse shape.
        shape: PulseShape,
        /// Peak torque (N m).
        torque_nm: f64,
        /// Time between pulse starts (s), > width.
        period_s: f64,
        /// Start of the first pulse (s).
        start_s: f64,
        /// Width of each pulse (s), > 0.
        width_s: f64,
    },
    /// `offset_nm + amplitude_nm sin(2 pi f t + phase)`.
    Sinusoid {
        /// Amplitude (N m).
        amplitude_nm: f64,
        /// Frequency (Hz).
        frequency_hz: f64,
        /// Phase (rad).
        phase_rad: f64,
    },
    /// Seeded band-limited noise: see [`Noise`].
    Noise(Noise),
}

impl Disturbance {
    /// Torque at `t_s` (N m).
    #[inline]
    pub fn eval(&self, t_s: f64) -> f64 {
        match self {
            Disturbance::Constant { torque_nm } => *torque_nm,
            Disturbance::Step { torque_nm, start_s } => {
                if t_s >= *start_s {
                    *torque_nm
                } else {
                    0.0
                }
            }
            Disturbance::Pulse { .. } | Disturbance::Periodic { .. } => self
                .pulse_at(t_s)
                .map_or(0.0, |(torque_nm, _, (unit, _))| torque_nm * unit),
            Disturbance::Sinusoid {
                amplitude_nm,
                frequency_hz,
                phase_rad,
            } => amplitude_nm * (TAU * frequency_hz * t_s + phase_rad).sin(),
            Disturbance::Noise(n) => n.eval(t_s),
        }
    }

    /// `d tau / dt` at `t_s` (N m/s), where the torque is smooth; at a breakpoint, the rate on
    /// its right.
    pub fn rate(&self, t_s: f64) -> f64 {
        match self {
            Disturbance::Constant { .. } | Disturbance::Step { .. } => 0.0,
            Disturbance::Pulse { .. } | Disturbance::Periodic { .. } => self
                .pulse_at(t_s)
                .map_or(0.0, |(torque_nm, width_s, (_, slope))| {
                    torque_nm * slope / width_s
                }),
            Disturbance::Sinusoid {
                amplitude_nm,
                frequency_hz,
                phase_rad,
            } => amplitude_nm * TAU * frequency_hz * (TAU * frequency_hz * t_s + phase_rad).cos(),
            Disturbance::Noise(n) => n.rate(t_s),
        }
    }

    /// A pulse, or the current one of a train, at `t_s`: its peak torque (N m), its width (s) and
    /// the unit pulse's value and slope there (see [`PulseShape::unit`]); `None` before a train's
    /// first pulse and for the components that are no pulses.
    #[inline]
    fn pulse_at(&self, t_s: f64) -> Option<(f64, f64, (f64, f64))> {
        let (shape, torque_nm, width_s, x) = match self {
            Disturbance::Pulse {
                shape,
                torque_nm,
                start_s,
                width_s,
            } => (shape, torque_nm, width_s, (t_s - start_s) / width_s),
            Disturbance::Periodic {
                shape,
                torque_nm,
                period_s,
                start_s,
                width_s,
            } => {
                let within = within_period(t_s, *start_s, *period_s)?;
                (shape, torque_nm, width_s, within / width_s)
            }
            _ => return None,
        };
        Some((*torque_nm, *width_s, shape.unit(x)))
    }

    /// The first time after `t_s` where the torque or its rate jumps (a step's time, a pulse's
    /// start and end); `None` if there is none. A solver that assumes smoothness ends a step on
    /// each. A periodic train too dense for `t_s`'s precision has none.
    pub fn next_breakpoint(&self, t_s: f64) -> Option<f64> {
        let first = |candidates: &[f64]| {
            candidates
                .iter()
                .copied()
                .filter(|&b| b > t_s)
                .min_by(f64::total_cmp)
        };
        match self {
            Disturbance::Step { start_s, .. } => first(&[*start_s]),
            Disturbance::Pulse {
                start_s, width_s, ..
            } => first(&[*start_s, start_s + width_s]),
            Disturbance::Periodic {
                period_s,
                start_s,
                width_s,
                ..
            } => {
                if t_s < *start_s {
                    return Some(*start_s);
                }
                let k = ((t_s - start_s) / period_s).floor();
                let edge = |j: f64| start_s + (k + j) * period_s;
                first(&[
                    edge(0.0) + width_s,
                    edge(1.0),
                    edge(1.0) + width_s,
                    edge(2.0),
                ])
            }
            Disturbance::Constant { .. } | Disturbance::Sinusoid { .. } | Disturbance::Noise(_) => {
                None
            }
        }
    }
}

/// The time since the start of the current period of a train that starts at `start_s`
/// (s); `None` before it starts.
#[inline]
fn within_period(t_s: f64, start_s: f64, period_s: f64) -> Option<f64> {
    let since = t_s - start_s;
    (since >= 0.0).then(|| since - (since / period_s).floor() * period_s)
}

/// Band-limited noise as a random-phase multisine: `sum_i a sin(2 pi f_i t + p_i)` with `f_i` drawn
/// uniformly from `(0, cutoff_hz]`, `p_i` uniformly from `[0, 2 pi)` and `a = rms sqrt(2 / n)`, so that
/// its mean square over a long window is `rms^2` and it holds no energy above the cutoff. Its values
/// are approximately Gaussian for many components (central limit). The draws come from ChaCha8 seeded
/// by the scenario's seed, so the same seed gives the same signal bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub struct Noise {
    amplitude_nm: f64,
    /// `(2 pi f_i, p_i)`.
    components: Vec<(f64, f64)>,
}

impl Noise {
    /// Draw the noise components.
    pub fn new(rms_nm: f64, cutoff_hz: f64, components: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut unit = || (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        let comps = (0..components)
            .map(|_| {
                let f = cutoff_hz * (1.0 - unit()); // (0, cutoff]
                (TAU * f, TAU * unit())
            })
            .collect();
        Self {
            amplitude_nm: rms_nm * (2.0 / components.max(1) as f64).sqrt(),
            components: comps,
        }
    }

    /// Scale the noise's RMS by `k` (the same components).
    pub(crate) fn scale(&mut self, k: f64) {
        self.amplitude_nm *= k;
    }

    /// Torque at `t_s` (N m).
    #[inline]
    pub fn eval(&self, t_s: f64) -> f64 {
        self.amplitude_nm
            * self
                .components
                .iter()
                .map(|&(w, p)| (w * t_s + p).sin())
                .sum::<f64>()
    }

    /// Its rate at `t_s` (N m/s).
    pub fn rate(&self, t_s: f64) -> f64 {
        self.amplitude_nm
            * self
                .components
                .iter()
                .map(|&(w, p)| w * (w * t_s + p).cos())
                .sum::<f64>()
    }
}

/// The sum of all disturbance components.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Profile {
    /// The components.
    pub parts: Vec<Disturbance>,
}

impl Profile {
    /// Total torque at `t_s` (N m).
    #[inline]
    pub fn eval(&self, t_s: f64) -> f64 {
        // An empty f64 sum is -0.0; a run without disturbance reports +0.
        if self.parts.is_empty() {
            return 0.0;
        }
        self.parts.iter().map(|d| d.eval(t_s)).sum()
    }

    /// Total rate `d tau / dt` at `t_s` (N m/s): see [`Disturbance::rate`].
    pub fn rate(&self, t_s: f64) -> f64 {
        self.parts.iter().map(|d| d.rate(t_s)).sum()
    }

    /// The first breakpoint of any component after `t_s`: see [`Disturbance::next_breakpoint`].
    pub fn next_breakpoint(&self, t_s: f64) -> Option<f64> {
        self.parts
            .iter()
            .filter_map(|d| d.next_breakpoint(t_s))
            .min_by(f64::total_cmp)
    }

    /// Whether there is no disturbance at all.
    pub fn is_empty(&self) -> bool {
        self.parts.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_have_their_closed_forms() {
        let rect = Disturbance::Pulse {
            shape: PulseShape::Rect,
            torque_nm: 2.0,
            start_s: 1.0,
            width_s: 0.1,
        };
        assert_eq!(rect.eval(0.99), 0.0);
        assert_eq!(rect.eval(1.0), 2.0);
        assert_eq!(rect.eval(1.05), 2.0);
        assert_eq!(rect.eval(1.1), 0.0);
        let hs = Disturbance::Pulse {
            shape: PulseShape::HalfSine,
            torque_nm: 2.0,
            start_s: 1.0,
            width_s: 0.1,
        };
        assert!((hs.eval(1.05) - 2.0).abs() < 1e-12);
        assert!((hs.eval(1.025) - 2.0 * (PI / 4.0).sin()).abs() < 1e-12);
        let heel = Disturbance::Periodic {
            shape: PulseShape::Rect,
            torque_nm: -1.5,
            period_s: 1.2,
            start_s: 0.3,
            width_s: 0.02,
        };
        assert_eq!(heel.eval(0.29), 0.0);
        assert_eq!(heel.eval(0.31), -1.5);
        assert_eq!(heel.eval(0.33), 0.0);
        assert_eq!(heel.eval(0.3 + 1.2 * 3.0 + 0.01), -1.5);
        assert_eq!(heel.eval(0.3 + 1.2 * 3.0 + 0.03), 0.0);
        let step = Disturbance::Step {
            torque_nm: 0.7,
            start_s: 2.0,
        };
        let sum = Profile {
            parts: vec![step, Disturbance::Constant { torque_nm: 0.1 }],
        };
        assert_eq!(sum.eval(1.0), 0.1);
        assert_eq!(sum.eval(3.0), 0.7 + 0.1);
        let sine = Disturbance::Sinusoid {
            amplitude_nm: 0.5,
            frequency_hz: 2.0,
            phase_rad: 0.0,
        };
        assert!((sine.eval(0.125) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn noise_is_seeded_band_limited_and_has_its_rms() {
        let a = Noise::new(0.3, 20.0, 64, 7);
        let b = Noise::new(0.3, 20.0, 64, 7);
        let c = Noise::new(0.3, 20.0, 64, 8);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(
            a.components
                .iter()
                .all(|&(w, _)| w > 0.0 && w <= TAU * 20.0)
        );
        let n = 200_000;
        let dt = 1e-3;
        let ms = (0..n)
            .map(|i| a.eval(f64::from(i) * dt).powi(2))
            .sum::<f64>()
            / f64::from(n);
        let rms = ms.sqrt();
        assert!((rms - 0.3).abs() < 0.03, "rms {rms}");
    }
}
