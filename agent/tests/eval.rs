//! Evaluation end to end, against real env-servers: the lockstep greedy
//! episodes give exactly the returns that sequential episodes on a single
//! instance give, and `agent eval` spreads, chunks, reports and gates.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use agent::algo::learner::{Learner, Rows};
use agent::env::{rows, ActionSpace};
use agent::replay::Action;
use agent::run::config::TrainConfig;
use agent::run::obs_norm::ObsNorm;
use agent::run::run_dir::Checkpoint;
use common::{agent, run_ok, temp_dir};
use protocol::local::LocalServer;
use protocol::{Client, CreateInstance, DType, Reset, Tensor, Value};
use serde_json::Value as Json;

fn server(args: &[&str]) -> LocalServer {
    let mut b = LocalServer::builder().arg("--log-level").arg("warning");
    for a in args {
        b = b.arg(*a);
    }
    b.start().unwrap()
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

fn fixture(learner: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/checkpoints-949cab3")
        .join(learner)
}

/// The reference: one single (unbatched) instance, episode `i` reset with
/// `seed + i` and played to its end, one request per step.
async fn sequential(
    client: &Client,
    cfg: &TrainConfig,
    action: &ActionSpace,
    learner: &dyn Learner,
    norm: Option<&ObsNorm>,
    episodes: usize,
    seed: u64,
) -> Vec<f64> {
    let request = CreateInstance {
        kwargs: cfg.env_kwargs_json().unwrap(),
        observation: cfg.observation_config(),
        ..CreateInstance::new(&cfg.env_id)
    };
    let id = client.create_instance(&request).await.unwrap().instance_id;
    let mut returns = Vec::new();
    for i in 0..episodes {
        let reset = client.reset(&id, &Reset::seeded(seed + i as u64)).await;
        let mut obs = reset.unwrap().observation;
        let mut total = 0.0;
        loop {
            let (mut vector, pixels) = decode(&obs);
            if let Some(n) = norm {
                n.apply(&mut vector);
            }
            let rows = Rows {
                vector: &vector,
                pixels: &pixels,
                rows: 1,
            };
            let a = encode(action, learner.greedy(rows).unwrap().get(0));
            let step = client.step(&id, &a).await.unwrap();
            total += step.reward;
            obs = step.observation;
            if step.terminated || step.truncated {
                break;
            }
        }
        returns.push(total);
    }
    client.close_instance(&id).await.unwrap();
    returns
}

/// A single env's observation: a state vector, or one uint8 frame.
fn decode(obs: &Value) -> (Vec<f32>, Vec<u8>) {
    match obs {
        Value::Tensor(t) if t.dtype() == DType::Uint8 => (Vec::new(), t.bytes().to_vec()),
        other => (rows(other, 1).unwrap().remove(0), Vec::new()),
    }
}

fn encode(space: &ActionSpace, action: Action) -> Value {
    match (space, action) {
        (ActionSpace::Discrete { start, .. }, Action::Discrete(a)) => Value::Int(a as i64 + start),
        (ActionSpace::Box { .. }, Action::Continuous(v)) => {
            Value::Tensor(Tensor::from_slice(&[v.len()], &v).unwrap())
        }
        other => panic!("{other:?}"),
    }
}

/// `episodes` from `seed` both ways on `url`, and in lockstep again on
/// `chunked` (a server whose `max_num_envs` makes it play in rounds);
/// returns the returns, which must agree exactly.
fn both_ways(
    cfg: &TrainConfig,
    learner: impl Fn(&agent::env::EnvShape) -> Box<dyn Learner>,
    norm: Option<&ObsNorm>,
    urls: (&str, &str),
    episodes: usize,
    seed: u64,
) -> Vec<f64> {
    runtime().block_on(async {
        let client = Client::new(urls.0).unwrap();
        let chunked = Client::new(urls.1).unwrap();
        let (kwargs, observation) = (cfg.env_kwargs_json().unwrap(), cfg.observation_config());
        let create = |c: Client| {
            let (kwargs, observation) = (kwargs.clone(), observation.clone());
            async move {
                agent::run::eval::create(&[c], &cfg.env_id, &kwargs, &observation, episodes, seed)
                    .await
                    .unwrap()
            }
        };
        let env = create(client.clone()).await;
        assert_eq!(env.actors, episodes, "one copy per episode");
        let learner = learner(&env.shape);
        let play = |env| {
            agent::run::eval::greedy_episodes(env, learner.as_ref(), norm, episodes, seed, None)
        };
        let lockstep = play(&env).await.unwrap().returns();
        env.close().await;
        let rounds_env = create(chunked).await;
        assert!(rounds_env.actors < episodes, "{} copies", rounds_env.actors);
        let rounds = play(&rounds_env).await.unwrap();
        rounds_env.close().await;
        let one_by_one = sequential(
            &client,
            cfg,
            &rounds_env.shape.action,
            learner.as_ref(),
            norm,
            episodes,
            seed,
        )
        .await;
        assert_eq!(
            lockstep, one_by_one,
            "{}: lockstep vs sequential",
            cfg.env_id
        );
        assert_eq!(rounds.returns(), one_by_one, "{}: in rounds", cfg.env_id);
        let seeds: Vec<u64> = rounds.episodes.iter().map(|e| e.seed).collect();
        assert_eq!(seeds, (seed..seed + episodes as u64).collect::<Vec<_>>());
        one_by_one
    })
}

/// CartPole-v1 (DQN), Pendulum-v1 (DDPG, TD3) and CartPole-v1 from pixels
/// (a fresh conv DQN): the same returns, to the bit, played in lockstep, in
/// rounds, and one by one on a single instance.
#[test]
fn lockstep_episodes_return_what_sequential_ones_do() {
    let plain = server(&[]);
    let small = server(&["--max-num-envs", "3"]);
    let urls = (plain.url(), small.url());
    for (learner, episodes) in [("dqn", 7), ("ddpg", 4), ("td3", 4)] {
        let ckpt = Checkpoint::open(&fixture(learner)).unwrap();
        let load = |shape: &_| ckpt.load_learner(shape, &ckpt.config).unwrap();
        let norm = ckpt.state.obs_norm.as_ref();
        let returns = both_ways(&ckpt.config, load, norm, urls, episodes, 1_000_000_000);
        let distinct: BTreeSet<u64> = returns.iter().map(|r| r.to_bits()).collect();
        assert!(
            distinct.len() > 1,
            "{learner}: the seeds give different episodes: {returns:?}"
        );
    }
    let mut pixels = TrainConfig::default();
    pixels = pixels
        .set("observation=pixels")
        .unwrap()
        .set("pixel_size=36")
        .unwrap();
    let fresh =
        |shape: &_| (pixels.learner.family().build)(&pixels.setup(shape, 0).unwrap()).unwrap();
    both_ways(&pixels, fresh, None, urls, 4, 0);
}

fn read_json(path: &Path) -> Json {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn episode_lines(report: &Path) -> Vec<Json> {
    std::fs::read_to_string(report.join("episodes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn returns_of(lines: &[Json]) -> Vec<f64> {
    lines
        .iter()
        .map(|e| e["return"].as_f64().unwrap())
        .collect()
}

/// `agent eval --report` over two servers: every episode recorded once,
/// with its seed, whichever server played it; the summary's statistics;
/// one server gives the same returns; `--min-return` passes, or fails with
/// status 3 after the report is written.
#[test]
fn eval_spreads_the_episodes_and_gates_on_the_mean() {
    let servers = [server(&[]), server(&[])];
    let dir = temp_dir("eval-report");
    let eval = |report: &Path, urls: &[&str], extra: &[&str]| {
        let mut cmd = agent();
        cmd.args(["eval", "--episodes", "7", "--seed", "5", "--checkpoint"])
            .arg(fixture("dqn"))
            .arg("--report")
            .arg(report)
            .args(extra);
        for u in urls {
            cmd.args(["--env-url", u]);
        }
        cmd.output().unwrap()
    };
    let two = dir.path().join("two");
    let out = eval(
        &two,
        &[servers[0].url(), servers[1].url()],
        &["--min-return", "0", "--json"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("| IQM |"), "{stdout}");

    let lines = episode_lines(&two);
    let index: Vec<u64> = lines
        .iter()
        .map(|e| e["episode"].as_u64().unwrap())
        .collect();
    assert_eq!(index, (0..7).collect::<Vec<_>>());
    for e in &lines {
        assert_eq!(
            e["seed"].as_u64(),
            Some(5 + e["episode"].as_u64().unwrap()),
            "{e}"
        );
        assert_eq!(e["env_id"], "CartPole-v1");
        // CartPole pays 1 a step.
        assert_eq!(e["length"].as_f64(), e["return"].as_f64(), "{e}");
        assert!(
            e.get("success").is_none(),
            "CartPole reports no success: {e}"
        );
    }
    let used: BTreeSet<&str> = lines
        .iter()
        .map(|e| e["server"].as_str().unwrap())
        .collect();
    assert_eq!(
        used,
        servers.iter().map(|s| s.url()).collect::<BTreeSet<_>>()
    );

    let returns = returns_of(&lines);
    let summary = read_json(&two.join("summary.json"));
    assert_eq!(summary["passed"], true, "{summary}");
    let r = &summary["results"][0];
    let mean = returns.iter().sum::<f64>() / 7.0;
    assert!((r["mean"].as_f64().unwrap() - mean).abs() < 1e-9, "{r}");
    assert_eq!(r["episodes"], 7);
    let ci = [
        r["ci95"][0].as_f64().unwrap(),
        r["ci95"][1].as_f64().unwrap(),
    ];
    assert!(ci[0] <= mean && mean <= ci[1], "{r}");
    let md = std::fs::read_to_string(two.join("summary.md")).unwrap();
    assert!(md.contains("| CartPole-v1 | 7 |"), "{md}");
    let json_line: Json = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(json_line["returns"], serde_json::json!(returns));

    // One server plays the same seeds to the same returns.
    let one = dir.path().join("one");
    let out = eval(&one, &[servers[0].url()], &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(returns_of(&episode_lines(&one)), returns);

    // The gate: a mean below the bound is exit status 3, the report written.
    let gated = dir.path().join("gated");
    let bound = format!("{}", mean + 1.0);
    let out = eval(&gated, &[servers[0].url()], &["--min-return", &bound]);
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = read_json(&gated.join("summary.json"));
    assert_eq!(summary["passed"], false, "{summary}");
    assert_eq!(summary["results"][0]["passed"], false, "{summary}");
    assert_eq!(returns_of(&episode_lines(&gated)), returns);
}

/// Several checkpoints and envs: a row per (checkpoint, env); an env whose
/// shapes do not fit a checkpoint is an error that says so.
#[test]
fn eval_takes_several_checkpoints_and_refuses_an_unfit_env() {
    let server = server(&[]);
    let dir = temp_dir("eval-many");
    let report = dir.path().join("report");
    let out = run_ok(
        agent()
            .args(["eval", "--episodes", "2", "--env-url", server.url()])
            .arg("--checkpoint")
            .arg(fixture("ddpg"))
            .arg("--checkpoint")
            .arg(fixture("td3"))
            .args(["--env", "Pendulum-v1", "--report"])
            .arg(&report),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary = read_json(&report.join("summary.json"));
    let algos: Vec<&str> = summary["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["algo"].as_str().unwrap())
        .collect();
    assert_eq!(algos, ["bt-ddpg", "td3"], "{stdout}");
    assert_eq!(episode_lines(&report).len(), 4);

    for (learner, env) in [("dqn", "Pendulum-v1"), ("ddpg", "Robot2DReach-v0")] {
        let out = agent()
            .args([
                "eval",
                "--episodes",
                "1",
                "--env-url",
                server.url(),
                "--env",
                env,
            ])
            .arg("--checkpoint")
            .arg(fixture(learner))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(&format!("{env} does not fit the checkpoint")),
            "{stderr}"
        );
    }
}
