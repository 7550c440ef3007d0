//! DDPG as Algorithm 1 of the BT paper's supplement; with the backtrack
//! sampler filling the batch (IS weights in `batch.weights`), this is BT DDPG.

use super::{ActorCritic, Critic};
use crate::replay::Batch;
use crate::td::UpdateStats;
use crate::Result;

/// Lines 10-15: critic TD step towards `y = r + gamma (1 - terminated)
/// Q'(s', mu'(s'))`, the actor's policy-gradient step on the same batch,
/// then the soft target update when `value_update_interval` says so.
pub(super) fn update<N: Critic>(ac: &mut ActorCritic<N>, batch: &Batch) -> Result<UpdateStats> {
    let (next_actions, next_input) = ac.target_actions(batch)?;
    let q_next = ac.target_q(0, batch, &next_actions, &next_input)?;
    let y = ac.td_targets(batch, &q_next);
    let (loss, mean_q, td_errors) = ac.critic_step(0, batch, &y)?;
    let actor_loss = ac.actor_step(batch)?;
    ac.updates += 1;
    ac.follow_targets(ac.updates)?;
    Ok(UpdateStats {
        loss,
        mean_q,
        td_errors,
        actor_loss: Some(actor_loss),
    })
}
