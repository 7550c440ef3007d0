//! The actor-critic update, TD3's (Fujimoto et al. 2018) with DDPG as its
//! special case, as Stable-Baselines3 has it: DDPG is one critic, the actor
//! every update and no target smoothing, which is Algorithm 1 of the BT
//! paper's supplement (lines 10-15). With the backtrack sampler filling the
//! batch (IS weights in `batch.weights`), these are BT DDPG and BT TD3.

use rand::Rng;

use super::{ActorCritic, Critic};
use crate::noise::standard_normal;
use crate::replay::Batch;
use crate::td::UpdateStats;
use crate::Result;

/// Every critic steps towards `y = r + gamma (1 - terminated) min_c
/// Q'_c(s', a')` with `a' = mu'(s')`, smoothed for TD3 to `clip(mu'(s') +
/// clip(N(0, target_noise), +-target_noise_clip))` (noise in half action
/// ranges). Every `policy_delay`-th update the actor steps on critic 0 and
/// the targets follow their schedule, counted in actor updates. The loss is
/// the critics' mean; `td_errors` are critic 0's.
pub(super) fn update<N: Critic>(
    ac: &mut ActorCritic<N>,
    batch: &Batch,
    rng: &mut dyn Rng,
) -> Result<UpdateStats> {
    let (mut next_actions, next_input) = ac.target_actions(batch)?;
    if ac.variant.smooths() {
        smooth(ac, &mut next_actions, rng);
    }
    let mut q_next = ac.target_q(0, batch, &next_actions, &next_input)?;
    for c in 1..ac.critics.len() {
        let q = ac.target_q(c, batch, &next_actions, &next_input)?;
        q_next = clipped_double_q(&q_next, &q);
    }
    let y = ac.td_targets(batch, &q_next);
    let (mut loss, mean_q, td_errors) = ac.critic_step(0, batch, &y)?;
    for c in 1..ac.critics.len() {
        loss += ac.critic_step(c, batch, &y)?.0;
    }
    ac.updates += 1;
    let actor_loss = if ac.updates.is_multiple_of(ac.variant.policy_delay(&ac.cfg)) {
        let l = ac.actor_step(batch)?;
        ac.follow_targets(ac.actor_updates)?;
        Some(l)
    } else {
        None
    };
    Ok(UpdateStats {
        loss: loss / ac.critics.len() as f32,
        mean_q,
        td_errors,
        actor_loss,
    })
}

/// Target policy smoothing, in place on row-major target actions.
pub(super) fn smooth<N: Critic>(ac: &ActorCritic<N>, actions: &mut [f32], rng: &mut dyn Rng) {
    let (sigma, clip) = (ac.cfg.target_noise, ac.cfg.target_noise_clip);
    let half = ac.bounds.half();
    for (k, a) in actions.iter_mut().enumerate() {
        let eps = (sigma * standard_normal(rng)).clamp(-clip, clip) as f32;
        *a += eps * half[k % half.len()];
    }
    ac.bounds.clip(actions);
}

/// The smaller of two critics' values, row by row.
pub(super) fn clipped_double_q(q1: &[f32], q2: &[f32]) -> Vec<f32> {
    q1.iter().zip(q2).map(|(a, b)| a.min(*b)).collect()
}
