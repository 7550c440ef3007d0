//! The native envs against their references, run here in the real Python:
//! gymnasium's CartPole-v1, MountainCar-v0 and Pendulum-v1 from the same
//! state and action (set through `env.unwrapped.state`) reach the same next
//! state to 1e-6, and the grid world's Q* equals the Python task's.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use env_server_rs::envs::{CartPole, GridWorld, MountainCar, Pendulum};
use env_server_rs::{Env as _, EnvRng};
use serde_json::{json, Value as Json};

const CASES: usize = 2000;
const TOLERANCE: f64 = 1e-6;

/// `$ENV_SERVER_PYTHON`, else the checkout's venv (as protocol::local finds it).
fn python() -> PathBuf {
    std::env::var_os("ENV_SERVER_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
            root.join(".venv/bin/python")
        })
}

/// Runs `script` with `input` as JSON on stdin and reads its JSON stdout.
fn run_python(script: &str, input: &Json) -> Json {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../env-server");
    let mut child = Command::new(python())
        .args(["-c", script])
        .env("PYTHONPATH", src)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("run {}: {e} (set ENV_SERVER_PYTHON)", python().display()));
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "the reference script failed");
    serde_json::from_slice(&out.stdout).expect("the script prints JSON")
}

/// For each `[state, action]` case, gymnasium's next state, reward,
/// terminated and observation after one step of the unwrapped env.
const STEP_SCRIPT: &str = r#"
import json, sys
import gymnasium, numpy as np
request = json.load(sys.stdin)
env = gymnasium.make(request["id"]).unwrapped
env.reset(seed=0)
out = []
for state, action in request["cases"]:
    env.state = np.array(state, dtype=np.float64)
    if hasattr(env, "steps_beyond_terminated"):
        env.steps_beyond_terminated = None
    if request["box"]:
        action = np.array([action], dtype=np.float32)
    obs, reward, terminated, truncated, _ = env.step(action)
    out.append([[float(x) for x in env.state], float(reward), bool(terminated), obs.tolist()])
print(json.dumps(out))
"#;

fn reference(
    id: &str,
    cases: &[(Vec<f64>, Json)],
    continuous: bool,
) -> Vec<(Vec<f64>, f64, bool, Vec<f64>)> {
    let cases: Vec<Json> = cases.iter().map(|(s, a)| json!([s, a])).collect();
    let out = run_python(
        STEP_SCRIPT,
        &json!({"id": id, "cases": cases, "box": continuous}),
    );
    out.as_array()
        .unwrap()
        .iter()
        .map(|row| {
            let floats = |v: &Json| {
                v.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            };
            (
                floats(&row[0]),
                row[1].as_f64().unwrap(),
                row[2].as_bool().unwrap(),
                floats(&row[3]),
            )
        })
        .collect()
}

fn close(what: &str, ours: &[f64], theirs: &[f64]) {
    assert_eq!(ours.len(), theirs.len(), "{what}");
    for (a, b) in ours.iter().zip(theirs) {
        assert!(
            (a - b).abs() <= TOLERANCE,
            "{what}: {ours:?} vs gymnasium's {theirs:?}"
        );
    }
}

fn f32s(value: &protocol::Value) -> Vec<f64> {
    value.as_tensor().unwrap().to_f64()
}

#[test]
fn cart_pole_steps_as_gymnasium() {
    let mut rng = EnvRng::new();
    rng.reseed(Some(1));
    let ranges = [2.6, 3.0, 0.25, 3.0]; // past the bounds too, for termination
    let cases: Vec<(Vec<f64>, Json)> = (0..CASES)
        .map(|_| {
            (
                ranges.iter().map(|r| rng.uniform(-r, *r)).collect(),
                json!(rng.below(2)),
            )
        })
        .collect();
    let theirs = reference("CartPole-v1", &cases, false);
    let mut terminations = 0;
    for ((state, action), (next, _, terminated, obs)) in cases.iter().zip(theirs) {
        let state: [f64; 4] = state.clone().try_into().unwrap();
        let (ours, ours_terminated) = CartPole::dynamics(state, action.as_i64().unwrap());
        close(&format!("CartPole from {state:?}"), &ours, &next);
        close("CartPole observation", &ours.map(|x| x as f32 as f64), &obs);
        assert_eq!(
            ours_terminated, terminated,
            "CartPole termination from {state:?}"
        );
        terminations += terminated as usize;
    }
    assert!(
        terminations > 0 && terminations < CASES,
        "both outcomes are covered"
    );
}

#[test]
fn mountain_car_steps_as_gymnasium() {
    let mut rng = EnvRng::new();
    rng.reseed(Some(2));
    let mut cases: Vec<(Vec<f64>, Json)> = (0..CASES)
        .map(|_| {
            (
                vec![rng.uniform(-1.2, 0.6), rng.uniform(-0.07, 0.07)],
                json!(rng.below(3)),
            )
        })
        .collect();
    // The left wall (velocity zeroed) and the goal.
    cases.push((vec![-1.2, -0.01], json!(0)));
    cases.push((vec![0.499, 0.01], json!(2)));
    let theirs = reference("MountainCar-v0", &cases, false);
    for ((state, action), (next, reward, terminated, obs)) in cases.iter().zip(theirs) {
        let (ours, ours_terminated) =
            MountainCar::dynamics([state[0], state[1]], action.as_i64().unwrap());
        close(&format!("MountainCar from {state:?}"), &ours, &next);
        close(
            "MountainCar observation",
            &ours.map(|x| x as f32 as f64),
            &obs,
        );
        assert_eq!((ours_terminated, reward), (terminated, -1.0));
    }
}

#[test]
fn pendulum_steps_as_gymnasium() {
    let mut rng = EnvRng::new();
    rng.reseed(Some(3));
    let cases: Vec<(Vec<f64>, Json)> = (0..CASES)
        .map(|_| {
            let torque = rng.uniform(-2.5, 2.5) as f32; // past the bounds too, for the clip
            (
                vec![rng.uniform(-7.0, 7.0), rng.uniform(-8.0, 8.0)],
                json!(torque),
            )
        })
        .collect();
    let theirs = reference("Pendulum-v1", &cases, true);
    let pendulum = Pendulum::new(10.0);
    for ((state, action), (next, reward, _, obs)) in cases.iter().zip(theirs) {
        let (ours, ours_reward) =
            pendulum.dynamics([state[0], state[1]], action.as_f64().unwrap() as f32);
        close(&format!("Pendulum from {state:?}"), &ours, &next);
        close("Pendulum reward", &[ours_reward], &[reward]);
        let [th, thdot] = ours;
        close(
            "Pendulum observation",
            &[
                th.cos() as f32 as f64,
                th.sin() as f32 as f64,
                thdot as f32 as f64,
            ],
            &obs,
        );
    }
}

#[test]
fn reset_draws_the_start_state_from_gymnasiums_range() {
    let mut env = CartPole::new(false);
    let (first, _) = env.reset(Some(5), None).unwrap();
    assert!(f32s(&first).iter().all(|x| x.abs() <= 0.05));
    assert_eq!(
        env.reset(Some(5), None).unwrap().0,
        first,
        "same seed, same start"
    );
    let (other, _) = env.reset(None, None).unwrap();
    assert_ne!(other, first, "no seed goes on with the generator");
    let bounds = json!({"low": -0.5, "high": -0.4});
    let (moved, _) = env.reset(None, Some(&bounds)).unwrap();
    assert!(f32s(&moved).iter().all(|x| (-0.5..=-0.4).contains(x)));
    assert!(env.reset(None, Some(&json!({"low": "abc"}))).is_err());
}

const Q_STAR_SCRIPT: &str = r#"
import json, sys
from env_server.tasks.grid_world import RobotGridWorldEnv
out = []
for kwargs, gamma in json.load(sys.stdin):
    q = RobotGridWorldEnv(**kwargs).q_star(gamma)
    out.append({"q": q["q"].tolist(), "observations": q["observations"].tolist(),
                "cells": q["cells"].tolist(), "terminal": q["terminal"].tolist()})
print(json.dumps(out))
"#;

#[test]
fn grid_world_q_star_equals_the_python_tasks() {
    let layouts = [
        (json!({}), 0.9),
        (json!({"slip": 0.2}), 0.95),
        (
            json!({"rows": 5, "cols": 7, "walls": [[1, 1], [2, 3], [3, 5]], "start": [4, 0], "goal": [0, 6], "slip": 0.1}),
            0.5,
        ),
        (
            json!({"rows": 1, "cols": 4, "walls": [], "start": [0, 0], "goal": [0, 3]}),
            0.0,
        ),
    ];
    let theirs = run_python(Q_STAR_SCRIPT, &json!(layouts));
    for ((kwargs, gamma), theirs) in layouts.iter().zip(theirs.as_array().unwrap()) {
        let int = |k: &str, d: i64| kwargs.get(k).and_then(Json::as_i64).unwrap_or(d);
        let cells = |k: &str, d: Json| -> Vec<Vec<i64>> {
            serde_json::from_value(kwargs.get(k).cloned().unwrap_or(d)).unwrap()
        };
        let list = |k: &str, d: Json| -> Vec<i64> {
            serde_json::from_value(kwargs.get(k).cloned().unwrap_or(d)).unwrap()
        };
        let default_walls: Vec<[i64; 2]> = (0..7)
            .map(|r| [r, 3])
            .chain((3..10).map(|r| [r, 6]))
            .collect();
        let env = GridWorld::new(
            int("rows", 10),
            int("cols", 10),
            &cells("walls", json!(default_walls)),
            &list("start", json!([0, 0])),
            &list("goal", json!([9, 9])),
            kwargs.get("slip").and_then(Json::as_f64).unwrap_or(0.0),
        )
        .unwrap();
        let ours = env.q_star(*gamma).unwrap();
        let q_theirs: Vec<f64> = theirs["q"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .collect();
        let q_ours = ours.q.to_f64();
        assert_eq!(q_ours.len(), q_theirs.len(), "{kwargs}");
        for (a, b) in q_ours.iter().zip(&q_theirs) {
            assert!(
                (a - b).abs() < 1e-9,
                "{kwargs} gamma {gamma}: Q* {a} vs {b}"
            );
        }
        assert!(q_ours.iter().any(|&q| q > 0.0) || *gamma == 0.0);
        let flat_i = |v: &Json| -> Vec<i64> {
            v.as_array()
                .unwrap()
                .iter()
                .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_i64().unwrap()))
                .collect()
        };
        let flat_f = |v: &Json| -> Vec<f32> {
            v.as_array()
                .unwrap()
                .iter()
                .flat_map(|r| {
                    r.as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap() as f32)
                })
                .collect()
        };
        assert_eq!(ours.cells.to_i64(), flat_i(&theirs["cells"]), "{kwargs}");
        assert_eq!(
            ours.observations.to_f32(),
            flat_f(&theirs["observations"]),
            "{kwargs}"
        );
        let terminal: Vec<bool> = serde_json::from_value(theirs["terminal"].clone()).unwrap();
        assert_eq!(ours.terminal, terminal, "{kwargs}");
    }
}
