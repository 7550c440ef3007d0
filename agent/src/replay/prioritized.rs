//! Proportional prioritized replay (PER DQN, Schaul et al. 2016).
//!
//! `P(i) = p_i^alpha / sum_j p_j^alpha` with `p_i = |delta_i| + epsilon`; new
//! transitions enter at the largest priority seen so far so that each is
//! replayed at least about once before its TD error is known. IS weights
//! `w_i = (N P(i))^-beta / max_j w_j = (p_i^alpha / min_j p_j^alpha)^-beta`,
//! beta annealed linearly from `beta0` to 1 over training.

use rand::{Rng, RngExt};

use super::snapshot::{Meta, Snapshot};
use super::storage::Storage;
use super::sum_tree::SumTree;
use super::{
    check_lengths, ActionSpec, Batch, ObsLayout, Progress, Replay, ReplayError, SamplerKind,
    Transition,
};
use crate::replay::array_file::{Array, ArrayFile};

/// How a TD error becomes a sampling priority: `q = (|delta| + epsilon)^alpha`.
/// Shared by PER and the BT + PER variant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdPriority {
    /// How much priorities count: 0 is uniform. Default 0.6.
    pub alpha: f64,
    /// Keeps zero-error transitions drawable. Default 1e-6.
    pub epsilon: f64,
}

impl Default for TdPriority {
    fn default() -> Self {
        TdPriority {
            alpha: 0.6,
            epsilon: 1e-6,
        }
    }
}

impl TdPriority {
    pub fn validate(&self) -> Result<(), ReplayError> {
        if !(self.alpha >= 0.0 && self.alpha.is_finite()) {
            return Err(ReplayError::Config(
                "priority alpha must be finite and >= 0".into(),
            ));
        }
        if !(self.epsilon > 0.0 && self.epsilon.is_finite()) {
            return Err(ReplayError::Config(
                "priority epsilon must be finite and > 0".into(),
            ));
        }
        Ok(())
    }

    /// Raw priority `|delta| + epsilon` of a TD error.
    pub(crate) fn raw(&self, td_error: f32) -> Result<f64, ReplayError> {
        if !td_error.is_finite() {
            return Err(ReplayError::NonFiniteTdError(td_error));
        }
        Ok(td_error.abs() as f64 + self.epsilon)
    }

    /// Checks a whole priority update before any of it is applied.
    pub(crate) fn check(&self, indices: &[u64], td: &[f32]) -> Result<(), ReplayError> {
        check_lengths(indices, td)?;
        td.iter().try_for_each(|&d| self.raw(d).map(|_| ()))
    }
}

/// PER parameters; the defaults are the paper's proportional variant.
/// The config's `[per]` table (also the TD-priority part of BT + PER).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerConfig {
    /// Default 0.6.
    pub alpha: f64,
    /// IS exponent at the start, annealed linearly to 1. Default 0.4.
    pub beta0: f64,
    /// Default 1e-6.
    pub epsilon: f64,
}

impl Default for PerConfig {
    fn default() -> Self {
        let p = TdPriority::default();
        PerConfig {
            alpha: p.alpha,
            beta0: 0.4,
            epsilon: p.epsilon,
        }
    }
}

impl PerConfig {
    pub fn priority(&self) -> TdPriority {
        TdPriority {
            alpha: self.alpha,
            epsilon: self.epsilon,
        }
    }

    pub fn validate(&self) -> Result<(), ReplayError> {
        if !(0.0..=1.0).contains(&self.beta0) {
            return Err(ReplayError::Config("PER beta0 must be in [0, 1]".into()));
        }
        self.priority().validate()
    }
}

#[derive(Debug)]
pub struct PrioritizedReplay {
    storage: Storage,
    config: PerConfig,
    /// `p_i^alpha` per slot.
    tree: SumTree,
    /// Largest raw priority seen, given to new transitions.
    max_raw: f64,
}

impl PrioritizedReplay {
    pub fn new(
        capacity: usize,
        layout: impl Into<ObsLayout>,
        spec: ActionSpec,
        config: PerConfig,
    ) -> Result<Self, ReplayError> {
        config.validate()?;
        Ok(PrioritizedReplay {
            storage: Storage::new(capacity, layout.into(), spec)?,
            tree: SumTree::new(capacity),
            config,
            max_raw: 1.0,
        })
    }

    pub fn config(&self) -> &PerConfig {
        &self.config
    }

    /// `P(i)` of a stored transition, `None` if it was evicted.
    pub fn probability(&self, id: u64) -> Option<f64> {
        let slot = self.storage.slot_of(id)?;
        Some(self.tree.get(slot) / self.tree.total())
    }
}

impl Replay for PrioritizedReplay {
    fn push(&mut self, actor: usize, t: &Transition) -> Result<u64, ReplayError> {
        let pushed = self.storage.push(actor, t)?;
        self.tree
            .set(pushed.slot, self.max_raw.powf(self.config.alpha));
        Ok(pushed.id)
    }

    fn truncate(&mut self, actor: usize) {
        self.storage.truncate(actor);
    }

    /// Stratified: the batch takes one draw from each of `M` equal slices of
    /// the total priority, which lowers variance and leaves each draw's
    /// marginal at `P(i)`.
    fn sample_into(
        &mut self,
        batch_size: usize,
        rng: &mut dyn Rng,
        progress: Progress,
        out: &mut Batch,
    ) -> Result<(), ReplayError> {
        self.storage.prepare(out)?;
        let beta = progress.beta(self.config.beta0);
        let total = self.tree.total();
        let min = self.tree.min_positive();
        let slice = total / batch_size as f64;
        for k in 0..batch_size {
            let prefix = (k as f64 + rng.random::<f64>()) * slice;
            let slot = self.tree.find(prefix);
            let weight = (self.tree.get(slot) / min).powf(-beta);
            self.storage.gather(slot, weight as f32, out);
        }
        Ok(())
    }

    fn update_priorities(&mut self, indices: &[u64], td_errors: &[f32]) -> Result<(), ReplayError> {
        let priority = self.config.priority();
        priority.check(indices, td_errors)?;
        for (&id, &td) in indices.iter().zip(td_errors) {
            if let Some(slot) = self.storage.slot_of(id) {
                let raw = priority.raw(td)?;
                self.max_raw = self.max_raw.max(raw);
                self.tree.set(slot, raw.powf(self.config.alpha));
            }
        }
        Ok(())
    }

    fn snapshot(&self) -> Snapshot<'_> {
        let mut shape = self.storage.shape(SamplerKind::Per);
        shape.alpha = Some(self.config.alpha);
        let mut s = self.storage.snapshot(shape);
        s.meta.max_raw_bits = Some(self.max_raw.to_bits());
        s.arrays
            .push(("per.priorities", Array::of(self.tree.leaves())));
        s
    }

    fn restore(&mut self, file: &mut ArrayFile, meta: &Meta) -> crate::Result<()> {
        self.storage.restore(file, meta)?;
        let leaves: Vec<f64> = file.read("per.priorities")?;
        self.tree = SumTree::from_leaves(&leaves)
            .filter(|t| t.capacity() == self.storage.capacity())
            .ok_or_else(|| file.corrupt("the PER priorities do not fit the buffer"))?;
        self.max_raw = meta.max_raw(file, "PER")?;
        Ok(())
    }

    fn cut_episodes(&mut self) {
        self.storage.cut_episodes();
    }

    storage_accessors!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::stats::{chi_square_ok, Tally};
    use crate::replay::storage::tests::step;
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    fn filled(n: usize, capacity: usize, config: PerConfig) -> PrioritizedReplay {
        let mut r = PrioritizedReplay::new(capacity, 2, ActionSpec::Discrete, config).unwrap();
        for t in 0..n {
            r.push(0, &step(0, t, t % 7 == 6, false)).unwrap();
        }
        r
    }

    #[test]
    fn new_transitions_enter_at_max_priority() {
        let mut r = filled(
            3,
            8,
            PerConfig {
                alpha: 1.0,
                ..Default::default()
            },
        );
        assert!((0..3).all(|id| (r.probability(id).unwrap() - 1.0 / 3.0).abs() < 1e-12));
        r.update_priorities(&[0, 1], &[-4.0, 0.5]).unwrap();
        let id = r.push(0, &step(0, 3, false, false)).unwrap();
        let eps = 1e-6;
        let total = (4.0 + eps) * 2.0 + (0.5 + eps) + (1.0 + 0.0);
        // Slot 2 keeps its initial 1.0; the new one gets max = 4 + eps.
        assert!((r.probability(id).unwrap() - (4.0 + eps) / total).abs() < 1e-12);
        assert!((r.probability(2).unwrap() - 1.0 / total).abs() < 1e-12);
    }

    #[test]
    fn is_weights_exact_on_a_small_example() {
        let config = PerConfig {
            alpha: 0.5,
            beta0: 0.4,
            epsilon: 0.0001,
        };
        let mut r = filled(3, 3, config.clone());
        r.update_priorities(&[0, 1, 2], &[3.0, -1.0, 0.0]).unwrap();
        let q: Vec<f64> = [3.0, 1.0, 0.0]
            .iter()
            .map(|d: &f64| (d + config.epsilon).powf(0.5))
            .collect();
        let qmin = q[2];
        let mut rng = Pcg64::seed_from_u64(9);
        for (progress, beta) in [
            (Progress::new(0, 100), 0.4),
            (Progress::new(50, 100), 0.7),
            (Progress::new(100, 100), 1.0),
        ] {
            let b = r.sample(64, &mut rng, progress).unwrap();
            for (&id, &w) in b.indices.iter().zip(&b.weights) {
                let expected = (q[id as usize] / qmin).powf(-beta);
                assert!(
                    (w as f64 - expected).abs() < 1e-6 * expected,
                    "id {id}: {w} vs {expected}"
                );
            }
            assert!(b.weights.iter().all(|&w| w <= 1.0));
        }
    }

    /// Aggregated over batches, stratified draws hit each slot with P(i):
    /// chi-square at significance 1e-6 (see `stats`).
    #[test]
    fn frequencies_match_priorities() {
        let mut r = filled(300, 200, PerConfig::default());
        let mut rng = Pcg64::seed_from_u64(21);
        let ids: Vec<u64> = (100..300).collect();
        let td: Vec<f32> = ids
            .iter()
            .map(|&i| ((i * 37) % 101) as f32 / 10.0)
            .collect();
        r.update_priorities(&ids, &td).unwrap();
        // Evicted ids are ignored, not applied to the slot's new tenant.
        r.update_priorities(&[0, 5], &[1e6, 1e6]).unwrap();
        let probs: Vec<f64> = (0..300)
            .map(|id| r.probability(id).unwrap_or(0.0))
            .collect();
        let mut tally = Tally::new(300);
        let mut batch = Batch::new(2, ActionSpec::Discrete);
        let rounds = 4000;
        for _ in 0..rounds {
            r.sample_into(64, &mut rng, Progress::new(0, 1), &mut batch)
                .unwrap();
            batch.indices.iter().for_each(|&id| tally.add(id as usize));
        }
        chi_square_ok(&tally.counts, &probs, rounds * 64);
    }

    #[test]
    fn rejects_bad_updates_whole() {
        let mut r = filled(4, 4, PerConfig::default());
        let before = r.probability(0).unwrap();
        assert_eq!(
            r.update_priorities(&[0, 1], &[5.0, f32::NAN])
                .unwrap_err()
                .to_string(),
            "TD error NaN is not finite"
        );
        assert_eq!(r.probability(0).unwrap(), before);
        assert!(matches!(
            r.update_priorities(&[0], &[]),
            Err(ReplayError::LengthMismatch { .. })
        ));
        assert!(PrioritizedReplay::new(
            4,
            2,
            ActionSpec::Discrete,
            PerConfig {
                beta0: 1.5,
                ..Default::default()
            }
        )
        .is_err());
    }
}
