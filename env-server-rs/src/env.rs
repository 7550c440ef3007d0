//! What a Rust environment implements to be served: gymnasium's `Env` in
//! small, with values in the protocol's own [`Value`] form.

use protocol::types::{Info, QStar};
use protocol::Space;
use protocol::Tensor;
use protocol::Value;

/// What `step` returns: exactly gymnasium's five results.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub observation: Value,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: Info,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// The env refused the reset options (gymnasium's `TypeError`/`ValueError`):
    /// `invalid_options`, the instance stays usable.
    #[error("{0}")]
    InvalidOptions(String),
    /// Anything else (`env_error`): the instance becomes broken.
    #[error("{0}")]
    Failed(String),
}

/// One environment. The server calls it from one task at a time (one lock per
/// instance) and hands it only actions it has checked against `action_space`:
/// the right type, shape and dtype, finite and within the bounds.
pub trait Env: Send + 'static {
    fn observation_space(&self) -> Space;
    fn action_space(&self) -> Space;
    /// gymnasium's `reset(seed=..., options=...)`: a seed reseeds the env's
    /// generator, `None` goes on with it (see [`EnvRng`](super::EnvRng)).
    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError>;
    fn step(&mut self, action: &Value) -> Result<Transition, EnvError>;
    /// An RGB frame, uint8 `[H, W, 3]`; called only for an entry declared with
    /// [`EnvEntry::renders`](super::EnvEntry::renders).
    fn render(&mut self) -> Result<Tensor, EnvError> {
        Err(EnvError::Failed("this env does not render".into()))
    }
    /// Exact optimal action values of this env's layout; called only for an
    /// entry declared with [`EnvEntry::q_star`](super::EnvEntry::q_star).
    fn q_star(&self, _gamma: f64) -> Result<QStar, EnvError> {
        Err(EnvError::Failed("this env has no Q*".into()))
    }
}

/// An env around another, as gymnasium's `Wrapper`: every method passes
/// through to [`Wrapper::inner`] unless the wrapper writes its own, so a
/// wrapper writes only what it changes. Every wrapper is an [`Env`].
pub(crate) trait Wrapper: Send + 'static {
    fn inner(&self) -> &dyn Env;
    fn inner_mut(&mut self) -> &mut dyn Env;

    fn observation_space(&self) -> Space {
        self.inner().observation_space()
    }

    fn action_space(&self) -> Space {
        self.inner().action_space()
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError> {
        self.inner_mut().reset(seed, options)
    }

    fn step(&mut self, action: &Value) -> Result<Transition, EnvError> {
        self.inner_mut().step(action)
    }

    fn render(&mut self) -> Result<Tensor, EnvError> {
        self.inner_mut().render()
    }

    fn q_star(&self, gamma: f64) -> Result<QStar, EnvError> {
        self.inner().q_star(gamma)
    }
}

impl<W: Wrapper> Env for W {
    fn observation_space(&self) -> Space {
        Wrapper::observation_space(self)
    }

    fn action_space(&self) -> Space {
        Wrapper::action_space(self)
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError> {
        Wrapper::reset(self, seed, options)
    }

    fn step(&mut self, action: &Value) -> Result<Transition, EnvError> {
        Wrapper::step(self, action)
    }

    fn render(&mut self) -> Result<Tensor, EnvError> {
        Wrapper::render(self)
    }

    fn q_star(&self, gamma: f64) -> Result<QStar, EnvError> {
        Wrapper::q_star(self, gamma)
    }
}
