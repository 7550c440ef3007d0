//! A sum tree with a min tree beside it, over a fixed number of leaves.
//!
//! PER needs two things per batch: draw a leaf with probability proportional
//! to its value (prefix-sum search) and know the smallest positive value (the
//! largest IS weight). Both are O(log n) per update and O(log n) per query.
//! Parents are recomputed from their children, never updated by deltas, so
//! floating error does not accumulate over millions of updates.

/// Sum and min over `capacity` non-negative leaves. A leaf of value 0 counts
/// as absent: it is never drawn and does not enter the min.
#[derive(Debug, Clone)]
pub struct SumTree {
    capacity: usize,
    /// Leaves start at `base` (a power of two); node `k`'s children are `2k`, `2k+1`.
    base: usize,
    sum: Vec<f64>,
    min: Vec<f64>,
}

impl SumTree {
    pub fn new(capacity: usize) -> Self {
        let base = capacity.max(1).next_power_of_two();
        SumTree {
            capacity,
            base,
            sum: vec![0.0; 2 * base],
            min: vec![f64::INFINITY; 2 * base],
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Sum of all leaves.
    pub fn total(&self) -> f64 {
        self.sum[1]
    }

    /// Smallest positive leaf, `+inf` if there is none.
    pub fn min_positive(&self) -> f64 {
        self.min[1]
    }

    pub fn get(&self, i: usize) -> f64 {
        assert!(i < self.capacity, "leaf {i} out of {}", self.capacity);
        self.sum[self.base + i]
    }

    /// Sets leaf `i`; `value` must be finite and non-negative. O(log n).
    pub fn set(&mut self, i: usize, value: f64) {
        assert!(i < self.capacity, "leaf {i} out of {}", self.capacity);
        assert!(
            value.is_finite() && value >= 0.0,
            "bad sum-tree value {value}"
        );
        let mut k = self.base + i;
        self.sum[k] = value;
        self.min[k] = if value > 0.0 { value } else { f64::INFINITY };
        while k > 1 {
            k /= 2;
            self.pull(k);
        }
    }

    fn pull(&mut self, k: usize) {
        self.sum[k] = self.sum[2 * k] + self.sum[2 * k + 1];
        self.min[k] = self.min[2 * k].min(self.min[2 * k + 1]);
    }

    /// The leaf `i` whose cumulative range `[S_{i-1}, S_i)` holds `prefix`,
    /// for `prefix` in `[0, total)`. Out-of-range or rounding-affected values
    /// still land on a positive leaf (the last one for `prefix >= total`).
    /// Panics if the tree is empty (total 0). O(log n).
    pub fn find(&self, mut prefix: f64) -> usize {
        assert!(self.total() > 0.0, "find on an empty sum tree");
        let mut k = 1;
        while k < self.base {
            let left = 2 * k;
            // Each step keeps to a child of positive sum, so the leaf is positive.
            if prefix < self.sum[left] || self.sum[left + 1] <= 0.0 {
                k = left;
            } else {
                prefix -= self.sum[left];
                k = left + 1;
            }
        }
        k - self.base
    }

    /// The leaves, `0..capacity`.
    pub fn leaves(&self) -> &[f64] {
        &self.sum[self.base..self.base + self.capacity]
    }

    /// A tree over `leaves` (each finite and non-negative, else `None`):
    /// the same sums and minima, bit for bit, as the tree they came from,
    /// whose parents are always recomputed from their children.
    pub fn from_leaves(leaves: &[f64]) -> Option<SumTree> {
        if !leaves.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return None;
        }
        let mut tree = SumTree::new(leaves.len());
        for (i, &v) in leaves.iter().enumerate() {
            tree.sum[tree.base + i] = v;
            tree.min[tree.base + i] = if v > 0.0 { v } else { f64::INFINITY };
        }
        for k in (1..tree.base).rev() {
            tree.pull(k);
        }
        Some(tree)
    }

    /// Changes the number of leaves, keeping leaves `0..min(old, new)` and
    /// dropping the rest. O(new capacity).
    pub fn resize(&mut self, capacity: usize) {
        let mut next = SumTree::new(capacity);
        let keep = capacity.min(self.capacity);
        for i in 0..keep {
            let v = self.sum[self.base + i];
            next.sum[next.base + i] = v;
            next.min[next.base + i] = if v > 0.0 { v } else { f64::INFINITY };
        }
        for k in (1..next.base).rev() {
            next.pull(k);
        }
        *self = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::stats::{chi_square_ok, Tally};
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    /// The reference: a linear scan over the cumulative sums.
    fn brute_find(values: &[f64], prefix: f64) -> usize {
        let mut acc = 0.0;
        for (i, v) in values.iter().enumerate() {
            acc += v;
            if prefix < acc {
                return i;
            }
        }
        values.iter().rposition(|&v| v > 0.0).unwrap()
    }

    fn random_tree(rng: &mut Pcg64, n: usize) -> (SumTree, Vec<f64>) {
        let mut tree = SumTree::new(n);
        let mut values = vec![0.0; n];
        // Some zeros, a wide dynamic range, and repeated overwrites.
        for _ in 0..3 * n {
            let i = rng.random_range(0..n);
            let v = if rng.random_bool(0.2) {
                0.0
            } else {
                rng.random::<f64>().powi(3) * 10.0
            };
            tree.set(i, v);
            values[i] = v;
        }
        (tree, values)
    }

    #[test]
    fn totals_and_min_match_brute_force() {
        let mut rng = Pcg64::seed_from_u64(11);
        for n in [1, 2, 3, 7, 64, 100, 1000] {
            let (tree, values) = random_tree(&mut rng, n);
            let total: f64 = values.iter().sum();
            assert!((tree.total() - total).abs() <= 1e-9 * total.max(1.0));
            let min = values
                .iter()
                .copied()
                .filter(|&v| v > 0.0)
                .fold(f64::INFINITY, f64::min);
            assert_eq!(tree.min_positive(), min);
            for (i, v) in values.iter().enumerate() {
                assert_eq!(tree.get(i), *v);
            }
        }
    }

    /// Every query lands on the same leaf as the linear scan, except within
    /// 1e-9 * total of a boundary, where the two sums may round differently.
    #[test]
    fn find_matches_brute_force() {
        let mut rng = Pcg64::seed_from_u64(12);
        for n in [1, 3, 5, 64, 333, 1024] {
            let (tree, values) = random_tree(&mut rng, n);
            if tree.total() == 0.0 {
                continue;
            }
            let mut cum = Vec::with_capacity(n);
            let mut acc = 0.0;
            for v in &values {
                acc += v;
                cum.push(acc);
            }
            for _ in 0..2000 {
                let prefix = rng.random::<f64>() * tree.total();
                let near = cum.iter().any(|c| (c - prefix).abs() < 1e-9 * tree.total());
                let i = tree.find(prefix);
                assert!(values[i] > 0.0, "landed on an empty leaf");
                if !near {
                    assert_eq!(i, brute_find(&values, prefix), "n={n} prefix={prefix}");
                }
            }
            // Edges: 0 and >= total still give positive leaves.
            assert!(values[tree.find(0.0)] > 0.0);
            assert_eq!(
                tree.find(tree.total() * 2.0),
                brute_find(&values, f64::INFINITY)
            );
        }
    }

    /// Sampling by `find(U * total)` reproduces P(i) = v_i / sum v: a
    /// chi-square test at df + 5 sd (false-alarm odds below 1e-5 for any seed).
    #[test]
    fn sampling_frequencies_match_values() {
        let mut rng = Pcg64::seed_from_u64(13);
        let (tree, values) = random_tree(&mut rng, 200);
        let total: f64 = values.iter().sum();
        let probs: Vec<f64> = values.iter().map(|v| v / total).collect();
        let mut tally = Tally::new(values.len());
        let draws = 200_000;
        for _ in 0..draws {
            tally.add(tree.find(rng.random::<f64>() * tree.total()));
        }
        assert!(tally
            .counts
            .iter()
            .zip(&values)
            .all(|(&c, &v)| v > 0.0 || c == 0));
        chi_square_ok(&tally.counts, &probs, draws);
    }

    #[test]
    fn resize_keeps_prefix_leaves() {
        let mut t = SumTree::new(3);
        t.set(0, 1.0);
        t.set(2, 4.0);
        t.resize(9);
        assert_eq!((t.capacity(), t.total(), t.min_positive()), (9, 5.0, 1.0));
        t.set(8, 0.5);
        assert_eq!(t.min_positive(), 0.5);
        t.resize(2);
        assert_eq!((t.total(), t.min_positive(), t.get(1)), (1.0, 1.0, 0.0));
        t.set(0, 0.0);
        assert_eq!((t.total(), t.min_positive()), (0.0, f64::INFINITY));
    }
}
