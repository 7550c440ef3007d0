//! gymnasium's `TimeLimit`: the step that reaches the limit is `truncated`.

use super::env::{Env, EnvError, Transition};
use protocol::types::{Info, QStar};
use protocol::Space;
use protocol::Tensor;
use protocol::Value;

pub(crate) struct TimeLimit {
    env: Box<dyn Env>,
    limit: Option<u64>,
    elapsed: u64,
}

impl TimeLimit {
    pub fn new(env: Box<dyn Env>, limit: Option<u64>) -> Self {
        TimeLimit {
            env,
            limit,
            elapsed: 0,
        }
    }
}

impl Env for TimeLimit {
    fn observation_space(&self) -> Space {
        self.env.observation_space()
    }

    fn action_space(&self) -> Space {
        self.env.action_space()
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError> {
        self.elapsed = 0;
        self.env.reset(seed, options)
    }

    fn step(&mut self, action: &Value) -> Result<Transition, EnvError> {
        let mut t = self.env.step(action)?;
        self.elapsed += 1;
        if self.limit.is_some_and(|limit| self.elapsed >= limit) {
            t.truncated = true;
        }
        Ok(t)
    }

    fn render(&mut self) -> Result<Tensor, EnvError> {
        self.env.render()
    }

    fn q_star(&self, gamma: f64) -> Result<QStar, EnvError> {
        self.env.q_star(gamma)
    }
}
