//! The one training config of a run (CleanRL style: every hyperparameter is a
//! visible field), its TOML form, and the layering that resolves it:
//! tuned per-env defaults < `--preset` < `--config FILE` < CLI flags.
//!
//! Layers are partial TOML tables merged key by key, so a config file or a
//! preset only names what it changes.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use crate::actor_critic::ActorCriticConfig;
use crate::dqn::{DqnConfig, Loss, TargetUpdate};
use crate::noise::NoiseConfig;
use crate::replay::{BacktrackConfig, PerConfig, SamplerConfig, TdPriority};

/// The algorithm: a learner (DQN, DDPG, TD3) times a sampler (uniform, PER,
/// backtrack, backtrack x PER), under the names the CLI and the paper use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// DQN, uniform replay.
    Dqn,
    /// DQN, prioritized replay (TD-error priorities).
    PerDqn,
    /// DQN, backtrack sampling (weights by distance to the episode's end).
    BtDqn,
    /// DQN, backtrack weights times TD-error priorities.
    BtPerDqn,
    /// DDPG (continuous actions), uniform replay.
    Ddpg,
    /// DDPG, prioritized replay.
    PerDdpg,
    /// DDPG, backtrack sampling (the paper's Algorithm 1).
    BtDdpg,
    /// TD3 (clipped double Q, target smoothing, delayed actor), uniform replay.
    Td3,
    /// TD3, backtrack sampling.
    BtTd3,
}

/// The learner half of an [`Algo`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LearnerKind {
    Dqn,
    Ddpg,
    Td3,
}

impl LearnerKind {
    /// DDPG and TD3 act in a Box space; DQN in a Discrete one.
    pub fn continuous(self) -> bool {
        !matches!(self, LearnerKind::Dqn)
    }
}

/// The sampler half of an [`Algo`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SamplerKind {
    Uniform,
    Prioritized,
    Backtrack,
    BacktrackPrioritized,
}

impl Algo {
    pub fn name(self) -> &'static str {
        match self {
            Algo::Dqn => "dqn",
            Algo::PerDqn => "per-dqn",
            Algo::BtDqn => "bt-dqn",
            Algo::BtPerDqn => "bt-per-dqn",
            Algo::Ddpg => "ddpg",
            Algo::PerDdpg => "per-ddpg",
            Algo::BtDdpg => "bt-ddpg",
            Algo::Td3 => "td3",
            Algo::BtTd3 => "bt-td3",
        }
    }

    pub fn learner(self) -> LearnerKind {
        match self {
            Algo::Dqn | Algo::PerDqn | Algo::BtDqn | Algo::BtPerDqn => LearnerKind::Dqn,
            Algo::Ddpg | Algo::PerDdpg | Algo::BtDdpg => LearnerKind::Ddpg,
            Algo::Td3 | Algo::BtTd3 => LearnerKind::Td3,
        }
    }

    pub fn sampler(self) -> SamplerKind {
        match self {
            Algo::Dqn | Algo::Ddpg | Algo::Td3 => SamplerKind::Uniform,
            Algo::PerDqn | Algo::PerDdpg => SamplerKind::Prioritized,
            Algo::BtDqn | Algo::BtDdpg | Algo::BtTd3 => SamplerKind::Backtrack,
            Algo::BtPerDqn => SamplerKind::BacktrackPrioritized,
        }
    }
}

/// Exploration noise of DDPG and TD3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NoiseKind {
    /// Independent `N(0, sigma^2)` per step.
    Gaussian,
    /// Ornstein-Uhlenbeck, temporally correlated, reset at each episode start.
    Ou,
}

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

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetKind {
    /// `theta- <- eta theta + (1 - eta) theta-` every `target_every` updates.
    Soft,
    /// Copy every `target_every` updates.
    Hard,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossKind {
    Huber,
    Mse,
}

/// PER parameters (also the TD-priority part of BT + PER).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerParams {
    pub alpha: f64,
    pub beta0: f64,
    pub epsilon: f64,
}

/// Backtrack sampling parameters (`replay::BacktrackConfig`); `h_max` absent
/// means "the longest episode seen so far".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BacktrackParams {
    pub h0: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h_max: Option<f64>,
    pub kappa: f64,
    pub rho: f64,
    pub lambda_trunc: f64,
    pub beta0: f64,
    pub exact_distances: u32,
    pub buckets_per_octave: u32,
}

/// Every hyperparameter of a training run. Steps are environment steps
/// (transitions, summed over actors) unless a field says otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub algo: Algo,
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
    pub gamma: f64,
    pub lr: f64,
    /// N_m: the replay buffer holds at most this many transitions.
    pub buffer_size: usize,
    pub batch_size: usize,
    /// No learning before this many env steps (DDPG / TD3 act uniformly at
    /// random until then).
    pub learning_starts: u64,
    /// Vector steps (one step of each of the K actors) between training
    /// rounds, as Stable-Baselines3 counts it with vector envs and as
    /// Algorithm 1's loop runs: K actors add K transitions per round.
    pub train_freq: u64,
    /// Learner updates per training round.
    pub gradient_steps: u64,
    pub target_update: TargetKind,
    /// Soft-update rate eta; ignored by hard updates.
    pub target_eta: f64,
    /// Learner updates between target updates (Algorithm 1's
    /// `value_update_interval`; TD3 counts its delayed actor updates).
    pub target_every: u64,
    pub eps_start: f64,
    pub eps_end: f64,
    /// Fraction of the run over which epsilon goes linearly from start to end.
    pub eps_fraction: f64,
    pub double_dqn: bool,
    pub loss: LossKind,
    /// Gradient clipping by global norm; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_grad_norm: Option<f64>,
    /// Hidden layer widths of the DQN's MLP (Table I: [256, 256]).
    pub hidden: Vec<usize>,
    /// DDPG / TD3: Adam's learning rate for the actor (`--lr` sets it too).
    pub actor_lr: f64,
    /// DDPG / TD3: Adam's learning rate for the critic(s) (`--lr` sets it too).
    pub critic_lr: f64,
    /// DDPG / TD3: the actor's hidden widths (Table IV: [40, 30]; Table V: [256, 256]).
    pub actor_hidden: Vec<usize>,
    /// DDPG / TD3: the critic's hidden widths; its input is [obs, action].
    pub critic_hidden: Vec<usize>,
    /// DDPG / TD3: exploration noise, `gaussian` or `ou`.
    pub noise: NoiseKind,
    /// DDPG / TD3: noise std (Gaussian) or diffusion (OU) at the start, in
    /// units of half the action range.
    pub noise_sigma: f64,
    /// DDPG / TD3: the sigma the noise anneals to (linearly).
    pub noise_sigma_final: f64,
    /// DDPG / TD3: fraction of the run over which sigma anneals.
    pub noise_fraction: f64,
    /// OU mean reversion rate theta.
    pub ou_theta: f64,
    /// OU time step dt.
    pub ou_dt: f64,
    /// TD3: critic updates per actor (and target) update.
    pub policy_delay: u64,
    /// TD3: std of the target policy smoothing noise, in half action ranges.
    pub target_noise: f64,
    /// TD3: the smoothing noise is clipped to +-this (half action ranges).
    pub target_noise_clip: f64,
    /// DDPG / TD3: weight of the actor's penalty on its squared pre-tanh
    /// outputs (0, Algorithm 1: none).
    pub action_l2: f64,
    /// DDPG / TD3 on pixels: the actor is a head on critic 0's conv features,
    /// which only the critic trains (false, Table VI: its own conv stack).
    pub shared_encoder: bool,
    /// DDPG / TD3 on pixels: every head's first hidden layer is LayerNorm
    /// then tanh (SAC-AE's and DrQ's encoder output; false, Table VI: ReLU).
    #[serde(default)]
    pub head_norm: bool,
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
    pub per: PerParams,
    pub backtrack: BacktrackParams,
    /// Env steps between greedy evaluations (0: only at the end).
    pub eval_interval: u64,
    pub eval_episodes: usize,
    /// Env steps between checkpoints (0: only at the end).
    pub checkpoint_interval: u64,
    /// Env steps between interval metrics lines.
    pub log_interval: u64,
}

impl Default for TrainConfig {
    /// The generic defaults: Table I's net and Table III's classic-control
    /// values where the paper gives them, common DQN choices elsewhere.
    fn default() -> Self {
        let bt = BacktrackConfig::default();
        let per = PerConfig::default();
        TrainConfig {
            algo: Algo::BtDqn,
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
            gamma: 0.99,
            lr: 1e-4,
            buffer_size: 10_000,
            batch_size: 64,
            learning_starts: 1_000,
            train_freq: 1,
            gradient_steps: 1,
            target_update: TargetKind::Soft,
            target_eta: 0.005,
            target_every: 1,
            eps_start: 1.0,
            eps_end: 0.0,
            eps_fraction: 1.0,
            double_dqn: false,
            loss: LossKind::Huber,
            max_grad_norm: Some(10.0),
            hidden: vec![256, 256],
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            actor_hidden: vec![256, 256],
            critic_hidden: vec![256, 256],
            noise: NoiseKind::Gaussian,
            noise_sigma: 0.1,
            noise_sigma_final: 0.1,
            noise_fraction: 1.0,
            ou_theta: 0.15,
            ou_dt: 1e-2,
            policy_delay: 2,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            action_l2: 0.0,
            shared_encoder: false,
            random_shift: 0,
            head_norm: false,
            obs_norm: false,
            obs_norm_clip: 10.0,
            per: PerParams {
                alpha: per.alpha,
                beta0: per.beta0,
                epsilon: per.epsilon,
            },
            backtrack: BacktrackParams {
                h0: bt.h0,
                h_max: bt.h_max,
                kappa: bt.kappa,
                rho: bt.rho,
                lambda_trunc: bt.lambda_trunc,
                beta0: bt.beta0,
                exact_distances: bt.exact_distances,
                buckets_per_octave: bt.buckets_per_octave,
            },
            eval_interval: 5_000,
            eval_episodes: 10,
            checkpoint_interval: 10_000,
            log_interval: 1_000,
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

impl TrainConfig {
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).context("serialise the config")
    }

    pub fn from_toml(text: &str) -> Result<TrainConfig> {
        let config: TrainConfig = toml::from_str(text).context("parse the config")?;
        config.validate()?;
        Ok(config)
    }

    pub fn to_table(&self) -> Result<toml::Table> {
        toml::Table::try_from(self).context("serialise the config")
    }

    /// Reads a full table back, checking every value.
    pub fn from_table(table: toml::Table) -> Result<TrainConfig> {
        let config: TrainConfig = toml::Value::Table(table)
            .try_into()
            .context("the config has a wrong or unknown field")?;
        config.validate()?;
        Ok(config)
    }

    /// This config with `layer`'s keys (a partial table) laid over it.
    pub fn merged(&self, layer: &toml::Table) -> Result<TrainConfig> {
        let mut table = self.to_table()?;
        merge(&mut table, layer);
        TrainConfig::from_table(table)
    }

    /// Applies `key=value` (dotted keys reach nested tables: `backtrack.rho=0.1`).
    /// The value is read as TOML (`hidden=[64, 64]`, `algo="dqn"`), else as
    /// a bare string (`algo=dqn`); `none` removes an optional field.
    pub fn set(&self, assignment: &str) -> Result<TrainConfig> {
        let (key, raw) = assignment
            .split_once('=')
            .with_context(|| format!("--set wants key=value, got {assignment:?}"))?;
        let (key, raw) = (key.trim(), raw.trim());
        let mut table = self.to_table()?;
        let path: Vec<&str> = key.split('.').collect();
        let (last, parents) = path.split_last().expect("split yields one item");
        let mut node = &mut table;
        for part in parents {
            node = node
                .get_mut(*part)
                .and_then(toml::Value::as_table_mut)
                .with_context(|| format!("--set {key}: no table {part:?} in the config"))?;
        }
        if raw == "none" {
            node.remove(*last);
        } else {
            let value = parse_value(raw);
            // Integers given for float fields are fine in TOML terms but not to serde.
            let value = match (node.get(*last), value) {
                (Some(toml::Value::Float(_)), toml::Value::Integer(i)) => {
                    toml::Value::Float(i as f64)
                }
                (_, v) => v,
            };
            node.insert((*last).to_owned(), value);
        }
        TrainConfig::from_table(table).with_context(|| format!("--set {assignment}"))
    }

    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("total_steps", self.total_steps),
            ("actors", self.actors as u64),
            ("buffer_size", self.buffer_size as u64),
            ("batch_size", self.batch_size as u64),
            ("train_freq", self.train_freq),
            ("target_every", self.target_every),
            ("policy_delay", self.policy_delay),
            ("eval_episodes", self.eval_episodes as u64),
            ("log_interval", self.log_interval),
        ];
        for (name, v) in positive {
            if v == 0 {
                bail!("{name} must be at least 1");
            }
        }
        if !(0.0..1.0).contains(&self.gamma) {
            bail!("gamma must be in [0, 1), got {}", self.gamma);
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            bail!("lr must be > 0, got {}", self.lr);
        }
        if !(0.0..=1.0).contains(&self.target_eta) || self.target_eta == 0.0 {
            bail!("target_eta must be in (0, 1], got {}", self.target_eta);
        }
        for (name, v) in [("eps_start", self.eps_start), ("eps_end", self.eps_end)] {
            if !(0.0..=1.0).contains(&v) {
                bail!("{name} must be in [0, 1], got {v}");
            }
        }
        if !(self.eps_fraction > 0.0 && self.eps_fraction <= 1.0) {
            bail!("eps_fraction must be in (0, 1], got {}", self.eps_fraction);
        }
        for (name, widths) in [
            ("hidden", &self.hidden),
            ("actor_hidden", &self.actor_hidden),
            ("critic_hidden", &self.critic_hidden),
        ] {
            if widths.is_empty() || widths.contains(&0) {
                bail!("{name} must list at least one non-zero width");
            }
        }
        for (name, v) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            if !(v > 0.0 && v.is_finite()) {
                bail!("{name} must be > 0, got {v}");
            }
        }
        for (name, v) in [
            ("noise_sigma", self.noise_sigma),
            ("noise_sigma_final", self.noise_sigma_final),
            ("target_noise", self.target_noise),
            ("target_noise_clip", self.target_noise_clip),
            ("action_l2", self.action_l2),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                bail!("{name} must be >= 0, got {v}");
            }
        }
        if self.algo.learner() == LearnerKind::Dqn && (self.shared_encoder || self.head_norm) {
            bail!(
                "shared_encoder and head_norm are DDPG / TD3 settings; {} has one net",
                self.algo.name()
            );
        }
        if !(self.noise_fraction > 0.0 && self.noise_fraction <= 1.0) {
            bail!(
                "noise_fraction must be in (0, 1], got {}",
                self.noise_fraction
            );
        }
        if !(self.ou_theta > 0.0 && self.ou_dt > 0.0 && self.ou_theta * self.ou_dt <= 1.0) {
            bail!(
                "ou_theta and ou_dt must be > 0 with theta * dt <= 1, got {} and {}",
                self.ou_theta,
                self.ou_dt
            );
        }
        if self.obs_norm_clip.is_nan() || self.obs_norm_clip <= 0.0 {
            bail!("obs_norm_clip must be > 0");
        }
        if self.pixel_size == 0 || self.frame_stack == 0 {
            bail!(
                "pixel_size and frame_stack must be at least 1, got {} and {}",
                self.pixel_size,
                self.frame_stack
            );
        }
        self.sampler_config()
            .validate()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    }

    /// Epsilon at `progress` in [0, 1] (fraction of the run done).
    pub fn epsilon(&self, progress: f64) -> f64 {
        anneal(self.eps_start, self.eps_end, progress / self.eps_fraction)
    }

    /// Env steps (transitions, over the actors) between training rounds:
    /// `train_freq` vector steps of K transitions each.
    pub fn train_every(&self) -> u64 {
        self.train_freq * self.actors as u64
    }

    /// The exploration noise's sigma at `progress` in [0, 1].
    pub fn noise_sigma_at(&self, progress: f64) -> f64 {
        anneal(
            self.noise_sigma,
            self.noise_sigma_final,
            progress / self.noise_fraction,
        )
    }

    /// How the actors explore at env step `step`, `progress` into the run:
    /// DQN by epsilon-greedy; DDPG and TD3 uniformly until `learning_starts`,
    /// then with the actor's action plus noise.
    pub fn exploration(&self, step: u64, progress: f64) -> Exploration {
        if !self.algo.learner().continuous() {
            Exploration::Epsilon(self.epsilon(progress))
        } else if step < self.learning_starts {
            Exploration::Uniform
        } else {
            Exploration::Noise(self.noise_sigma_at(progress))
        }
    }

    pub fn actor_critic_config(&self) -> ActorCriticConfig {
        ActorCriticConfig {
            gamma: self.gamma,
            actor_lr: self.actor_lr,
            critic_lr: self.critic_lr,
            actor_hidden: self.actor_hidden.clone(),
            critic_hidden: self.critic_hidden.clone(),
            loss: self.loss_fn(),
            target: self.target_schedule(),
            max_grad_norm: self.max_grad_norm,
            noise: NoiseConfig {
                kind: self.noise,
                theta: self.ou_theta,
                dt: self.ou_dt,
            },
            policy_delay: self.policy_delay,
            target_noise: self.target_noise,
            target_noise_clip: self.target_noise_clip,
            action_l2: self.action_l2,
            shared_encoder: self.shared_encoder,
            head_norm: self.head_norm,
        }
    }

    fn loss_fn(&self) -> Loss {
        match self.loss {
            LossKind::Huber => Loss::Huber,
            LossKind::Mse => Loss::Mse,
        }
    }

    fn target_schedule(&self) -> TargetUpdate {
        match self.target_update {
            TargetKind::Soft => TargetUpdate::Soft {
                eta: self.target_eta,
                every: self.target_every,
            },
            TargetKind::Hard => TargetUpdate::Hard {
                every: self.target_every,
            },
        }
    }

    pub fn dqn_config(&self) -> DqnConfig {
        DqnConfig {
            gamma: self.gamma,
            lr: self.lr,
            hidden: self.hidden.clone(),
            double_dqn: self.double_dqn,
            loss: self.loss_fn(),
            target: self.target_schedule(),
            max_grad_norm: self.max_grad_norm,
        }
    }

    pub fn sampler_config(&self) -> SamplerConfig {
        let per = PerConfig {
            alpha: self.per.alpha,
            beta0: self.per.beta0,
            epsilon: self.per.epsilon,
        };
        let b = &self.backtrack;
        let backtrack = |per: Option<TdPriority>| BacktrackConfig {
            h0: b.h0,
            h_max: b.h_max,
            kappa: b.kappa,
            rho: b.rho,
            lambda_trunc: b.lambda_trunc,
            beta0: b.beta0,
            per,
            exact_distances: b.exact_distances,
            buckets_per_octave: b.buckets_per_octave,
        };
        match self.algo.sampler() {
            SamplerKind::Uniform => SamplerConfig::Uniform,
            SamplerKind::Prioritized => SamplerConfig::Prioritized(per),
            SamplerKind::Backtrack => SamplerConfig::Backtrack(backtrack(None)),
            SamplerKind::BacktrackPrioritized => {
                SamplerConfig::Backtrack(backtrack(Some(per.priority())))
            }
        }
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

/// How the actors pick their actions this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Exploration {
    /// Epsilon-greedy with this epsilon (DQN).
    Epsilon(f64),
    /// Uniform over the action box (DDPG / TD3 before `learning_starts`).
    Uniform,
    /// The actor's action plus noise of this sigma (DDPG / TD3).
    Noise(f64),
}

/// `start + (end - start) * clamp(t, 0, 1)`.
fn anneal(start: f64, end: f64, t: f64) -> f64 {
    start + (end - start) * t.clamp(0.0, 1.0)
}

/// Checks that a sampler config is one `replay::build` accepts.
trait ValidateSampler {
    fn validate(&self) -> Result<(), crate::replay::ReplayError>;
}

impl ValidateSampler for SamplerConfig {
    fn validate(&self) -> Result<(), crate::replay::ReplayError> {
        match self {
            SamplerConfig::Uniform => Ok(()),
            SamplerConfig::Prioritized(c) => c.validate(),
            SamplerConfig::Backtrack(c) => c.validate(),
        }
    }
}

/// Lays `layer` over `base`: tables merge key by key, anything else replaces.
pub fn merge(base: &mut toml::Table, layer: &toml::Table) {
    for (key, value) in layer {
        match (base.get_mut(key), value) {
            // env_kwargs replace as a whole: kwargs of another env must not leak in.
            (Some(toml::Value::Table(b)), toml::Value::Table(l)) if key != "env_kwargs" => {
                merge(b, l)
            }
            (Some(toml::Value::Float(_)), toml::Value::Integer(i)) => {
                base.insert(key.clone(), toml::Value::Float(*i as f64));
            }
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

/// A `--set` value: TOML if it parses as one, else the bare string.
fn parse_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match doc.parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").expect("parsed key v"),
        Err(_) => toml::Value::String(raw.to_owned()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip() {
        let mut c = TrainConfig::default();
        c.env_kwargs.insert("rows".into(), toml::Value::Integer(5));
        c.backtrack.h_max = Some(50.0);
        let back = TrainConfig::from_toml(&c.to_toml().unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn set_reaches_nested_and_typed_fields() {
        let c = TrainConfig::default();
        let c = c.set("backtrack.rho=0.1").unwrap();
        assert_eq!(c.backtrack.rho, 0.1);
        let c = c.set("algo=per-dqn").unwrap();
        assert_eq!(c.algo, Algo::PerDqn);
        let c = c.set("hidden=[64, 32]").unwrap();
        assert_eq!(c.hidden, vec![64, 32]);
        let c = c.set("lr=1").unwrap();
        assert_eq!(c.lr, 1.0);
        let c = c.set("max_grad_norm=none").unwrap();
        assert_eq!(c.max_grad_norm, None);
        let c = c.set("backtrack.h_max=20").unwrap();
        assert_eq!(c.backtrack.h_max, Some(20.0));
        assert!(c.set("no_such_field=1").is_err());
        assert!(c.set("gamma=2").is_err());
        assert!(c.set("per.nope=1").is_err());
        assert!(c.set("batch_size").is_err());
    }

    #[test]
    fn merge_is_partial() {
        let c = TrainConfig::default();
        let layer: toml::Table = "gamma = 0.9\n[backtrack]\nrho = 0.5\n".parse().unwrap();
        let m = c.merged(&layer).unwrap();
        assert_eq!(m.gamma, 0.9);
        assert_eq!(m.backtrack.rho, 0.5);
        assert_eq!(m.backtrack.h0, c.backtrack.h0);
        assert_eq!(m.lr, c.lr);
    }

    #[test]
    fn epsilon_schedule() {
        let c = TrainConfig::default();
        assert_eq!(c.epsilon(0.0), 1.0);
        assert!((c.epsilon(0.25) - 0.75).abs() < 1e-12);
        let c = TrainConfig {
            eps_end: 0.04,
            eps_fraction: 0.16,
            ..c
        };
        assert!((c.epsilon(0.08) - 0.52).abs() < 1e-12);
        assert!((c.epsilon(0.5) - 0.04).abs() < 1e-12);
    }

    #[test]
    fn actor_critic_fields_and_exploration() {
        let c = TrainConfig::default()
            .set("algo=bt-td3")
            .unwrap()
            .set("noise=ou")
            .unwrap()
            .set("noise_sigma=0.4")
            .unwrap()
            .set("noise_sigma_final=0.1")
            .unwrap()
            .set("noise_fraction=0.5")
            .unwrap()
            .set("critic_hidden=[400, 300]")
            .unwrap();
        assert_eq!(
            (c.algo.learner(), c.algo.sampler()),
            (LearnerKind::Td3, SamplerKind::Backtrack)
        );
        assert_eq!(c.noise, NoiseKind::Ou);
        assert_eq!(c.actor_critic_config().critic_hidden, vec![400, 300]);
        assert_eq!(
            c.exploration(10, 0.0),
            Exploration::Uniform,
            "before learning_starts"
        );
        assert_eq!(c.exploration(1000, 0.0), Exploration::Noise(0.4));
        for (progress, want) in [(0.25, 0.25), (0.5, 0.1), (0.9, 0.1)] {
            let Exploration::Noise(sigma) = c.exploration(1000, progress) else {
                panic!("noise after learning_starts")
            };
            assert!((sigma - want).abs() < 1e-12, "{sigma} at {progress}");
        }
        let dqn = TrainConfig::default();
        assert_eq!(dqn.exploration(0, 0.25), Exploration::Epsilon(0.75));
        assert!(c.set("policy_delay=0").is_err());
        assert!(c.set("ou_theta=-1").is_err());
        assert!(c.set("noise=pink").is_err());
        assert!(c.set("head_norm=true").unwrap().head_norm);
        let err = dqn.set("head_norm=true").unwrap_err();
        assert!(
            format!("{err:#}").contains("DDPG / TD3 settings"),
            "{err:#}"
        );
        assert_eq!(Algo::PerDdpg.sampler(), SamplerKind::Prioritized);
        assert_eq!(Algo::Ddpg.learner(), LearnerKind::Ddpg);
    }

    #[test]
    fn algos_pick_their_samplers() {
        let mut c = TrainConfig {
            algo: Algo::Dqn,
            ..Default::default()
        };
        assert_eq!(c.sampler_config(), SamplerConfig::Uniform);
        c.algo = Algo::PerDqn;
        assert!(matches!(c.sampler_config(), SamplerConfig::Prioritized(_)));
        c.algo = Algo::BtPerDqn;
        match c.sampler_config() {
            SamplerConfig::Backtrack(b) => assert!(b.per.is_some()),
            other => panic!("{other:?}"),
        }
    }
}
