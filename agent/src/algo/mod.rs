//! The algorithms: a learner family (DQN, DDPG / TD3, SAC) updates on the
//! batches a sampler (`replay/`) draws. `learner` is the seam the training
//! loop drives and the registry of families; `td` the TD math they share;
//! `noise` and `schedule` their exploration.

pub mod actor_critic;
pub mod dqn;
pub mod learner;
pub mod noise;
pub mod sac;
pub mod schedule;
pub mod td;

/// Every learner family, in the order `--help` lists them: a family is its
/// module above and one line here (`learner/registry.rs` says what a
/// family gives).
pub const FAMILIES: &[&learner::Family] = &[
    &dqn::DQN,
    &actor_critic::DDPG,
    &actor_critic::TD3,
    &sac::SAC,
];
