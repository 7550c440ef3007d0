//! The learning tier: seeded runs long enough to learn, each asserting a
//! return bound. This target has `test = false` (agent/Cargo.toml), so a
//! plain `cargo test` skips it; `make test-learning` (and so `make test`)
//! runs it with `cargo test -p agent --test learning`.

mod common;

use common::*;

/// DDPG with Pendulum-v1's tuned defaults, seed 0, learns to swing up and
/// hold within 5,000 steps: mean greedy return above -300 over 5 episodes
/// (a random policy scores about -1200; measured here: -164 at 5,000 steps).
#[test]
fn ddpg_learns_pendulum_within_5000_steps() {
    let dir = temp_dir("learn");
    let run = dir.path().join("run");
    let out = run_ok(
        agent()
            .args(["train", "--algo", "ddpg", "--env", "Pendulum-v1"])
            .args(["--steps", "5000", "--seed", "0", "--run-dir"])
            .arg(&run)
            .args(["--set", "eval_interval=0", "--set", "eval_episodes=5"]),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let evals = of_kind(&metrics(&run), "eval")
        .iter()
        .map(|e| e["mean_return"].as_f64().unwrap())
        .collect::<Vec<_>>();
    assert_eq!(evals.len(), 1, "{stdout}");
    assert!(
        evals[0] > -300.0,
        "mean greedy return {} at 5000 steps",
        evals[0]
    );
}

/// The main job against the Rust server (env-server-rs, a real process):
/// BT DQN on CartPole-v1 with the defaults reaches a greedy evaluation mean
/// of at least 475 within 50,000 steps, as it does on the Python server.
#[test]
fn bt_dqn_solves_cart_pole_on_the_rust_server_within_50000_steps() {
    let server = e2e::rust_server().start().expect("start env-server-rs");
    let dir = temp_dir("learn-rust");
    let run = dir.path().join("run");
    let out = run_ok(
        agent()
            .args(["train", "--algo", "bt-dqn", "--env", "CartPole-v1"])
            .args(["--steps", "50000", "--env-url", server.url(), "--run-dir"])
            .arg(&run),
    );
    let evals: Vec<f64> = of_kind(&metrics(&run), "eval")
        .iter()
        .map(|e| e["mean_return"].as_f64().unwrap())
        .collect();
    let best = evals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(
        best >= 475.0,
        "best greedy mean {best} over evaluations {evals:?}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
