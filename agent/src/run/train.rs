//! Algorithm 1 top to bottom: K actors step one vector env (epsilon-greedy
//! for DQN; the actor plus noise for DDPG and TD3), every real transition
//! goes into the replay buffer (which evicts the oldest beyond N_m), and one
//! learner samples batches, updates its networks and their targets, and
//! feeds TD errors back to the prioritised samplers. Around it: metrics,
//! evaluation, checkpoints, plot, and the time each part took (`timing.rs`).
//!
//! Acting overlapped with learning (`overlap = "on"`): a due round of
//! updates goes to the learner's thread with the buffer as it stands, and
//! the actors step the next `train_freq` vector steps beside it with an
//! acting copy of the learner's nets from before the round (one round
//! old). Their transitions wait in `pending` and enter the buffer when the
//! round is back, before the next one starts; evaluations, checkpoints and
//! the grid world's Q error wait for the round in flight. With `off` the
//! loop is the synchronous one, bit for bit.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use serde_json::json;

use crate::algo::learner::{follow_for_acting, Exploration, Learner, Rows, RunPoint};
use crate::env::{
    EnvShape, Failover, GaveUp, Observations, Remote, Role, Servers, VecEnv, VecStep,
};
use crate::replay::{self, Actions, Batch, Progress, Replay, Transition};
use crate::run::augment::RandomShift;
use crate::run::config::{Overlap, TrainConfig};
use crate::run::eval::{self, greedy_episodes};
use crate::run::metrics::{summary, Metrics};
use crate::run::obs_norm::ObsNorm;
use crate::run::plot::{self, Curves};
use crate::run::progress;
use crate::run::q_error::QTable;
use crate::run::run_dir::{Checkpoint, RunDir, TrainState};
use crate::run::timing::{self, Part, Tally, Timings};

pub struct TrainArgs {
    pub config: TrainConfig,
    pub run_dir: PathBuf,
    /// The `--env-url` servers (none: start a local one).
    pub remote: Remote,
    /// Continue from the run directory's latest checkpoint.
    pub resume: bool,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct Summary {
    pub steps: u64,
    pub episodes: u64,
    /// Steps of the episodes still running at the end, in no episode
    /// record: with them, the records' lengths add up to `steps`.
    pub running_steps: u64,
    pub updates: u64,
    pub final_eval: Option<f64>,
    pub best_eval: Option<f64>,
    pub steps_per_s: f64,
    /// Where the wall time went (`Timings::table`), for stdout.
    pub time_breakdown: String,
}

/// Seed offsets, so that the actors, the evaluation env, a resumed run's
/// envs and actors recreated after a lost server never share a seed stream.
const EVAL_SEED_OFFSET: u64 = 1_000_000_000;
const RESUME_SEED_STRIDE: u64 = 7_919;
const RECREATE_SEED_OFFSET: u64 = 2_000_000_000;
/// The learner thread's RNG (sampling, TD3's smoothing) with overlap.
const LEARNER_SEED_OFFSET: u64 = 3_000_000_000;

pub async fn run(args: TrainArgs) -> Result<Summary> {
    let begun = Instant::now();
    let mut t = Trainer::start(args).await?;
    t.begun = begun;
    t.timings.main.add(Part::Setup, begun.elapsed());
    if let Err(e) = t.train().await {
        return Err(t.abandon(e));
    }
    t.finish().await
}

/// Everything a run holds between iterations.
struct Trainer {
    cfg: TrainConfig,
    run: RunDir,
    envs: VecEnv,
    /// `eval_episodes` copies, one vector instance on the first server.
    eval_env: VecEnv,
    /// Where the evaluation env is made again when its server is lost.
    eval_failover: Failover,
    /// The actors' current observations, raw, `[K * obs_dim]` (and their
    /// images, uint8).
    obs: Observations,
    /// The learner and its buffer; `None` while a round is away.
    learning: Option<Learning>,
    /// With overlap: the round on the learner's thread.
    away: Option<std::thread::JoinHandle<RoundDone>>,
    /// With overlap: what the actors act with, the learner's nets as they
    /// were before the round away.
    actor: Option<Box<dyn Learner>>,
    /// Transitions and cuts stored while a round is away, in their order.
    pending: Vec<Pending>,
    state: TrainState,
    /// Learning waits until the buffer holds this many transitions.
    warmup: usize,
    q_table: Option<QTable>,
    metrics: Metrics,
    bar: ProgressBar,
    /// When `run` was called (the breakdown's wall starts there).
    begun: Instant,
    started: Instant,
    timings: Timings,
    start_step: u64,
    window: Window,
    recent: VecDeque<f64>,
    ep_return: Vec<f64>,
    ep_len: Vec<u64>,
    scratch: Vec<f32>,
    /// Refilled for every stored copy, so a step allocates nothing (a pixel
    /// transition is ~42 KB).
    transition: Transition,
    last_eval_step: Option<u64>,
    // Dropped last: the local env-server stops with them.
    _pid_file: Option<PidFile>,
    servers: Servers,
}

impl Trainer {
    async fn start(args: TrainArgs) -> Result<Trainer> {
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

        let workers = cfg.actors + cfg.eval_episodes;
        let servers = Servers::connect(&args.remote, Some(&run.server_log()), workers).await?;
        // Removed on exit; a test or a user can see which server this run owns.
        let pid_file = match (servers.local_pid(), servers.local_url()) {
            (Some(pid), Some(url)) => Some(PidFile::write(run.server_pid(), pid, url)?),
            _ => None,
        };
        let reset_seed = match &resumed {
            Some(c) => cfg.seed + RESUME_SEED_STRIDE * (c.state.step + 1),
            None => cfg.seed,
        };
        let failover = Failover::new(
            &servers.clients,
            Duration::from_secs_f64(cfg.server_retry_s),
        );
        let request = protocol::CreateInstance {
            kwargs: cfg.env_kwargs_json()?,
            vectorization: cfg.vectorization,
            observation: cfg.observation_config(),
            ..protocol::CreateInstance::new(&cfg.env_id)
        };
        let (envs, obs) = VecEnv::create(failover.clone(), request, cfg.actors, reset_seed).await?;
        let eval_env = eval_env_on(&servers.clients[0], &cfg).await?;
        let shape = envs.shape.clone();
        tracing::info!(
            env = cfg.env_id,
            algo = %cfg.algo(),
            actors = cfg.actors,
            obs_dim = shape.obs_dim,
            image = ?shape.image,
            action_space = %shape.action,
            servers = servers.clients.len(),
            run_dir = %run.root.display(),
            "training"
        );

        let (learner, mut state) = match &resumed {
            Some(c) => {
                tracing::info!(
                    step = c.state.step,
                    episodes = c.state.episodes,
                    "resuming from {}",
                    c.dir.display()
                );
                (c.load_learner(&shape, &cfg)?, c.state.clone())
            }
            None => (
                build_learner(&cfg, &shape)?,
                TrainState::fresh(&cfg, shape.obs_dim),
            ),
        };
        if let Some(n) = &mut state.obs_norm {
            n.update(&obs.vector);
        }
        let layout = shape.layout();
        let build = || {
            replay::build(
                cfg.buffer_size,
                layout,
                learner.action_spec(),
                cfg.sampler,
                &cfg.per,
                &cfg.backtrack,
            )
        };
        let mut buffer = build()?;
        // A resumed run without its buffer refills it before learning again.
        if let Some(file) = resumed.as_ref().and_then(Checkpoint::buffer_file) {
            match replay::snapshot::load(buffer.as_mut(), &file) {
                Ok(n) => tracing::info!("replay buffer restored: {n} transitions"),
                Err(e) => {
                    tracing::warn!("replay buffer not restored ({e}); it refills");
                    buffer = build()?;
                }
            }
        }
        // The envs start new episodes, so those running at the checkpoint end there.
        buffer.cut_episodes();
        if layout.pixels > 0 {
            // Each frame once: the total depends on how long episodes are (agent/REPLAY.md).
            let gib = |len: f64| {
                layout.bytes_at_capacity(cfg.buffer_size, len, cfg.actors) as f64
                    / (1u64 << 30) as f64
            };
            tracing::info!(
                "a full replay buffer holds {:.2} GiB of observations ({:.2} GiB if every episode were one step)",
                gib(f64::INFINITY),
                gib(1.0)
            );
        }
        let warmup = (cfg.learning_starts as usize)
            .min(cfg.buffer_size)
            .max(cfg.batch_size);
        // The Q error is of vector observations only (the grid world's cells).
        let q_table = match shape.image {
            None => q_table_for(&eval_env, &cfg).await?,
            Some(_) => None,
        };
        let metrics = Metrics::open(&run.metrics(), resumed.as_ref().map(|c| c.state.step))?;
        let mut recent: VecDeque<f64> = VecDeque::with_capacity(RECENT);
        for &(_, r) in metrics.episodes.iter().rev().take(RECENT).rev() {
            recent.push_back(r);
        }
        let augment = match (cfg.random_shift, shape.image) {
            (0, _) => None,
            (pad, Some(image)) => Some(RandomShift::new(pad, image)?),
            (_, None) => anyhow::bail!(
                "random_shift needs image observations (observation = pixels or both)"
            ),
        };
        let actor = match cfg.overlap {
            Overlap::Off => None,
            Overlap::On => {
                let actor = build_learner(&cfg, &shape)?;
                follow_for_acting(actor.as_ref(), learner.as_ref())?;
                if state.learner_rng.is_none() {
                    state.learner_rng = Some(Pcg64::seed_from_u64(cfg.seed + LEARNER_SEED_OFFSET));
                }
                Some(actor)
            }
        };
        let k = cfg.actors;
        Ok(Trainer {
            bar: progress::start(cfg.total_steps, state.step),
            begun: Instant::now(),
            started: Instant::now(),
            timings: Timings::new(cfg.overlap == Overlap::On),
            start_step: state.step,
            window: Window::new(state.step, state.updates),
            recent,
            ep_return: vec![0.0; k],
            ep_len: vec![0; k],
            learning: Some(Learning {
                batch: Batch::new(layout, learner.action_spec()),
                augment,
                learner,
                buffer,
            }),
            away: None,
            actor,
            pending: Vec::new(),
            scratch: Vec::with_capacity(k * shape.obs_dim),
            transition: Transition {
                obs: Vec::new(),
                action: replay::Action::Discrete(0),
                reward: 0.0,
                next_obs: Vec::new(),
                pixels: Vec::new(),
                next_pixels: Vec::new(),
                terminated: false,
                truncated: false,
            },
            last_eval_step: None,
            cfg,
            run,
            envs,
            eval_env,
            eval_failover: failover,
            obs,
            state,
            warmup,
            q_table,
            metrics,
            _pid_file: pid_file,
            servers,
        })
    }

    /// The iterations, then the final evaluation (unless one just ran).
    async fn train(&mut self) -> Result<()> {
        while !done(&self.cfg, &self.state) {
            self.iteration().await?;
        }
        if self.last_eval_step != Some(self.state.step) {
            self.evaluate().await?;
        }
        Ok(())
    }

    /// One vector step of the K actors, then whatever falls due: training
    /// rounds, the interval log, an evaluation, a checkpoint.
    async fn iteration(&mut self) -> Result<()> {
        // Algorithm 1, line 3.
        let at = RunPoint {
            progress: fraction(&self.cfg, &self.state),
            learning: self.state.step >= self.cfg.learning_starts,
        };
        let t = Instant::now();
        let how = self.acting().exploration(at);
        let actions = self.act(how)?;
        self.timings.main.add(Part::Act, t.elapsed());
        // Lines 4-8.
        // Actors recreated after a lost server start from seeds no other
        // reset has used: actor i's at step t is offset + K t + i.
        let fresh_seed =
            self.cfg.seed + RECREATE_SEED_OFFSET + self.cfg.actors as u64 * self.state.step;
        let t = Instant::now();
        let out = self.envs.step_replacing_lost(&actions, fresh_seed).await?;
        self.timings.main.add(Part::Env, t.elapsed());
        self.record_server_events()?;
        let t = Instant::now();
        self.store(&actions, &out)?;
        self.obs.vector.copy_from_slice(&out.obs.vector);
        self.obs.pixels.copy_from_slice(&out.obs.pixels);
        if let Some(n) = &mut self.state.obs_norm {
            n.update(&out.obs.vector);
        }
        self.timings.main.add(Part::Store, t.elapsed());
        // Lines 9-15.
        match self.cfg.overlap {
            Overlap::Off => self.train_rounds()?,
            Overlap::On => self.send_round()?,
        }
        let cfg = &self.cfg;
        self.eval_failover
            .rerun(
                &mut self.eval_env,
                &Role::Evaluation,
                |e| e.server(0),
                async |c| eval_env_on(c, cfg).await,
                async |e| e.keep_alive().await,
            )
            .await?;
        self.record_server_events()?;

        let t = Instant::now();
        self.bar
            .set_position(self.state.step.min(self.cfg.total_steps));
        if self.state.step >= self.state.next_log_at {
            while self.state.next_log_at <= self.state.step {
                self.state.next_log_at += self.cfg.log_interval;
            }
            self.log(how)?;
        }
        self.timings.main.add(Part::Log, t.elapsed());
        if self.state.step >= self.state.next_eval_at {
            while self.state.next_eval_at <= self.state.step {
                self.state.next_eval_at += self.cfg.eval_interval;
            }
            self.evaluate().await?;
        }
        if self.state.step >= self.state.next_checkpoint_at {
            while self.state.next_checkpoint_at <= self.state.step {
                self.state.next_checkpoint_at += self.cfg.checkpoint_interval;
            }
            self.save_latest()?;
        }
        Ok(())
    }

    /// The latest checkpoint, with the time run so far (and the buffer,
    /// when `checkpoint_buffer` keeps it), once the round away is back.
    fn save_latest(&mut self) -> Result<()> {
        self.settle()?;
        let t = Instant::now();
        let mut snapshot = self.state.clone();
        snapshot.elapsed_s += self.started.elapsed().as_secs_f64();
        let l = self.learning.as_ref().expect("settled");
        let buffer: &dyn replay::Replay = l.buffer.as_ref();
        let kept = self.cfg.checkpoint_buffer.then_some(buffer);
        self.run
            .save_latest(l.learner.as_ref(), kept, &snapshot, &self.cfg)?;
        self.timings.main.add(Part::Checkpoint, t.elapsed());
        Ok(())
    }

    /// The learner the actors act with: the acting copy with overlap, else
    /// the learner itself.
    fn acting(&mut self) -> &mut dyn Learner {
        acting(&mut self.actor, &mut self.learning)
    }

    /// One action per actor, from the normalised observations.
    fn act(&mut self, how: Exploration) -> Result<Actions> {
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.obs.vector);
        if let Some(n) = &self.state.obs_norm {
            n.apply(&mut self.scratch);
        }
        let obs = Rows {
            vector: &self.scratch,
            pixels: &self.obs.pixels,
            rows: self.cfg.actors,
        };
        let learner = acting(&mut self.actor, &mut self.learning);
        Ok(learner.explore(obs, how, &mut self.state.rng)?)
    }

    /// Actor `i`'s transition (`self.transition`) into the buffer, or into
    /// `pending` while the round is away.
    fn push(&mut self, i: usize) -> Result<()> {
        match &mut self.learning {
            Some(l) => {
                l.buffer.push(i, &self.transition)?;
            }
            None => self.pending.push(Pending::Push(i, self.transition.clone())),
        }
        Ok(())
    }

    /// Actor `i`'s episode ends at its last stored step, as truncated.
    fn truncate(&mut self, i: usize) {
        match &mut self.learning {
            Some(l) => l.buffer.truncate(i),
            None => self.pending.push(Pending::Truncate(i)),
        }
    }

    /// Pushes each copy's real transition (never an autoreset step, nor
    /// the step of a copy whose server was lost) under its actor's id, and
    /// records the episodes that ended.
    fn store(&mut self, actions: &Actions, out: &VecStep) -> Result<()> {
        let d = self.envs.shape.obs_dim;
        let p = self.envs.shape.layout().pixels;
        for i in 0..self.cfg.actors {
            if let Some(server) = &out.lost[i] {
                self.truncate(i);
                if self.ep_len[i] > 0 {
                    self.end_episode(i, false, true, Some(server))?;
                }
                continue;
            }
            if out.autoreset[i] {
                continue;
            }
            let t = &mut self.transition;
            refill(&mut t.obs, &self.obs.vector[i * d..(i + 1) * d]);
            refill(&mut t.next_obs, &out.obs.vector[i * d..(i + 1) * d]);
            refill(&mut t.pixels, &self.obs.pixels[i * p..(i + 1) * p]);
            refill(&mut t.next_pixels, &out.obs.pixels[i * p..(i + 1) * p]);
            t.action = actions.get(i);
            t.reward = out.reward[i] as f32;
            t.terminated = out.terminated[i];
            t.truncated = out.truncated[i];
            let reward = t.reward as f64;
            let (terminated, truncated) = (t.terminated, t.truncated);
            self.push(i)?;
            self.state.step += 1;
            self.ep_return[i] += reward;
            self.ep_len[i] += 1;
            if terminated || truncated {
                self.end_episode(i, terminated, truncated, None)?;
            }
        }
        Ok(())
    }

    /// Records actor `i`'s episode that just ended (`lost_server`: cut
    /// short there) and starts its next one.
    fn end_episode(
        &mut self,
        i: usize,
        terminated: bool,
        truncated: bool,
        lost_server: Option<&str>,
    ) -> Result<()> {
        self.state.episodes += 1;
        let mut record = json!({
            "kind": "episode", "step": self.state.step, "episode": self.state.episodes,
            "actor": i, "return": self.ep_return[i], "length": self.ep_len[i],
            "terminated": terminated, "truncated": truncated,
        });
        if let Some(server) = lost_server {
            record["interrupted"] = json!("lost_server");
            record["server"] = json!(server);
        }
        self.metrics.write(record)?;
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(self.ep_return[i]);
        self.ep_return[i] = 0.0;
        self.ep_len[i] = 0;
        self.acting().end_episode(i);
        Ok(())
    }

    /// The server events since the last call, as `"kind": "server"` lines.
    fn record_server_events(&mut self) -> Result<()> {
        let mut events = self.envs.take_events();
        events.extend(self.eval_failover.take_events());
        for event in events {
            let mut record = event.record();
            record["step"] = json!(self.state.step);
            self.metrics.write(record)?;
        }
        Ok(())
    }

    /// A run that cannot go on: the server events so far are recorded and,
    /// when it gave up on a server, a checkpoint is saved to resume from.
    fn abandon(&mut self, e: anyhow::Error) -> anyhow::Error {
        if let Err(m) = self.record_server_events() {
            tracing::warn!("server events not recorded: {m:#}");
        }
        if !e.chain().any(|c| c.is::<GaveUp>()) {
            return e;
        }
        let step = self.state.step;
        match self.save_latest() {
            Ok(()) => e.context(format!(
                "training stopped at step {step}; its checkpoint is saved: \
                 continue with --resume once a server answers"
            )),
            Err(s) => e.context(format!(
                "training stopped at step {step}, and its checkpoint failed: {s:#}"
            )),
        }
    }

    /// `gradient_steps` updates every `train_freq` vector steps once
    /// learning starts, here and now (`Learning::round`).
    fn train_rounds(&mut self) -> Result<()> {
        let cfg = &self.cfg;
        let l = self
            .learning
            .as_mut()
            .expect("without overlap it stays here");
        while self.state.step >= self.state.next_train_at {
            self.state.next_train_at += cfg.train_every();
            if self.state.step < cfg.learning_starts || l.buffer.len() < self.warmup {
                continue;
            }
            let progress = replay_progress(cfg, &self.state);
            l.round(
                cfg.gradient_steps,
                cfg.batch_size,
                progress,
                self.state.obs_norm.as_ref(),
                &mut self.state.rng,
                &mut self.window.sums,
                &mut self.timings.learner,
            )?;
            self.state.updates = l.learner.updates();
        }
        Ok(())
    }

    /// With overlap: once a round is due, the last one is taken back
    /// (`settle`), and the updates now due go to the learner's thread.
    fn send_round(&mut self) -> Result<()> {
        if self.state.step < self.state.next_train_at {
            return Ok(());
        }
        self.settle()?;
        let cfg = &self.cfg;
        let mut l = self.learning.take().expect("settled");
        let mut updates = 0;
        while self.state.step >= self.state.next_train_at {
            self.state.next_train_at += cfg.train_every();
            if self.state.step >= cfg.learning_starts && l.buffer.len() >= self.warmup {
                updates += cfg.gradient_steps;
            }
        }
        if updates == 0 {
            self.learning = Some(l);
            return Ok(());
        }
        let progress = replay_progress(cfg, &self.state);
        let norm = self.state.obs_norm.clone();
        let mut rng = self.state.learner_rng.take().expect("seeded with overlap");
        let batch_size = cfg.batch_size;
        let away = std::thread::Builder::new()
            .name("learner".into())
            .spawn(move || {
                let (mut sums, mut tally) = (Sums::default(), Tally::default());
                let result = l.round(
                    updates,
                    batch_size,
                    progress,
                    norm.as_ref(),
                    &mut rng,
                    &mut sums,
                    &mut tally,
                );
                tally.merge(&timing::take_spans());
                RoundDone {
                    learning: l,
                    rng,
                    sums,
                    tally,
                    result,
                }
            })
            .context("start the learner's thread")?;
        self.away = Some(away);
        Ok(())
    }

    /// Waits for the round away, then stores what the actors did meanwhile
    /// and gives the acting copy the new parameters.
    fn settle(&mut self) -> Result<()> {
        let Some(away) = self.away.take() else {
            return Ok(());
        };
        let t = Instant::now();
        let done = away
            .join()
            .map_err(|_| anyhow!("the learner's thread panicked"))?;
        self.timings.main.add(Part::LearnerWait, t.elapsed());
        self.state.learner_rng = Some(done.rng);
        self.timings.learner.merge(&done.tally);
        self.window.sums.merge(&done.sums);
        let l = self.learning.insert(done.learning);
        done.result?;
        self.state.updates = l.learner.updates();
        let t = Instant::now();
        for p in self.pending.drain(..) {
            match p {
                Pending::Push(i, transition) => {
                    l.buffer.push(i, &transition)?;
                }
                Pending::Truncate(i) => l.buffer.truncate(i),
            }
        }
        self.timings.main.add(Part::Store, t.elapsed());
        if let Some(actor) = &self.actor {
            let t = Instant::now();
            follow_for_acting(actor.as_ref(), l.learner.as_ref())?;
            self.timings.main.add(Part::Act, t.elapsed());
        }
        Ok(())
    }

    /// The interval record: losses, Q, exploration, throughput (and the grid
    /// world's Q error).
    fn log(&mut self, how: Exploration) -> Result<()> {
        if self.q_table.is_some() {
            self.settle()?;
        }
        let state = &self.state;
        let mut record = self.window.record(state, how);
        let learner = self.learning.as_ref().map(|l| l.learner.as_ref());
        let errors = self
            .q_table
            .as_ref()
            .zip(learner)
            .and_then(|(t, l)| t.errors(l, state.obs_norm.as_ref()));
        if let (Some(table), Some(errors)) = (&self.q_table, errors) {
            let errors = errors?;
            let by_action: serde_json::Map<_, _> = table
                .actions
                .iter()
                .zip(&errors)
                .map(|(a, e)| (a.clone(), json!(e)))
                .collect();
            tracing::info!(step = state.step, "mean |Q - Q*|: {by_action:?}");
            record["q_error"] = serde_json::Value::Object(by_action);
        }
        let recent = mean(&self.recent);
        record["recent_return"] = json!(recent);
        tracing::info!(
            step = state.step,
            episodes = state.episodes,
            recent_return = recent,
            loss = record["loss"].as_f64(),
            actor_loss = record["actor_loss"].as_f64(),
            mean_q = record["mean_q"].as_f64(),
            epsilon = record["epsilon"].as_f64(),
            noise_scale = record["noise_scale"].as_f64(),
            steps_per_s = record["env_steps_per_s"].as_f64(),
            updates_per_s = record["updates_per_s"].as_f64(),
            "interval"
        );
        self.metrics.write(record)?;
        self.window = Window::new(state.step, state.updates);
        self.bar.set_message(format!(
            "ep {} | recent return {recent:.1} | {:.0} steps/s",
            state.episodes,
            (state.step - self.start_step) as f64 / self.started.elapsed().as_secs_f64().max(1e-9)
        ));
        Ok(())
    }

    /// Greedy episodes on the evaluation env, in lockstep; a new best is checkpointed and
    /// the learning curve redrawn.
    async fn evaluate(&mut self) -> Result<()> {
        self.settle()?;
        let (cfg, learner) = (&self.cfg, self.learning.as_ref().expect("settled"));
        let learner = learner.learner.as_ref();
        let norm = self.state.obs_norm.as_ref();
        let t = Instant::now();
        // A lost server's evaluation is played again from its first episode.
        let played = self
            .eval_failover
            .rerun(
                &mut self.eval_env,
                &Role::Evaluation,
                |e| e.server(0),
                async |c| eval_env_on(c, cfg).await,
                async |e| {
                    let seed = EVAL_SEED_OFFSET + cfg.seed;
                    greedy_episodes(e, learner, norm, cfg.eval_episodes, seed, None).await
                },
            )
            .await?;
        self.record_server_events()?;
        self.timings.main.add(Part::Eval, t.elapsed());
        let logged = Instant::now();
        let (cfg, state) = (&self.cfg, &mut self.state);
        let returns = played.returns();
        let (mean, std, min, max) = summary(&returns);
        let mut record = json!({
            "kind": "eval", "step": state.step, "episodes_done": state.episodes,
            "mean_return": mean, "std_return": std, "min_return": min, "max_return": max,
            "eval_episodes": returns.len(), "seconds": t.elapsed().as_secs_f64(),
            "returns": &returns,
        });
        let success_rate = played.success_rate();
        if let Some(rate) = success_rate {
            record["success_rate"] = json!(rate);
        }
        self.metrics.write(record)?;
        tracing::info!(
            step = state.step,
            mean_return = mean,
            std_return = std,
            success_rate,
            "evaluation"
        );
        state.last_eval = Some(mean);
        self.timings.main.add(Part::Log, logged.elapsed());
        if state.best_eval.is_none_or(|b| mean > b) {
            state.best_eval = Some(mean);
            let t = Instant::now();
            let learner = self.learning.as_ref().expect("settled").learner.as_ref();
            self.run.save_best(learner, state, cfg)?;
            self.timings.main.add(Part::Checkpoint, t.elapsed());
        }
        let drawn = Instant::now();
        let title = format!("{} on {}", cfg.algo(), cfg.env_id);
        let curves = Curves {
            title: &title,
            episodes: &self.metrics.episodes,
            evals: &self.metrics.evals,
            total_steps: cfg.total_steps,
        };
        if let Err(e) = plot::draw(&self.run.curve(), &curves) {
            tracing::warn!("learning curve not drawn: {e:#}");
        }
        self.timings.main.add(Part::Plot, drawn.elapsed());
        self.last_eval_step = Some(state.step);
        Ok(())
    }

    /// The final checkpoint.
    async fn finish(mut self) -> Result<Summary> {
        self.save_latest()?;
        let seconds = self.started.elapsed().as_secs_f64();
        self.state.elapsed_s += seconds;
        progress::finish();
        self.envs.close().await;
        self.eval_env.close().await;
        self.timings.main.merge(&timing::take_spans());
        let wall = self.begun.elapsed().as_secs_f64();
        self.timings.server_cpu_s = self.servers.local_pid().and_then(timing::process_cpu_s);
        let mut record = self.timings.record(wall);
        record["kind"] = json!("timing");
        record["step"] = json!(self.state.step);
        self.metrics.write(record)?;
        let s = &self.state;
        let summary = Summary {
            steps: s.step,
            episodes: s.episodes,
            running_steps: self.ep_len.iter().sum(),
            updates: s.updates,
            final_eval: s.last_eval,
            best_eval: s.best_eval,
            steps_per_s: (s.step - self.start_step) as f64 / seconds.max(1e-9),
            time_breakdown: self.timings.table(wall),
        };
        tracing::info!(
            steps = summary.steps,
            episodes = summary.episodes,
            running_steps = summary.running_steps,
            updates = summary.updates,
            final_eval = summary.final_eval,
            best_eval = summary.best_eval,
            steps_per_s = summary.steps_per_s,
            wall_s = wall,
            "done"
        );
        Ok(summary)
    }
}

impl TrainState {
    /// Counters at zero, the RNG from the seed, the schedules at their first marks.
    fn fresh(cfg: &TrainConfig, obs_dim: usize) -> TrainState {
        let first = |interval: u64| if interval > 0 { interval } else { u64::MAX };
        TrainState {
            step: 0,
            episodes: 0,
            updates: 0,
            rng: Pcg64::seed_from_u64(cfg.seed),
            obs_norm: cfg
                .obs_norm
                .then(|| ObsNorm::new(obs_dim, cfg.obs_norm_clip)),
            next_train_at: cfg.train_every(),
            next_log_at: cfg.log_interval,
            next_eval_at: first(cfg.eval_interval),
            next_checkpoint_at: first(cfg.checkpoint_interval),
            learner_rng: None,
            best_eval: None,
            last_eval: None,
            elapsed_s: 0.0,
        }
    }
}

/// Episodes over which the bar's and the log's recent return is averaged.
const RECENT: usize = 20;

/// A fresh learner of the config's family, for an env of `shape`; a family
/// that does not fit the env's action space is an error naming both.
fn build_learner(cfg: &TrainConfig, shape: &EnvShape) -> Result<Box<dyn Learner>> {
    let family = cfg.learner.family();
    if !cfg.learner.fits(&shape.action) {
        let wants = if family.continuous {
            "a continuous (Box)"
        } else {
            "a Discrete"
        };
        anyhow::bail!(
            "{} needs {wants} action space, but {} has {}",
            cfg.algo(),
            cfg.env_id,
            shape.action
        );
    }
    (family.build)(&cfg.setup(shape, cfg.seed)?).context("build the learner")
}

/// Makes `dst` a copy of `src`, reusing `dst`'s allocation.
fn refill<T: Copy>(dst: &mut Vec<T>, src: &[T]) {
    dst.clear();
    dst.extend_from_slice(src);
}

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

/// The evaluation env: `eval_episodes` copies on `client`'s server.
async fn eval_env_on(client: &protocol::Client, cfg: &TrainConfig) -> Result<VecEnv> {
    eval::create(
        std::slice::from_ref(client),
        &cfg.env_id,
        &cfg.env_kwargs_json()?,
        &cfg.observation_config(),
        cfg.eval_episodes,
        EVAL_SEED_OFFSET + cfg.seed,
    )
    .await
}

async fn q_table_for(env: &VecEnv, cfg: &TrainConfig) -> Result<Option<QTable>> {
    let q_star = env
        .q_star(&cfg.env_id, cfg.td.gamma)
        .await
        .context("for the Q-error metric")?;
    q_star.map(|q| QTable::new(&q)).transpose()
}

/// The learner's half of a run, which a round with overlap takes to the
/// learner's thread and back.
struct Learning {
    learner: Box<dyn Learner>,
    buffer: Box<dyn Replay + Send>,
    batch: Batch,
    /// `random_shift`'s augmentation of the batch's images.
    augment: Option<RandomShift>,
}

impl Learning {
    /// `updates` times: sample -> update (targets by their schedule) ->
    /// priorities.
    #[allow(clippy::too_many_arguments)]
    fn round(
        &mut self,
        updates: u64,
        batch_size: usize,
        progress: Progress,
        norm: Option<&ObsNorm>,
        rng: &mut Pcg64,
        sums: &mut Sums,
        tally: &mut Tally,
    ) -> Result<()> {
        for _ in 0..updates {
            let t = Instant::now();
            self.buffer
                .sample_into(batch_size, rng, progress, &mut self.batch)?;
            if let Some(n) = norm {
                n.apply(&mut self.batch.obs);
                n.apply(&mut self.batch.next_obs);
            }
            if let Some(a) = &mut self.augment {
                a.apply(&mut self.batch.pixels, rng);
                a.apply(&mut self.batch.next_pixels, rng);
            }
            tally.add(Part::Sample, t.elapsed());
            let stats = tally.time(Part::Update, || self.learner.update(&self.batch, rng))?;
            let t = Instant::now();
            self.buffer
                .update_priorities(&self.batch.indices, &stats.td_errors)?;
            tally.add(Part::Priorities, t.elapsed());
            sums.add(&stats);
        }
        Ok(())
    }
}

/// What the learner's thread gives back.
struct RoundDone {
    learning: Learning,
    rng: Pcg64,
    sums: Sums,
    tally: Tally,
    result: Result<()>,
}

/// What the actors stored while a round was away.
enum Pending {
    Push(usize, Transition),
    Truncate(usize),
}

/// The learner to act with: the acting copy when there is one.
fn acting<'a>(
    actor: &'a mut Option<Box<dyn Learner>>,
    learning: &'a mut Option<Learning>,
) -> &'a mut dyn Learner {
    match actor {
        Some(a) => a.as_mut(),
        None => learning
            .as_mut()
            .expect("without overlap the learner stays here")
            .learner
            .as_mut(),
    }
}

/// Sums of the updates' losses and Q values.
#[derive(Default)]
struct Sums {
    loss: f64,
    q: f64,
    n: u64,
    actor_loss: f64,
    actor_n: u64,
}

impl Sums {
    fn add(&mut self, stats: &crate::algo::td::UpdateStats) {
        self.loss += stats.loss as f64;
        self.q += stats.mean_q as f64;
        self.n += 1;
        if let Some(l) = stats.actor_loss {
            self.actor_loss += l as f64;
            self.actor_n += 1;
        }
    }

    fn merge(&mut self, other: &Sums) {
        self.loss += other.loss;
        self.q += other.q;
        self.n += other.n;
        self.actor_loss += other.actor_loss;
        self.actor_n += other.actor_n;
    }
}

/// Losses, Q and throughput since the last interval record.
struct Window {
    started: Instant,
    step: u64,
    updates: u64,
    sums: Sums,
}

impl Window {
    fn new(step: u64, updates: u64) -> Window {
        Window {
            started: Instant::now(),
            step,
            updates,
            sums: Sums::default(),
        }
    }

    /// DQN lines carry `epsilon`; DDPG / TD3 lines `critic_loss` (= `loss`),
    /// `actor_loss` and `noise_scale` (null while actions are uniform).
    fn record(&self, s: &TrainState, how: Exploration) -> serde_json::Value {
        let secs = self.started.elapsed().as_secs_f64().max(1e-9);
        let avg = |x: f64, n: u64| (n > 0).then(|| x / n as f64);
        let w = &self.sums;
        let mut r = json!({
            "kind": "interval", "step": s.step, "episodes": s.episodes, "updates": s.updates,
            "loss": avg(w.loss, w.n), "mean_q": avg(w.q, w.n),
            "updates_per_s": (s.updates - self.updates) as f64 / secs,
            "env_steps_per_s": (s.step - self.step) as f64 / secs,
        });
        match how {
            Exploration::Epsilon(eps) => r["epsilon"] = json!(eps),
            Exploration::Uniform | Exploration::Noise(_) | Exploration::Policy => {
                r["critic_loss"] = r["loss"].clone();
                r["actor_loss"] = json!(avg(w.actor_loss, w.actor_n));
                r["noise_scale"] = match how {
                    Exploration::Noise(sigma) => json!(sigma),
                    _ => serde_json::Value::Null,
                };
            }
        }
        r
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
