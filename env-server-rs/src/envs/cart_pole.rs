//! CartPole-v1 as gymnasium's `CartPoleEnv` (euler integrator, float64 state).

use super::{discrete_action, f32_box, f32_value, kwarg, native, reset_bounds, started};
use crate::env::{Env, EnvError, Transition};
use crate::registry::EnvEntry;
use crate::EnvRng;
use protocol::types::{Info, KwargType};
use protocol::Space;
use protocol::Value;

const GRAVITY: f64 = 9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASS_POLE + MASS_CART;
const LENGTH: f64 = 0.5; // half the pole's length
const POLE_MASS_LENGTH: f64 = MASS_POLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.02;
const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
const X_THRESHOLD: f64 = 2.4;

pub(super) fn entry() -> EnvEntry {
    let entry = EnvEntry::new("CartPole-v1", |kwargs| {
        let sutton_barto = kwargs
            .get("sutton_barto_reward")
            .and_then(|v| v.as_bool())
            .unwrap_or(false);
        Ok(Box::new(CartPole::new(sutton_barto)) as Box<dyn Env>)
    })
    .kwarg(
        "sutton_barto_reward",
        kwarg(
            KwargType::Bool,
            false.into(),
            "reward 0 per step and -1 on failure instead of +1 per step",
            None,
            None,
        ),
    )
    .max_episode_steps(500);
    native(
        entry,
        "Balance a pole on a cart by pushing it left or right; +1 per step",
    )
}

pub struct CartPole {
    /// `(x, x_dot, theta, theta_dot)`; `None` before the first reset.
    pub state: Option<[f64; 4]>,
    steps_beyond_terminated: Option<u64>,
    sutton_barto_reward: bool,
    rng: EnvRng,
}

impl CartPole {
    pub fn new(sutton_barto_reward: bool) -> Self {
        CartPole {
            state: None,
            steps_beyond_terminated: None,
            sutton_barto_reward,
            rng: EnvRng::new(),
        }
    }

    fn observation(state: &[f64; 4]) -> Value {
        f32_value(&state.map(|x| x as f32))
    }

    /// gymnasium's `step` on the state alone: the next state and whether it terminates.
    pub fn dynamics(state: [f64; 4], action: i64) -> ([f64; 4], bool) {
        let [x, x_dot, theta, theta_dot] = state;
        let force = if action == 1 { FORCE_MAG } else { -FORCE_MAG };
        let (sin, cos) = theta.sin_cos();
        let temp = (force + POLE_MASS_LENGTH * (theta_dot * theta_dot) * sin) / TOTAL_MASS;
        let theta_acc = (GRAVITY * sin - cos * temp)
            / (LENGTH * (4.0 / 3.0 - MASS_POLE * (cos * cos) / TOTAL_MASS));
        let x_acc = temp - POLE_MASS_LENGTH * theta_acc * cos / TOTAL_MASS;
        let next = [
            x + TAU * x_dot,
            x_dot + TAU * x_acc,
            theta + TAU * theta_dot,
            theta_dot + TAU * theta_acc,
        ];
        let [x, _, theta, _] = next;
        // gymnasium's comparisons, which leave a NaN state unterminated
        // (a range's `contains` would end it).
        #[allow(clippy::manual_range_contains)]
        let terminated = x < -X_THRESHOLD
            || x > X_THRESHOLD
            || theta < -THETA_THRESHOLD
            || theta > THETA_THRESHOLD;
        (next, terminated)
    }
}

impl Env for CartPole {
    fn observation_space(&self) -> Space {
        let high = [
            (X_THRESHOLD * 2.0) as f32,
            f32::INFINITY,
            (THETA_THRESHOLD * 2.0) as f32,
            f32::INFINITY,
        ];
        f32_box(&high.map(|h| -h), &high)
    }

    fn action_space(&self) -> Space {
        Space::Discrete { n: 2, start: 0 }
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&serde_json::Value>,
    ) -> Result<(Value, Info), EnvError> {
        self.rng.reseed(seed);
        let (low, high) = reset_bounds(options, -0.05, 0.05)?;
        let state = [(); 4].map(|()| self.rng.uniform(low, high));
        self.state = Some(state);
        self.steps_beyond_terminated = None;
        Ok((Self::observation(&state), Info::new()))
    }

    fn step(&mut self, action: &Value) -> Result<Transition, EnvError> {
        let state = started(self.state)?;
        let (next, terminated) = Self::dynamics(state, discrete_action(action)?);
        self.state = Some(next);
        let reward = if !terminated {
            if self.sutton_barto_reward {
                0.0
            } else {
                1.0
            }
        } else if self.steps_beyond_terminated.is_none() {
            self.steps_beyond_terminated = Some(0);
            if self.sutton_barto_reward {
                -1.0
            } else {
                1.0
            }
        } else {
            self.steps_beyond_terminated = self.steps_beyond_terminated.map(|s| s + 1);
            if self.sutton_barto_reward {
                -1.0
            } else {
                0.0
            }
        };
        Ok(Transition {
            observation: Self::observation(&next),
            reward,
            terminated,
            truncated: false,
            info: Info::new(),
        })
    }
}
