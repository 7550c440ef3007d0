//! A trained network with its target copy and its optimizer: DQN's Q net,
//! DDPG's and TD3's actor and critics.

use crate::adam::{Adam, AdamConfig};
use crate::checkpoint::Named;
use crate::net::Mlp;
use crate::td::TargetUpdate;
use crate::Result;

/// `[input, hidden..., output]`.
pub fn layer_sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    let mut sizes = Vec::with_capacity(hidden.len() + 2);
    sizes.push(input);
    sizes.extend_from_slice(hidden);
    sizes.push(output);
    sizes
}

pub struct TargetNet {
    pub online: Mlp,
    pub target: Mlp,
    pub adam: Adam,
}

impl TargetNet {
    /// The online net initialised from `seed`, the target a copy of it.
    pub fn new(sizes: &[usize], seed: u64, lr: f64, max_grad_norm: Option<f64>) -> Result<Self> {
        let online = Mlp::new(sizes, seed)?;
        let target = Mlp::new(sizes, seed)?;
        target.copy_from(&online)?;
        let adam = Adam::new(
            online.vars(),
            AdamConfig {
                lr,
                max_grad_norm,
                ..AdamConfig::default()
            },
        )?;
        Ok(TargetNet {
            online,
            target,
            adam,
        })
    }

    /// Blends or copies the target if the schedule says so after update `count`.
    pub fn follow(&self, schedule: &TargetUpdate, count: u64) -> Result<()> {
        match schedule.due(count) {
            Some(eta) => self.target.blend_from(&self.online, eta),
            None => Ok(()),
        }
    }

    /// Adds `{prefix}online.*`, `{prefix}target.*`, `{prefix}adam.m.*` and
    /// `{prefix}adam.v.*` to a checkpoint's tensors.
    pub fn name_into(&self, prefix: &str, named: &mut Named) {
        named.net(&format!("{prefix}online."), &self.online);
        named.net(&format!("{prefix}target."), &self.target);
        let names = self.online.named_vars().map(|(n, _)| n);
        for ((name, m), v) in names
            .zip(self.adam.first_moments())
            .zip(self.adam.second_moments())
        {
            named.push(format!("{prefix}adam.m.{name}"), m);
            named.push(format!("{prefix}adam.v.{name}"), v);
        }
    }
}
