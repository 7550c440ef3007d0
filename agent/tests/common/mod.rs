//! Helpers shared by the `agent` binary's end-to-end tests: `cli.rs` (the
//! fast tier) and `learning.rs` (the learning tier). Each test target uses
//! its own subset.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

use serde_json::Value;
use tempfile::TempDir;

pub use e2e::process_running;

/// `--set A` for each assignment `A`.
pub fn sets<'a>(assignments: &'a [&'a str]) -> impl Iterator<Item = &'a str> {
    assignments.iter().flat_map(|a| ["--set", a])
}

pub fn agent() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_agent"));
    c.env("RUST_LOG", "info");
    c
}

/// A fresh directory for one test, removed when the guard drops: at the end
/// of the test, and also while unwinding from a failed assertion.
pub fn temp_dir(name: &str) -> TempDir {
    tempfile::Builder::new()
        .prefix(&format!("agent-cli-{name}-"))
        .tempdir()
        .expect("create a temporary directory")
}

pub fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("run the agent");
    assert!(
        out.status.success(),
        "agent failed ({}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// The pid the agent logged for the env-server it started.
pub fn server_pid_from_log(stderr: &[u8]) -> u32 {
    let text = String::from_utf8_lossy(stderr);
    let line = text
        .lines()
        .find(|l| l.contains("env-server started"))
        .unwrap_or_else(|| panic!("no server start in the log:\n{text}"));
    line.split("pid=").nth(1).unwrap().trim().parse().unwrap()
}

pub fn wait_gone(pid: u32, limit: Duration) {
    let deadline = Instant::now() + limit;
    while process_running(pid) {
        if Instant::now() > deadline {
            let _ = Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status();
            panic!("env-server {pid} outlived the agent");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Waits up to 60 s for `ready` and the run's `env-server.pid`, and returns
/// that pid; panics with `late` on timeout, or if the agent exits first.
pub fn server_pid_when(run: &Path, child: &mut Child, late: &str, ready: impl Fn() -> bool) -> u32 {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let (true, Ok(text)) = (ready(), std::fs::read_to_string(run.join("env-server.pid"))) {
            return text.lines().next().unwrap().parse().unwrap();
        }
        assert!(Instant::now() < deadline, "{late} within 60 s");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the agent exited early"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

pub fn metrics(run: &Path) -> Vec<Value> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

pub fn of_kind<'a>(lines: &'a [Value], kind: &str) -> Vec<&'a Value> {
    lines.iter().filter(|v| v["kind"] == kind).collect()
}

pub fn latest_checkpoint(run: &Path) -> Option<PathBuf> {
    let name = std::fs::read_to_string(run.join("checkpoints/latest")).ok()?;
    Some(run.join("checkpoints").join(name.trim()))
}

pub fn state(checkpoint: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(checkpoint.join("state.json")).unwrap()).unwrap()
}

/// `agent train --resume RUN --steps TO`: it must succeed, stop the
/// env-server it started, and leave its latest checkpoint at step `to`;
/// returns its output and that checkpoint's state.
pub fn resume(run: &Path, to: u64) -> (Output, Value) {
    let out = run_ok(
        agent()
            .args(["train", "--resume"])
            .arg(run)
            .args(["--steps", &to.to_string()]),
    );
    wait_gone(server_pid_from_log(&out.stderr), Duration::from_secs(2));
    let after = state(&latest_checkpoint(run).expect("a latest checkpoint"));
    assert_eq!(after["step"].as_u64(), Some(to), "resumed to {to}: {after}");
    (out, after)
}

/// What [`train_resume_eval`] saw.
pub struct Trained {
    /// `train`'s output.
    pub train: Output,
    /// The run's metrics lines, and its latest checkpoint's state, when
    /// `train` had exited (before any resume).
    pub trained_metrics: Vec<Value>,
    pub trained_state: Value,
    /// The latest checkpoint's state after the resume, when there was one.
    pub resumed_state: Option<Value>,
    /// `eval`'s output, and its JSON summary (the last line of its stdout).
    pub eval: Output,
    pub summary: Value,
}

/// What a user does with a run: `train` (a full `agent train ... --run-dir
/// RUN` command, whose agent starts its own env-server); with `resume_to`,
/// [`resume`] to that step; then `agent eval --json --checkpoint RUN EVAL`.
/// Every command must succeed, and the env-server each started must be gone
/// once it has exited.
pub fn train_resume_eval<I>(
    run: &Path,
    train: &mut Command,
    resume_to: Option<u64>,
    eval: I,
) -> Trained
where
    I: IntoIterator,
    I::Item: AsRef<OsStr>,
{
    let train = run_ok(train);
    wait_gone(server_pid_from_log(&train.stderr), Duration::from_secs(2));
    let trained_metrics = metrics(run);
    let trained_state = state(&latest_checkpoint(run).expect("a latest checkpoint"));
    let resumed_state = resume_to.map(|to| resume(run, to).1);
    let eval = run_ok(
        agent()
            .args(["eval", "--json", "--checkpoint"])
            .arg(run)
            .args(eval),
    );
    wait_gone(server_pid_from_log(&eval.stderr), Duration::from_secs(2));
    let stdout = String::from_utf8_lossy(&eval.stdout);
    let summary = serde_json::from_str(stdout.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("no JSON summary last ({e}):\n{stdout}"));
    Trained {
        train,
        trained_metrics,
        trained_state,
        resumed_state,
        eval,
        summary,
    }
}
