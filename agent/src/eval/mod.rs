//! Greedy evaluation: episodes with each learner's greedy actions (argmax
//! Q, the actor without noise, SAC's mean) on a single env instance, used by the
//! training loop and by `agent eval`.

use std::path::{Path, PathBuf};

use anyhow::{ensure, Context, Result};
use serde_json::json;

use crate::env::{Servers, SingleEnv};
use crate::learner::{Learner, Rows};
use crate::metrics::summary;
use crate::obs_norm::ObsNorm;
use crate::run_dir::Checkpoint;

/// No env of ours runs this long; a guard against an env without a time limit.
const MAX_EPISODE_STEPS: usize = 1_000_000;

/// What greedy episodes gave.
pub struct Evaluation {
    pub returns: Vec<f64>,
    /// Per episode, `info["is_success"]` at its last step; empty where the
    /// env does not report it.
    pub successes: Vec<bool>,
}

impl Evaluation {
    /// The fraction of episodes that ended in success, where the env says.
    pub fn success_rate(&self) -> Option<f64> {
        let n = self.successes.len();
        (n > 0).then(|| self.successes.iter().filter(|&&s| s).count() as f64 / n as f64)
    }
}

/// Plays `episodes` greedy episodes (episode `i` reset with seed `seed + i`).
/// With `frames`, episode 0 is rendered to `frames/frame-NNNNN.png`, one PNG
/// per observation.
pub async fn greedy_episodes(
    env: &SingleEnv,
    learner: &dyn Learner,
    norm: Option<&ObsNorm>,
    episodes: usize,
    seed: u64,
    frames: Option<&Path>,
) -> Result<Evaluation> {
    let mut returns = Vec::with_capacity(episodes);
    let mut successes = Vec::new();
    for episode in 0..episodes {
        let mut obs = env.reset(seed + episode as u64).await?;
        let dump = frames.filter(|_| episode == 0);
        let mut total = 0.0;
        let mut success = None;
        for t in 0..MAX_EPISODE_STEPS {
            if let Some(dir) = dump {
                write_frame(&env.render().await?, &dir.join(format!("frame-{t:05}.png")))?;
            }
            if let Some(n) = norm {
                n.apply(&mut obs.vector);
            }
            let rows = Rows {
                vector: &obs.vector,
                pixels: &obs.pixels,
                rows: 1,
            };
            let action = learner.greedy(rows)?.get(0);
            let step = env.step(&action).await?;
            total += step.reward;
            success = step.success;
            obs = step.obs;
            if step.terminated || step.truncated {
                if let Some(dir) = dump {
                    let path = dir.join(format!("frame-{:05}.png", t + 1));
                    write_frame(&env.render().await?, &path)?;
                }
                break;
            }
        }
        returns.push(total);
        successes.extend(success);
    }
    Ok(Evaluation { returns, successes })
}

fn write_frame(frame: &protocol::Tensor, path: &Path) -> Result<()> {
    let shape = frame.shape();
    ensure!(
        shape.len() == 3 && shape[2] == 3,
        "a frame is [H, W, 3], got {shape:?}"
    );
    let image = image::RgbImage::from_raw(shape[1] as u32, shape[0] as u32, frame.to_u8())
        .context("frame size does not match its data")?;
    image
        .save(path)
        .with_context(|| format!("write {}", path.display()))
}

/// What `agent eval` is asked.
pub struct EvalArgs {
    pub checkpoint: PathBuf,
    pub episodes: usize,
    pub seed: u64,
    pub json: bool,
    pub frames: Option<PathBuf>,
    pub env_urls: Vec<String>,
}

/// `agent eval`: loads a checkpoint, plays greedy episodes, prints the
/// return's mean and spread (and one JSON object last with `--json`).
pub async fn run(args: EvalArgs) -> Result<()> {
    ensure!(args.episodes > 0, "--episodes must be at least 1");
    let ckpt = Checkpoint::open(&args.checkpoint)?;
    let config = &ckpt.config;
    if let Some(dir) = &args.frames {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    let servers = Servers::connect(&args.env_urls, None)?;
    let kwargs = config.env_kwargs_json()?;
    let (env, _) = SingleEnv::create(
        &servers.clients[0],
        &config.env_id,
        &kwargs,
        &config.observation_config(),
        args.seed,
    )
    .await?;
    let learner = ckpt.load_learner(&env.shape, config)?;
    let played = greedy_episodes(
        &env,
        learner.as_ref(),
        ckpt.state.obs_norm.as_ref(),
        args.episodes,
        args.seed,
        args.frames.as_deref(),
    )
    .await?;
    env.close().await;
    let returns = &played.returns;
    let (mean, std, min, max) = summary(returns);
    let success_rate = played.success_rate();
    println!(
        "{} {} from {} (step {}): mean return {mean:.2} +- {std:.2} (min {min:.2}, max {max:.2}) over {} episodes{}",
        config.algo(),
        config.env_id,
        ckpt.dir.display(),
        ckpt.state.step,
        returns.len(),
        success_rate.map_or(String::new(), |r| format!(", success rate {r:.2}")),
    );
    if let Some(dir) = &args.frames {
        println!("frames of episode 0 in {}", dir.display());
    }
    if args.json {
        let out = json!({
            "mean_return": mean, "std_return": std, "min_return": min, "max_return": max,
            "episodes": returns.len(), "returns": returns, "env_id": config.env_id,
            "algo": config.algo().to_string(), "checkpoint": ckpt.dir.display().to_string(),
            "step": ckpt.state.step, "success_rate": success_rate,
        });
        println!("{out}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::Evaluation;

    #[test]
    fn success_rate_counts_only_what_the_env_reported() {
        let played = |successes: Vec<bool>| Evaluation {
            returns: vec![0.0; 4],
            successes,
        };
        assert_eq!(
            played(vec![true, false, true, true]).success_rate(),
            Some(0.75)
        );
        assert_eq!(played(vec![false; 4]).success_rate(), Some(0.0));
        assert_eq!(played(Vec::new()).success_rate(), None);
    }
}
