//! Uniform replay (DQN): every stored transition equally likely, weights 1.

use rand::{Rng, RngExt};

use super::snapshot::{Meta, Snapshot};
use super::storage::Storage;
use super::{
    check_lengths, ActionSpec, Batch, ObsLayout, Progress, Replay, ReplayError, SamplerKind,
    Transition,
};
use crate::replay::array_file::ArrayFile;

#[derive(Debug)]
pub struct UniformReplay {
    storage: Storage,
}

impl UniformReplay {
    pub fn new(
        capacity: usize,
        layout: impl Into<ObsLayout>,
        spec: ActionSpec,
    ) -> Result<Self, ReplayError> {
        Ok(UniformReplay {
            storage: Storage::new(capacity, layout.into(), spec)?,
        })
    }
}

impl Replay for UniformReplay {
    fn push(&mut self, actor: usize, t: &Transition) -> Result<u64, ReplayError> {
        Ok(self.storage.push(actor, t)?.id)
    }

    fn truncate(&mut self, actor: usize) {
        self.storage.truncate(actor);
    }

    fn sample_into(
        &mut self,
        batch_size: usize,
        rng: &mut dyn Rng,
        _progress: Progress,
        out: &mut Batch,
    ) -> Result<(), ReplayError> {
        let n = self.storage.prepare(out)?;
        for _ in 0..batch_size {
            self.storage.gather(rng.random_range(0..n), 1.0, out);
        }
        Ok(())
    }

    fn update_priorities(&mut self, indices: &[u64], td_errors: &[f32]) -> Result<(), ReplayError> {
        check_lengths(indices, td_errors)
    }

    fn snapshot(&self) -> Snapshot<'_> {
        self.storage
            .snapshot(self.storage.shape(SamplerKind::Uniform))
    }

    fn restore(&mut self, file: &mut ArrayFile, meta: &Meta) -> crate::Result<()> {
        self.storage.restore(file, meta)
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

    #[test]
    fn uniform_over_what_is_stored() {
        let mut r = UniformReplay::new(10, 2, ActionSpec::Discrete).unwrap();
        let mut rng = Pcg64::seed_from_u64(3);
        assert_eq!(
            r.sample(1, &mut rng, Progress::new(0, 1)).unwrap_err(),
            ReplayError::Empty
        );
        for t in 0..14 {
            r.push(0, &step(0, t, t % 5 == 4, false)).unwrap();
        }
        assert_eq!(r.len(), 10);
        let mut tally = Tally::new(14);
        let mut batch = Batch::new(2, ActionSpec::Discrete);
        let rounds = 2000;
        for _ in 0..rounds {
            r.sample_into(32, &mut rng, Progress::new(0, 1), &mut batch)
                .unwrap();
            assert_eq!(batch.len(), 32);
            assert!(batch.weights.iter().all(|&w| w == 1.0));
            for (k, &id) in batch.indices.iter().enumerate() {
                // The step number is in the observation: rows match their ids.
                assert_eq!(batch.obs[2 * k + 1], id as f32);
                tally.add(id as usize);
            }
        }
        // Ids 0..4 were evicted; 4..14 each have probability 1/10.
        let probs: Vec<f64> = (0..14).map(|i| if i < 4 { 0.0 } else { 0.1 }).collect();
        chi_square_ok(&tally.counts, &probs, rounds * 32);
    }
}
