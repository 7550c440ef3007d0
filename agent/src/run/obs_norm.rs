//! Running observation normalisation: per-dimension mean and variance
//! (Chan et al.'s parallel update), applied when observations reach the net.
//!
//! The buffer keeps raw observations, so a batch is normalised with the
//! statistics of the moment it is drawn, not those of when it was stored.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsNorm {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
    pub clip: f64,
}

impl ObsNorm {
    pub fn new(dim: usize, clip: f64) -> Self {
        ObsNorm {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            // A tiny prior count keeps the first update well defined.
            count: 1e-4,
            clip,
        }
    }

    /// Folds in `rows` observations laid out row-major.
    pub fn update(&mut self, obs: &[f32]) {
        let dim = self.mean.len();
        let rows = obs.len() / dim;
        if rows == 0 {
            return;
        }
        let n = rows as f64;
        for d in 0..dim {
            let col = obs.iter().skip(d).step_by(dim).map(|&x| x as f64);
            let mean = col.clone().sum::<f64>() / n;
            let var = col.map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
            let total = self.count + n;
            let delta = mean - self.mean[d];
            let m2 = self.var[d] * self.count + var * n + delta * delta * self.count * n / total;
            self.mean[d] += delta * n / total;
            self.var[d] = m2 / total;
        }
        self.count += n;
    }

    /// Normalises rows in place: `(x - mean) / sqrt(var + 1e-8)`, clipped.
    pub fn apply(&self, obs: &mut [f32]) {
        let dim = self.mean.len();
        for row in obs.chunks_mut(dim) {
            for (d, x) in row.iter_mut().enumerate() {
                let z = (*x as f64 - self.mean[d]) / (self.var[d] + 1e-8).sqrt();
                *x = z.clamp(-self.clip, self.clip) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_batch_statistics() {
        let data: Vec<f32> = (0..200)
            .map(|i| (i as f32 * 0.37).sin() * 3.0 + 5.0)
            .collect();
        let mut n = ObsNorm::new(2, 10.0);
        for chunk in data.chunks(14) {
            n.update(chunk);
        }
        for d in 0..2 {
            let col: Vec<f64> = data.iter().skip(d).step_by(2).map(|&x| x as f64).collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((n.mean[d] - mean).abs() < 1e-4, "{} vs {mean}", n.mean[d]);
            assert!((n.var[d] - var).abs() < 1e-3, "{} vs {var}", n.var[d]);
        }
        let mut x = vec![n.mean[0] as f32, 1e9];
        n.apply(&mut x);
        assert!(x[0].abs() < 1e-5);
        assert_eq!(x[1], 10.0);
    }
}
