//! Acting overlapped with learning (`--overlap on`): the same rounds of
//! updates as the synchronous loop, a breakdown whose main-thread parts
//! fit inside the wall, the learner thread's parts apart, and a resumable
//! checkpoint.

mod common;

use std::path::Path;

use common::{agent, latest_checkpoint, metrics, of_kind, resume, run_ok, sets, state, temp_dir};
use serde_json::Value;

const SHORT: &[&str] = &[
    "learning_starts=200",
    "train_freq=8",
    "gradient_steps=4",
    "hidden=[16]",
    "actor_hidden=[16]",
    "critic_hidden=[16]",
    "batch_size=16",
    "eval_interval=500",
    "eval_episodes=2",
    "checkpoint_interval=600",
];

fn train(algo: &str, env: &str, overlap: &str, steps: u64, run: &Path) {
    run_ok(
        agent()
            .args(["train", "--algo", algo, "--env", env, "--overlap", overlap])
            .args(["--steps", &steps.to_string(), "--run-dir"])
            .arg(run)
            .args(sets(SHORT)),
    );
}

/// The run's one `timing` record.
fn timing(run: &Path) -> Value {
    let lines = metrics(run);
    let timing = of_kind(&lines, "timing");
    assert_eq!(timing.len(), 1, "one timing record: {timing:?}");
    timing[0].clone()
}

/// The main thread's parts, less those inside others, and `other` make the wall;
/// parts are disjoint spans, so `other` is never negative.
fn check_adds_up(t: &Value) {
    let wall = t["wall_s"].as_f64().unwrap();
    let other = t["other_s"].as_f64().unwrap();
    let nested = ["env_http", "optimizer", "target_update"];
    let parts: f64 = t["parts"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| !nested.contains(&k.as_str()))
        .map(|(_, v)| v.as_f64().unwrap())
        .sum();
    assert!((parts + other - wall).abs() < 1e-6, "{t}");
    assert!(other >= 0.0, "parts overlap on the main thread: {t}");
    for part in [
        "setup",
        "act",
        "env",
        "env_http",
        "replay_push",
        "eval",
        "checkpoint",
    ] {
        assert!(t["parts"][part].as_f64().unwrap() > 0.0, "{part}: {t}");
    }
}

#[test]
fn overlap_makes_the_same_rounds_and_times_the_learner_apart() {
    let dir = temp_dir("overlap");
    for (algo, env) in [("bt-dqn", "CartPole-v1"), ("bt-ddpg", "Pendulum-v1")] {
        let (off, on) = (
            dir.path().join(format!("{algo}-off")),
            dir.path().join(format!("{algo}-on")),
        );
        train(algo, env, "off", 1200, &off);
        train(algo, env, "on", 1200, &on);
        let (s_off, s_on) = (
            state(&latest_checkpoint(&off).unwrap()),
            state(&latest_checkpoint(&on).unwrap()),
        );
        assert_eq!(s_on["step"], 1200);
        assert_eq!(s_on["updates"], s_off["updates"], "{algo}");
        assert!(s_on["updates"].as_u64().unwrap() > 0);
        assert!(s_off["learner_rng"].is_null());
        assert!(!s_on["learner_rng"].is_null());

        let (t_off, t_on) = (timing(&off), timing(&on));
        check_adds_up(&t_off);
        check_adds_up(&t_on);
        assert_eq!(t_off["overlap"], false);
        assert!(t_off["parts"]["update"].as_f64().unwrap() > 0.0);
        assert!(t_off.get("learner").is_none());
        assert_eq!(t_on["overlap"], true);
        assert!(t_on["parts"].get("update").is_none(), "{t_on}");
        assert!(t_on["learner"]["update"].as_f64().unwrap() > 0.0);
        assert!(t_on["learner"]["optimizer"].as_f64().unwrap() > 0.0);
        assert!(t_on["learner_busy"].as_f64().unwrap() > 0.0);
        // Every interval record after learning starts reports losses.
        let lines = metrics(&on);
        let last = of_kind(&lines, "interval").last().cloned().unwrap();
        assert!(last["loss"].as_f64().is_some(), "{last}");
    }
}

#[test]
fn an_overlapped_run_resumes_with_its_learner_rng() {
    let dir = temp_dir("overlap-resume");
    let run = dir.path().join("run");
    train("bt-dqn", "CartPole-v1", "on", 600, &run);
    let before = state(&latest_checkpoint(&run).unwrap());
    let (out, after) = resume(&run, 1200);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("acting overlapped with learning"),
        "{stdout}"
    );
    assert!(after["updates"].as_u64() > before["updates"].as_u64());
    assert_ne!(after["learner_rng"], before["learner_rng"]);
}

/// The learner thread reads nothing the actors write while a round is away,
/// and rounds leave and return at fixed steps: a seed gives one run.
#[test]
fn an_overlapped_run_is_the_same_run_every_time() {
    let dir = temp_dir("overlap-determinism");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    train("bt-dqn", "CartPole-v1", "on", 1200, &a);
    train("bt-dqn", "CartPole-v1", "on", 1200, &b);
    let learner = |run: &Path| {
        std::fs::read(latest_checkpoint(run).unwrap().join("dqn.safetensors")).unwrap()
    };
    assert!(learner(&a) == learner(&b), "two runs of seed 0 differ");
    let evals = |run: &Path| -> Vec<Value> {
        of_kind(&metrics(run), "eval")
            .into_iter()
            .map(|e| e["returns"].clone())
            .collect()
    };
    assert_eq!(evals(&a), evals(&b));
}
