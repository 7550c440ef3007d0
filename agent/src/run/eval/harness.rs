//! `agent eval`: checkpoints x envs, each played for the same seeded
//! episodes spread over the servers, reported, and gated on a return.

use std::path::PathBuf;

use anyhow::{ensure, Context, Result};

use super::report::{self, Outcome};
use super::stats::Stats;
use super::{create, greedy_episodes, Evaluation};
use crate::algo::learner::Learner;
use crate::env::{Remote, Servers, VecEnv};
use crate::run::run_dir::Checkpoint;

/// What `agent eval` is asked.
pub struct EvalArgs {
    pub checkpoints: Vec<PathBuf>,
    /// Env ids; empty: each checkpoint's own.
    pub envs: Vec<String>,
    pub episodes: usize,
    pub seed: u64,
    pub json: bool,
    pub frames: Option<PathBuf>,
    pub report: Option<PathBuf>,
    pub min_return: Option<f64>,
    /// The servers to use instead of starting one.
    pub remote: Remote,
}

/// Some evaluated mean is below `--min-return` (the report is written).
#[derive(Debug, thiserror::Error)]
#[error("{failed} of {total} evaluations have a mean return below {min_return}")]
pub struct BelowMinReturn {
    pub failed: usize,
    pub total: usize,
    pub min_return: f64,
}

impl BelowMinReturn {
    /// `agent eval`'s exit status for it (1 is any other error).
    pub const EXIT_CODE: u8 = 3;
}

/// Plays, prints the table (and `--json` lines), writes `--report`, then
/// fails with [`BelowMinReturn`] if a mean is below `--min-return`.
pub async fn run(args: EvalArgs) -> Result<()> {
    ensure!(args.episodes > 0, "--episodes must be at least 1");
    ensure!(!args.checkpoints.is_empty(), "no --checkpoint to evaluate");
    let checkpoints = args
        .checkpoints
        .iter()
        .map(|p| Checkpoint::open(p))
        .collect::<Result<Vec<_>>>()?;
    let pairs = checkpoints.len() * args.envs.len().max(1);
    if let Some(dir) = &args.frames {
        ensure!(
            pairs == 1,
            "--frames renders one evaluation's episode 0: give one --checkpoint and at most one --env"
        );
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    let servers = Servers::connect(&args.remote, None, args.episodes).await?;
    let mut outcomes = Vec::with_capacity(pairs);
    for ckpt in &checkpoints {
        let own = std::slice::from_ref(&ckpt.config.env_id);
        let envs = if args.envs.is_empty() {
            own
        } else {
            &args.envs[..]
        };
        for env_id in envs {
            outcomes.push(evaluate(ckpt, env_id, &servers, &args).await?);
        }
    }
    let table = report::table(&outcomes);
    print!("{table}");
    if let Some(dir) = &args.frames {
        println!("frames of episode 0 in {}", dir.display());
    }
    if let Some(dir) = &args.report {
        report::write(dir, &outcomes, args.seed, args.min_return)?;
        println!("report in {}", dir.display());
    }
    if args.json {
        for o in &outcomes {
            println!("{}", o.json_line());
        }
    }
    if let Some(min_return) = args.min_return {
        let failed = outcomes
            .iter()
            .filter(|o| o.stats.mean < min_return)
            .count();
        if failed > 0 {
            return Err(BelowMinReturn {
                failed,
                total: outcomes.len(),
                min_return,
            }
            .into());
        }
    }
    Ok(())
}

/// One checkpoint on one env: its own env's kwargs only on its own env,
/// its observation settings everywhere.
async fn evaluate(
    ckpt: &Checkpoint,
    env_id: &str,
    servers: &Servers,
    args: &EvalArgs,
) -> Result<Outcome> {
    let config = &ckpt.config;
    let own = env_id == config.env_id;
    let kwargs = if own {
        config.env_kwargs_json()?
    } else {
        serde_json::Map::new()
    };
    let env = create(
        &servers.clients,
        env_id,
        &kwargs,
        &config.observation_config(),
        args.episodes,
        args.seed,
    )
    .await?;
    let played = play(ckpt, env_id, &env, args).await;
    env.close().await;
    let played = played?;
    let stats = Stats::of(&played.returns());
    tracing::info!(
        checkpoint = %ckpt.dir.display(),
        env = env_id,
        mean = stats.mean,
        iqm = stats.iqm,
        "evaluated"
    );
    Ok(Outcome {
        checkpoint: ckpt.dir.display().to_string(),
        algo: config.algo().to_string(),
        step: ckpt.state.step,
        env_id: env_id.to_string(),
        played,
        stats,
    })
}

/// Loads the checkpoint's learner for `env` and plays the episodes.
async fn play(
    ckpt: &Checkpoint,
    env_id: &str,
    env: &VecEnv,
    args: &EvalArgs,
) -> Result<Evaluation> {
    let learner = load_for(ckpt, env_id, env)?;
    greedy_episodes(
        env,
        learner.as_ref(),
        ckpt.state.obs_norm.as_ref(),
        args.episodes,
        args.seed,
        args.frames.as_deref(),
    )
    .await
}

/// The checkpoint's learner, or an error saying how `env` does not fit it.
fn load_for(ckpt: &Checkpoint, env_id: &str, env: &VecEnv) -> Result<Box<dyn Learner>> {
    let config = &ckpt.config;
    let shape = &env.shape;
    let unfit = |why: String| {
        anyhow::anyhow!(
            "{env_id} does not fit the checkpoint {} (trained on {}): {why}",
            ckpt.dir.display(),
            config.env_id
        )
    };
    if !config.learner.fits(&shape.action) {
        return Err(unfit(format!(
            "{} cannot act in {}",
            config.algo(),
            shape.action
        )));
    }
    if let Some(n) = ckpt
        .state
        .obs_norm
        .as_ref()
        .filter(|n| n.mean.len() != shape.obs_dim)
    {
        return Err(unfit(format!(
            "observations of {} values, its normaliser takes {}",
            shape.obs_dim,
            n.mean.len()
        )));
    }
    ckpt.load_learner(shape, config).map_err(|e| {
        let image = shape.image.map_or(String::new(), |i| {
            format!(" beside a {}x{}x{} image", i.height, i.width, i.channels)
        });
        unfit(format!(
            "observations of {} values{image}, actions {}: {e:#}",
            shape.obs_dim, shape.action
        ))
    })
}
