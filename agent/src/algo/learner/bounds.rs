//! The action box: the actor's tanh output rescaled to `[low, high]`, and
//! noisy actions clipped back into it.

use candle_core::{Device, Tensor};
use rand::{Rng, RngExt};

use crate::Result;

#[derive(Debug, Clone, PartialEq)]
pub struct ActionBounds {
    low: Vec<f32>,
    high: Vec<f32>,
    /// `(high + low) / 2` and `(high - low) / 2` per dimension.
    mid: Vec<f32>,
    half: Vec<f32>,
}

impl ActionBounds {
    /// Finite bounds with `low < high` in every dimension.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Result<ActionBounds> {
        let ok = !low.is_empty()
            && low.len() == high.len()
            && low
                .iter()
                .zip(&high)
                .all(|(l, h)| l.is_finite() && h.is_finite() && l < h);
        if !ok {
            return Err(crate::Error::Config(format!(
                "action bounds must be finite with low < high, got {low:?}..{high:?}"
            )));
        }
        let mid = low.iter().zip(&high).map(|(l, h)| (h + l) / 2.0).collect();
        let half = low.iter().zip(&high).map(|(l, h)| (h - l) / 2.0).collect();
        Ok(ActionBounds {
            low,
            high,
            mid,
            half,
        })
    }

    pub fn dim(&self) -> usize {
        self.low.len()
    }

    pub fn low(&self) -> &[f32] {
        &self.low
    }

    pub fn high(&self) -> &[f32] {
        &self.high
    }

    /// Half the range per dimension: noise in "half ranges" times this is
    /// in action units.
    pub fn half(&self) -> &[f32] {
        &self.half
    }

    /// Row-major actions from the actor's pre-tanh output `z`, feature-major
    /// `[dim, rows]`: `mid + half * tanh(z)`, clipped (rounding may step a
    /// hair past a bound).
    pub fn scale_host(&self, z: &[f32], rows: usize) -> Vec<f32> {
        let d = self.dim();
        let mut out = vec![0f32; rows * d];
        for j in 0..d {
            for i in 0..rows {
                out[i * d + j] = self.mid[j] + self.half[j] * z[j * rows + i].tanh();
            }
        }
        self.clip(&mut out);
        out
    }

    /// The same rescaling as tensor ops, for backprop through the actor:
    /// `[dim, rows] -> [dim, rows]`.
    pub fn scale_tensor(&self, z: &Tensor) -> Result<Tensor> {
        let d = self.dim();
        let mid = Tensor::from_slice(&self.mid, (d, 1), &Device::Cpu)?;
        let half = Tensor::from_slice(&self.half, (d, 1), &Device::Cpu)?;
        Ok(z.tanh()?.broadcast_mul(&half)?.broadcast_add(&mid)?)
    }

    /// `rows` uniform actions over the box, row-major (the actor-critics
    /// act so before learning starts).
    pub fn uniform(&self, rows: usize, rng: &mut dyn Rng) -> Vec<f32> {
        let d = self.dim();
        (0..rows * d)
            .map(|k| {
                let j = k % d;
                self.low[j] + rng.random::<f32>() * (self.high[j] - self.low[j])
            })
            .collect()
    }

    /// Clips row-major actions into the box.
    pub fn clip(&self, actions: &mut [f32]) {
        let d = self.dim();
        for (k, a) in actions.iter_mut().enumerate() {
            *a = a.clamp(self.low[k % d], self.high[k % d]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_maps_onto_the_box_and_clips_at_its_bounds() {
        let b = ActionBounds::new(vec![-2.0, 0.0], vec![2.0, 1.0]).unwrap();
        // Feature-major [2, 3]: dim 0 then dim 1; very large z saturates tanh.
        let z = [-50.0f32, 0.0, 50.0, -50.0, 0.0, 50.0];
        let a = b.scale_host(&z, 3);
        assert_eq!(a, [-2.0, 0.0, 0.0, 0.5, 2.0, 1.0]);
        let t = b
            .scale_tensor(&Tensor::from_slice(&z, (2, 3), &Device::Cpu).unwrap())
            .unwrap()
            .t()
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for (x, y) in t.iter().zip(&a) {
            assert!((x - y).abs() < 1e-6, "{t:?} vs {a:?}");
        }
        // tanh(0.5) on [0, 1]: 0.5 + 0.5 tanh(0.5).
        let mid = b.scale_host(&[0.0, 0.5], 1);
        assert!((mid[1] - (0.5 + 0.5 * 0.5f32.tanh())).abs() < 1e-7);
        let mut noisy = [2.5f32, -0.1, -3.0, 0.7];
        b.clip(&mut noisy);
        assert_eq!(noisy, [2.0, 0.0, -2.0, 0.7]);
        assert_eq!(b.half(), [2.0, 0.5]);
        assert!(ActionBounds::new(vec![1.0], vec![1.0]).is_err());
        assert!(ActionBounds::new(vec![0.0], vec![f32::INFINITY]).is_err());
    }
}
