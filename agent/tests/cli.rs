//! The `agent` binary end to end, against the real Python env-server and
//! the real learner: every run is a few hundred steps (the fast tier; the
//! runs that must learn are in `learning.rs`).

mod common;

use std::ffi::OsStr;
use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use agent::run::config::TrainConfig;
use common::*;
use serde_json::Value;

/// Small, fast settings for CartPole: learning after 100 steps, a small net.
const FAST: &[&str] = &[
    "learning_starts=100",
    "train_freq=4",
    "gradient_steps=1",
    "hidden=[32, 32]",
    "eval_interval=300",
    "eval_episodes=2",
    "checkpoint_interval=200",
    "log_interval=100",
];

#[test]
fn train_writes_every_artefact_and_eval_reads_them() {
    let dir = temp_dir("train");
    let run = dir.path().join("run");
    // eval: greedy episodes from the run's best checkpoint, JSON last.
    let frames = dir.path().join("frames");
    let trained = train_resume_eval(
        &run,
        agent()
            .args([
                "train",
                "--algo",
                "bt-dqn",
                "--env",
                "CartPole-v1",
                "--steps",
                "600",
            ])
            .args(["--actors", "2", "--seed", "3", "--run-dir"])
            .arg(&run)
            .args(sets(FAST)),
        None,
        [
            OsStr::new("--episodes"),
            "2".as_ref(),
            "--frames".as_ref(),
            frames.as_os_str(),
        ],
    );
    assert!(!run.join("env-server.pid").exists());

    let config =
        TrainConfig::from_toml(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(
        (config.total_steps, config.actors, config.seed),
        (600, 2, 3)
    );
    assert_eq!(config.dqn.hidden, vec![32, 32]);

    let lines = metrics(&run);
    let episodes = of_kind(&lines, "episode");
    assert!(episodes.len() >= 5, "{} episodes", episodes.len());
    for e in &episodes {
        // CartPole pays 1 per step: an autoreset step stored as a transition
        // would make an episode one step longer than its return.
        assert_eq!(e["length"].as_f64(), e["return"].as_f64(), "{e}");
        assert!(e["terminated"].as_bool().unwrap() || e["truncated"].as_bool().unwrap());
    }
    let actors: std::collections::BTreeSet<_> = episodes
        .iter()
        .map(|e| e["actor"].as_u64().unwrap())
        .collect();
    assert_eq!(actors.into_iter().collect::<Vec<_>>(), vec![0, 1]);
    let intervals = of_kind(&lines, "interval");
    assert!(intervals.len() >= 5);
    let last = intervals.last().unwrap();
    for key in [
        "loss",
        "mean_q",
        "epsilon",
        "updates_per_s",
        "env_steps_per_s",
    ] {
        assert!(
            last[key].as_f64().is_some_and(f64::is_finite),
            "{key} in {last}"
        );
    }
    assert!(last["updates"].as_u64().unwrap() > 0);
    let evals = of_kind(&lines, "eval");
    assert_eq!(evals.len(), 2, "at 300 and at the end");
    assert!(evals[1]["mean_return"].as_f64().unwrap() >= 8.0);

    let latest = latest_checkpoint(&run).expect("a latest checkpoint");
    for f in ["dqn.safetensors", "state.json", "config.toml"] {
        assert!(latest.join(f).exists(), "{f}");
        assert!(run.join("checkpoints/best").join(f).exists(), "best {f}");
    }
    let done = &trained.trained_state;
    assert!(done["step"].as_u64().unwrap() >= 600);
    // train_freq counts vector steps: one update per 4 steps of both actors,
    // i.e. per 8 transitions, from step 100 to 600 (per 4 would be ~125).
    let updates = done["updates"].as_u64().unwrap();
    assert!((58..=68).contains(&updates), "{updates} updates");
    let png = std::fs::read(run.join("learning_curve.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    let summary = &trained.summary;
    let mean = summary["mean_return"].as_f64().unwrap();
    let returns: Vec<f64> = summary["returns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_f64().unwrap())
        .collect();
    assert_eq!(returns.len(), 2);
    assert!((mean - (returns[0] + returns[1]) / 2.0).abs() < 1e-9);
    let n_frames = std::fs::read_dir(&frames).unwrap().count();
    // One frame per observation of episode 0: its length plus the first.
    assert_eq!(n_frames as f64, returns[0] + 1.0);
}

#[test]
fn presets_lists_the_paper_presets() {
    let out = run_ok(agent().arg("presets"));
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "[preset.grid-world]",
        "[preset.classic-control]",
        "gamma = 0.9\n",
        "total_episodes = 7000",
        "total_episodes = 3000",
        "lr = 1e-4",
        "[defaults.\"CartPole-v1\"]",
        "[preset.robot-2d]",
        "[preset.dm-control]",
        "actor_hidden = [40, 30]",
        "batch_size = 100",
        "[defaults.\"Pendulum-v1\"]",
        "policy_delay = 2",
    ] {
        assert!(text.contains(needle), "{needle:?} missing from:\n{text}");
    }
}

/// `--version` names the commit the binary was built from (`build.rs`). In
/// a git checkout (CI's clone included) it must be HEAD's, and a `git` that
/// cannot answer fails the test; only a source tree without `.git` (an
/// unpacked tarball) skips the comparison, and says so on stderr.
#[test]
fn version_names_the_commit() {
    let out = run_ok(agent().arg("--version"));
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let prefix = format!("agent {} (commit ", env!("CARGO_PKG_VERSION"));
    let commit = text
        .strip_prefix(&prefix)
        .and_then(|t| t.strip_suffix(')'))
        .unwrap_or_else(|| panic!("{text:?}"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    if !root.join(".git").exists() {
        // Straight to stderr: the test harness would swallow an eprintln!.
        let _ = writeln!(
            std::io::stderr(),
            "version_names_the_commit: {} has no .git (not a git checkout): \
             the binary says commit {commit:?}, not compared with HEAD",
            root.display()
        );
        return;
    }
    let head = Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .current_dir(root)
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "{} is a git checkout, but git does not run: {e}",
                root.display()
            )
        });
    assert!(
        head.status.success(),
        "git rev-parse HEAD failed in {}: {}",
        root.display(),
        String::from_utf8_lossy(&head.stderr)
    );
    let head = String::from_utf8_lossy(&head.stdout).trim().to_string();
    assert!(
        commit == head || commit == format!("{head}+changes"),
        "{commit:?} vs HEAD {head:?}"
    );
}

/// Every flag of every subcommand's `--help` has a description.
#[test]
fn help_explains_every_flag() {
    for sub in ["train", "eval", "presets"] {
        let out = run_ok(agent().args([sub, "--help"]));
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let lines: Vec<&str> = text.lines().collect();
        let mut flags = 0;
        for (i, line) in lines.iter().enumerate() {
            let trimmed = line.trim_start();
            // `--long` or `-s, --long`; not the `- value: ...` lines of an enum.
            let is_flag = trimmed.starts_with("--")
                || (trimmed.starts_with('-') && trimmed.as_bytes().get(2) == Some(&b','));
            if !is_flag {
                continue;
            }
            flags += 1;
            let same_line = trimmed
                .split_once("  ")
                .map(|(_, d)| d.trim())
                .unwrap_or("");
            let next = lines.get(i + 1).map(|l| l.trim()).unwrap_or("");
            let described = !same_line.is_empty() || (!next.is_empty() && !next.starts_with('-'));
            assert!(
                described,
                "`agent {sub} --help`: {trimmed:?} has no description\n{text}"
            );
        }
        assert!(flags >= 1, "{sub}");
        if sub == "train" {
            for flag in [
                "--algo",
                "--env",
                "--steps",
                "--seed",
                "--actors",
                "--preset",
                "--config",
                "--run-dir",
                "--resume",
                "--env-url",
                "--set",
                "--double-dqn",
                "--obs-norm",
                "--observation",
            ] {
                assert!(text.contains(flag), "train --help lacks {flag}");
            }
        }
    }
}

/// SIGKILL of the agent: the server goes too; `--resume` then continues from
/// the last checkpoint, with the step and episode counters running on.
#[test]
fn kill_9_then_resume_continues() {
    let dir = temp_dir("resume");
    let run = dir.path().join("run");
    let mut child: Child = agent()
        .args([
            "train",
            "--algo",
            "bt-per-dqn",
            "--double-dqn",
            "--steps",
            "1000000",
        ])
        .arg("--run-dir")
        .arg(&run)
        .args(sets(FAST))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = server_pid_when(&run, &mut child, "no checkpoint", || {
        latest_checkpoint(&run).is_some_and(|c| c.join("state.json").exists())
    });
    child.kill().unwrap();
    child.wait().unwrap();
    wait_gone(pid, Duration::from_secs(10));

    let saved = state(&latest_checkpoint(&run).unwrap());
    let (step, episodes) = (
        saved["step"].as_u64().unwrap(),
        saved["episodes"].as_u64().unwrap(),
    );
    assert!(step >= 200);
    let target = step + 300;
    let (_, after) = resume(&run, target);
    assert!(after["episodes"].as_u64().unwrap() > episodes);
    assert!(after["updates"].as_u64().unwrap() > saved["updates"].as_u64().unwrap());

    // The metrics run on without repeating the lost interval.
    let lines = metrics(&run);
    let numbers: Vec<u64> = of_kind(&lines, "episode")
        .iter()
        .map(|e| e["episode"].as_u64().unwrap())
        .collect();
    assert!(numbers.windows(2).all(|w| w[1] == w[0] + 1), "{numbers:?}");
    assert!(numbers.contains(&(episodes + 1)));
    let steps: Vec<u64> = lines.iter().map(|v| v["step"].as_u64().unwrap()).collect();
    assert!(
        steps.windows(2).all(|w| w[0] <= w[1]),
        "steps go back: {steps:?}"
    );
    assert_eq!(steps.last(), Some(&target));
    let config =
        TrainConfig::from_toml(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(config.total_steps, target);
}

/// With `checkpoint_buffer`, a killed run's checkpoint holds its replay
/// buffer, and the resumed run restores it and learns at once: 100 steps
/// after the checkpoint it has made its 25 updates (one per 4 steps), where
/// the same run resumed without the buffer file is still refilling it.
#[test]
fn kill_9_then_resume_with_the_buffer_learns_at_once() {
    let dir = temp_dir("resume-buffer");
    let run = dir.path().join("run");
    let log = std::fs::File::create(dir.path().join("train.log")).unwrap();
    let mut child: Child = agent()
        .args(["train", "--algo", "bt-per-dqn", "--steps", "1000000"])
        .arg("--run-dir")
        .arg(&run)
        .args(sets(FAST))
        .args(["--set", "checkpoint_buffer=true"])
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap();
    let pid = server_pid_when(&run, &mut child, "no checkpoint with a buffer", || {
        latest_checkpoint(&run).is_some_and(|c| c.join("state.json").exists())
    });
    child.kill().unwrap();
    child.wait().unwrap();
    wait_gone(pid, Duration::from_secs(10));
    let checkpoint = latest_checkpoint(&run).unwrap();
    assert!(checkpoint.join("replay.safetensors").exists());
    let log = std::fs::read_to_string(dir.path().join("train.log")).unwrap();
    assert!(log.contains("replay buffer: "), "{log}");
    let saved = state(&checkpoint);
    let step = saved["step"].as_u64().unwrap();
    let updates = saved["updates"].as_u64().unwrap();
    assert!(step >= 200);

    let refill = dir.path().join("refill");
    let copied = Command::new("cp")
        .arg("-a")
        .arg(&run)
        .arg(&refill)
        .status()
        .unwrap();
    assert!(copied.success());
    let copy = latest_checkpoint(&refill).unwrap();
    std::fs::remove_file(copy.join("replay.safetensors")).unwrap();

    let (out, after) = resume(&run, step + 100);
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(
        text.contains(&format!("replay buffer restored: {step} transitions")),
        "{text}"
    );
    assert_eq!(after["updates"].as_u64().unwrap(), updates + 25, "{text}");
    let (out, after) = resume(&refill, step + 100);
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(!text.contains("restored"), "{text}");
    assert!(after["updates"].as_u64().unwrap() <= updates + 1, "{text}");
}

/// Ctrl-C (SIGINT to the agent alone): exit 130, and the server is stopped.
#[test]
fn sigint_stops_the_server() {
    let dir = temp_dir("sigint");
    let run = dir.path().join("run");
    let mut child = agent()
        .args(["train", "--steps", "1000000", "--run-dir"])
        .arg(&run)
        .args(sets(FAST))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = server_pid_when(&run, &mut child, "the run did not start", || {
        std::fs::read_to_string(run.join("metrics.jsonl")).is_ok_and(|s| !s.is_empty())
    });
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130));
    assert!(
        !process_running(pid),
        "server {pid} still runs after the agent exited"
    );
}

#[test]
fn grid_world_logs_the_four_q_error_classes() {
    let dir = temp_dir("grid");
    let run = dir.path().join("run");
    let file = dir.path().join("overrides.toml");
    std::fs::write(
        &file,
        "gamma = 0.8\nlog_interval = 50\n[backtrack]\nrho = 0.3\n",
    )
    .unwrap();
    run_ok(
        agent()
            .args([
                "train",
                "--algo",
                "dqn",
                "--preset",
                "grid-world",
                "--steps",
                "400",
            ])
            .arg("--config")
            .arg(&file)
            .arg("--run-dir")
            .arg(&run)
            .args(["--set", "learning_starts=100", "--set", "log_interval=100"])
            .args(["--set", "hidden=[32, 32]", "--set", "eval_episodes=1"]),
    );
    // Precedence: preset < config file < flags and --set.
    let config =
        TrainConfig::from_toml(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(config.env_id, "RobotGridWorld-v0");
    assert_eq!((config.total_episodes, config.total_steps), (7000, 400));
    assert_eq!(
        (config.td.gamma, config.backtrack.rho, config.log_interval),
        (0.8, 0.3, 100)
    );
    let lines = metrics(&run);
    let intervals = of_kind(&lines, "interval");
    assert_eq!(intervals.len(), 4);
    for v in intervals {
        let q = v["q_error"]
            .as_object()
            .unwrap_or_else(|| panic!("no q_error in {v}"));
        let keys: Vec<&str> = q.keys().map(String::as_str).collect();
        assert_eq!(keys, ["up", "down", "left", "right"]);
        assert!(q
            .values()
            .all(|e| e.as_f64().is_some_and(|e| e.is_finite() && e >= 0.0)));
    }
}

/// With `--env-url`s the agent starts no server of its own and spreads the
/// actors over the given ones.
#[test]
fn remote_servers_share_the_actors() {
    let servers: Vec<_> = (0..2)
        .map(|_| {
            protocol::local::LocalServer::builder()
                .arg("--log-level")
                .arg("warning")
                .start()
                .unwrap()
        })
        .collect();
    let dir = temp_dir("remote");
    let run = dir.path().join("run");
    let out = run_ok(
        agent()
            .args([
                "train",
                "--algo",
                "per-dqn",
                "--steps",
                "300",
                "--actors",
                "3",
                "--obs-norm",
            ])
            .args(["--env-url", servers[0].url(), "--env-url", servers[1].url()])
            .arg("--run-dir")
            .arg(&run)
            .args(sets(FAST)),
    );
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(!log.contains("env-server started"), "{log}");
    assert!(log.contains("servers=2"), "{log}");
    let lines = metrics(&run);
    let actors: std::collections::BTreeSet<_> = of_kind(&lines, "episode")
        .iter()
        .map(|e| e["actor"].as_u64().unwrap())
        .collect();
    assert_eq!(actors.into_iter().collect::<Vec<_>>(), vec![0, 1, 2]);
    let norm = &state(&latest_checkpoint(&run).unwrap())["obs_norm"];
    assert!(norm["count"].as_f64().unwrap() >= 300.0, "{norm}");
    assert_eq!(norm["mean"].as_array().unwrap().len(), 4);
}

/// A server that closes instances idle for 1 s: the evaluation env, unused
/// from the start to step 8,000, is kept alive and evaluates twice. An
/// instance made once training runs, and never touched, is closed before
/// that first evaluation: without the keep-alive, so would the evaluation
/// env have been.
#[test]
fn the_evaluation_env_outlives_the_servers_idle_timeout() {
    let server = protocol::local::LocalServer::builder()
        .arg("--log-level")
        .arg("warning")
        .arg("--idle-timeout")
        .arg("1")
        .start()
        .unwrap();
    let client = server.client().unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let dir = temp_dir("idle");
    let run = dir.path().join("run");
    let log = dir.path().join("agent.log");
    let mut child = agent()
        .args(["train", "--algo", "dqn", "--steps", "8500"])
        .args(["--env-url", server.url(), "--run-dir"])
        .arg(&run)
        .args(sets(FAST))
        .args(["--set", "eval_interval=8000"])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let lines_so_far = || {
        std::fs::read_to_string(run.join("metrics.jsonl"))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str::<Value>(l).ok())
            .collect::<Vec<_>>()
    };
    // The deadlines only bound the waits: a loaded machine is only slower.
    let deadline = Instant::now() + Duration::from_secs(60);
    while lines_so_far().is_empty() {
        assert!(Instant::now() < deadline, "no metrics within 60 s");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the agent exited early"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let control = rt
        .block_on(client.create_instance(&protocol::CreateInstance::new("CartPole-v1")))
        .unwrap()
        .instance_id;
    let deadline = Instant::now() + Duration::from_secs(60);
    // Listing touches no instance.
    while rt
        .block_on(client.instances())
        .unwrap()
        .iter()
        .any(|i| i.instance_id == control)
    {
        assert!(
            Instant::now() < deadline,
            "the untouched instance was never closed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        of_kind(&lines_so_far(), "eval").is_empty(),
        "the first evaluation came before the server closed an untouched instance: \
         the run is too short to need the keep-alive"
    );
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "agent failed ({status}):\n{}",
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    let lines = metrics(&run);
    assert_eq!(of_kind(&lines, "eval").len(), 2, "at 8,000 and at the end");
}

#[test]
fn bad_config_is_an_error_with_context() {
    let out = agent()
        .args([
            "train",
            "--set",
            "gamma=1.5",
            "--run-dir",
            "/nonexistent/never",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("gamma"), "{err}");
    let dir = temp_dir("taken");
    std::fs::write(dir.path().join("config.toml"), "").unwrap();
    let out = agent()
        .args(["train", "--run-dir"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resume"));
    let out = agent()
        .args(["train", "--preset", "no-such"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("grid-world"));
}

/// Small settings for Pendulum-v1 (200-step episodes, all truncated).
const FAST_PENDULUM: &[&str] = &[
    "learning_starts=100",
    "actor_hidden=[32, 32]",
    "critic_hidden=[32, 32]",
    "batch_size=32",
    "eval_interval=400",
    "eval_episodes=1",
    "checkpoint_interval=200",
    "log_interval=100",
];

/// BT DDPG with two actors and OU noise on Pendulum-v1 writes every
/// artefact; `--resume` continues it; `eval` plays its actor.
#[test]
fn bt_ddpg_on_pendulum_writes_every_artefact_and_resumes() {
    let dir = temp_dir("ddpg");
    let run = dir.path().join("run");
    let trained = train_resume_eval(
        &run,
        agent()
            .args(["train", "--algo", "bt-ddpg", "--env", "Pendulum-v1"])
            .args(["--steps", "600", "--actors", "2", "--seed", "4"])
            .args(["--set", "noise=ou", "--set", "noise_sigma=0.3"])
            .args(["--set", "noise_sigma_final=0.1", "--run-dir"])
            .arg(&run)
            .args(sets(FAST_PENDULUM)),
        Some(1000),
        ["--episodes", "1"],
    );
    let config =
        TrainConfig::from_toml(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(config.algo().to_string(), "bt-ddpg");
    assert_eq!(
        (config.actor_critic.actor_hidden.clone(), config.batch_size),
        (vec![32, 32], 32)
    );

    // The first run's metrics, before the resume.
    let lines = &trained.trained_metrics;
    let episodes = of_kind(lines, "episode");
    // 600 steps over two actors: one 200-step episode each, ended by the time limit.
    assert_eq!(episodes.len(), 2, "{episodes:?}");
    for e in &episodes {
        assert_eq!(e["length"].as_u64(), Some(200), "{e}");
        assert_eq!(e["truncated"].as_bool(), Some(true));
        assert_eq!(e["terminated"].as_bool(), Some(false));
    }
    let intervals = of_kind(lines, "interval");
    assert_eq!(intervals.len(), 6);
    assert!(
        intervals[0]["noise_scale"].is_null(),
        "uniform actions before learning starts"
    );
    let last = intervals.last().unwrap();
    for key in ["loss", "critic_loss", "actor_loss", "mean_q", "noise_scale"] {
        assert!(
            last[key].as_f64().is_some_and(f64::is_finite),
            "{key} in {last}"
        );
    }
    // noise_sigma anneals from 0.3 to 0.1 over the run.
    let sigma = last["noise_scale"].as_f64().unwrap();
    assert!((0.1..0.3).contains(&sigma), "{sigma}");
    assert!(last["epsilon"].is_null());
    let evals = of_kind(lines, "eval");
    assert_eq!(evals.len(), 2, "at 400 and at the end");
    let latest = latest_checkpoint(&run).unwrap();
    for f in ["ddpg.safetensors", "state.json", "config.toml"] {
        assert!(latest.join(f).exists(), "{f}");
        assert!(run.join("checkpoints/best").join(f).exists(), "best {f}");
    }
    let png = std::fs::read(run.join("learning_curve.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    let summary = &trained.summary;
    let ret = summary["mean_return"].as_f64().unwrap();
    // Pendulum pays at most 0 and at least -16.3 per step.
    assert!((-16.3 * 200.0..=0.0).contains(&ret), "{ret}");
    // It has no notion of success: nothing is made up.
    assert!(summary["success_rate"].is_null(), "{summary}");
    assert!(evals.iter().all(|e| e.get("success_rate").is_none()));

    let (before, after) = (&trained.trained_state, trained.resumed_state.unwrap());
    assert!(after["updates"].as_u64() > before["updates"].as_u64());
    assert_eq!(of_kind(&metrics(&run), "episode").len(), 4);
}

/// A discrete learner on a Box env, or a continuous one on a Discrete
/// env, is refused with the env's action space in the message.
#[test]
fn algo_must_fit_the_action_space() {
    for (algo, env, space) in [
        ("td3", "CartPole-v1", "Discrete(2)"),
        ("bt-dqn", "Pendulum-v1", "Box(1,)"),
    ] {
        let dir = temp_dir(&format!("mismatch-{algo}"));
        let out = agent()
            .args(["train", "--algo", algo, "--env", env, "--steps", "10"])
            .arg("--run-dir")
            .arg(dir.path().join("run"))
            .output()
            .unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(algo) && err.contains(space), "{err}");
    }
}

#[test]
fn random_shift_needs_images() {
    let dir = temp_dir("shift-no-images");
    let out = agent()
        .args(["train", "--env", "Pendulum-v1", "--steps", "10"])
        .args(["--set", "random_shift=4", "--run-dir"])
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("random_shift needs image observations"),
        "{err}"
    );
}

/// Small settings for the grasp tasks from pixels (the robotic-grasping
/// preset's `both` observation, an RGB frame beside the gripper's 4-vector,
/// at 42 x 42 instead of the preset's 84 x 84): learning after 50 steps,
/// batch 8.
const PIXELS_FAST: &[&str] = &[
    "--preset",
    "robotic-grasping",
    "--batch-size",
    "8",
    "--learning-starts",
    "50",
];

/// The `--set`s of [`PIXELS_FAST`].
const PIXELS_SETS: &[&str] = &[
    "pixel_size=42",
    "train_freq=4",
    "eval_interval=150",
    "eval_episodes=1",
    "checkpoint_interval=100",
    "log_interval=50",
];

/// A pixel run's artefacts: config, metrics with episode, interval and
/// eval lines, the learner file in the latest checkpoint, the plot; the log
/// names the image and the buffer's memory.
fn check_pixel_run(run: &Path, stderr: &[u8], learner_file: &str) {
    let config =
        TrainConfig::from_toml(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(
        config.observation,
        agent::run::config::ObservationKind::Both
    );
    assert_eq!((config.pixel_size, config.frame_stack), (42, 1));
    let lines = metrics(run);
    for kind in ["episode", "interval", "eval"] {
        assert!(!of_kind(&lines, kind).is_empty(), "no {kind} lines");
    }
    // The grasp tasks report info["is_success"]: evaluation counts it.
    for e in of_kind(&lines, "eval") {
        let rate = e["success_rate"].as_f64();
        assert!(rate.is_some_and(|r| (0.0..=1.0).contains(&r)), "{e}");
    }
    let intervals = of_kind(&lines, "interval");
    assert!(
        intervals
            .iter()
            .any(|v| v["loss"].as_f64().is_some_and(f64::is_finite)),
        "no update was logged"
    );
    let ckpt = latest_checkpoint(run).expect("a latest checkpoint");
    assert!(ckpt.join(learner_file).exists());
    assert!(ckpt.join("state.json").exists());
    assert!(run.join("checkpoints/best").join(learner_file).exists());
    assert!(
        std::fs::metadata(run.join("learning_curve.png"))
            .unwrap()
            .len()
            > 1000
    );
    let log = String::from_utf8_lossy(stderr);
    assert!(log.contains("height: 42, width: 42, channels: 3"), "{log}");
    assert!(log.contains("GiB of observations"), "{log}");
}

/// The eval summary of a grasp run: a finite return and a success rate.
fn check_grasp_summary(summary: &Value) {
    assert!(
        summary["mean_return"].as_f64().is_some_and(f64::is_finite),
        "{summary}"
    );
    let rate = summary["success_rate"].as_f64();
    assert!(rate.is_some_and(|r| (0.0..=1.0).contains(&r)), "{summary}");
}

/// BT DQN from pixels on the discrete grasp task: a short run writes every
/// artefact, resumes, and evaluates (no learning is asserted: that takes
/// hours, docs/RESULTS.md).
#[test]
fn bt_dqn_from_pixels_trains_resumes_and_evaluates_on_the_discrete_grasp_task() {
    let dir = temp_dir("pixels-dqn");
    let run = dir.path().join("run");
    // Resume restores the conv net (BatchNorm statistics included) and goes on.
    let trained = train_resume_eval(
        &run,
        agent()
            .args([
                "train",
                "--env",
                "RobotGraspDiscrete-v0",
                "--algo",
                "bt-dqn",
            ])
            .args(["--steps", "200"])
            .args(PIXELS_FAST)
            .args(sets(PIXELS_SETS))
            .arg("--run-dir")
            .arg(&run),
        Some(250),
        ["--episodes", "1"],
    );
    check_pixel_run(&run, &trained.train.stderr, "dqn.safetensors");
    check_grasp_summary(&trained.summary);
}

/// BT DDPG from pixels, with random shifts, on the continuous grasp task: a
/// short run writes every artefact and evaluates (no learning is asserted).
#[test]
fn bt_ddpg_from_pixels_trains_and_evaluates_on_the_continuous_grasp_task() {
    let dir = temp_dir("pixels-ddpg");
    let run = dir.path().join("run");
    let trained = train_resume_eval(
        &run,
        agent()
            .args(["train", "--steps", "200"])
            .args(PIXELS_FAST)
            .args(sets(PIXELS_SETS))
            .args(["--set", "random_shift=4"])
            .arg("--run-dir")
            .arg(&run),
        None,
        ["--episodes", "1"],
    );
    let config =
        TrainConfig::from_toml(&std::fs::read_to_string(run.join("config.toml")).unwrap()).unwrap();
    assert_eq!(
        (
            config.env_id.as_str(),
            config.algo().to_string().as_str(),
            config.random_shift
        ),
        ("RobotGrasp-v0", "bt-ddpg", 4)
    );
    check_pixel_run(&run, &trained.train.stderr, "ddpg.safetensors");
    assert!(of_kind(&trained.trained_metrics, "interval")
        .iter()
        .any(|v| v["actor_loss"].as_f64().is_some_and(f64::is_finite)));
    check_grasp_summary(&trained.summary);
}
