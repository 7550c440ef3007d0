//! The paper's presets (Tables III and VIII) and the tuned per-env defaults,
//! each a partial TOML table laid over `TrainConfig::default()`.
//!
//! A "training epoch" of Tables III and VIII is read as one episode: a preset sets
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

/// What Table VIII leaves open for DDPG / TD3, filled in the same way for
/// its presets and the continuous envs' defaults (ours).
macro_rules! actor_critic_common {
    () => {
        r#"algo = "bt-ddpg"
train_freq = 1
gradient_steps = 1
loss = "mse"
target_update = "soft"
target_eta = 0.005
target_every = 1  # value_update_interval
noise = "gaussian"
noise_sigma = 0.1
noise_sigma_final = 0.1
"#
    };
}

/// The tuned Pendulum-v1 and Robot2DReach-v0 defaults (ours): their
/// budget, gamma, widths and evaluation interval, the rest shared.
macro_rules! tuned_actor_critic {
    ($steps:literal, $gamma:literal, $hidden:literal, $eval_interval:literal) => {
        concat!(
            actor_critic_common!(),
            concat!("total_steps = ", $steps, "\n"),
            concat!("gamma = ", $gamma, "\n"),
            concat!("actor_hidden = ", $hidden, "\n"),
            concat!("critic_hidden = ", $hidden, "\n"),
            concat!("eval_interval = ", $eval_interval, "\n"),
            r#"actor_lr = 1e-3
critic_lr = 1e-3
buffer_size = 100000
batch_size = 64
learning_starts = 1000
eval_episodes = 10
checkpoint_interval = 5000
log_interval = 1000
"#
        )
    };
}

/// One column of Table VIII (gamma, learning rate, buffer, batch) with its
/// nets (Table IV or V), for actor and critic alike.
macro_rules! table_viii_column {
    ($gamma:literal, $lr:literal, $buffer:literal, $batch:literal, $hidden:literal, $table:literal) => {
        concat!(
            concat!("gamma = ", $gamma, "\n"),
            concat!("actor_lr = ", $lr, "\n"),
            concat!("critic_lr = ", $lr, "\n"),
            concat!("buffer_size = ", $buffer, "\n"),
            concat!("batch_size = ", $batch, "\n"),
            concat!("actor_hidden = ", $hidden, "  # ", $table, "\n"),
            concat!("critic_hidden = ", $hidden, "\n"),
        )
    };
}

/// Table VIII's DM-Control column and Table V's nets.
macro_rules! dm_control_values {
    () => {
        table_viii_column!("0.99", "1e-3", "1000000", "100", "[256, 256]", "Table V")
    };
}

/// Tables III and VIII, with the values they leave open filled in (marked "ours").
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "grid-world",
        about: "Table III, Robot Grid World: 7000 epochs (episodes of at most 100 steps)",
        values: table_iii!(
            r#"env_id = "RobotGridWorld-v0"
env_kwargs = { start = [] }  # ours: a random start cell, so every cell is visited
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
    Preset {
        name: "robot-2d",
        about: "Table VIII, Robot 2D arm (Robot2DReach-v0, BT DDPG): 3000 epochs of 100 steps",
        values: concat!(
            r#"env_id = "Robot2DReach-v0"
total_episodes = 3000
total_steps = 300000  # cap: 3000 episodes x 100 steps
"#,
            // Table VIII's Robot 2D column and Table IV's nets.
            table_viii_column!("0.9", "1e-4", "5000", "64", "[40, 30]", "Table IV"),
            "# ours (not in the paper):\n",
            actor_critic_common!(),
            "learning_starts = 1000\neval_interval = 20000\ncheckpoint_interval = 20000\nlog_interval = 5000\n",
        ),
    },
    Preset {
        name: "dm-control",
        about: "Table VIII, DM-Control (dm_control/reacher/easy; also --env BipedalWalker-v3): 3000 epochs",
        values: concat!(
            r#"env_id = "dm_control/reacher/easy"
total_episodes = 3000
total_steps = 4800000  # cap: 3000 episodes x 1600 steps (BipedalWalker's limit; reacher's is 1000)
"#,
            dm_control_values!(),
            "# ours (not in the paper):\n",
            actor_critic_common!(),
            "learning_starts = 1000\neval_interval = 20000\ncheckpoint_interval = 20000\nlog_interval = 5000\n",
        ),
    },
    Preset {
        name: "robotic-grasping",
        about: "Table VIII, robotic grasping from pixels (RobotGrasp-v0 with BT DDPG; --env RobotGraspDiscrete-v0 --algo bt-dqn; --env dm_control/manipulation/lift_brick_vision --set observation=state --set env_kwargs={}): 5000 epochs",
        values: concat!(
            r#"env_id = "RobotGrasp-v0"
env_kwargs = { observe_block = false }  # the block is seen only in the image
observation = "both"  # the 84x84 RGB frame beside the gripper's 4-vector
pixel_size = 84
grayscale = false
frame_stack = 1
total_episodes = 5000
total_steps = 250000  # cap: 5000 episodes x 50 steps (the grasp tasks' time limit)
gamma = 0.99
lr = 1e-3  # BT DQN on RobotGraspDiscrete-v0 (Table II net)
actor_lr = 1e-3
critic_lr = 1e-3
# Table VIII says 1e6, but an 84x84x3 uint8 frame is 21,168 bytes, kept
# once per transition (agent/REPLAY.md): 1e6 would take 20 GiB, 150,000
# take 3.0 GiB (5.9 at most, with one-step episodes), inside 8 GiB.
# frame_stack = k multiplies the frames by k.
buffer_size = 150000
batch_size = 100
actor_hidden = [256, 256]  # Table VI
critic_hidden = [256, 256]
"#,
            "# ours (not in the paper):\n",
            actor_critic_common!(),
            "learning_starts = 1000\neval_interval = 10000\neval_episodes = 10\ncheckpoint_interval = 10000\nlog_interval = 2000\n",
        ),
    },
    Preset {
        name: "sac",
        about: "SAC with Stable-Baselines3's defaults, on any Box env (not from the paper)",
        values: r#"algo = "sac"
actor_lr = 3e-4
critic_lr = 3e-4
actor_hidden = [256, 256]
critic_hidden = [256, 256]
buffer_size = 1000000
batch_size = 256
learning_starts = 100
gamma = 0.99
loss = "mse"
target_update = "soft"
target_eta = 0.005
target_every = 1
train_freq = 1
gradient_steps = 1
[sac]
ent_coef_init = 1.0
learn_ent_coef = true  # target entropy -dim(A)
"#,
    },
];

/// Env ids with tuned defaults of their own.
pub const TUNED_ENVS: &[&str] = &[
    "CartPole-v1",
    "LunarLander-v3",
    "RobotGridWorld-v0",
    "Pendulum-v1",
    "Robot2DReach-v0",
    "dm_control/reacher/easy",
    "BipedalWalker-v3",
];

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
eval_interval = 2500
eval_episodes = 20  # the target's measure: greedy, 20 episodes
checkpoint_interval = 5000
log_interval = 1000
"#
        }
        // rl-zoo's tuned DQN for LunarLander; measured in docs/RESULTS.md (DQN 221 at 100k).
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
        // Table III's values but lr 1e-3 and a 20k-step budget: BT DQN's
        // mean |Q - Q*| falls faster with it (docs/RESULTS.md, grid world).
        "RobotGridWorld-v0" => {
            r#"env_kwargs = { start = [] }
gamma = 0.9
total_steps = 20000
lr = 1e-3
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
        // Measured here (docs/RESULTS.md, Pendulum-v1): DDPG, BT DDPG, TD3
        // and BT TD3 all pass -200 mean greedy return by 20k steps with these.
        "Pendulum-v1" => tuned_actor_critic!("20000", "0.98", "[128, 128]", "5000"),
        // Table VIII's gamma and batch; lr, buffer, width and observation
        // normalisation tuned on DDPG seed 0 (docs/notes/robot2d-tuning.md):
        // with Table VIII's lr 1e-4, 5,000-transition buffer and 40-30 nets,
        // no greedy episode ended within the 1 cm success radius by 50k steps.
        "Robot2DReach-v0" => concat!(
            tuned_actor_critic!("50000", "0.9", "[256, 256]", "2500"),
            "obs_norm = true\n"
        ),
        "dm_control/reacher/easy" => concat!(
            actor_critic_common!(),
            dm_control_values!(),
            "total_steps = 100000\nlearning_starts = 1000\neval_interval = 10000\ncheckpoint_interval = 10000\nlog_interval = 2000\n",
        ),
        "BipedalWalker-v3" => concat!(
            actor_critic_common!(),
            dm_control_values!(),
            "total_steps = 300000\nlearning_starts = 10000\neval_interval = 20000\neval_episodes = 5\ncheckpoint_interval = 20000\nlog_interval = 5000\n",
        ),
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
        for p in ["grid-world", "classic-control"].map(|n| find(n).unwrap()) {
            let c = defaults_for("CartPole-v1")
                .unwrap()
                .merged(&p.table())
                .unwrap();
            assert_eq!(c.batch_size, 64, "{}", p.name);
            assert_eq!(c.dqn.lr, 1e-4);
            assert_eq!(c.buffer_size, 10_000);
            assert_eq!(
                (c.dqn.eps_start, c.dqn.eps_end, c.dqn.eps_fraction),
                (1.0, 0.0, 1.0)
            );
        }
        let gw = defaults_for("CartPole-v1")
            .unwrap()
            .merged(&find("grid-world").unwrap().table())
            .unwrap();
        assert_eq!((gw.td.gamma, gw.total_episodes), (0.9, 7000));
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
            (cp.dqn.lr, cp.train_freq, cp.gradient_steps),
            (2.3e-3, 256, 128)
        );
        assert!(find("nope").is_err());
    }

    #[test]
    fn sac_preset_is_stable_baselines3s_defaults() {
        let c = defaults_for("Pendulum-v1")
            .unwrap()
            .merged(&find("sac").unwrap().table())
            .unwrap();
        assert_eq!(c.algo().to_string(), "sac");
        assert_eq!((c.actor_critic.actor_lr, c.batch_size), (3e-4, 256));
        assert_eq!(c.env_id, "Pendulum-v1", "any Box env");
        assert_eq!(c.families["sac"]["ent_coef_init"].as_float(), Some(1.0));
        let text = c.to_toml().unwrap();
        assert!(text.contains("[sac]"), "{text}");
        assert_eq!(TrainConfig::from_toml(&text).unwrap(), c);
    }

    #[test]
    fn actor_critic_presets_follow_table_viii() {
        let base = defaults_for("Pendulum-v1").unwrap();
        let r2 = base.merged(&find("robot-2d").unwrap().table()).unwrap();
        assert_eq!(r2.env_id, "Robot2DReach-v0");
        assert_eq!(
            (
                r2.td.gamma,
                r2.total_episodes,
                r2.actor_critic.actor_lr,
                r2.actor_critic.critic_lr
            ),
            (0.9, 3000, 1e-4, 1e-4)
        );
        assert_eq!((r2.buffer_size, r2.batch_size), (5000, 64));
        assert_eq!(
            (
                r2.actor_critic.actor_hidden.clone(),
                r2.actor_critic.critic_hidden.clone()
            ),
            (vec![40, 30], vec![40, 30])
        );
        let dm = base.merged(&find("dm-control").unwrap().table()).unwrap();
        assert_eq!(dm.env_id, "dm_control/reacher/easy");
        assert_eq!(
            (dm.td.gamma, dm.total_episodes, dm.actor_critic.actor_lr),
            (0.99, 3000, 1e-3)
        );
        assert_eq!((dm.buffer_size, dm.batch_size), (1_000_000, 100));
        assert_eq!(dm.actor_critic.critic_hidden, vec![256, 256]);
        for c in [&r2, &dm, &base] {
            assert!(c.learner.family().continuous, "{}", c.env_id);
        }
        for env in TUNED_ENVS {
            assert_eq!(defaults_for(env).unwrap().env_id, *env);
        }
    }

    /// Table VIII's grasping column, from pixels, with the buffer capped so
    /// that its frames fit in 8 GiB even at their most (two a transition,
    /// one-step episodes).
    #[test]
    fn robotic_grasping_preset_is_pixels_within_8_gib() {
        let g = TrainConfig::default()
            .merged(&find("robotic-grasping").unwrap().table())
            .unwrap();
        assert_eq!(
            (g.env_id.as_str(), g.algo().to_string().as_str()),
            ("RobotGrasp-v0", "bt-ddpg")
        );
        assert_eq!(
            (
                g.td.gamma,
                g.total_episodes,
                g.dqn.lr,
                g.actor_critic.actor_lr,
                g.actor_critic.critic_lr,
                g.batch_size
            ),
            (0.99, 5000, 1e-3, 1e-3, 1e-3, 100)
        );
        assert_eq!(g.observation, crate::config::ObservationKind::Both);
        assert_eq!(g.env_kwargs["observe_block"].as_bool(), Some(false));
        let frame = (g.pixel_size * g.pixel_size * 3 * g.frame_stack) as usize;
        let bytes = g.buffer_size * 2 * frame;
        assert!(bytes < 8 << 30, "{bytes} bytes of frames");
        let obs = g.observation_config();
        assert_eq!((obs.width, obs.height, obs.frame_stack), (84, 84, 1));
        assert_eq!(
            TrainConfig::default().observation_config(),
            protocol::ObservationConfig::default(),
            "state runs send the request they always sent"
        );
    }
}
