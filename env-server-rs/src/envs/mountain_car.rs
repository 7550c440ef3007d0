//! MountainCar-v0 as gymnasium's `MountainCarEnv` (float64 state).

use super::{discrete_action, f32_box, f32_value, native, reset_bounds, started};
use crate::env::{Env, EnvError, Transition};
use crate::registry::EnvEntry;
use crate::EnvRng;
use protocol::types::Info;
use protocol::Space;
use protocol::Value;

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.5;
const GOAL_VELOCITY: f64 = 0.0;
const FORCE: f64 = 0.001;
const GRAVITY: f64 = 0.0025;

pub(super) fn entry() -> EnvEntry {
    let entry = EnvEntry::new("MountainCar-v0", |_| {
        Ok(Box::new(MountainCar::new()) as Box<dyn Env>)
    })
    .max_episode_steps(200);
    native(
        entry,
        "Drive an underpowered car up the right hill; -1 per step, 3 discrete pushes",
    )
}

pub struct MountainCar {
    /// `(position, velocity)`; `None` before the first reset.
    pub state: Option<[f64; 2]>,
    rng: EnvRng,
}

impl MountainCar {
    pub fn new() -> Self {
        MountainCar {
            state: None,
            rng: EnvRng::new(),
        }
    }

    /// gymnasium's `step` on the state alone: the next state and whether it terminates.
    pub fn dynamics([position, velocity]: [f64; 2], action: i64) -> ([f64; 2], bool) {
        let velocity = velocity + ((action - 1) as f64 * FORCE + (3.0 * position).cos() * -GRAVITY);
        let mut velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        let position = (position + velocity).clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= GOAL_POSITION && velocity >= GOAL_VELOCITY;
        ([position, velocity], terminated)
    }
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for MountainCar {
    fn observation_space(&self) -> Space {
        f32_box(
            &[MIN_POSITION as f32, -MAX_SPEED as f32],
            &[MAX_POSITION as f32, MAX_SPEED as f32],
        )
    }

    fn action_space(&self) -> Space {
        Space::Discrete { n: 3, start: 0 }
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError> {
        self.rng.reseed(seed);
        let (low, high) = reset_bounds(options, -0.6, -0.4)?;
        let state = [self.rng.uniform(low, high), 0.0];
        self.state = Some(state);
        Ok((f32_value(&state.map(|x| x as f32)), Info::new()))
    }

    fn step(&mut self, action: &Value) -> Result<Transition, EnvError> {
        let state = started(self.state)?;
        let (next, terminated) = Self::dynamics(state, discrete_action(action)?);
        self.state = Some(next);
        Ok(Transition {
            observation: f32_value(&next.map(|x| x as f32)),
            reward: -1.0,
            terminated,
            truncated: false,
            info: Info::new(),
        })
    }
}
