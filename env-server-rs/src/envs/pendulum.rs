//! Pendulum-v1 as gymnasium's `PendulumEnv`, numpy's float32 promotions kept
//! where the torque enters.

use std::f64::consts::PI;

use super::{f32_box, f32_value, kwarg, native, option_float, started};
use crate::env::{Env, EnvError, Transition};
use crate::registry::EnvEntry;
use crate::EnvRng;
use protocol::types::{Info, KwargType};
use protocol::Space;
use protocol::Value;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f32 = 2.0;
const DT: f64 = 0.05;

pub(super) fn entry() -> EnvEntry {
    let entry = EnvEntry::new("Pendulum-v1", |kwargs| {
        let g = kwargs.get("g").and_then(|v| v.as_f64()).unwrap_or(10.0);
        Ok(Box::new(Pendulum::new(g)) as Box<dyn Env>)
    })
    .kwarg(
        "g",
        kwarg(
            KwargType::Float,
            10.0.into(),
            "gravitational acceleration",
            Some(0.0),
            Some(30.0),
        ),
    )
    .max_episode_steps(200);
    native(
        entry,
        "Swing a pendulum up and keep it upright; continuous torque",
    )
}

pub struct Pendulum {
    /// `(theta, theta_dot)`; `None` before the first reset.
    pub state: Option<[f64; 2]>,
    g: f64,
    rng: EnvRng,
}

fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    pub fn new(g: f64) -> Self {
        Pendulum {
            state: None,
            g,
            rng: EnvRng::new(),
        }
    }

    fn observation([theta, theta_dot]: [f64; 2]) -> Value {
        f32_value(&[theta.cos() as f32, theta.sin() as f32, theta_dot as f32])
    }

    /// gymnasium's `step` on the state alone: the next state and the reward.
    pub fn dynamics(&self, [th, thdot]: [f64; 2], torque: f32) -> ([f64; 2], f64) {
        let u = torque.clamp(-MAX_TORQUE, MAX_TORQUE);
        // numpy: a Python float times a float32 scalar stays float32.
        let control_cost = 0.001f32 * (u * u);
        let costs = angle_normalize(th).powi(2) + 0.1 * thdot.powi(2) + control_cost as f64;
        let torque_term = 3.0f32 * u;
        let new_thdot = thdot + (3.0 * self.g / 2.0 * th.sin() + torque_term as f64) * DT;
        let new_thdot = new_thdot.clamp(-MAX_SPEED, MAX_SPEED);
        ([th + new_thdot * DT, new_thdot], -costs)
    }
}

impl Env for Pendulum {
    fn observation_space(&self) -> Space {
        let high = [1.0, 1.0, MAX_SPEED as f32];
        f32_box(&high.map(|h| -h), &high)
    }

    fn action_space(&self) -> Space {
        f32_box(&[-MAX_TORQUE], &[MAX_TORQUE])
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError> {
        self.rng.reseed(seed);
        let x = option_float(options, "x_init", PI)?;
        let y = option_float(options, "y_init", 1.0)?;
        let state = [self.rng.uniform(-x, x), self.rng.uniform(-y, y)];
        self.state = Some(state);
        Ok((Self::observation(state), Info::new()))
    }

    fn step(&mut self, action: &Value) -> Result<Transition, EnvError> {
        let state = started(self.state)?;
        let torque = action
            .as_tensor()
            .and_then(|t| t.to_f32().first().copied())
            .ok_or_else(|| EnvError::Failed(format!("{action:?} is no torque")))?;
        let (next, reward) = self.dynamics(state, torque);
        self.state = Some(next);
        Ok(Transition {
            observation: Self::observation(next),
            reward,
            terminated: false,
            truncated: false,
            info: Info::new(),
        })
    }
}
