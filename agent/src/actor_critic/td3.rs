//! TD3 (Fujimoto et al. 2018): clipped double Q, target policy smoothing,
//! and the actor and the targets updated every `policy_delay` critic
//! updates. With the backtrack sampler filling the batch, BT TD3.

use rand::Rng;

use super::{ActorCritic, Critic};
use crate::noise::standard_normal;
use crate::replay::Batch;
use crate::td::UpdateStats;
use crate::Result;

/// Both critics step towards `y = r + gamma (1 - terminated) min_c Q'_c(s',
/// a')`, `a' = clip(mu'(s') + clip(N(0, target_noise), +-target_noise_clip))`
/// (noise in half action ranges). Every `policy_delay`-th update the actor
/// steps on critic 0 and the targets follow their schedule, counted in
/// actor updates. `td_errors` are critic 0's.
pub(super) fn update<N: Critic>(
    ac: &mut ActorCritic<N>,
    batch: &Batch,
    rng: &mut dyn Rng,
) -> Result<UpdateStats> {
    let (mut next_actions, next_input) = ac.target_actions(batch)?;
    smooth(ac, &mut next_actions, rng);
    let q1 = ac.target_q(0, batch, &next_actions, &next_input)?;
    let q2 = ac.target_q(1, batch, &next_actions, &next_input)?;
    let y = ac.td_targets(batch, &clipped_double_q(&q1, &q2));
    let (loss, mean_q, td_errors) = ac.critic_step(0, batch, &y)?;
    let (loss2, _, _) = ac.critic_step(1, batch, &y)?;
    ac.updates += 1;
    let actor_loss = if ac.updates.is_multiple_of(ac.cfg.policy_delay) {
        let l = ac.actor_step(batch)?;
        ac.follow_targets(ac.actor_updates)?;
        Some(l)
    } else {
        None
    };
    Ok(UpdateStats {
        loss: 0.5 * (loss + loss2),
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

/// The smaller of the two target critics, row by row.
pub(super) fn clipped_double_q(q1: &[f32], q2: &[f32]) -> Vec<f32> {
    q1.iter().zip(q2).map(|(a, b)| a.min(*b)).collect()
}
