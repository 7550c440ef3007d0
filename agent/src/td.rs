//! What every learner's TD step shares: the per-sample loss and the target
//! network schedule.

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::replay::Batch;
use crate::{Error, Result};

/// What one update measured.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateStats {
    /// The (IS-weighted) TD loss before the step (the critic's, for DDPG / TD3).
    pub loss: f32,
    /// Mean of `Q(s_i, a_i)` over the batch, before the step.
    pub mean_q: f32,
    /// `y_i - Q(s_i, a_i)` per row, for `Replay::update_priorities`.
    pub td_errors: Vec<f32>,
    /// DDPG / TD3: the actor's loss `-mean Q(s, mu(s))`, when it stepped.
    pub actor_loss: Option<f32>,
}

/// `rows` row-major observations of `obs_dim` values as a `[rows, obs_dim]` tensor.
pub fn obs_tensor(obs: &[f32], rows: usize, obs_dim: usize) -> Result<Tensor> {
    if rows == 0 || obs.len() != rows * obs_dim {
        return Err(Error::Shape(format!(
            "{} observation values for {rows} rows of {obs_dim}",
            obs.len()
        )));
    }
    Ok(Tensor::from_slice(obs, (rows, obs_dim), &Device::Cpu)?)
}

/// Checks that a batch has rows of the learner's observation width and that
/// every column has one entry per row (`actions` values: `action_values`,
/// expected `action_want`).
pub fn check_columns(
    b: &Batch,
    obs_dim: usize,
    action_values: usize,
    action_want: usize,
) -> Result<()> {
    let m = b.len();
    let cols = [
        ("obs", b.obs.len(), m * obs_dim),
        ("next_obs", b.next_obs.len(), m * obs_dim),
        ("pixels", b.pixels.len(), m * b.pixel_len),
        ("next_pixels", b.next_pixels.len(), m * b.pixel_len),
        ("actions", action_values, action_want),
        ("rewards", b.rewards.len(), m),
        ("terminated", b.terminated.len(), m),
        ("weights", b.weights.len(), m),
    ];
    if m == 0 || b.obs_dim != obs_dim {
        return Err(Error::Shape(format!(
            "batch of {m} rows of {} values, the learner takes {obs_dim}",
            b.obs_dim
        )));
    }
    if let Some((name, got, want)) = cols.iter().find(|(_, g, w)| g != w) {
        return Err(Error::Shape(format!(
            "batch {name} has {got} values, expected {want}"
        )));
    }
    Ok(())
}

/// The per-sample TD loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Loss {
    /// Huber with delta 1 (PyTorch's `SmoothL1Loss`).
    Huber,
    /// Squared error.
    Mse,
}

impl Loss {
    /// The loss of TD error `td` and its derivative by `td`.
    pub fn value_and_slope(self, td: f32) -> (f32, f32) {
        match self {
            Loss::Huber if td.abs() <= 1.0 => (0.5 * td * td, td),
            Loss::Huber => (td.abs() - 0.5, td.signum()),
            Loss::Mse => (td * td, 2.0 * td),
        }
    }
}

/// How a target network follows its online one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetUpdate {
    /// `theta_target <- eta theta + (1 - eta) theta_target` every `every` updates
    /// (Algorithm 1, lines 13-14: `every` is its `value_update_interval`).
    Soft { eta: f64, every: u64 },
    /// Copy every `every` updates.
    Hard { every: u64 },
}

impl TargetUpdate {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        match *self {
            TargetUpdate::Soft { eta, every } => {
                if !(eta > 0.0 && eta <= 1.0) {
                    return bad(format!("soft target eta must be in (0, 1], got {eta}"));
                }
                if every == 0 {
                    return bad("target update interval must be at least 1".into());
                }
            }
            TargetUpdate::Hard { every: 0 } => {
                return bad("target update interval must be at least 1".into())
            }
            TargetUpdate::Hard { .. } => {}
        }
        Ok(())
    }

    /// The blend rate to apply after the `count`-th update (1 = copy), or
    /// `None` when this update is not on the schedule.
    pub fn due(&self, count: u64) -> Option<f32> {
        match *self {
            TargetUpdate::Soft { eta, every } if count.is_multiple_of(every) => Some(eta as f32),
            TargetUpdate::Hard { every } if count.is_multiple_of(every) => Some(1.0),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loss_slopes_are_derivatives() {
        for loss in [Loss::Huber, Loss::Mse] {
            for td in [-3.0f32, -0.5, 0.25, 2.0] {
                let (_, slope) = loss.value_and_slope(td);
                let h = 1e-3;
                let numeric =
                    (loss.value_and_slope(td + h).0 - loss.value_and_slope(td - h).0) / (2.0 * h);
                assert!((slope - numeric).abs() < 1e-2, "{loss:?} at {td}");
            }
        }
        assert_eq!(Loss::Huber.value_and_slope(3.0), (2.5, 1.0));
    }

    #[test]
    fn schedules() {
        let soft = TargetUpdate::Soft { eta: 0.5, every: 2 };
        assert_eq!((soft.due(1), soft.due(4)), (None, Some(0.5)));
        let hard = TargetUpdate::Hard { every: 3 };
        assert_eq!((hard.due(2), hard.due(3)), (None, Some(1.0)));
        assert!(TargetUpdate::Soft { eta: 0.0, every: 1 }
            .validate()
            .is_err());
        assert!(TargetUpdate::Hard { every: 0 }.validate().is_err());
    }
}
