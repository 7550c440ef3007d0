//! Where a run's wall time goes: the training loop times each part of an
//! iteration ([`Timings`]); the parts inside an update (the optimizer, the
//! target blend) and inside an env step (the HTTP round trip) are timed
//! where they happen, by [`span`] guards into a per-thread tally, because
//! the update runs on the learner's thread when acting overlaps learning.
//! Two `Instant::now()` calls a span: about 50 ns beside a millisecond update.

use std::cell::RefCell;
use std::time::{Duration, Instant};

use serde_json::{json, Map, Value};

/// A timed part of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Starting the run: the local env-server, the envs, the learner.
    Setup,
    /// Action selection: normalising observations, the acting forward pass
    /// (with overlap, also copying the new parameters to the acting copy).
    Act,
    /// The actors' env step: the HTTP round trips and decoding the answers.
    Env,
    /// Inside `Env`: from sending the requests to the parsed answers (the
    /// server's own time is part of it).
    EnvHttp,
    /// Pushing transitions into the replay buffer (episode records too).
    Store,
    /// Drawing a batch: sampling, gathering rows, normalising, augmenting.
    Sample,
    /// The learner's update: forward, backward, optimizer, target blend.
    Update,
    /// Inside `Update`: Adam's step.
    Optimizer,
    /// Inside `Update`: the target nets' blend or copy.
    Target,
    /// Writing TD errors back as priorities.
    Priorities,
    /// The main thread waiting for an overlapped round of updates to end.
    LearnerWait,
    /// Greedy evaluation episodes (their env steps included).
    Eval,
    /// Latest and best checkpoints.
    Checkpoint,
    /// Interval records, metrics and TensorBoard writes, the progress bar.
    Log,
    /// Redrawing the learning curve.
    Plot,
}

const PARTS: [Part; 15] = [
    Part::Setup,
    Part::Act,
    Part::Env,
    Part::EnvHttp,
    Part::Store,
    Part::Sample,
    Part::Update,
    Part::Optimizer,
    Part::Target,
    Part::Priorities,
    Part::LearnerWait,
    Part::Eval,
    Part::Checkpoint,
    Part::Log,
    Part::Plot,
];

impl Part {
    pub fn name(self) -> &'static str {
        match self {
            Part::Setup => "setup",
            Part::Act => "act",
            Part::Env => "env",
            Part::EnvHttp => "env_http",
            Part::Store => "replay_push",
            Part::Sample => "replay_sample",
            Part::Update => "update",
            Part::Optimizer => "optimizer",
            Part::Target => "target_update",
            Part::Priorities => "priority_write",
            Part::LearnerWait => "learner_wait",
            Part::Eval => "eval",
            Part::Checkpoint => "checkpoint",
            Part::Log => "log",
            Part::Plot => "plot",
        }
    }

    /// Whether the part is timed inside another (and so is not added to the wall).
    fn nested(self) -> bool {
        matches!(self, Part::EnvHttp | Part::Optimizer | Part::Target)
    }

    /// Whether the part runs on the learner's thread when acting overlaps learning.
    fn learner_side(self) -> bool {
        matches!(
            self,
            Part::Sample | Part::Update | Part::Optimizer | Part::Target | Part::Priorities
        )
    }
}

/// Seconds per part.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tally([f64; PARTS.len()]);

impl Tally {
    pub fn add(&mut self, part: Part, d: Duration) {
        self.0[part as usize] += d.as_secs_f64();
    }

    pub fn get(&self, part: Part) -> f64 {
        self.0[part as usize]
    }

    pub fn merge(&mut self, other: &Tally) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a += b;
        }
    }

    /// Times `f` as `part`.
    pub fn time<T>(&mut self, part: Part, f: impl FnOnce() -> T) -> T {
        let t = Instant::now();
        let out = f();
        self.add(part, t.elapsed());
        out
    }
}

thread_local! {
    static SPANS: RefCell<Tally> = RefCell::new(Tally::default());
}

/// Adds the time until it drops to this thread's tally under `part`.
#[must_use = "a span times until it is dropped"]
pub struct Span {
    part: Part,
    started: Instant,
}

pub fn span(part: Part) -> Span {
    Span {
        part,
        started: Instant::now(),
    }
}

impl Drop for Span {
    fn drop(&mut self) {
        let d = self.started.elapsed();
        SPANS.with(|s| s.borrow_mut().add(self.part, d));
    }
}

/// This thread's spans since the last call, and a fresh tally.
pub fn take_spans() -> Tally {
    SPANS.with(|s| std::mem::take(&mut *s.borrow_mut()))
}

/// A run's breakdown: what the main thread spent (its parts add up to the
/// wall time, less `other`), and with overlap what the learner's thread spent
/// beside it.
#[derive(Debug, Clone, Default)]
pub struct Timings {
    pub main: Tally,
    pub learner: Tally,
    pub overlap: bool,
    /// The run's own env-server's CPU time (user and system), where it
    /// started one: how much of `env_http` the server spent computing.
    pub server_cpu_s: Option<f64>,
}

impl Timings {
    pub fn new(overlap: bool) -> Timings {
        Timings {
            overlap,
            ..Timings::default()
        }
    }

    /// `{"wall_s", "parts": {name: s}, "other_s", "learner": {...}}`; with
    /// overlap the learner's parts are apart from the wall's, and
    /// `learner_busy` is the share of the wall its thread was updating.
    pub fn record(&self, wall_s: f64) -> Value {
        let mut all = self.main;
        if !self.overlap {
            all.merge(&self.learner);
        }
        let mut parts = Map::new();
        let mut counted = 0.0;
        for p in PARTS {
            if self.overlap && p.learner_side() {
                continue;
            }
            if !self.overlap && p == Part::LearnerWait {
                continue;
            }
            parts.insert(p.name().into(), json!(all.get(p)));
            if !p.nested() {
                counted += all.get(p);
            }
        }
        let mut r = json!({
            "wall_s": wall_s,
            "overlap": self.overlap,
            "parts": parts,
            "other_s": wall_s - counted,
        });
        if let Some(cpu) = self.server_cpu_s {
            r["server_cpu_s"] = json!(cpu);
        }
        if self.overlap {
            let mut learner = Map::new();
            let mut busy = 0.0;
            for p in PARTS.into_iter().filter(|p| p.learner_side()) {
                learner.insert(p.name().into(), json!(self.learner.get(p)));
                if !p.nested() {
                    busy += self.learner.get(p);
                }
            }
            r["learner"] = Value::Object(learner);
            r["learner_busy"] = json!(busy / wall_s.max(1e-9));
        }
        r
    }

    /// One line per part, its seconds and its share of the wall, for the
    /// run's summary on stdout.
    pub fn table(&self, wall_s: f64) -> String {
        let r = self.record(wall_s);
        let mut out = format!("time breakdown of {wall_s:.1} s");
        if self.overlap {
            out.push_str(" (acting overlapped with learning)");
        }
        out.push('\n');
        let share = |s: f64| 100.0 * s / wall_s.max(1e-9);
        let mut row = |name: &str, s: f64, indent: bool| {
            let pad = if indent { "    " } else { "  " };
            out.push_str(&format!("{pad}{name:<16} {s:>9.2} s {:>5.1}%\n", share(s)));
        };
        let show = |row: &mut dyn FnMut(&str, f64, bool), parts: &Map<String, Value>| {
            for p in PARTS {
                if let Some(s) = parts.get(p.name()).and_then(Value::as_f64) {
                    row(p.name(), s, p.nested());
                }
            }
        };
        if let Some(parts) = r["parts"].as_object() {
            show(&mut row, parts);
        }
        row("other", r["other_s"].as_f64().unwrap_or(0.0), false);
        if let Some(cpu) = self.server_cpu_s {
            out.push_str(&format!(
                "  (the local env-server used {cpu:.2} s of CPU)\n"
            ));
        }
        if let Some(parts) = r["learner"].as_object() {
            out.push_str(&format!(
                "  learner thread, busy {:.0}% of the wall:\n",
                100.0 * r["learner_busy"].as_f64().unwrap_or(0.0)
            ));
            let mut row = |name: &str, s: f64, _indent: bool| {
                out.push_str(&format!("    {name:<16} {s:>9.2} s {:>5.1}%\n", share(s)));
            };
            show(&mut row, parts);
        }
        out
    }
}

/// CPU seconds (user and system) process `pid` has used so far, from
/// `/proc` (Linux); `None` elsewhere or once it is gone. Of the env's HTTP
/// time, the local server's CPU time is what it spent serving.
pub fn process_cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name, which may hold spaces.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf reads a constant of the running system.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| ticks / hz as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_and_other_add_up_to_the_wall() {
        let mut t = Timings::new(false);
        t.main.add(Part::Act, Duration::from_secs(2));
        t.main.add(Part::Env, Duration::from_secs(3));
        t.main.add(Part::EnvHttp, Duration::from_secs(2));
        t.learner.add(Part::Update, Duration::from_secs(4));
        t.learner.add(Part::Optimizer, Duration::from_secs(1));
        let r = t.record(10.0);
        assert_eq!(r["other_s"], 1.0);
        assert_eq!(r["parts"]["update"], 4.0);
        assert_eq!(r["parts"]["optimizer"], 1.0);
        assert!(r.get("learner").is_none());
        assert!(t.table(10.0).contains("other"));
    }

    #[test]
    fn with_overlap_the_learner_is_apart_from_the_wall() {
        let mut t = Timings::new(true);
        t.main.add(Part::Env, Duration::from_secs(6));
        t.main.add(Part::LearnerWait, Duration::from_secs(2));
        t.learner.add(Part::Update, Duration::from_secs(5));
        let r = t.record(10.0);
        assert_eq!(r["other_s"], 2.0);
        assert!(r["parts"].get("update").is_none());
        assert_eq!(r["learner"]["update"], 5.0);
        assert_eq!(r["learner_busy"], 0.5);
    }

    #[test]
    fn this_process_has_used_some_cpu() {
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(31).wrapping_add(i);
        }
        assert!(x != 1);
        let cpu = process_cpu_s(std::process::id()).expect("/proc on Linux");
        assert!(cpu > 0.0, "{cpu}");
        assert!(process_cpu_s(u32::MAX).is_none());
    }

    #[test]
    fn spans_go_to_their_thread_s_tally() {
        let pause = || std::thread::sleep(Duration::from_micros(50));
        take_spans();
        let s = span(Part::Optimizer);
        pause();
        drop(s);
        let other = std::thread::spawn(move || {
            let s = span(Part::Target);
            pause();
            drop(s);
            take_spans()
        })
        .join()
        .unwrap();
        let here = take_spans();
        assert!(here.get(Part::Optimizer) > 0.0);
        assert_eq!(here.get(Part::Target), 0.0);
        assert!(other.get(Part::Target) > 0.0);
    }
}
