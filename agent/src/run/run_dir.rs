//! A run directory's layout and its checkpoints.
//!
//! ```text
//! RUN/config.toml              the resolved config
//! RUN/metrics.jsonl            episode, interval and eval records
//! RUN/learning_curve.png       redrawn at every evaluation
//! RUN/tb/events.out.tfevents.* TensorBoard scalars of those records (metrics.rs)
//! RUN/env-server.log           the local env-server's stderr
//! RUN/env-server.pid           pid and URL of the local env-server while it runs
//! RUN/checkpoints/step-N/      the learner (<learner>.safetensors), state.json, config.toml,
//!                              with `checkpoint_buffer` the replay buffer (replay.safetensors)
//! RUN/checkpoints/latest       name of the newest complete step-N
//! RUN/checkpoints/best/        the best checkpoint by greedy evaluation
//! ```
//!
//! A checkpoint directory is complete before `latest` names it (the pointer
//! is replaced atomically), so a `kill -9` at any moment leaves the previous
//! one readable: at most one checkpoint interval is lost.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::algo::learner::Learner;
use crate::env::EnvShape;
use crate::nets::checkpoint;
use crate::replay::{snapshot, Replay};
use crate::run::config::TrainConfig;
use crate::run::obs_norm::ObsNorm;

pub const STATE_FILE: &str = "state.json";
pub const CONFIG_FILE: &str = "config.toml";

/// The loop's counters and RNG, saved beside the learner.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainState {
    /// Env steps (transitions) so far, over all actors.
    pub step: u64,
    pub episodes: u64,
    pub updates: u64,
    pub rng: Pcg64,
    pub obs_norm: Option<ObsNorm>,
    pub next_train_at: u64,
    pub next_log_at: u64,
    pub next_eval_at: u64,
    pub next_checkpoint_at: u64,
    /// With overlap: the learner thread's RNG (states saved before it existed load without).
    #[serde(default)]
    pub learner_rng: Option<Pcg64>,
    pub best_eval: Option<f64>,
    pub last_eval: Option<f64>,
    /// Training wall time before this process (resumed runs add theirs).
    pub elapsed_s: f64,
}

pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn new(root: impl Into<PathBuf>) -> RunDir {
        RunDir { root: root.into() }
    }

    pub fn create(&self) -> Result<()> {
        std::fs::create_dir_all(self.checkpoints())
            .with_context(|| format!("create the run directory {}", self.root.display()))
    }

    pub fn config(&self) -> PathBuf {
        self.root.join(CONFIG_FILE)
    }
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }
    pub fn curve(&self) -> PathBuf {
        self.root.join("learning_curve.png")
    }
    pub fn server_log(&self) -> PathBuf {
        self.root.join("env-server.log")
    }
    pub fn server_pid(&self) -> PathBuf {
        self.root.join("env-server.pid")
    }
    pub fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }
    pub fn best(&self) -> PathBuf {
        self.checkpoints().join("best")
    }

    /// The newest complete checkpoint, if any.
    pub fn latest(&self) -> Result<Option<PathBuf>> {
        let pointer = self.checkpoints().join("latest");
        if !pointer.exists() {
            return Ok(None);
        }
        let name = std::fs::read_to_string(&pointer)?;
        Ok(Some(self.checkpoints().join(name.trim())))
    }

    pub fn read_config(&self) -> Result<TrainConfig> {
        let path = self.config();
        let text =
            std::fs::read_to_string(&path).with_context(|| format!("read {}", path.display()))?;
        TrainConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))
    }

    pub fn write_config(&self, config: &TrainConfig) -> Result<()> {
        checkpoint::write_atomic(&self.config(), config.to_toml()?.as_bytes())?;
        Ok(())
    }

    /// Writes `step-N` (with `buffer`, when given), points `latest` at it
    /// and removes older step dirs.
    pub fn save_latest(
        &self,
        learner: &dyn Learner,
        buffer: Option<&dyn Replay>,
        state: &TrainState,
        config: &TrainConfig,
    ) -> Result<()> {
        let name = format!("step-{:010}", state.step);
        let dir = self.checkpoints().join(&name);
        write_checkpoint(&dir, learner, state, config)?;
        if let Some(buffer) = buffer {
            let saved = snapshot::save(buffer, &dir.join(snapshot::FILE))
                .with_context(|| format!("save the replay buffer to {}", dir.display()))?;
            tracing::info!(
                "replay buffer: {} transitions, {:.1} MiB",
                saved.transitions,
                saved.bytes as f64 / (1u64 << 20) as f64
            );
        }
        checkpoint::write_atomic(&self.checkpoints().join("latest"), name.as_bytes())?;
        for entry in std::fs::read_dir(self.checkpoints())? {
            let entry = entry?;
            let other = entry.file_name().to_string_lossy().into_owned();
            if other.starts_with("step-") && other != name {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
        Ok(())
    }

    /// Replaces `best/` (written beside it first, then swapped in).
    pub fn save_best(
        &self,
        learner: &dyn Learner,
        state: &TrainState,
        config: &TrainConfig,
    ) -> Result<()> {
        let tmp = self.checkpoints().join("best.tmp");
        let _ = std::fs::remove_dir_all(&tmp);
        write_checkpoint(&tmp, learner, state, config)?;
        let _ = std::fs::remove_dir_all(self.best());
        std::fs::rename(&tmp, self.best())?;
        Ok(())
    }
}

fn write_checkpoint(
    dir: &Path,
    learner: &dyn Learner,
    state: &TrainState,
    config: &TrainConfig,
) -> Result<()> {
    std::fs::create_dir_all(dir)?;
    learner
        .save(&dir.join(config.learner.file_name()))
        .with_context(|| format!("save the learner to {}", dir.display()))?;
    checkpoint::save_json(&dir.join(STATE_FILE), state)?;
    checkpoint::write_atomic(&dir.join(CONFIG_FILE), config.to_toml()?.as_bytes())?;
    Ok(())
}

/// A checkpoint directory: its config and state (the learner is loaded
/// once the env's sizes are known).
pub struct Checkpoint {
    pub dir: PathBuf,
    pub config: TrainConfig,
    pub state: TrainState,
}

impl Checkpoint {
    /// `path` is a checkpoint directory, its learner file, or a run
    /// directory (then its best checkpoint, else its latest).
    pub fn open(path: &Path) -> Result<Checkpoint> {
        let mut dir = if path.is_file() {
            path.parent().unwrap_or(Path::new(".")).to_path_buf()
        } else {
            path.to_path_buf()
        };
        if !dir.join(STATE_FILE).exists() {
            let run = RunDir::new(&dir);
            dir = if run.best().join(STATE_FILE).exists() {
                run.best()
            } else if let Some(latest) = run.latest()? {
                latest
            } else {
                bail!("{} holds no checkpoint", path.display());
            };
        }
        let text = std::fs::read_to_string(dir.join(CONFIG_FILE))
            .with_context(|| format!("read {}", dir.join(CONFIG_FILE).display()))?;
        let config = TrainConfig::from_toml(&text)?;
        let state: TrainState = checkpoint::load_json(&dir.join(STATE_FILE))
            .with_context(|| format!("read {}", dir.join(STATE_FILE).display()))?;
        Ok(Checkpoint { dir, config, state })
    }

    /// The replay buffer saved here, if this checkpoint has one.
    pub fn buffer_file(&self) -> Option<PathBuf> {
        Some(self.dir.join(snapshot::FILE)).filter(|f| f.exists())
    }

    /// The learner saved here, for an env of `shape` (the checkpoint's own
    /// config names the file; `config` gives the hyperparameters).
    pub fn load_learner(&self, shape: &EnvShape, config: &TrainConfig) -> Result<Box<dyn Learner>> {
        let file = self.dir.join(self.config.learner.file_name());
        (self.config.learner.family().load)(&config.setup(shape, 0)?, &file)
            .with_context(|| format!("load the learner from {}", self.dir.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn state_json_round_trips_the_rng() {
        use rand::RngExt;
        let mut rng = Pcg64::seed_from_u64(7);
        let _: u64 = rng.random();
        let state = TrainState {
            step: 5,
            episodes: 1,
            updates: 2,
            rng: rng.clone(),
            obs_norm: Some(ObsNorm::new(2, 5.0)),
            next_train_at: 1,
            next_log_at: 2,
            next_eval_at: 3,
            next_checkpoint_at: 4,
            learner_rng: Some(Pcg64::seed_from_u64(8)),
            best_eval: Some(1.5),
            last_eval: None,
            elapsed_s: 0.5,
        };
        let text = serde_json::to_string(&state).unwrap();
        let mut back: TrainState = serde_json::from_str(&text).unwrap();
        assert_eq!(back.rng.random::<u64>(), rng.random::<u64>());
        assert_eq!(back.obs_norm, state.obs_norm);
    }
}
