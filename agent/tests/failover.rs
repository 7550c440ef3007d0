//! Training through a lost env-server: real servers, killed by pid (and a
//! worker process of one), while `agent train` runs against them.

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use common::*;
use protocol::local::LocalServer;
use serde_json::Value;

/// CartPole DQN, small and quick; the runs are long enough to outlast a kill.
const FAST: &[&str] = &[
    "learning_starts=100",
    "train_freq=4",
    "gradient_steps=1",
    "hidden=[32, 32]",
    "eval_interval=0",
    "eval_episodes=2",
    "checkpoint_interval=0",
    "log_interval=100",
];

fn server() -> LocalServer {
    LocalServer::builder()
        .arg("--log-level")
        .arg("warning")
        .start()
        .expect("start an env-server")
}

/// `agent train` on `servers` with `extra` settings, its stderr in `log`.
fn spawn_train(run: &Path, log: &Path, servers: &[&str], steps: u64, extra: &[&str]) -> Child {
    let mut cmd = agent();
    cmd.args(["train", "--algo", "dqn", "--steps", &steps.to_string()]);
    for url in servers {
        cmd.args(["--env-url", url]);
    }
    cmd.arg("--run-dir")
        .arg(run)
        .args(sets(FAST))
        .args(sets(extra))
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// Waits (up to 120 s: it only bounds the wait) until `ready`, panicking if
/// the agent exits first.
fn wait_until(child: &mut Child, log: &Path, what: &str, ready: impl Fn() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while !ready() {
        assert!(Instant::now() < deadline, "{what}: not within 120 s");
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the agent exited ({status}) before {what}:\n{}", read(log));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The first interval line: the run is training.
fn training(run: &Path) -> bool {
    read(&run.join("metrics.jsonl")).contains(r#""kind":"interval""#)
}

fn finish(child: &mut Child) -> ExitStatus {
    child.wait().unwrap()
}

fn assert_success(status: ExitStatus, log: &Path) {
    assert!(status.success(), "agent failed ({status}):\n{}", read(log));
}

/// The `"kind": "server"` records with `event`.
fn server_events<'a>(lines: &'a [Value], event: &str) -> Vec<&'a Value> {
    of_kind(lines, "server")
        .into_iter()
        .filter(|v| v["event"] == event)
        .collect()
}

/// Episodes are numbered 1, 2, ... once each, and their lengths with the
/// steps of the episodes still running add up to the run's steps: no
/// transition counted twice, none lost. Returns the interrupted episodes.
fn check_episodes<'a>(lines: &'a [Value], log: &Path, run: &Path) -> Vec<&'a Value> {
    let episodes = of_kind(lines, "episode");
    let numbers: Vec<u64> = episodes
        .iter()
        .map(|e| e["episode"].as_u64().unwrap())
        .collect();
    assert_eq!(numbers, (1..=numbers.len() as u64).collect::<Vec<_>>());
    let lengths: u64 = episodes.iter().map(|e| e["length"].as_u64().unwrap()).sum();
    let text = read(log);
    let running: u64 = text
        .split("running_steps=")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .unwrap_or_else(|| panic!("no summary in the log:\n{text}"))
        .parse()
        .unwrap();
    let steps = state(&latest_checkpoint(run).unwrap())["step"]
        .as_u64()
        .unwrap();
    assert_eq!(lengths + running, steps, "episode lengths + running steps");
    let interrupted: Vec<_> = episodes
        .into_iter()
        .filter(|e| e.get("interrupted").is_some())
        .collect();
    for e in &interrupted {
        assert_eq!(e["interrupted"], "lost_server", "{e}");
        assert_eq!(
            (&e["truncated"], &e["terminated"]),
            (&Value::Bool(true), &Value::Bool(false))
        );
        assert!(e["length"].as_u64().unwrap() > 0, "{e}");
    }
    interrupted
}

/// Each actor lost in `event` had its episode cut there as truncated, or
/// had none under way: its episode had just ended (its next-step autoreset
/// was due or done). Steps count every actor's stored transitions, so a
/// cut record comes up to `actors` steps after the event, and an episode
/// that ended on either of the last two env steps up to `2 actors` before.
fn assert_each_lost_actor_cut(lines: &[Value], event: &Value, actors: u64) {
    let at = event["step"].as_u64().unwrap();
    let episodes = of_kind(lines, "episode");
    for actor in actors_of(event) {
        let mine: Vec<&&Value> = episodes.iter().filter(|e| e["actor"] == actor).collect();
        let step = |e: &Value| e["step"].as_u64().unwrap();
        let cut = mine
            .iter()
            .any(|e| e.get("interrupted").is_some() && (at..=at + actors).contains(&step(e)));
        let just_ended = mine
            .iter()
            .rev()
            .find(|e| step(e) <= at)
            .is_some_and(|e| step(e) + 2 * actors >= at);
        let last: Vec<_> = mine.iter().rev().take(3).collect();
        assert!(cut || just_ended, "actor {actor}, {event}: {last:?}");
    }
}

fn actors_of(event: &Value) -> Vec<u64> {
    event["actors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_u64().unwrap())
        .collect()
}

/// Two servers, four actors; server 1 (actors 2 and 3) is killed mid-run.
/// Its actors move to server 0, their episodes close as truncated, and the
/// run completes.
#[test]
fn a_killed_server_moves_its_actors_and_the_run_completes() {
    let mut servers = [server(), server()];
    let urls: Vec<String> = servers.iter().map(|s| s.url().to_owned()).collect();
    let dir = temp_dir("failover-kill");
    let (run, log) = (dir.path().join("run"), dir.path().join("agent.log"));
    let refs: Vec<&str> = urls.iter().map(String::as_str).collect();
    let mut child = spawn_train(&run, &log, &refs, 1500, &["actors=4", "server_retry_s=60"]);
    wait_until(&mut child, &log, "training", || training(&run));
    servers[1].kill().unwrap();
    assert_success(finish(&mut child), &log);

    let lines = metrics(&run);
    let lost = server_events(&lines, "lost");
    assert_eq!(lost.len(), 1, "{lost:?}");
    assert_eq!(
        (&lost[0]["server"], &lost[0]["loss"]),
        (&Value::from(urls[1].clone()), &Value::from("unreachable"))
    );
    assert_eq!(actors_of(lost[0]), [2, 3]);
    let moved = server_events(&lines, "recreated");
    assert_eq!(moved.len(), 1, "{moved:?}");
    assert_eq!(moved[0]["server"], urls[0].as_str());
    assert_eq!(moved[0]["from"], urls[1].as_str());
    assert_eq!(moved[0]["moved"], true);
    assert_eq!(actors_of(moved[0]), [2, 3]);
    assert!(server_events(&lines, "gave_up").is_empty());

    for e in check_episodes(&lines, &log, &run) {
        assert!([2, 3].contains(&e["actor"].as_u64().unwrap()), "{e}");
        assert_eq!(e["server"], urls[1].as_str());
    }
    assert_each_lost_actor_cut(&lines, lost[0], 4);
    // The moved actors go on: episodes of theirs end after the loss.
    let lost_at = lost[0]["step"].as_u64().unwrap();
    for actor in [2, 3] {
        assert!(
            of_kind(&lines, "episode")
                .iter()
                .any(|e| e["actor"] == actor
                    && e["step"].as_u64().unwrap() > lost_at
                    && e.get("interrupted").is_none()),
            "actor {actor} ended no episode after the loss"
        );
    }
    let log_text = read(&log);
    assert!(log_text.contains("lost actors 2..4"), "{log_text}");
}

/// One server, killed and started again on its port while the run waits:
/// the actors (and the evaluation env) are made there again.
#[test]
fn a_server_that_comes_back_on_its_port_is_used_again() {
    let mut first = server();
    let url = first.url().to_owned();
    let port: u16 = url.rsplit(':').next().unwrap().parse().unwrap();
    let dir = temp_dir("failover-back");
    let (run, log) = (dir.path().join("run"), dir.path().join("agent.log"));
    let mut child = spawn_train(
        &run,
        &log,
        &[&url],
        1500,
        &["actors=2", "server_retry_s=120", "eval_interval=1000"],
    );
    wait_until(&mut child, &log, "training", || training(&run));
    first.kill().unwrap();
    // The run notices, and waits.
    wait_until(&mut child, &log, "the loss", || {
        read(&log).contains("lost actors 0..2")
    });
    let _second = LocalServer::builder()
        .arg("--log-level")
        .arg("warning")
        .port(port)
        .start()
        .expect("start the server again on its port");
    assert_success(finish(&mut child), &log);

    let lines = metrics(&run);
    let lost = server_events(&lines, "lost");
    assert!(!lost.is_empty(), "no lost record");
    assert_eq!(lost[0]["loss"], "unreachable");
    assert_eq!(actors_of(lost[0]), [0, 1]);
    let recovered = server_events(&lines, "recovered");
    assert_eq!(recovered.len(), 1, "{recovered:?}");
    assert_eq!(recovered[0]["server"], url.as_str());
    let recreated = server_events(&lines, "recreated");
    assert!(recreated
        .iter()
        .all(|e| e["server"] == url.as_str() && e["moved"] == false));
    assert!(recreated.iter().any(|e| e["role"] == "actors"));
    // The evaluation env was lost with the server: it was made again for
    // the evaluations (the restarted server no longer knew it).
    assert!(
        recreated.iter().any(|e| e["role"] == "evaluation"),
        "{recreated:?}"
    );
    assert_eq!(of_kind(&lines, "eval").len(), 2, "at 1,000 and at the end");
    check_episodes(&lines, &log, &run);
}

/// One server that never comes back: the run gives up after
/// `server_retry_s`, saves a checkpoint and exits non-zero naming the server.
#[test]
fn a_server_that_never_comes_back_ends_the_run_with_a_checkpoint() {
    let mut only = server();
    let url = only.url().to_owned();
    let dir = temp_dir("failover-gone");
    let (run, log) = (dir.path().join("run"), dir.path().join("agent.log"));
    let mut child = spawn_train(
        &run,
        &log,
        &[&url],
        100_000,
        &["actors=2", "server_retry_s=3"],
    );
    wait_until(&mut child, &log, "training", || training(&run));
    assert!(latest_checkpoint(&run).is_none(), "checkpoint_interval = 0");
    only.kill().unwrap();
    let status = finish(&mut child);
    assert!(!status.success(), "the run went on without a server");
    let text = read(&log);
    assert!(
        text.contains(&format!("gave up on env-server {url}")),
        "{text}"
    );
    assert!(text.contains("its checkpoint is saved"), "{text}");

    let checkpoint = latest_checkpoint(&run).expect("a checkpoint after giving up");
    let step = state(&checkpoint)["step"].as_u64().unwrap();
    assert!((100..100_000).contains(&step), "{step}");
    let lines = metrics(&run);
    let gave_up = server_events(&lines, "gave_up");
    assert_eq!(gave_up.len(), 1, "{gave_up:?}");
    assert_eq!(gave_up[0]["server"], url.as_str());
    assert!(gave_up[0]["after_s"].as_f64().unwrap() >= 3.0);
    assert_eq!(gave_up[0]["step"].as_u64(), Some(step));
}

/// A server process's running descendants two levels down or more: the
/// async vector instances' workers (the forkserver's children).
fn workers(server: u32) -> BTreeSet<u32> {
    let parents: Vec<(u32, u32)> = std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| {
            let pid: u32 = e.ok()?.file_name().to_str()?.parse().ok()?;
            let stat = std::fs::read_to_string(PathBuf::from(format!("/proc/{pid}/stat"))).ok()?;
            let ppid = stat
                .rsplit_once(')')?
                .1
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()?;
            Some((pid, ppid))
        })
        .collect();
    let children = |of: &BTreeSet<u32>| -> BTreeSet<u32> {
        parents
            .iter()
            .filter(|(_, pp)| of.contains(pp))
            .map(|(p, _)| *p)
            .collect()
    };
    let mut found = BTreeSet::new();
    let mut level = children(&children(&BTreeSet::from([server])));
    while !level.is_empty() {
        found.extend(&level);
        level = children(&level);
    }
    found.retain(|&p| process_running(p));
    found
}

/// Async vectorization: a worker process of the actors' instance is
/// killed; the instance is made again on the same server and the run
/// completes.
#[test]
fn a_dead_worker_process_is_recovered() {
    let only = server();
    let url = only.url().to_owned();
    let dir = temp_dir("failover-worker");
    let (run, log) = (dir.path().join("run"), dir.path().join("agent.log"));
    let mut child = spawn_train(
        &run,
        &log,
        &[&url],
        2000,
        &["actors=2", "vectorization=\"async\"", "server_retry_s=60"],
    );
    wait_until(&mut child, &log, "training", || training(&run));
    let before = workers(only.pid());
    assert_eq!(before.len(), 2, "one worker per actor: {before:?}");
    let victim = *before.iter().next().unwrap();
    let killed = std::process::Command::new("kill")
        .args(["-KILL", &victim.to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    assert_success(finish(&mut child), &log);

    let lines = metrics(&run);
    let lost = server_events(&lines, "lost");
    assert_eq!(lost.len(), 1, "{lost:?}");
    assert_eq!(lost[0]["loss"], "instance_gone");
    assert!(
        lost[0]["error"].as_str().unwrap().contains("worker_died"),
        "{}",
        lost[0]
    );
    let recreated = server_events(&lines, "recreated");
    assert_eq!(recreated.len(), 1, "{recreated:?}");
    assert_eq!(
        (&recreated[0]["server"], &recreated[0]["moved"]),
        (&Value::from(url.clone()), &Value::Bool(false))
    );
    assert!(
        server_events(&lines, "recovered").is_empty(),
        "the server never went away"
    );
    check_episodes(&lines, &log, &run);
    assert_each_lost_actor_cut(&lines, lost[0], 2);
    // The broken instance's other worker went with it, and the new
    // instance's with the run.
    let deadline = Instant::now() + Duration::from_secs(30);
    while !workers(only.pid()).is_empty() {
        assert!(
            Instant::now() < deadline,
            "workers left: {:?}",
            workers(only.pid())
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
