//! gymnasium's `TimeLimit`: the step that reaches the limit is `truncated`.

use super::env::{Env, EnvError, Transition, Wrapper};
use protocol::types::Info;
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

impl Wrapper for TimeLimit {
    fn inner(&self) -> &dyn Env {
        self.env.as_ref()
    }

    fn inner_mut(&mut self) -> &mut dyn Env {
        self.env.as_mut()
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
}
