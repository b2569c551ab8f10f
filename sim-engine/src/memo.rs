//! Memos of pure computations that validation repeats.
//!
//! Submissions, sweep points and the run itself share plants and references, so the same stability
//! bound and reference range are computed again and again (each costs tens to a hundred
//! microseconds, most of what validating a scenario costs). A memo keeps the most recent results
//! keyed by the exact bits of every input the computation reads, so a hit returns exactly what
//! computing again would: `0.0` and `-0.0`, or two NaNs of different payloads, are different keys,
//! which at worst computes a value twice. It holds no I/O and no clock: the engine stays a pure
//! function of its inputs.

use std::collections::VecDeque;
use std::sync::Mutex;

/// How many recent results a memo keeps.
pub(crate) const MEMO_CAPACITY: usize = 64;

/// The most recent results of one computation; least recently used entries go first.
pub(crate) struct Memo<K, V> {
    entries: Mutex<VecDeque<(K, V)>>,
}

impl<K: PartialEq, V: Copy> Memo<K, V> {
    /// An empty memo.
    pub(crate) const fn new() -> Self {
        Self {
            entries: Mutex::new(VecDeque::new()),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, VecDeque<(K, V)>> {
        // The entries are whole after any panic (pushes and removals only), so a poisoned lock is
        // taken as it is.
        self.entries.lock().unwrap_or_else(|p| p.into_inner())
    }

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
        let memo: Memo<u64, f64> = Memo::new();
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
