//! The variant search's changes to backtrack sampling
//! (docs/notes/bt-variant-search.md), each behind a `[backtrack]` key that
//! is off by default, so the default sampler draws as before.

use std::collections::VecDeque;

use crate::replay::storage::Storage;
use crate::replay::EndKind;

/// `success_only`: an episode that terminated on a reward above its mean
/// one (reaching a goal, not falling). Over its stored transitions, in order.
pub(crate) fn is_success(kind: EndKind, rewards: &[f32]) -> bool {
    let Some(&last) = rewards.last() else {
        return false;
    };
    let mean = rewards.iter().map(|&r| f64::from(r)).sum::<f64>() / rewards.len() as f64;
    kind == EndKind::Terminated && f64::from(last) > mean
}

/// `horizon_by = "td_error"`: the batches' mean |TD error|, an exponential
/// average over about the last `1 / RATE` batches, against the first batch's.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct TdFall {
    /// `(first, recent)`, `None` before the first batch.
    means: Option<(f64, f64)>,
}

impl TdFall {
    const RATE: f64 = 0.01;

    pub fn add(&mut self, td_errors: &[f32]) {
        if td_errors.is_empty() {
            return;
        }
        let m = td_errors.iter().map(|&d| f64::from(d.abs())).sum::<f64>() / td_errors.len() as f64;
        self.means = Some(match self.means {
            None => (m, m),
            Some((first, recent)) => (first, recent + Self::RATE * (m - recent)),
        });
    }

    /// How far the horizon has moved, `1 - recent / first` in [0, 1]; 0
    /// before the first batch or when the first batch had no error.
    pub fn fraction(&self) -> f64 {
        match self.means {
            Some((first, recent)) if first > 0.0 => (1.0 - recent / first).clamp(0.0, 1.0),
            _ => 0.0,
        }
    }

    /// For a checkpoint: `f64::to_bits` of both means, so that a restored
    /// buffer moves its horizon exactly as the saved one.
    pub fn bits(&self) -> Option<[u64; 2]> {
        self.means.map(|(f, r)| [f.to_bits(), r.to_bits()])
    }

    pub fn from_bits(bits: Option<[u64; 2]>) -> Self {
        TdFall {
            means: bits.map(|[f, r]| (f64::from_bits(f), f64::from_bits(r))),
        }
    }
}

/// `sweep`: the ids of ended episodes' transitions waiting to be replayed,
/// each episode from its last step to its first (Episodic Backward Update).
#[derive(Debug, Default)]
pub(crate) struct Sweep {
    queue: VecDeque<u64>,
}

impl Sweep {
    /// Queues an ended episode's transitions, given oldest first.
    pub fn add(&mut self, ids: impl DoubleEndedIterator<Item = u64>) {
        self.queue.extend(ids.rev());
    }

    /// The slot of the next queued transition still stored, if any.
    pub fn next(&mut self, storage: &Storage) -> Option<usize> {
        while let Some(id) = self.queue.pop_front() {
            if let Some(slot) = storage.slot_of(id) {
                return Some(slot);
            }
        }
        None
    }

    pub fn ids(&self) -> Vec<u64> {
        self.queue.iter().copied().collect()
    }

    pub fn restore(&mut self, ids: Vec<u64>) {
        self.queue = ids.into();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_success_terminates_above_the_mean_reward() {
        assert!(is_success(EndKind::Terminated, &[-1.0, -1.0, 10.0]));
        assert!(!is_success(EndKind::Truncated, &[-1.0, -1.0, 10.0]));
        // A fall: CartPole's last reward is its mean one.
        assert!(!is_success(EndKind::Terminated, &[1.0, 1.0, 1.0]));
        assert!(!is_success(EndKind::Terminated, &[0.0, 0.0, -100.0]));
        assert!(!is_success(EndKind::Terminated, &[]));
    }

    #[test]
    fn td_fall_moves_with_the_error_against_the_first_batch() {
        let mut t = TdFall::default();
        assert_eq!(t.fraction(), 0.0);
        t.add(&[2.0, -2.0]);
        assert_eq!(t.fraction(), 0.0);
        for _ in 0..2000 {
            t.add(&[0.5, -0.5]);
        }
        assert!((t.fraction() - 0.75).abs() < 1e-6, "{}", t.fraction());
        // A rising error never moves the horizon back below h0.
        for _ in 0..2000 {
            t.add(&[8.0]);
        }
        assert_eq!(t.fraction(), 0.0);
        assert_eq!(TdFall::from_bits(t.bits()), t);
        assert_eq!(TdFall::from_bits(None), TdFall::default());
    }
}
