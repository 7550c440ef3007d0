//! DDPG as Algorithm 1 of the BT paper's supplement; with the backtrack
//! sampler filling the batch (IS weights in `batch.weights`), this is BT DDPG.

use super::ActorCritic;
use crate::replay::Batch;
use crate::td::UpdateStats;
use crate::Result;

/// Lines 10-15: critic TD step towards `y = r + gamma (1 - terminated)
/// Q'(s', mu'(s'))`, the actor's policy-gradient step on the same batch,
/// then the soft target update when `value_update_interval` says so.
pub(super) fn update(ac: &mut ActorCritic, batch: &Batch) -> Result<UpdateStats> {
    let rows = batch.len();
    let next_actions = ac.target_actions(&batch.next_obs, rows)?;
    let q_next = ac.target_q(0, &batch.next_obs, &next_actions, rows)?;
    let y = ac.td_targets(batch, &q_next);
    let (loss, mean_q, td_errors) = ac.critic_step(0, batch, &y)?;
    let actor_loss = ac.actor_step(&batch.obs, rows)?;
    ac.updates += 1;
    ac.follow_targets(ac.updates)?;
    Ok(UpdateStats {
        loss,
        mean_q,
        td_errors,
        actor_loss: Some(actor_loss),
    })
}
