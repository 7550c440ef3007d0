//! Walker's alias table (Vose's construction): O(k) to build over k weights,
//! O(1) per draw. The backtrack sampler rebuilds one over its groups per
//! batch, which keeps a batch at O(groups + M) instead of O(groups + M log k).

use rand::{Rng, RngExt};

#[derive(Debug, Default, Clone)]
pub(crate) struct AliasTable {
    prob: Vec<f64>,
    alias: Vec<u32>,
    small: Vec<u32>,
    large: Vec<u32>,
}

impl AliasTable {
    /// Rebuilds over `weights` (non-negative, positive sum), reusing buffers.
    pub fn rebuild(&mut self, weights: &[f64]) {
        let k = weights.len();
        let total: f64 = weights.iter().sum();
        assert!(
            total > 0.0 && total.is_finite(),
            "alias over weights summing to {total}"
        );
        self.prob.clear();
        self.prob
            .extend(weights.iter().map(|w| w * k as f64 / total));
        self.alias.clear();
        self.alias.resize(k, 0);
        self.small.clear();
        self.large.clear();
        for (i, &p) in self.prob.iter().enumerate() {
            if p < 1.0 {
                &mut self.small
            } else {
                &mut self.large
            }
            .push(i as u32);
        }
        // Any positive-weight entry, for leftovers of rounding below.
        let fallback = weights.iter().position(|&w| w > 0.0).unwrap() as u32;
        while let (Some(&s), Some(&l)) = (self.small.last(), self.large.last()) {
            self.small.pop();
            self.alias[s as usize] = l;
            let rest = self.prob[l as usize] + self.prob[s as usize] - 1.0;
            self.prob[l as usize] = rest;
            if rest < 1.0 {
                self.large.pop();
                self.small.push(l);
            }
        }
        // What is left is 1 up to rounding, except zero weights, which must
        // never be drawn.
        for &i in self.large.iter().chain(&self.small) {
            if weights[i as usize] > 0.0 {
                self.prob[i as usize] = 1.0;
            } else {
                self.prob[i as usize] = 0.0;
                self.alias[i as usize] = fallback;
            }
        }
    }

    pub fn draw(&self, rng: &mut dyn Rng) -> usize {
        let i = rng.random_range(0..self.prob.len());
        if rng.random::<f64>() < self.prob[i] {
            i
        } else {
            self.alias[i] as usize
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::stats::{chi_square_ok, Tally};
    use rand::SeedableRng;
    use rand_pcg::Pcg64;

    #[test]
    fn draws_follow_weights_and_skip_zeros() {
        let mut rng = Pcg64::seed_from_u64(5);
        let mut table = AliasTable::default();
        for weights in [
            vec![1.0],
            vec![0.0, 3.0, 0.0],
            vec![1.0, 2.0, 3.0, 4.0],
            (0..100)
                .map(|i| (-(i as f64) / 7.0).exp())
                .chain([0.0, 0.0])
                .collect(),
        ] {
            table.rebuild(&weights);
            let total: f64 = weights.iter().sum();
            let probs: Vec<f64> = weights.iter().map(|w| w / total).collect();
            let mut tally = Tally::new(weights.len());
            let draws = 100_000;
            for _ in 0..draws {
                tally.add(table.draw(&mut rng));
            }
            if weights.iter().filter(|&&w| w > 0.0).count() > 1 {
                chi_square_ok(&tally.counts, &probs, draws);
            } else {
                let only = weights.iter().position(|&w| w > 0.0).unwrap();
                assert_eq!(tally.counts[only], draws);
            }
        }
    }
}
