//! Every learner with every sampler (`Algo::all`: the registry's families
//! times uniform, PER, backtrack and backtrack x PER) trains a few hundred
//! steps, updates, checkpoints, and its checkpoint plays through `eval`.

mod common;

use std::path::Path;

use agent::run::config::{Algo, TrainConfig};
use common::{agent, run_ok, sets};
use serde_json::Value;

/// Small nets, a few updates, no evaluation before the end.
const SHORT: &[&str] = &[
    "learning_starts=100",
    "train_freq=4",
    "gradient_steps=1",
    "hidden=[16]",
    "actor_hidden=[16]",
    "critic_hidden=[16]",
    "batch_size=16",
    "eval_interval=0",
    "eval_episodes=1",
    "checkpoint_interval=0",
];

/// A short run of `algo` on CartPole-v1 (Discrete) or Pendulum-v1 (Box).
fn train(algo: &Algo, url: &str, run: &Path) {
    let env = if algo.learner.family().continuous {
        "Pendulum-v1"
    } else {
        "CartPole-v1"
    };
    run_ok(
        agent()
            .args(["train", "--algo", &algo.to_string(), "--env", env])
            .args(["--steps", "300", "--env-url", url, "--run-dir"])
            .arg(run)
            .args(sets(SHORT)),
    );
}

#[test]
fn every_learner_trains_with_every_sampler() {
    let server = protocol::local::LocalServer::builder()
        .arg("--log-level")
        .arg("warning")
        .start()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let algos = Algo::all();
    assert!(algos.len() >= 12, "{algos:?}");
    for algo in &algos {
        let run = dir.path().join(algo.to_string());
        train(algo, server.url(), &run);
        let config =
            TrainConfig::from_toml(&std::fs::read_to_string(run.join("config.toml")).unwrap())
                .unwrap();
        assert_eq!(config.algo(), *algo);
        let latest = std::fs::read_to_string(run.join("checkpoints/latest")).unwrap();
        let checkpoint = run.join("checkpoints").join(latest.trim());
        assert!(checkpoint.join(algo.learner.file_name()).exists(), "{algo}");
        let state: Value =
            serde_json::from_str(&std::fs::read_to_string(checkpoint.join("state.json")).unwrap())
                .unwrap();
        assert!(state["updates"].as_u64().unwrap() >= 40, "{algo}: {state}");
        let out = run_ok(
            agent()
                .args([
                    "eval",
                    "--episodes",
                    "1",
                    "--json",
                    "--env-url",
                    server.url(),
                ])
                .arg("--checkpoint")
                .arg(&checkpoint),
        );
        let report: Value =
            serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap())
                .unwrap();
        assert_eq!(report["algo"], algo.to_string());
        assert!(report["mean_return"].as_f64().unwrap().is_finite());
    }
}
