//! The paper's presets (Table III) and the tuned per-env defaults, each a
//! partial TOML table laid over `TrainConfig::default()`.
//!
//! A "training epoch" of Table III is read as one episode: a preset sets
//! `total_episodes` to the epoch count and `total_steps` to a cap of epochs x
//! the env's longest episode, so the episode count ends the run and epsilon
//! (`1 - progress`) reaches 0 with it.

use anyhow::{Context, Result};

use crate::config::TrainConfig;

pub struct Preset {
    pub name: &'static str,
    pub about: &'static str,
    /// The values it sets, as TOML.
    pub values: &'static str,
}

/// A preset's own head lines, then the Table III values all presets share.
macro_rules! table_iii {
    ($head:literal) => {
        concat!(
            $head,
            r#"lr = 1e-4
buffer_size = 10000
batch_size = 64
eps_start = 1.0  # epsilon = 1 - current_step / total_step
eps_end = 0.0
eps_fraction = 1.0
hidden = [256, 256]  # Table I
# ours (not in the paper):
learning_starts = 1000
train_freq = 1
gradient_steps = 1
target_update = "soft"
target_eta = 0.005
target_every = 1
eval_interval = 20000
checkpoint_interval = 20000
log_interval = 5000
"#
        )
    };
}

/// Table III, with the values it leaves open filled in (marked "ours").
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "grid-world",
        about: "Table III, Robot Grid World: 7000 epochs (episodes of at most 100 steps)",
        values: table_iii!(
            r#"env_id = "RobotGridWorld-v0"
gamma = 0.9
total_episodes = 7000
total_steps = 700000  # cap: 7000 episodes x 100 steps
"#
        ),
    },
    Preset {
        name: "classic-control",
        about: "Table III, classic robot control (CartPole, LunarLander): 3000 epochs",
        values: table_iii!(
            r#"gamma = 0.99
total_episodes = 3000
total_steps = 1500000  # cap: 3000 episodes x 500 steps (CartPole-v1's limit)
"#
        ),
    },
];

/// Env ids with tuned defaults of their own.
pub const TUNED_ENVS: &[&str] = &["CartPole-v1", "LunarLander-v3", "RobotGridWorld-v0"];

/// Tuned defaults per env id (what `train` uses when no preset is named), as TOML.
pub fn env_defaults(env_id: &str) -> &'static str {
    match env_id {
        // SB3 rl-zoo's tuned DQN for CartPole-v1; its target sync every 10 env
        // steps falls between training rounds, i.e. once per round of 128 updates.
        "CartPole-v1" => {
            r#"total_steps = 50000
lr = 2.3e-3
batch_size = 64
buffer_size = 100000
learning_starts = 1000
gamma = 0.99
train_freq = 256
gradient_steps = 128
target_update = "hard"
target_every = 128
eps_start = 1.0
eps_end = 0.04
eps_fraction = 0.16
hidden = [256, 256]
max_grad_norm = 10.0
eval_interval = 5000
eval_episodes = 10
checkpoint_interval = 5000
log_interval = 1000
"#
        }
        // rl-zoo's tuned DQN for LunarLander (not yet measured here).
        "LunarLander-v3" => {
            r#"total_steps = 100000
lr = 6.3e-4
batch_size = 128
buffer_size = 50000
learning_starts = 0
gamma = 0.99
train_freq = 4
gradient_steps = 4
target_update = "hard"
target_every = 250
eps_start = 1.0
eps_end = 0.1
eps_fraction = 0.12
hidden = [256, 256]
eval_interval = 10000
checkpoint_interval = 10000
log_interval = 2000
"#
        }
        "RobotGridWorld-v0" => {
            r#"gamma = 0.9
total_steps = 100000
lr = 1e-4
buffer_size = 10000
batch_size = 64
learning_starts = 1000
eps_start = 1.0
eps_end = 0.0
eps_fraction = 1.0
eval_interval = 10000
checkpoint_interval = 10000
log_interval = 2000
"#
        }
        _ => "",
    }
}

pub fn find(name: &str) -> Result<&'static Preset> {
    PRESETS.iter().find(|p| p.name == name).with_context(|| {
        let names: Vec<_> = PRESETS.iter().map(|p| p.name).collect();
        format!("no preset {name:?}; there are {}", names.join(", "))
    })
}

impl Preset {
    pub fn table(&self) -> toml::Table {
        self.values
            .parse()
            .unwrap_or_else(|e| panic!("preset {} is not TOML: {e}", self.name))
    }
}

/// `TrainConfig::default()` with the tuned values for `env_id`.
pub fn defaults_for(env_id: &str) -> Result<TrainConfig> {
    let mut layer: toml::Table = env_defaults(env_id).parse().expect("env defaults are TOML");
    layer.insert("env_id".into(), toml::Value::String(env_id.into()));
    TrainConfig::default().merged(&layer)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_and_defaults_resolve() {
        for p in PRESETS {
            let c = defaults_for("CartPole-v1")
                .unwrap()
                .merged(&p.table())
                .unwrap();
            assert_eq!(c.batch_size, 64, "{}", p.name);
            assert_eq!(c.lr, 1e-4);
            assert_eq!(c.buffer_size, 10_000);
            assert_eq!((c.eps_start, c.eps_end, c.eps_fraction), (1.0, 0.0, 1.0));
        }
        let gw = defaults_for("CartPole-v1")
            .unwrap()
            .merged(&find("grid-world").unwrap().table())
            .unwrap();
        assert_eq!((gw.gamma, gw.total_episodes), (0.9, 7000));
        assert_eq!(gw.env_id, "RobotGridWorld-v0");
        let cc = find("classic-control").unwrap().table();
        assert_eq!(cc["total_episodes"].as_integer(), Some(3000));
        for env in [
            "CartPole-v1",
            "LunarLander-v3",
            "RobotGridWorld-v0",
            "Pendulum-v1",
        ] {
            assert_eq!(defaults_for(env).unwrap().env_id, env);
        }
        let cp = defaults_for("CartPole-v1").unwrap();
        assert_eq!(
            (cp.lr, cp.train_freq, cp.gradient_steps),
            (2.3e-3, 256, 128)
        );
        assert!(find("nope").is_err());
    }
}
