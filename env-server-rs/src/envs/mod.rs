//! Native environments served under gymnasium's ids, with gymnasium's
//! dynamics, spaces, time limits and reward ranges, and the project's grid
//! world with its exact Q*.

mod cart_pole;
mod grid_world;
mod mountain_car;
mod pendulum;

pub use cart_pole::CartPole;
pub use grid_world::GridWorld;
pub use mountain_car::MountainCar;
pub use pendulum::Pendulum;

use serde_json::Value as Json;

use super::env::EnvError;
use super::registry::{EnvEntry, Registry};
use protocol::types::{KwargSpec, KwargType};
use protocol::Space;
use protocol::Value;
use protocol::{DType, Tensor};

/// CartPole-v1, MountainCar-v0, Pendulum-v1 and RobotGridWorld-v0.
pub fn registry() -> Registry {
    Registry::new()
        .register(cart_pole::entry())
        .register(mountain_car::entry())
        .register(pendulum::entry())
        .register(grid_world::entry())
}

/// Every entry's description says it is the native port.
fn native(entry: EnvEntry, what: &str) -> EnvEntry {
    entry.description(format!("{what} (native Rust port)"))
}

pub(crate) fn kwarg(
    kind: KwargType,
    default: Json,
    description: &str,
    minimum: Option<f64>,
    maximum: Option<f64>,
) -> KwargSpec {
    KwargSpec {
        kind,
        default,
        description: description.to_owned(),
        minimum,
        maximum,
        choices: None,
    }
}

/// A float32 box of the given bounds.
fn f32_box(low: &[f32], high: &[f32]) -> Space {
    let shape = [low.len()];
    Space::Box {
        shape: shape.to_vec(),
        dtype: DType::Float32,
        low: Tensor::from_slice(&shape, low).expect("bounds of the box's shape"),
        high: Tensor::from_slice(&shape, high).expect("bounds of the box's shape"),
    }
}

fn f32_value(x: &[f32]) -> Value {
    Value::Tensor(Tensor::from_slice(&[x.len()], x).expect("a 1-d tensor"))
}

/// A reset option read as gymnasium's `verify_number_and_cast` does: `float(x)`.
fn option_float(options: Option<&Json>, name: &str, default: f64) -> Result<f64, EnvError> {
    let Some(value) = options.and_then(|o| o.get(name)) else {
        return Ok(default);
    };
    let x = match value {
        Json::Number(n) => n.as_f64(),
        Json::Bool(b) => Some(*b as u8 as f64),
        Json::String(s) => s.trim().parse::<f64>().ok(),
        _ => None,
    };
    x.ok_or_else(|| {
        EnvError::InvalidOptions(format!(
            "ValueError: An option ({value}) could not be converted to a float."
        ))
    })
}

/// gymnasium's `maybe_parse_reset_bounds`: `low`/`high` options, `low <= high`.
fn reset_bounds(options: Option<&Json>, low: f64, high: f64) -> Result<(f64, f64), EnvError> {
    let low = option_float(options, "low", low)?;
    let high = option_float(options, "high", high)?;
    if low > high {
        return Err(EnvError::InvalidOptions(format!(
            "ValueError: Lower bound ({low}) must be lower than higher bound ({high})."
        )));
    }
    Ok((low, high))
}

fn discrete_action(action: &Value) -> Result<i64, EnvError> {
    action
        .as_int()
        .ok_or_else(|| EnvError::Failed(format!("{action:?} is no discrete action")))
}

/// The state `reset` set, or gymnasium's error for a step before any reset.
fn started<S: Copy>(state: Option<S>) -> Result<S, EnvError> {
    state.ok_or_else(|| EnvError::Failed("Call reset before using step method.".into()))
}
