//! `agent`: train and evaluate a learner (DQN, DDPG, TD3, SAC) with a sampler
//! (uniform, PER, backtrack, backtrack x PER) against the project's
//! env-server (started here on a free loopback port unless `--env-url`
//! names servers to use).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};

use agent::env;
use agent::run::config::{Algo, Overlap, TrainConfig};
use agent::run::{eval, presets, progress, run_dir::RunDir, train};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// The crate's version and the commit the binary was built from (`build.rs`).
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("AGENT_COMMIT"),
    ")"
);

#[derive(Parser)]
#[command(name = "agent", version = VERSION, about = "Off-policy learners with uniform, prioritized and backtrack (BT) replay, for the env-server", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train a learner; writes a run directory (config, metrics, checkpoints, plot).
    Train(Box<TrainCli>),
    /// Play greedy episodes with checkpoints and report the returns.
    ///
    /// Greedy episodes of each checkpoint on each env, spread over the servers
    /// (one vector instance each), episode i reset with seed SEED + i whichever
    /// server plays it. Prints a table, a row per (checkpoint, env): episodes, mean,
    /// std, min, max, the interquartile mean (IQM: the mean of the middle 50%,
    /// rliable's 25% trimmed mean) and a 95% confidence interval of the mean
    /// (percentile bootstrap, 10,000 resamples, a fixed seeded RNG: the same
    /// returns give the same interval).
    ///
    /// Exit status: 0; 1 on an error; 3 when --min-return is given and some
    /// mean is below it (after the report is written); 130 on Ctrl-C / SIGTERM.
    Eval(EvalCli),
    /// List the paper's presets (Tables III and VIII) and the tuned per-env defaults.
    Presets,
}

#[derive(Args)]
struct TrainCli {
    /// Algorithm = learner x sampler, named [bt-][per-]LEARNER: the sampler
    /// is uniform replay (no prefix), per- (prioritized by TD error), bt-
    /// (backtrack sampling) or bt-per- (backtrack x TD priority); dqn acts
    /// in Discrete action spaces, the others in Box spaces. Default: bt-dqn,
    /// or bt-ddpg where the env's tuned defaults say so (Pendulum-v1,
    /// Robot2DReach-v0, dm_control/reacher/easy, BipedalWalker-v3).
    #[arg(long, value_parser = algo_names())]
    algo: Option<Algo>,
    /// Env id as the server names it (CartPole-v1, RobotGridWorld-v0,
    /// Pendulum-v1, Robot2DReach-v0, dm_control/reacher/easy, ...). Picks the
    /// tuned defaults for that env. Default: CartPole-v1.
    #[arg(long)]
    env: Option<String>,
    /// Total environment steps (transitions over all actors). Default: the
    /// env's tuned value (CartPole-v1: 50000; see `agent presets`).
    #[arg(long)]
    steps: Option<u64>,
    /// Also stop after this many episodes (a "training epoch" of Table III); 0: no limit.
    #[arg(long)]
    episodes: Option<u64>,
    /// Seed of the learner, the RNG and the envs. Default: 0.
    #[arg(long)]
    seed: Option<u64>,
    /// Number of actors K: one vector env instance of K copies (spread over
    /// the servers). `train_freq` counts vector steps, so K actors add K
    /// transitions per training round where one adds one. Default: 1.
    #[arg(long)]
    actors: Option<usize>,
    /// on: each round of updates runs on its own thread while the actors
    /// step on with the parameters from before it; off: act, step, store,
    /// update in turn (Algorithm 1 as written). Default: the config's.
    #[arg(long, value_enum)]
    overlap: Option<Overlap>,
    /// Start from a preset of the paper (see `agent presets`): grid-world,
    /// classic-control (Table III), robot-2d, dm-control, robotic-grasping
    /// (Table VIII; from pixels).
    #[arg(long, conflicts_with = "resume")]
    preset: Option<String>,
    /// A TOML file of config fields (any subset), laid over the preset.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Where the run writes its files. Default: runs/<env>-<algo>-seed<S>-<unix time>.
    #[arg(long, value_name = "DIR", conflicts_with = "resume")]
    run_dir: Option<PathBuf>,
    /// Continue an interrupted run from its latest checkpoint (its saved config,
    /// with any flags given here laid over it; --steps can extend the run).
    #[arg(long, value_name = "RUN_DIR")]
    resume: Option<PathBuf>,
    #[command(flatten)]
    servers: ServerFlags,
    /// Learning rate of Adam (DQN: lr; DDPG / TD3 / SAC: both actor_lr and critic_lr).
    #[arg(long)]
    lr: Option<f64>,
    /// Discount factor.
    #[arg(long)]
    gamma: Option<f64>,
    /// Mini-batch size M.
    #[arg(long)]
    batch_size: Option<usize>,
    /// Replay buffer capacity N_m (the oldest transition is evicted beyond it).
    #[arg(long)]
    buffer_size: Option<usize>,
    /// Env steps before the first update.
    #[arg(long)]
    learning_starts: Option<u64>,
    /// Double-DQN targets (the online net picks a', the target net values it).
    #[arg(long)]
    double_dqn: bool,
    /// Normalise observations by their running mean and std.
    #[arg(long)]
    obs_norm: bool,
    /// What the server sends: state (default: the env's own observation),
    /// pixels (the rendered frame) or both. Images are stored uint8 and go
    /// through the conv nets (DQN: Table II; DDPG / TD3: Table VI); frame
    /// options: --set pixel_size=84, grayscale=true, frame_stack=4.
    #[arg(long, value_enum)]
    observation: Option<agent::run::config::ObservationKind>,
    /// Set any config field: key=value, dotted for nested tables
    /// (backtrack.rho=0.1, hidden=[64,64], target_update=hard, max_grad_norm=none,
    /// noise=ou, noise_sigma=0.2, policy_delay=2, critic_hidden=[400,300],
    /// observation=pixels, pixel_size=64, grayscale=true, frame_stack=4).
    /// Repeatable; applied last, in order.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

#[derive(Args)]
struct EvalCli {
    /// A checkpoint directory (RUN/checkpoints/best, RUN/checkpoints/step-N), its
    /// learner file (<learner>.safetensors), or a run directory (its best
    /// checkpoint, else its latest). Repeatable: each is evaluated.
    #[arg(long = "checkpoint", value_name = "PATH", required = true)]
    checkpoints: Vec<PathBuf>,
    /// Env id to evaluate on (repeatable). Default: each checkpoint's own env.
    /// Another env gets its default kwargs and must have the observation
    /// and action shapes the checkpoint was trained on (else an error).
    #[arg(long = "env", value_name = "ENV_ID")]
    envs: Vec<String>,
    /// Greedy episodes per (checkpoint, env), played in lockstep on vector
    /// instances (in rounds beyond the servers' max_num_envs).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Episode i is reset with seed SEED + i.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also print one JSON object per (checkpoint, env) (mean_return,
    /// std_return, min_return, max_return, iqm_return, ci95_return, returns,
    /// ...), the last lines of stdout.
    #[arg(long)]
    json: bool,
    /// Write PNG frames of episode 0 (the render route) to this directory;
    /// one checkpoint and at most one env.
    #[arg(long, value_name = "DIR")]
    frames: Option<PathBuf>,
    /// Write DIR/episodes.jsonl (one record per episode: checkpoint, env_id,
    /// episode, seed, return, length, success where the env reports it,
    /// server), DIR/summary.json and DIR/summary.md (the table).
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// Exit with status 3 when any evaluated mean return is below X (after
    /// writing the report): a CI gate on a checkpoint.
    #[arg(long, value_name = "X", allow_negative_numbers = true)]
    min_return: Option<f64>,
    #[command(flatten)]
    servers: ServerFlags,
}

/// The env-servers a command uses instead of starting its own.
#[derive(Args)]
struct ServerFlags {
    /// Use this env-server instead of starting one (repeatable: the actors,
    /// or the evaluation's episodes, are spread over the servers, one vector
    /// instance each). A host name with several addresses (a scaled compose
    /// service, a Kubernetes headless Service) counts as one server per
    /// address. HTTP_PROXY, HTTPS_PROXY, ALL_PROXY and NO_PROXY apply,
    /// except to loopback servers.
    #[arg(long = "env-url", value_name = "URL")]
    env_urls: Vec<String>,
    /// Bearer token for the --env-url servers (started with a token).
    #[arg(
        long,
        env = "ENV_SERVER_TOKEN",
        hide_env_values = true,
        value_name = "TOKEN"
    )]
    env_token: Option<String>,
    /// Read the --env-url servers' token from this file (a Docker or
    /// Kubernetes secret); a trailing newline is dropped.
    #[arg(
        long,
        env = "ENV_SERVER_TOKEN_FILE",
        value_name = "PATH",
        conflicts_with = "env_token"
    )]
    env_token_file: Option<PathBuf>,
}

impl ServerFlags {
    fn remote(self) -> Result<env::Remote> {
        let token = match (self.env_token, &self.env_token_file) {
            (Some(token), _) => Some(token),
            (None, Some(path)) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("read the token file {}", path.display()))?;
                Some(text.trim_end_matches(['\n', '\r']).to_owned())
            }
            (None, None) => None,
        };
        if token.as_deref() == Some("") {
            bail!("the env-server token is empty");
        }
        Ok(env::Remote {
            urls: self.env_urls,
            token,
        })
    }
}

fn main() -> ExitCode {
    // candle's matmuls run on rayon; on the Table I MLP one thread measured
    // faster than two (docs/AGENT.md), and the env-server needs a core too.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let cli = Cli::parse();
    init_tracing();
    let outcome = match cli.command {
        Command::Presets => {
            print_presets();
            Ok(())
        }
        Command::Train(t) => run_async(train_command(*t)),
        Command::Eval(e) => EvalArgs::try_from(e).and_then(|e| run_async(eval::run(e.0))),
    };
    progress::finish();
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.is::<Interrupted>() => {
            eprintln!("agent: {e}");
            ExitCode::from(130)
        }
        Err(e) if e.is::<eval::BelowMinReturn>() => {
            eprintln!("agent: {e}");
            ExitCode::from(eval::BelowMinReturn::EXIT_CODE)
        }
        Err(e) => {
            eprintln!("agent: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[error("{0}; the env-server was stopped")]
struct Interrupted(&'static str);

/// Runs `work` on a single-threaded runtime until it ends or a Ctrl-C /
/// SIGTERM arrives; either way `work` (and any local server it owns) is
/// dropped before this returns.
fn run_async(work: impl std::future::Future<Output = Result<()>>) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("start the async runtime")?;
    rt.block_on(async {
        tokio::select! {
            biased;
            why = env::shutdown_signal() => Err(Interrupted(why).into()),
            r = work => r,
        }
    })
}

async fn train_command(t: TrainCli) -> Result<()> {
    tracing::info!("agent {VERSION}");
    let (config, run_dir, resume) = resolve(&t)?;
    println!("run directory: {}", run_dir.display());
    let summary = train::run(train::TrainArgs {
        config,
        run_dir: run_dir.clone(),
        remote: t.servers.remote()?,
        resume,
    })
    .await?;
    println!(
        "done: {} steps, {} episodes, {} updates, {:.0} steps/s; final eval return {}, best {}",
        summary.steps,
        summary.episodes,
        summary.updates,
        summary.steps_per_s,
        fmt_opt(summary.final_eval),
        fmt_opt(summary.best_eval)
    );
    print!("{}", summary.time_breakdown);
    Ok(())
}

/// `--algo`'s values, every learner in the registry with every sampler.
fn algo_names() -> impl clap::builder::TypedValueParser<Value = Algo> {
    use clap::builder::TypedValueParser;
    let names: Vec<String> = Algo::all().iter().map(Algo::to_string).collect();
    clap::builder::PossibleValuesParser::new(names)
        .map(|name| name.parse::<Algo>().expect("a listed name parses"))
}

fn fmt_opt(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{v:.2}"))
}

/// The config by precedence: tuned env defaults < --preset < --config < flags
/// (on --resume: the run's saved config < --config < flags).
fn resolve(t: &TrainCli) -> Result<(TrainConfig, PathBuf, bool)> {
    let file: Option<toml::Table> = match &t.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("read {}", path.display()))?;
            Some(
                text.parse()
                    .with_context(|| format!("parse {}", path.display()))?,
            )
        }
        None => None,
    };
    let (mut config, run_dir, resume) = if let Some(dir) = &t.resume {
        (RunDir::new(dir).read_config()?, dir.clone(), true)
    } else {
        let preset = t.preset.as_deref().map(presets::find).transpose()?;
        let preset_table = preset.map(|p| p.table());
        let env_of = |table: &Option<toml::Table>| {
            table
                .as_ref()
                .and_then(|t| t.get("env_id"))
                .and_then(|v| v.as_str())
                .map(str::to_owned)
        };
        let env_id = t
            .env
            .clone()
            .or_else(|| env_of(&file))
            .or_else(|| env_of(&preset_table))
            .unwrap_or_else(|| "CartPole-v1".into());
        let mut config = presets::defaults_for(&env_id)?;
        if let Some(table) = &preset_table {
            config = config.merged(table).context("apply the preset")?;
        }
        (config, PathBuf::new(), false)
    };
    if let Some(table) = &file {
        config = config
            .merged(table)
            .with_context(|| format!("apply {}", t.config.as_ref().unwrap().display()))?;
    }
    if let Some(v) = t.algo {
        config = config.with_algo(v)?;
    }
    if let Some(v) = &t.env {
        if resume && *v != config.env_id {
            bail!("--resume: the run trained on {}, not {v}", config.env_id);
        }
        config.env_id = v.clone();
    }
    macro_rules! flag {
        ($($($field:ident).+ <- $value:expr),* $(,)?) => {
            $(if let Some(v) = $value { config.$($field).+ = v; })*
        };
    }
    flag!(
        total_steps <- t.steps,
        total_episodes <- t.episodes,
        seed <- t.seed,
        actors <- t.actors,
        overlap <- t.overlap,
        td.gamma <- t.gamma,
        batch_size <- t.batch_size,
        buffer_size <- t.buffer_size,
        learning_starts <- t.learning_starts,
        observation <- t.observation,
    );
    if let Some(lr) = t.lr {
        let (ac, sac) = (&mut config.actor_critic, &mut config.sac);
        (config.dqn.lr, ac.actor_lr, ac.critic_lr) = (lr, lr, lr);
        (sac.actor_lr, sac.critic_lr) = (lr, lr);
    }
    if t.double_dqn {
        config.dqn.double_dqn = true;
    }
    if t.obs_norm {
        config.obs_norm = true;
    }
    for assignment in &t.sets {
        config = config.set(assignment)?;
    }
    config.validate()?;
    let run_dir = if resume {
        run_dir
    } else {
        t.run_dir
            .clone()
            .unwrap_or_else(|| default_run_dir(&config))
    };
    Ok((config, run_dir, resume))
}

fn default_run_dir(c: &TrainConfig) -> PathBuf {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let env = c.env_id.replace(['/', ' '], "_");
    PathBuf::from("runs").join(format!("{env}-{}-seed{}-{now}", c.algo(), c.seed))
}

struct EvalArgs(eval::EvalArgs);

impl TryFrom<EvalCli> for EvalArgs {
    type Error = anyhow::Error;

    fn try_from(e: EvalCli) -> Result<Self> {
        Ok(EvalArgs(eval::EvalArgs {
            checkpoints: e.checkpoints,
            envs: e.envs,
            episodes: e.episodes,
            seed: e.seed,
            json: e.json,
            frames: e.frames,
            report: e.report,
            min_return: e.min_return,
            remote: e.servers.remote()?,
        }))
    }
}

fn print_presets() {
    println!(
        "# Presets (--preset NAME): Tables III and VIII of the paper; a \"training epoch\" is one"
    );
    println!("# episode, so total_episodes ends the run and total_steps is only a cap.");
    println!("# Precedence: tuned env defaults < --preset < --config FILE < flags and --set.");
    println!("# A learner setting at the top (lr, actor_lr, noise, ...) goes into each learner");
    println!("# table that has it ([dqn], [actor_critic], [sac]).\n");
    for p in presets::PRESETS {
        println!("[preset.{}]  # {}", p.name(), p.about());
        println!("{}", p.text());
    }
    println!("# Tuned defaults, used when no preset is named (over the generic defaults below).\n");
    for (env, _) in presets::TUNED_ENVS {
        println!("[defaults.\"{env}\"]");
        println!("{}", presets::env_defaults(env));
    }
    println!("# Learners (--algo [bt-][per-]LEARNER; the sampler is the prefix):\n");
    for family in agent::algo::FAMILIES {
        println!("#   {:<6} {}", family.name, family.about);
    }
    println!("\n# Generic defaults (every field of the config):\n");
    match TrainConfig::default().to_toml() {
        Ok(text) => println!("{text}"),
        Err(e) => eprintln!("agent: {e:#}"),
    }
}

fn init_tracing() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(progress::LogWriter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .init();
}
