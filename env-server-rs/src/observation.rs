//! `CreateInstance.observation` as wrappers around one env, in the Python
//! server's order (env_server/pixels.py): the rendered frame (`pixels`, or
//! `both` beside the state), then gymnasium's `FrameStackObservation`.

use std::collections::VecDeque;

use indexmap::IndexMap;

use super::batch::batch;
use super::env::{Env, EnvError, Transition, Wrapper};
use super::pixels::{resize_area, rgb_to_gray, Image};
use protocol::types::{Info, ObservationConfig, ObservationMode};
use protocol::Space;
use protocol::Value;
use protocol::{DType, Tensor};

/// `config` validated (routes.rs): frames at most 1024 x 1024, stacks at most 16.
pub(crate) fn wrap(env: Box<dyn Env>, config: &ObservationConfig) -> Result<Box<dyn Env>, String> {
    let env = match config.mode {
        ObservationMode::State => env,
        _ => Box::new(Rendered::new(env, config)?),
    };
    Ok(match config.frame_stack {
        0 | 1 => env,
        k => Box::new(FrameStack::new(env, k as usize)?),
    })
}

/// gymnasium's `ObservationWrapper`: the env with each observation remade
/// by `remake`, on the space `remake` gives.
struct Observed<R> {
    env: Box<dyn Env>,
    space: Space,
    remake: R,
}

/// How an [`Observed`] env remakes the observation of a reset and a step.
trait Remake: Send + 'static {
    fn reset(&mut self, env: &mut dyn Env, observation: Value) -> Result<Value, EnvError>;
    fn step(&mut self, env: &mut dyn Env, observation: Value) -> Result<Value, EnvError>;
}

impl<R: Remake> Wrapper for Observed<R> {
    fn inner(&self) -> &dyn Env {
        self.env.as_ref()
    }

    fn inner_mut(&mut self) -> &mut dyn Env {
        self.env.as_mut()
    }

    fn observation_space(&self) -> Space {
        self.space.clone()
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError> {
        let (observation, info) = self.env.reset(seed, options)?;
        Ok((self.remake.reset(self.env.as_mut(), observation)?, info))
    }

    fn step(&mut self, action: &Value) -> Result<Transition, EnvError> {
        let mut t = self.env.step(action)?;
        let observation = std::mem::replace(&mut t.observation, Value::Int(0));
        t.observation = self.remake.step(self.env.as_mut(), observation)?;
        Ok(t)
    }
}

/// The env's frame resized (and grayed) as the observation, or beside it.
struct Rendered {
    mode: ObservationMode,
    grayscale: bool,
    height: usize,
    width: usize,
}

impl Rendered {
    fn new(env: Box<dyn Env>, config: &ObservationConfig) -> Result<Observed<Self>, String> {
        let (height, width) = (config.height as usize, config.width as usize);
        let shape = if config.grayscale {
            vec![height, width]
        } else {
            vec![height, width, 3]
        };
        let n = protocol::numel(&shape);
        let bound = |v: u8| Tensor::from_slice(&shape, &vec![v; n]).map_err(|e| e.to_string());
        let image = Space::Box {
            low: bound(0)?,
            high: bound(255)?,
            shape,
            dtype: DType::Uint8,
        };
        let space = match config.mode {
            ObservationMode::Both => Space::Dict {
                spaces: IndexMap::from([
                    ("state".to_owned(), env.observation_space()),
                    ("pixels".to_owned(), image),
                ]),
            },
            _ => image,
        };
        let remake = Rendered {
            mode: config.mode,
            grayscale: config.grayscale,
            height,
            width,
        };
        Ok(Observed { env, space, remake })
    }

    fn observe(&self, env: &mut dyn Env, state: Value) -> Result<Value, EnvError> {
        let frame = env.render()?;
        let &[height, width, 3] = frame.shape() else {
            return Err(EnvError::Failed(format!(
                "render gave a frame of shape {:?}, not [H, W, 3]",
                frame.shape()
            )));
        };
        let mut pixels = frame.into_bytes();
        if (height, width) != (self.height, self.width) {
            let image = Image {
                data: &pixels,
                height,
                width,
                channels: 3,
            };
            pixels = resize_area(&image, self.height, self.width);
        }
        let shape = if self.grayscale {
            pixels = rgb_to_gray(&pixels);
            vec![self.height, self.width]
        } else {
            vec![self.height, self.width, 3]
        };
        let image = Value::Tensor(
            Tensor::new(DType::Uint8, shape, pixels)
                .map_err(|e| EnvError::Failed(e.to_string()))?,
        );
        Ok(match self.mode {
            ObservationMode::Both => Value::Dict(IndexMap::from([
                ("state".to_owned(), state),
                ("pixels".to_owned(), image),
            ])),
            _ => image,
        })
    }
}

/// The last `k` observations on a new leading axis; a reset fills all `k`.
struct FrameStack {
    frames: VecDeque<Value>,
    k: usize,
    inner: Space,
}

impl FrameStack {
    fn new(env: Box<dyn Env>, k: usize) -> Result<Observed<Self>, String> {
        let inner = env.observation_space();
        let space = inner.batch(k).map_err(|e| e.to_string())?;
        let remake = FrameStack {
            frames: VecDeque::with_capacity(k),
            k,
            inner,
        };
        Ok(Observed { env, space, remake })
    }

    fn stacked(&self) -> Result<Value, EnvError> {
        batch(self.frames.iter().cloned().collect(), &self.inner)
            .map_err(|why| EnvError::Failed(format!("stacking observations: {why}")))
    }
}

impl Remake for Rendered {
    fn reset(&mut self, env: &mut dyn Env, observation: Value) -> Result<Value, EnvError> {
        self.observe(env, observation)
    }

    fn step(&mut self, env: &mut dyn Env, observation: Value) -> Result<Value, EnvError> {
        self.observe(env, observation)
    }
}

impl Remake for FrameStack {
    fn reset(&mut self, _env: &mut dyn Env, observation: Value) -> Result<Value, EnvError> {
        self.frames.clear();
        self.frames.extend(std::iter::repeat_n(observation, self.k));
        self.stacked()
    }

    fn step(&mut self, _env: &mut dyn Env, observation: Value) -> Result<Value, EnvError> {
        self.frames.pop_front();
        self.frames.push_back(observation);
        self.stacked()
    }
}
