//! The actor-critic update, TD3's (Fujimoto et al. 2018) with DDPG as its
//! special case, as Stable-Baselines3 has it: DDPG is one critic, the actor
//! every update and no target smoothing, which is Algorithm 1 of the BT
//! paper's supplement (lines 10-15). With the backtrack sampler filling the
//! batch (IS weights in `batch.weights`), these are BT DDPG and BT TD3.

use candle_core::{Device, Tensor};
use rand::Rng;

use super::{ActorCritic, Critic};
use crate::algo::noise::standard_normal;
use crate::algo::td::{self, Loss, UpdateStats};
use crate::nets::host::read;
use crate::nets::target_net::TargetNet;
use crate::replay::Batch;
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

/// The steps of [`update`], in the order it takes them.
impl<N: Critic> ActorCritic<N> {
    /// `mu_target(s')`, row-major, in the box, and the target actor's input
    /// (for [`ActorCritic::target_q`]).
    pub(super) fn target_actions(&self, batch: &Batch) -> Result<(Vec<f32>, N::Input)> {
        let net = &self.actor.target;
        let x = net.input(&batch.next_obs, &batch.next_pixels, batch.len())?;
        Ok((self.policy_on(net, &x, batch.len())?, x))
    }

    /// `Q_target_c(s', a')`, one value per row; `actor_input` is
    /// [`ActorCritic::target_actions`]'.
    pub(super) fn target_q(
        &self,
        c: usize,
        batch: &Batch,
        actions: &[f32],
        actor_input: &N::Input,
    ) -> Result<Vec<f32>> {
        let net = &self.critics[c].target;
        let (obs, dim, rows) = (&batch.next_obs, self.bounds.dim(), batch.len());
        let x = net.beside_actor(actor_input, obs, actions, dim, rows)?;
        read(&net.forward_t_no_grad(&x)?)
    }

    /// `y = r + gamma (1 - terminated) q_next` ([`td::targets`]).
    pub(super) fn td_targets(&self, batch: &Batch, q_next: &[f32]) -> Vec<f32> {
        td::targets(self.td.gamma, batch, q_next)
    }

    pub(super) fn critic_step(&mut self, c: usize, batch: &Batch, y: &[f32]) -> Result<CriticStep> {
        critic_step(&mut self.critics[c], self.td.loss, batch, y)
    }

    /// One Adam step of the actor up the deterministic policy gradient:
    /// loss `-mean_i Q_0(s_i, mu(s_i))`, unweighted (Algorithm 1, line 12),
    /// plus `action_l2` times the mean square of the pre-tanh outputs.
    /// The critic runs on its detached weights, so only the actor gets
    /// gradients. Returns the loss before the step.
    pub(super) fn actor_step(&mut self, batch: &Batch) -> Result<f32> {
        let rows = batch.len();
        let obs_t = self.actor.online.input(&batch.obs, &batch.pixels, rows)?;
        let z_t = self.actor.online.forward_t(&obs_t)?;
        let a_t = self.bounds.scale_tensor(&z_t)?;
        let critic = &self.critics[0].online;
        let x = critic.with_action_tensor(&obs_t, &a_t)?;
        let q_t = critic.forward_t_no_grad(&x)?;
        let mut loss = q_t.sum_all()?.affine(-1.0 / rows as f64, 0.0)?;
        if self.cfg.action_l2 > 0.0 {
            let penalty = z_t.sqr()?.mean_all()?.affine(self.cfg.action_l2, 0.0)?;
            loss = (loss + penalty)?;
        }
        let grads = loss.backward()?;
        self.actor.adam.step(&grads)?;
        self.actor_updates += 1;
        Ok(loss.to_scalar::<f32>()?)
    }

    /// Every target follows its net by the schedule, at update `count`.
    pub(super) fn follow_targets(&self, count: u64) -> Result<()> {
        self.actor.follow(&self.target, count)?;
        for c in &self.critics {
            c.follow(&self.target, count)?;
        }
        Ok(())
    }
}

/// What a critic's TD step measured, before the step: the weighted loss,
/// the mean Q and the TD errors.
pub(crate) type CriticStep = (f32, f32, Vec<f32>);

/// One Adam step of `critic` on `mean_i(w_i * loss(y_i - Q(s_i, a_i)))`
/// ([`td::weighted`]) with the batch's continuous actions (checked by the
/// caller).
pub(crate) fn critic_step<N: Critic>(
    critic: &mut TargetNet<N>,
    loss_fn: Loss,
    batch: &Batch,
    y: &[f32],
) -> Result<CriticStep> {
    let rows = batch.len();
    let (actions, dim) = batch.actions.as_continuous().expect("checked");
    let x = critic
        .online
        .with_actions(&batch.obs, &batch.pixels, actions, dim, rows)?;
    let q_t = critic.online.forward_t(&x)?;
    let step = td::weighted(loss_fn, &batch.weights, y, &read(&q_t)?);
    let dq = Tensor::from_vec(step.dq, (1, rows), &Device::Cpu)?;
    let grads = q_t.mul(&dq)?.sum_all()?.backward()?;
    critic.adam.step(&grads)?;
    Ok((step.loss, step.mean_q, step.td_errors))
}
