//! Metrics as JSON lines (`metrics.jsonl`): one object per line with a
//! `kind` of `episode`, `interval` or `eval` and the env `step` it belongs
//! to. The episode and eval series are also kept in memory for the plot.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

use anyhow::{Context, Result};
use serde_json::Value;

pub struct Metrics {
    file: File,
    /// `(step, return)` of every finished training episode.
    pub episodes: Vec<(u64, f64)>,
    /// `(step, mean, std)` of every evaluation.
    pub evals: Vec<(u64, f64, f64)>,
}

impl Metrics {
    /// Opens (creating) the file. With `resume_at`, lines after that step
    /// (from the part of a killed run that its checkpoint does not cover)
    /// are dropped, so the resumed run does not log them twice.
    pub fn open(path: &Path, resume_at: Option<u64>) -> Result<Metrics> {
        let mut kept = Vec::new();
        if let (Some(limit), true) = (resume_at, path.exists()) {
            let reader = BufReader::new(File::open(path)?);
            for line in reader.lines() {
                let line = line?;
                // A line cut short by a kill does not parse: drop it too.
                let Ok(v) = serde_json::from_str::<Value>(&line) else {
                    continue;
                };
                if v["step"].as_u64().is_some_and(|s| s <= limit) {
                    kept.push(v);
                }
            }
            let mut text = String::new();
            for v in &kept {
                text.push_str(&v.to_string());
                text.push('\n');
            }
            let tmp = path.with_extension("jsonl.tmp");
            std::fs::write(&tmp, text)?;
            std::fs::rename(&tmp, path)?;
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("open {}", path.display()))?;
        let mut m = Metrics {
            file,
            episodes: Vec::new(),
            evals: Vec::new(),
        };
        for v in &kept {
            m.remember(v);
        }
        Ok(m)
    }

    /// Appends one record (flushed at once, so a kill loses at most a line).
    pub fn write(&mut self, record: Value) -> Result<()> {
        self.remember(&record);
        let mut line = record.to_string();
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .context("write metrics.jsonl")
    }

    fn remember(&mut self, v: &Value) {
        let step = v["step"].as_u64().unwrap_or(0);
        match v["kind"].as_str() {
            Some("episode") => {
                if let Some(r) = v["return"].as_f64() {
                    self.episodes.push((step, r));
                }
            }
            Some("eval") => {
                if let Some(m) = v["mean_return"].as_f64() {
                    self.evals
                        .push((step, m, v["std_return"].as_f64().unwrap_or(0.0)));
                }
            }
            _ => {}
        }
    }
}

/// Mean and population standard deviation, min and max.
pub fn summary(xs: &[f64]) -> (f64, f64, f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    let min = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let max = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (mean, var.sqrt(), min, max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn resume_drops_lines_after_the_checkpoint() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let path = dir.join("metrics.jsonl");
        let _ = std::fs::remove_file(&path);
        let mut m = Metrics::open(&path, None).unwrap();
        for step in [10, 20, 30] {
            m.write(json!({"kind": "episode", "step": step, "return": step as f64}))
                .unwrap();
        }
        m.write(json!({"kind": "eval", "step": 20, "mean_return": 5.0, "std_return": 1.0}))
            .unwrap();
        drop(m);
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"kind\": \"epis").unwrap();
        let m = Metrics::open(&path, Some(20)).unwrap();
        assert_eq!(m.episodes, vec![(10, 10.0), (20, 20.0)]);
        assert_eq!(m.evals, vec![(20, 5.0, 1.0)]);
        assert_eq!(std::fs::read_to_string(&path).unwrap().lines().count(), 3);
    }

    #[test]
    fn summary_of_returns() {
        assert_eq!(summary(&[1.0, 3.0]), (2.0, 1.0, 1.0, 3.0));
        assert!(summary(&[]).0.is_nan());
    }
}
