//! What every learner's TD step shares: its config (discount, loss, target
//! schedule, gradient clip), the bootstrapped targets, the per-sample loss
//! and its IS-weighted mean over a batch, and the target network schedule
//! it sets ([`TargetUpdate`], which the nets follow).

use serde::{Deserialize, Serialize};

use crate::nets::target_net::TargetUpdate;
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

/// `y_i = r_i + gamma * (1 - terminated_i) * q_next_i`: truncation
/// bootstraps, only termination stops it.
pub fn targets(gamma: f64, batch: &Batch, q_next: &[f32]) -> Vec<f32> {
    let gamma = gamma as f32;
    (0..batch.len())
        .map(|i| {
            let boot = if batch.terminated[i] { 0.0 } else { q_next[i] };
            batch.rewards[i] + gamma * boot
        })
        .collect()
}

/// A batch's IS-weighted TD loss `mean_i(w_i * loss(y_i - q_i))`, as
/// [`weighted`] measures it before the step.
pub struct WeightedTd {
    pub loss: f32,
    /// Mean of `q_i`.
    pub mean_q: f32,
    /// `y_i - q_i`, for `Replay::update_priorities`.
    pub td_errors: Vec<f32>,
    /// The loss's slope in each `q_i`: `-(w_i / M) * dloss/dtd`.
    pub dq: Vec<f32>,
}

/// The weighted loss of values `q` against targets `y` with the batch's
/// IS weights (1 where the sampler has none).
pub fn weighted(loss_fn: Loss, weights: &[f32], y: &[f32], q: &[f32]) -> WeightedTd {
    let rows = q.len();
    let inv_m = 1.0 / rows as f32;
    let (mut loss, mut sum_q) = (0f64, 0f64);
    let mut td_errors = Vec::with_capacity(rows);
    let mut dq = Vec::with_capacity(rows);
    for i in 0..rows {
        let td = y[i] - q[i];
        let w = weights[i];
        let (l, slope) = loss_fn.value_and_slope(td);
        loss += (w * l) as f64;
        sum_q += q[i] as f64;
        dq.push(-w * inv_m * slope);
        td_errors.push(td);
    }
    WeightedTd {
        loss: (loss / rows as f64) as f32,
        mean_q: (sum_q / rows as f64) as f32,
        td_errors,
        dq,
    }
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

/// The TD settings every learner shares: the config's `gamma`, `loss`,
/// `target_update`, `target_eta`, `target_every` and `max_grad_norm`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TdConfig {
    pub gamma: f64,
    pub loss: Loss,
    pub target_update: TargetKind,
    /// Soft-update rate eta; ignored by hard updates.
    pub target_eta: f64,
    /// Learner updates between target updates (Algorithm 1's
    /// `value_update_interval`; TD3 counts its delayed actor updates).
    pub target_every: u64,
    /// Gradient clipping by global norm; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_grad_norm: Option<f64>,
}

impl Default for TdConfig {
    /// Table III's gamma; a soft target with eta 0.005 every update (not in
    /// the paper); Huber loss; gradients clipped at norm 10.
    fn default() -> Self {
        TdConfig {
            gamma: 0.99,
            loss: Loss::Huber,
            target_update: TargetKind::Soft,
            target_eta: 0.005,
            target_every: 1,
            max_grad_norm: Some(10.0),
        }
    }
}

impl TdConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        if !(0.0..1.0).contains(&self.gamma) {
            return bad(format!("gamma must be in [0, 1), got {}", self.gamma));
        }
        if !(self.target_eta > 0.0 && self.target_eta <= 1.0) {
            return bad(format!(
                "target_eta must be in (0, 1], got {}",
                self.target_eta
            ));
        }
        if self.target_every == 0 {
            return bad("target_every must be at least 1".into());
        }
        if let Some(n) = self.max_grad_norm {
            if !(n > 0.0 && n.is_finite()) {
                return bad(format!("max_grad_norm must be > 0, got {n}"));
            }
        }
        Ok(())
    }

    /// The target schedule these settings name.
    pub fn target(&self) -> TargetUpdate {
        match self.target_update {
            TargetKind::Soft => TargetUpdate::Soft {
                eta: self.target_eta,
                every: self.target_every,
            },
            TargetKind::Hard => TargetUpdate::Hard {
                every: self.target_every,
            },
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetKind {
    /// `theta- <- eta theta + (1 - eta) theta-` every `target_every` updates.
    Soft,
    /// Copy every `target_every` updates.
    Hard,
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
        let td = TdConfig::default();
        assert_eq!(
            td.target(),
            TargetUpdate::Soft {
                eta: 0.005,
                every: 1
            }
        );
        for bad in [
            TdConfig {
                target_eta: 0.0,
                ..td.clone()
            },
            TdConfig {
                target_every: 0,
                ..td.clone()
            },
            TdConfig {
                gamma: 1.0,
                ..td.clone()
            },
            TdConfig {
                max_grad_norm: Some(0.0),
                ..td.clone()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
