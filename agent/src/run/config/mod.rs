//! The one training config of a run (CleanRL style: every hyperparameter is
//! a visible field of one TOML file). The run's own fields and the TD
//! settings every learner shares (`td`) sit at the top; each learner
//! family's settings are its serde type in a table of its own (`[dqn]`,
//! `[actor_critic]`, `[sac]`), as are the samplers' (`[per]`,
//! `[backtrack]`). The layering (defaults < preset < file < flags <
//! `--set`), with the older flat names, is `layers.rs`; algorithm names are
//! `algo.rs`.

mod algo;
mod layers;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

pub use algo::{Algo, LearnerKind};
pub use layers::merge;

use crate::algo::actor_critic::ActorCriticConfig;
use crate::algo::dqn::DqnConfig;
use crate::algo::learner::Setup;
use crate::algo::sac::SacConfig;
use crate::algo::td::TdConfig;
use crate::replay::{BacktrackConfig, PerConfig, SamplerKind};

/// What the env-server sends as the observation (`CreateInstance.observation.mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ObservationKind {
    /// The env's own observation (a vector; a vision task's own uint8
    /// camera image is kept as an image).
    #[default]
    State,
    /// The rendered frame only (uint8).
    Pixels,
    /// The rendered frame beside the env's own observation.
    Both,
}

/// Whether the actors step their envs while the learner updates
/// (`train.rs`, "Acting overlapped with learning").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Overlap {
    /// Act, step, store, then the round of updates: Algorithm 1 as written.
    /// Run configs written before overlap existed load with this.
    #[default]
    Off,
    /// A round of updates runs on its own thread while the actors step on
    /// with the parameters from before it (one round old).
    On,
}

/// Every hyperparameter of a training run. Steps are environment steps
/// (transitions, summed over actors) unless a field says otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// The learner family (`dqn`, `ddpg`, `td3`, ...).
    pub learner: LearnerKind,
    /// The sampler (`uniform`, `per`, `bt`, `bt+per`).
    pub sampler: SamplerKind,
    pub env_id: String,
    /// Keyword arguments for the env (`CreateInstance.kwargs`).
    pub env_kwargs: toml::Table,
    /// `state` (default), `pixels` or `both`. Any uint8 image in what arrives
    /// goes to the conv nets (Tables II, VI, VII) and is stored as uint8.
    #[serde(default)]
    pub observation: ObservationKind,
    /// Rendered frames are `pixel_size` x `pixel_size` (pixels / both).
    #[serde(default = "default_pixel_size")]
    pub pixel_size: u32,
    /// One grey channel instead of RGB (pixels / both).
    #[serde(default)]
    pub grayscale: bool,
    /// The last k frames, stacked into the channels (pixels / both; 1: none).
    #[serde(default = "default_frame_stack")]
    pub frame_stack: u32,
    /// Run length in env steps; the epsilon schedule and the samplers'
    /// annealing run over it.
    pub total_steps: u64,
    /// Also stop after this many finished episodes ("training epochs"); 0: no
    /// episode limit. With both set, progress is the larger of the two fractions.
    pub total_episodes: u64,
    pub seed: u64,
    /// K actors: one vector instance of K copies (spread over the servers).
    pub actors: usize,
    /// N_m: the replay buffer holds at most this many transitions.
    pub buffer_size: usize,
    pub batch_size: usize,
    /// No learning before this many env steps (the actor-critics act
    /// uniformly at random until then).
    pub learning_starts: u64,
    /// Vector steps (one step of each of the K actors) between training
    /// rounds, as Stable-Baselines3 counts it with vector envs and as
    /// Algorithm 1's loop runs: K actors add K transitions per round.
    pub train_freq: u64,
    /// Learner updates per training round.
    pub gradient_steps: u64,
    /// `on`: each round of updates runs beside the next `train_freq` vector
    /// steps, whose actions come from the parameters before that round.
    #[serde(default)]
    pub overlap: Overlap,
    /// Pixels: the learner's images are shifted by up to this many pixels
    /// each way, each image by its own draw (DrQ's random shift; 0: none, as
    /// the paper).
    #[serde(default)]
    pub random_shift: usize,
    /// Normalise observations by running mean and std (stored raw, normalised
    /// when fed to the net).
    pub obs_norm: bool,
    /// Normalised observations are clipped to +-this.
    pub obs_norm_clip: f64,
    /// Env steps between greedy evaluations (0: only at the end).
    pub eval_interval: u64,
    pub eval_episodes: usize,
    /// Env steps between checkpoints (0: only at the end).
    pub checkpoint_interval: u64,
    /// Every latest checkpoint also holds the replay buffer (`replay.safetensors`),
    /// so `--resume` learns on at once instead of refilling; off by default,
    /// since a pixel buffer takes gigabytes.
    #[serde(default)]
    pub checkpoint_buffer: bool,
    /// Env steps between interval metrics lines.
    pub log_interval: u64,
    /// How the actors' vector instances step their copies: `sync` (in the
    /// server process) or `async` (one worker process per copy).
    #[serde(default = "default_vectorization")]
    pub vectorization: protocol::Vectorization,
    /// A lost env-server's instances are made again on a live server; the
    /// run gives up (after a checkpoint) when none takes them for this long.
    #[serde(default = "default_server_retry_s")]
    pub server_retry_s: f64,
    /// Every learner's TD settings: gamma, loss, target schedule, gradient clip.
    #[serde(flatten)]
    pub td: TdConfig,
    /// `[dqn]`: lr, hidden, double_dqn, the epsilon schedule.
    pub dqn: DqnConfig,
    /// `[actor_critic]`, DDPG's and TD3's: the `actor_*`, `critic_*`, noise,
    /// TD3 and pixel-head fields.
    pub actor_critic: ActorCriticConfig,
    /// `[sac]`: its rates, widths and temperature. Configs written before
    /// SAC existed have none.
    #[serde(default)]
    pub sac: SacConfig,
    pub per: PerConfig,
    pub backtrack: BacktrackConfig,
}

impl Default for TrainConfig {
    /// The generic defaults: Table I's net and Table III's classic-control
    /// values where the paper gives them, common DQN choices elsewhere.
    fn default() -> Self {
        TrainConfig {
            learner: LearnerKind::find("dqn").expect("registered"),
            sampler: SamplerKind::Bt,
            env_id: "CartPole-v1".into(),
            env_kwargs: toml::Table::new(),
            observation: ObservationKind::State,
            pixel_size: default_pixel_size(),
            grayscale: false,
            frame_stack: default_frame_stack(),
            total_steps: 100_000,
            total_episodes: 0,
            seed: 0,
            actors: 1,
            buffer_size: 10_000,
            batch_size: 64,
            learning_starts: 1_000,
            train_freq: 1,
            gradient_steps: 1,
            overlap: Overlap::Off,
            random_shift: 0,
            obs_norm: false,
            obs_norm_clip: 10.0,
            eval_interval: 5_000,
            eval_episodes: 10,
            checkpoint_interval: 10_000,
            checkpoint_buffer: false,
            log_interval: 1_000,
            vectorization: default_vectorization(),
            server_retry_s: default_server_retry_s(),
            td: TdConfig::default(),
            dqn: DqnConfig::default(),
            actor_critic: ActorCriticConfig::default(),
            sac: SacConfig::default(),
            per: PerConfig::default(),
            backtrack: BacktrackConfig::default(),
        }
    }
}

// Run configs written before the pixel fields existed still load.
fn default_pixel_size() -> u32 {
    84
}

fn default_frame_stack() -> u32 {
    1
}

fn default_vectorization() -> protocol::Vectorization {
    protocol::Vectorization::Sync
}

fn default_server_retry_s() -> f64 {
    120.0
}

impl TrainConfig {
    /// The algorithm: this config's learner with its sampler.
    pub fn algo(&self) -> Algo {
        Algo {
            learner: self.learner,
            sampler: self.sampler,
        }
    }

    /// This config with `algo`'s learner and sampler, as `algo = NAME` in
    /// a layer.
    pub fn with_algo(&self, algo: Algo) -> Result<TrainConfig> {
        self.merged(&toml::Table::from_iter([(
            "algo".to_string(),
            algo.to_string().into(),
        )]))
    }

    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).context("serialise the config")
    }

    pub fn from_toml(text: &str) -> Result<TrainConfig> {
        let table: toml::Table = text.parse().context("parse the config")?;
        TrainConfig::from_table(table)
    }

    pub fn to_table(&self) -> Result<toml::Table> {
        toml::Table::try_from(self).context("serialise the config")
    }

    /// The run's own fields; each embedded config checks its own.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("total_steps", self.total_steps),
            ("actors", self.actors as u64),
            ("buffer_size", self.buffer_size as u64),
            ("batch_size", self.batch_size as u64),
            ("train_freq", self.train_freq),
            ("eval_episodes", self.eval_episodes as u64),
            ("log_interval", self.log_interval),
        ];
        for (name, v) in positive {
            if v == 0 {
                bail!("{name} must be at least 1");
            }
        }
        if self.obs_norm_clip.is_nan() || self.obs_norm_clip <= 0.0 {
            bail!("obs_norm_clip must be > 0");
        }
        if !matches!(
            self.vectorization,
            protocol::Vectorization::Sync | protocol::Vectorization::Async
        ) {
            bail!("vectorization must be sync or async");
        }
        if !(self.server_retry_s >= 0.0 && self.server_retry_s.is_finite()) {
            bail!("server_retry_s must be a number of seconds >= 0");
        }
        if self.pixel_size == 0 || self.frame_stack == 0 {
            bail!(
                "pixel_size and frame_stack must be at least 1, got {} and {}",
                self.pixel_size,
                self.frame_stack
            );
        }
        let ac = &self.actor_critic;
        if !self.learner.family().continuous && (ac.shared_encoder || ac.head_norm) {
            bail!(
                "shared_encoder and head_norm are actor-critic settings; {} has one net",
                self.algo()
            );
        }
        self.td.validate()?;
        self.dqn.validate()?;
        ac.validate()?;
        self.sac.validate()?;
        self.per.validate()?;
        self.backtrack.validate()?;
        Ok(())
    }

    /// Env steps (transitions, over the actors) between training rounds:
    /// `train_freq` vector steps of K transitions each.
    pub fn train_every(&self) -> u64 {
        self.train_freq * self.actors as u64
    }

    /// What the learner families build from: the learner's own table.
    pub fn setup<'a>(&'a self, shape: &'a crate::env::EnvShape, seed: u64) -> Result<Setup<'a>> {
        let family = self.learner.family();
        let table = match self.to_table()?.remove(family.table) {
            Some(toml::Value::Table(t)) => t,
            _ => bail!("the config has no table [{}]", family.table),
        };
        Ok(Setup {
            learner: family.name,
            shape,
            td: &self.td,
            table,
            seed,
        })
    }

    /// What `CreateInstance.observation` asks the server for. The state mode
    /// sends the protocol's defaults, so state runs make the same request as
    /// before the pixel options existed.
    pub fn observation_config(&self) -> protocol::ObservationConfig {
        let mode = match self.observation {
            ObservationKind::State => return protocol::ObservationConfig::default(),
            ObservationKind::Pixels => protocol::ObservationMode::Pixels,
            ObservationKind::Both => protocol::ObservationMode::Both,
        };
        protocol::ObservationConfig {
            mode,
            width: self.pixel_size,
            height: self.pixel_size,
            grayscale: self.grayscale,
            frame_stack: self.frame_stack,
            flatten: false,
        }
    }

    /// The env kwargs as the protocol's JSON map.
    pub fn env_kwargs_json(&self) -> Result<serde_json::Map<String, serde_json::Value>> {
        match serde_json::to_value(&self.env_kwargs)? {
            serde_json::Value::Object(map) => Ok(map),
            _ => unreachable!("a table serialises to an object"),
        }
    }
}

#[cfg(test)]
mod tests;
