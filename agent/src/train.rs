//! Algorithm 1 top to bottom: K actors step one vector env with
//! epsilon-greedy actions, every real transition goes into the replay buffer
//! (which evicts the oldest beyond N_m), and one learner samples batches,
//! updates the Q network and its target, and feeds TD errors back to the
//! prioritised samplers. Around it: metrics, evaluation, checkpoints, plot.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use serde_json::json;

use crate::config::TrainConfig;
use crate::dqn::Dqn;
use crate::env::{Servers, SingleEnv, VecEnv};
use crate::eval::greedy_returns;
use crate::metrics::{summary, Metrics};
use crate::obs_norm::ObsNorm;
use crate::plot::{self, Curves};
use crate::progress;
use crate::q_error::QTable;
use crate::replay::{self, Action, ActionSpec, Batch, Progress, Transition};
use crate::run_dir::{Checkpoint, RunDir, TrainState};

pub struct TrainArgs {
    pub config: TrainConfig,
    pub run_dir: PathBuf,
    pub env_urls: Vec<String>,
    /// Continue from the run directory's latest checkpoint.
    pub resume: bool,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct Summary {
    pub steps: u64,
    pub episodes: u64,
    pub updates: u64,
    pub final_eval: Option<f64>,
    pub best_eval: Option<f64>,
    pub steps_per_s: f64,
}

/// Seed offsets, so that the actors, the evaluation env and a resumed run's
/// envs never share a seed stream.
const EVAL_SEED_OFFSET: u64 = 1_000_000_000;
const RESUME_SEED_STRIDE: u64 = 7_919;

pub async fn run(args: TrainArgs) -> Result<Summary> {
    let cfg = args.config;
    let run = RunDir::new(&args.run_dir);
    if !args.resume && run.config().exists() {
        anyhow::bail!(
            "{} already holds a run: continue it with --resume, or pick another --run-dir",
            run.root.display()
        );
    }
    run.create()?;
    let resumed = if args.resume {
        let latest = run
            .latest()?
            .with_context(|| format!("{} has no checkpoint to resume", run.root.display()))?;
        Some(Checkpoint::open(&latest)?)
    } else {
        None
    };
    run.write_config(&cfg)?;

    let servers = Servers::connect(&args.env_urls, Some(&run.server_log()))?;
    // Removed on exit; a test or a user can see which server this run owns.
    let _pid_file = match (servers.local_pid(), servers.local_url()) {
        (Some(pid), Some(url)) => Some(PidFile::write(run.server_pid(), pid, url)?),
        _ => None,
    };
    let kwargs = cfg.env_kwargs_json()?;
    let reset_seed = match &resumed {
        Some(c) => cfg.seed + RESUME_SEED_STRIDE * (c.state.step + 1),
        None => cfg.seed,
    };
    let (envs, mut obs) = VecEnv::create(
        &servers.clients,
        &cfg.env_id,
        &kwargs,
        cfg.actors,
        reset_seed,
    )
    .await?;
    let (eval_env, _) = SingleEnv::create(
        &servers.clients[0],
        &cfg.env_id,
        &kwargs,
        EVAL_SEED_OFFSET + cfg.seed,
    )
    .await?;
    let shape = envs.shape;
    tracing::info!(
        env = cfg.env_id,
        algo = cfg.algo.name(),
        actors = cfg.actors,
        obs_dim = shape.obs_dim,
        n_actions = shape.n_actions,
        servers = servers.clients.len(),
        run_dir = %run.root.display(),
        "training"
    );

    let (mut dqn, mut state) = match &resumed {
        Some(c) => {
            tracing::info!(
                step = c.state.step,
                episodes = c.state.episodes,
                "resuming from {}",
                c.dir.display()
            );
            (
                c.load_dqn(shape.obs_dim, shape.n_actions, &cfg)?,
                c.state.clone(),
            )
        }
        None => (
            Dqn::new(shape.obs_dim, shape.n_actions, &cfg.dqn_config(), cfg.seed)
                .context("build the learner")?,
            TrainState {
                step: 0,
                episodes: 0,
                updates: 0,
                rng: Pcg64::seed_from_u64(cfg.seed),
                obs_norm: cfg
                    .obs_norm
                    .then(|| ObsNorm::new(shape.obs_dim, cfg.obs_norm_clip)),
                next_train_at: cfg.train_freq,
                next_log_at: cfg.log_interval,
                next_eval_at: if cfg.eval_interval > 0 {
                    cfg.eval_interval
                } else {
                    u64::MAX
                },
                next_checkpoint_at: if cfg.checkpoint_interval > 0 {
                    cfg.checkpoint_interval
                } else {
                    u64::MAX
                },
                best_eval: None,
                last_eval: None,
                elapsed_s: 0.0,
            },
        ),
    };
    if let Some(n) = &mut state.obs_norm {
        n.update(&obs);
    }
    // The buffer is not checkpointed: a resumed run refills it before learning again.
    let mut buffer = replay::build(
        cfg.buffer_size,
        shape.obs_dim,
        ActionSpec::Discrete,
        &cfg.sampler_config(),
    )?;
    let warmup = (cfg.learning_starts as usize)
        .min(cfg.buffer_size)
        .max(cfg.batch_size);
    let q_table = q_table_for(&eval_env, &cfg).await?;
    let mut metrics = Metrics::open(&run.metrics(), resumed.as_ref().map(|c| c.state.step))?;

    let bar = progress::start(cfg.total_steps, state.step);
    let started = Instant::now();
    let start_step = state.step;
    let mut window = Window::new(state.step, state.updates);
    let mut recent: VecDeque<f64> = VecDeque::with_capacity(RECENT);
    for &(_, r) in metrics.episodes.iter().rev().take(RECENT).rev() {
        recent.push_back(r);
    }
    let (k, d) = (cfg.actors, shape.obs_dim);
    let mut ep_return = vec![0.0f64; k];
    let mut ep_len = vec![0u64; k];
    let mut batch = Batch::new(d, ActionSpec::Discrete);
    let mut scratch = Vec::with_capacity(k * d);
    let mut actions = vec![0u32; k];
    let mut last_eval_step = None;

    while !done(&cfg, &state) {
        // Algorithm 1, line 3: epsilon-greedy per actor.
        let eps = cfg.epsilon(fraction(&cfg, &state));
        let explore: Vec<bool> = (0..k).map(|_| state.rng.random::<f64>() < eps).collect();
        if explore.iter().any(|e| !e) {
            scratch.clear();
            scratch.extend_from_slice(&obs);
            if let Some(n) = &state.obs_norm {
                n.apply(&mut scratch);
            }
            let greedy = dqn.greedy(&scratch, k)?;
            actions.copy_from_slice(&greedy);
        }
        for (a, &e) in actions.iter_mut().zip(&explore) {
            if e {
                *a = state.rng.random_range(0..shape.n_actions as u32);
            }
        }

        // Lines 4-8: step, store the real transitions (never an autoreset step).
        let out = envs.step(&actions).await?;
        for i in 0..k {
            let next = &out.obs[i * d..(i + 1) * d];
            if !out.autoreset[i] {
                let t = Transition {
                    obs: obs[i * d..(i + 1) * d].to_vec(),
                    action: Action::Discrete(actions[i]),
                    reward: out.reward[i],
                    next_obs: next.to_vec(),
                    terminated: out.terminated[i],
                    truncated: out.truncated[i],
                };
                buffer.push(i, &t)?;
                state.step += 1;
                ep_return[i] += out.reward[i] as f64;
                ep_len[i] += 1;
                if t.ends_episode() {
                    state.episodes += 1;
                    metrics.write(json!({
                        "kind": "episode", "step": state.step, "episode": state.episodes,
                        "actor": i, "return": ep_return[i], "length": ep_len[i],
                        "terminated": t.terminated, "truncated": t.truncated,
                    }))?;
                    if recent.len() == RECENT {
                        recent.pop_front();
                    }
                    recent.push_back(ep_return[i]);
                    ep_return[i] = 0.0;
                    ep_len[i] = 0;
                }
            }
        }
        obs.copy_from_slice(&out.obs);
        if let Some(n) = &mut state.obs_norm {
            n.update(&out.obs);
        }

        // Lines 9-15: train_freq / gradient_steps rounds once learning starts.
        while state.step >= state.next_train_at {
            state.next_train_at += cfg.train_freq;
            if state.step < cfg.learning_starts || buffer.len() < warmup {
                continue;
            }
            let progress = replay_progress(&cfg, &state);
            for _ in 0..cfg.gradient_steps {
                buffer.sample_into(cfg.batch_size, &mut state.rng, progress, &mut batch)?;
                if let Some(n) = &state.obs_norm {
                    n.apply(&mut batch.obs);
                    n.apply(&mut batch.next_obs);
                }
                let stats = dqn.update(&batch)?;
                buffer.update_priorities(&batch.indices, &stats.td_errors)?;
                window.add(stats.loss, stats.mean_q);
            }
            state.updates = dqn.updates();
        }

        bar.set_position(state.step.min(cfg.total_steps));
        if state.step >= state.next_log_at {
            while state.next_log_at <= state.step {
                state.next_log_at += cfg.log_interval;
            }
            let mut record = window.record(&state, eps);
            if let Some(table) = &q_table {
                let errors = table.errors(&dqn, state.obs_norm.as_ref())?;
                let by_action: serde_json::Map<_, _> = table
                    .actions
                    .iter()
                    .zip(&errors)
                    .map(|(a, e)| (a.clone(), json!(e)))
                    .collect();
                tracing::info!(step = state.step, "mean |Q - Q*|: {by_action:?}");
                record["q_error"] = serde_json::Value::Object(by_action);
            }
            record["recent_return"] = json!(mean(&recent));
            tracing::info!(
                step = state.step,
                episodes = state.episodes,
                recent_return = mean(&recent),
                loss = record["loss"].as_f64(),
                mean_q = record["mean_q"].as_f64(),
                epsilon = eps,
                steps_per_s = record["env_steps_per_s"].as_f64(),
                updates_per_s = record["updates_per_s"].as_f64(),
                "interval"
            );
            metrics.write(record)?;
            window = Window::new(state.step, state.updates);
            bar.set_message(format!(
                "ep {} | recent return {:.1} | {:.0} steps/s",
                state.episodes,
                mean(&recent),
                (state.step - start_step) as f64 / started.elapsed().as_secs_f64().max(1e-9)
            ));
        }
        if state.step >= state.next_eval_at {
            while state.next_eval_at <= state.step {
                state.next_eval_at += cfg.eval_interval;
            }
            evaluate(&cfg, &run, &eval_env, &dqn, &mut state, &mut metrics).await?;
            last_eval_step = Some(state.step);
        }
        if state.step >= state.next_checkpoint_at {
            while state.next_checkpoint_at <= state.step {
                state.next_checkpoint_at += cfg.checkpoint_interval;
            }
            let mut snapshot = state.clone();
            snapshot.elapsed_s += started.elapsed().as_secs_f64();
            run.save_latest(&dqn, &snapshot, &cfg)?;
        }
    }

    if last_eval_step != Some(state.step) {
        evaluate(&cfg, &run, &eval_env, &dqn, &mut state, &mut metrics).await?;
    }
    let seconds = started.elapsed().as_secs_f64();
    state.elapsed_s += seconds;
    run.save_latest(&dqn, &state, &cfg)?;
    progress::finish();
    envs.close().await;
    eval_env.close().await;
    let summary = Summary {
        steps: state.step,
        episodes: state.episodes,
        updates: state.updates,
        final_eval: state.last_eval,
        best_eval: state.best_eval,
        steps_per_s: (state.step - start_step) as f64 / seconds.max(1e-9),
    };
    tracing::info!(?summary, "done");
    Ok(summary)
}

/// Episodes over which the bar's and the log's recent return is averaged.
const RECENT: usize = 20;

/// The run ends at `total_steps`, or at `total_episodes` when that is set.
fn done(cfg: &TrainConfig, s: &TrainState) -> bool {
    s.step >= cfg.total_steps || (cfg.total_episodes > 0 && s.episodes >= cfg.total_episodes)
}

/// The fraction of the run done: the larger of the step and episode fractions.
fn fraction(cfg: &TrainConfig, s: &TrainState) -> f64 {
    let steps = s.step as f64 / cfg.total_steps as f64;
    let episodes = if cfg.total_episodes > 0 {
        s.episodes as f64 / cfg.total_episodes as f64
    } else {
        0.0
    };
    steps.max(episodes).min(1.0)
}

/// The samplers' `Progress`: env steps of total steps, or parts per million
/// when the episode limit is the nearer end.
fn replay_progress(cfg: &TrainConfig, s: &TrainState) -> Progress {
    let by_steps = s.step as f64 / cfg.total_steps as f64;
    let f = fraction(cfg, s);
    if f <= by_steps {
        Progress::new(s.step, cfg.total_steps)
    } else {
        Progress::new((f * 1e6).round() as u64, 1_000_000)
    }
}

fn mean(xs: &VecDeque<f64>) -> f64 {
    if xs.is_empty() {
        f64::NAN
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

async fn q_table_for(env: &SingleEnv, cfg: &TrainConfig) -> Result<Option<QTable>> {
    let spec = env.client.env(&cfg.env_id).await?;
    if !spec.summary.has_q_star {
        return Ok(None);
    }
    let q_star = env
        .client
        .q_star(&env.id, cfg.gamma)
        .await
        .context("fetch Q* for the Q-error metric")?;
    Ok(Some(QTable::new(&q_star)?))
}

/// Greedy episodes on the evaluation env; a new best is checkpointed and
/// the learning curve redrawn.
async fn evaluate(
    cfg: &TrainConfig,
    run: &RunDir,
    env: &SingleEnv,
    dqn: &Dqn,
    state: &mut TrainState,
    metrics: &mut Metrics,
) -> Result<()> {
    let t = Instant::now();
    let returns = greedy_returns(
        env,
        dqn,
        state.obs_norm.as_ref(),
        cfg.eval_episodes,
        EVAL_SEED_OFFSET + cfg.seed,
        None,
    )
    .await?;
    let (mean, std, min, max) = summary(&returns);
    metrics.write(json!({
        "kind": "eval", "step": state.step, "episodes_done": state.episodes,
        "mean_return": mean, "std_return": std, "min_return": min, "max_return": max,
        "eval_episodes": returns.len(), "seconds": t.elapsed().as_secs_f64(),
    }))?;
    tracing::info!(
        step = state.step,
        mean_return = mean,
        std_return = std,
        "evaluation"
    );
    state.last_eval = Some(mean);
    if state.best_eval.is_none_or(|b| mean > b) {
        state.best_eval = Some(mean);
        run.save_best(dqn, state, cfg)?;
    }
    let title = format!("{} on {}", cfg.algo.name(), cfg.env_id);
    let curves = Curves {
        title: &title,
        episodes: &metrics.episodes,
        evals: &metrics.evals,
        total_steps: cfg.total_steps,
    };
    if let Err(e) = plot::draw(&run.curve(), &curves) {
        tracing::warn!("learning curve not drawn: {e:#}");
    }
    Ok(())
}

/// Loss, Q and throughput since the last interval record.
struct Window {
    started: Instant,
    step: u64,
    updates: u64,
    loss: f64,
    q: f64,
    n: u64,
}

impl Window {
    fn new(step: u64, updates: u64) -> Window {
        Window {
            started: Instant::now(),
            step,
            updates,
            loss: 0.0,
            q: 0.0,
            n: 0,
        }
    }

    fn add(&mut self, loss: f32, q: f32) {
        self.loss += loss as f64;
        self.q += q as f64;
        self.n += 1;
    }

    fn record(&self, s: &TrainState, eps: f64) -> serde_json::Value {
        let secs = self.started.elapsed().as_secs_f64().max(1e-9);
        let avg = |x: f64| (self.n > 0).then(|| x / self.n as f64);
        json!({
            "kind": "interval", "step": s.step, "episodes": s.episodes, "updates": s.updates,
            "loss": avg(self.loss), "mean_q": avg(self.q), "epsilon": eps,
            "updates_per_s": (s.updates - self.updates) as f64 / secs,
            "env_steps_per_s": (s.step - self.step) as f64 / secs,
        })
    }
}

/// `env-server.pid`: pid and URL of the local server, removed on drop.
struct PidFile(PathBuf);

impl PidFile {
    fn write(path: PathBuf, pid: u32, url: &str) -> Result<PidFile> {
        std::fs::write(&path, format!("{pid}\n{url}\n"))?;
        Ok(PidFile(path))
    }
}

impl Drop for PidFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
