//! What `agent eval` leaves: one record per episode, and a summary per
//! (checkpoint, env) as JSON and as a Markdown table.

use std::path::Path;

use anyhow::{Context, Result};
use serde_json::{json, Value};

use super::stats::{Stats, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, CONFIDENCE};
use super::Evaluation;
use crate::nets::checkpoint::write_atomic;

/// One checkpoint evaluated on one env.
pub struct Outcome {
    pub checkpoint: String,
    pub algo: String,
    /// The checkpoint's training step.
    pub step: u64,
    pub env_id: String,
    pub played: Evaluation,
    pub stats: Stats,
}

impl Outcome {
    /// The `--json` line: the old single-checkpoint object, plus IQM and CI.
    pub fn json_line(&self) -> Value {
        let s = &self.stats;
        json!({
            "mean_return": s.mean, "std_return": s.std, "min_return": s.min, "max_return": s.max,
            "iqm_return": s.iqm, "ci95_return": s.ci95,
            "episodes": s.episodes, "returns": self.played.returns(), "env_id": self.env_id,
            "algo": self.algo, "checkpoint": self.checkpoint, "step": self.step,
            "success_rate": self.played.success_rate(),
        })
    }

    fn summary(&self, min_return: Option<f64>) -> Value {
        let mut v = json!({
            "checkpoint": self.checkpoint, "algo": self.algo, "step": self.step,
            "env_id": self.env_id, "success_rate": self.played.success_rate(),
        });
        let stats = serde_json::to_value(&self.stats).expect("stats serialise");
        v.as_object_mut()
            .unwrap()
            .extend(stats.as_object().unwrap().clone());
        if let Some(x) = min_return {
            v["passed"] = json!(self.stats.mean >= x);
        }
        v
    }
}

/// `episodes.jsonl`: checkpoint, env_id, episode, seed, return, length,
/// server, and success where the env reports it.
pub fn episode_lines(outcomes: &[Outcome]) -> String {
    let mut text = String::new();
    for o in outcomes {
        for e in &o.played.episodes {
            let mut line = json!({
                "checkpoint": o.checkpoint, "env_id": o.env_id, "episode": e.index,
                "seed": e.seed, "return": e.ret, "length": e.length, "server": e.server,
            });
            if let Some(s) = e.success {
                line["success"] = json!(s);
            }
            text.push_str(&line.to_string());
            text.push('\n');
        }
    }
    text
}

/// `summary.json`: the results, the gate and how the interval was drawn.
pub fn summary_json(outcomes: &[Outcome], seed: u64, min_return: Option<f64>) -> Value {
    json!({
        "seed": seed,
        "min_return": min_return,
        "passed": min_return.map(|x| outcomes.iter().all(|o| o.stats.mean >= x)),
        "bootstrap": {
            "method": "percentile", "statistic": "mean", "confidence": CONFIDENCE,
            "resamples": BOOTSTRAP_RESAMPLES, "seed": BOOTSTRAP_SEED,
        },
        "iqm": "mean of the middle 50% (25% trimmed from each end)",
        "results": outcomes.iter().map(|o| o.summary(min_return)).collect::<Vec<_>>(),
    })
}

/// `summary.md` (and stdout): one row per (checkpoint, env).
pub fn table(outcomes: &[Outcome]) -> String {
    let mut t = String::from(
        "| checkpoint | algo | step | env | episodes | mean | std | min | max | IQM | 95% CI of the mean | success |\n\
         |---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for o in outcomes {
        let s = &o.stats;
        let success = o
            .played
            .success_rate()
            .map_or("-".to_string(), |r| format!("{r:.2}"));
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | [{:.2}, {:.2}] | {success} |\n",
            o.checkpoint, o.algo, o.step, o.env_id, s.episodes, s.mean, s.std, s.min, s.max,
            s.iqm, s.ci95[0], s.ci95[1],
        ));
    }
    t
}

/// `DIR/episodes.jsonl`, `DIR/summary.json` and `DIR/summary.md`, each
/// written atomically.
pub fn write(dir: &Path, outcomes: &[Outcome], seed: u64, min_return: Option<f64>) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let mut summary = serde_json::to_vec_pretty(&summary_json(outcomes, seed, min_return))?;
    summary.push(b'\n');
    for (name, bytes) in [
        ("episodes.jsonl", episode_lines(outcomes).into_bytes()),
        ("summary.json", summary),
        ("summary.md", table(outcomes).into_bytes()),
    ] {
        let path = dir.join(name);
        write_atomic(&path, &bytes).with_context(|| format!("write {}", path.display()))?;
    }
    Ok(())
}
