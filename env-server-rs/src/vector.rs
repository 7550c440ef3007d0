//! The envs of an instance: one env, or `N` copies with gymnasium's
//! next-step autoreset (PROTOCOL.md, Step), stepped in parallel when heavy.

use rayon::prelude::*;

use super::batch::{batch, batch_infos, unbatch};
use super::env::{Env, EnvError, Transition};
use protocol::types::{Info, QStar};
use protocol::Space;
use protocol::Tensor;
use protocol::Value;

pub(crate) enum Envs {
    Single(Box<dyn Env>),
    Vector(Box<VectorEnv>),
}

/// What a vector step returns, batched.
pub(crate) struct VectorStep {
    pub observation: Value,
    pub reward: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub autoreset: Vec<bool>,
    pub info: Info,
}

pub(crate) struct VectorEnv {
    copies: Vec<Box<dyn Env>>,
    /// Copies whose episode ended on the last step: they reset on the next.
    pending: Vec<bool>,
    parallel: bool,
    observation_space: Space,
    action_space: Space,
}

impl VectorEnv {
    pub fn new(copies: Vec<Box<dyn Env>>, parallel: bool) -> Self {
        let observation_space = copies[0].observation_space();
        let action_space = copies[0].action_space();
        VectorEnv {
            pending: vec![false; copies.len()],
            copies,
            parallel,
            observation_space,
            action_space,
        }
    }

    pub fn len(&self) -> usize {
        self.copies.len()
    }

    /// Runs `f` on every copy, in parallel when the env is heavy.
    fn each<T: Send>(
        &mut self,
        f: impl Fn(usize, &mut Box<dyn Env>) -> Result<T, EnvError> + Sync + Send,
    ) -> Result<Vec<T>, EnvError> {
        if self.parallel {
            self.copies
                .par_iter_mut()
                .enumerate()
                .map(|(i, c)| f(i, c))
                .collect()
        } else {
            self.copies
                .iter_mut()
                .enumerate()
                .map(|(i, c)| f(i, c))
                .collect()
        }
    }

    pub fn reset(
        &mut self,
        seeds: &[Option<u64>],
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError> {
        let results = self.each(|i, copy| {
            copy.reset(seeds[i], options).map_err(|e| match e {
                EnvError::InvalidOptions(why) => {
                    EnvError::InvalidOptions(format!("copy {i}: {why}"))
                }
                other => other,
            })
        })?;
        self.pending.iter_mut().for_each(|p| *p = false);
        let (observations, infos): (Vec<Value>, Vec<Info>) = results.into_iter().unzip();
        let observation = batch(observations, &self.observation_space).map_err(EnvError::Failed)?;
        Ok((observation, batch_infos(&infos)))
    }

    pub fn step(&mut self, actions: Value) -> Result<VectorStep, EnvError> {
        let actions = unbatch(actions, &self.action_space, self.len());
        let pending = std::mem::take(&mut self.pending);
        let transitions = self.each(|i, copy| {
            if pending[i] {
                // The copy ignores its action and starts its next episode.
                let (observation, info) = copy.reset(None, None)?;
                Ok(Transition {
                    observation,
                    reward: 0.0,
                    terminated: false,
                    truncated: false,
                    info,
                })
            } else {
                copy.step(&actions[i])
            }
        })?;
        self.pending = transitions
            .iter()
            .map(|t| t.terminated || t.truncated)
            .collect();
        let mut step = VectorStep {
            observation: Value::Int(0),
            reward: transitions.iter().map(|t| t.reward).collect(),
            terminated: transitions.iter().map(|t| t.terminated).collect(),
            truncated: transitions.iter().map(|t| t.truncated).collect(),
            autoreset: pending,
            info: Info::new(),
        };
        let (observations, infos): (Vec<Value>, Vec<Info>) = transitions
            .into_iter()
            .map(|t| (t.observation, t.info))
            .unzip();
        step.observation =
            batch(observations, &self.observation_space).map_err(EnvError::Failed)?;
        step.info = batch_infos(&infos);
        Ok(step)
    }

    pub fn render(&mut self, index: usize) -> Result<Tensor, EnvError> {
        self.copies[index].render()
    }

    /// Copies share their kwargs, so copy 0's layout is every copy's.
    pub fn q_star(&self, gamma: f64) -> Result<QStar, EnvError> {
        self.copies[0].q_star(gamma)
    }
}
