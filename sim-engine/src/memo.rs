//! [`Memo`]: results of the pure computations that validating and running scenarios repeat.
//!
//! A stability bound costs a few thousand `g(phi)` evaluations and an eigenvalue scan, and a
//! Fourier reference's range a thousand evaluations of the series: a large part of a short run's
//! cost. A sweep's points and a margin search's runs share plants and references, so a caller that
//! runs many scenarios keeps one `Memo` and passes it in ([`crate::simulate_in`],
//! [`crate::Scenario::check`]); the engine holds none of its own. A memo keeps the most recent
//! results keyed by the exact bits of every input the computation reads, so a hit returns exactly
//! what computing again would: `0.0` and `-0.0`, or two NaNs of different payloads, are different
//! keys, which at worst computes a value twice. It is shared by reference across threads (each
//! list behind its own lock).

use std::collections::VecDeque;
use std::sync::Mutex;

/// How many recent results each of a memo's lists keeps.
pub(crate) const MEMO_CAPACITY: usize = 64;

/// Recent stability bounds and reference ranges, by their exact inputs (see the module docs).
#[derive(Default)]
pub struct Memo {
    /// `max |g|` over an angle range, by nominal parameters and range.
    pub(crate) g_max: Lru<[u64; 12], f64>,
    /// The stable step, by method, the gains as the error dynamics use them, and `max |g|`.
    pub(crate) step: Lru<[u64; 7], f64>,
    /// Ranges of Fourier references, by span and coefficients.
    pub(crate) fourier_range: Lru<Vec<u64>, (f64, f64)>,
}

impl Memo {
    /// An empty memo.
    pub const fn new() -> Self {
        Self {
            g_max: Lru::new(),
            step: Lru::new(),
            fourier_range: Lru::new(),
        }
    }
}

impl std::fmt::Debug for Memo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Memo")
            .field("g_max", &self.g_max.lock().len())
            .field("step", &self.step.lock().len())
            .field("fourier_range", &self.fourier_range.lock().len())
            .finish()
    }
}

/// The most recent results of one computation; least recently used entries go first.
pub(crate) struct Lru<K, V> {
    entries: Mutex<VecDeque<(K, V)>>,
}

impl<K, V> Default for Lru<K, V> {
    fn default() -> Self {
        Self::new()
    }
}

impl<K, V> Lru<K, V> {
    /// An empty list.
    pub(crate) const fn new() -> Self {
        Self {
            entries: Mutex::new(VecDeque::new()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<(K, V)>> {
        // The entries are whole after any panic (pushes and removals only), so a poisoned lock is
        // taken as it is.
        self.entries
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

impl<K: PartialEq, V: Copy> Lru<K, V> {
    /// The value stored for `key`, or `compute()` (outside the lock; two threads may both compute
    /// a value, and they compute the same one).
    pub(crate) fn get_or_compute(&self, key: K, compute: impl FnOnce() -> V) -> V {
        {
            let mut entries = self.lock();
            if let Some(i) = entries.iter().position(|(k, _)| *k == key)
                && let Some(hit) = entries.remove(i)
            {
                let value = hit.1;
                entries.push_back(hit);
                return value;
            }
        }
        let value = compute();
        let mut entries = self.lock();
        if !entries.iter().any(|(k, _)| *k == key) {
            if entries.len() == MEMO_CAPACITY {
                entries.pop_front();
            }
            entries.push_back((key, value));
        }
        value
    }

    /// How many results are kept.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.lock().len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    #[test]
    fn a_hit_does_not_compute_and_the_least_recently_used_goes_first() {
        let memo: Lru<u64, f64> = Lru::new();
        let calls = Cell::new(0);
        let f = |k: u64| {
            memo.get_or_compute(k, || {
                calls.set(calls.get() + 1);
                k as f64 * 0.5
            })
        };
        assert_eq!(f(1), 0.5);
        assert_eq!(f(1), 0.5);
        assert_eq!(calls.get(), 1);
        for k in 2..=MEMO_CAPACITY as u64 {
            f(k);
        }
        assert_eq!(memo.len(), MEMO_CAPACITY);
        // Touch 1, then add one more: 2 (now the oldest) goes, 1 stays.
        f(1);
        f(1000);
        assert_eq!(memo.len(), MEMO_CAPACITY);
        let before = calls.get();
        f(1);
        assert_eq!(calls.get(), before, "1 was evicted");
        f(2);
        assert_eq!(calls.get(), before + 1, "2 was kept");
    }
}
