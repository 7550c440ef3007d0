//! Metrics as JSON lines (`metrics.jsonl`): one object per line with a
//! `kind` of `episode`, `interval`, `eval`, `timing` or `server` and the env
//! `step` it belongs to. The episode and eval series are also kept in
//! memory for the plot, and every record's numbers go to a TensorBoard
//! event file in `tb/` beside `metrics.jsonl` ([`TB_SCALARS`]).

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

use anyhow::{Context, Result};
use serde_json::Value;

use crate::run::tensorboard::{self, EventWriter};

/// The TensorBoard folder of a run directory.
pub const TB_DIR: &str = "tb";

/// One TensorBoard scalar source in a record.
pub enum Tb {
    /// The number at this key, as this tag.
    One(&'static str, &'static str),
    /// Every number in the object at this key, as the tag prefix + its name.
    Each(&'static str, &'static str),
}

use Tb::{Each, One};

/// Which numbers of which records become which TensorBoard scalars, by
/// `kind`. Nulls and missing keys are skipped; `server` records have none.
pub const TB_SCALARS: &[(&str, &[Tb])] = &[
    (
        "episode",
        &[
            One("return", "episode/return"),
            One("length", "episode/length"),
        ],
    ),
    (
        "interval",
        &[
            One("loss", "train/loss"),
            One("mean_q", "train/mean_q"),
            One("actor_loss", "train/actor_loss"),
            One("epsilon", "train/epsilon"),
            One("noise_scale", "train/noise_scale"),
            One("recent_return", "train/recent_return"),
            One("env_steps_per_s", "perf/env_steps_per_s"),
            One("updates_per_s", "perf/updates_per_s"),
            Each("q_error", "train/q_error/"),
        ],
    ),
    (
        "eval",
        &[
            One("mean_return", "eval/mean_return"),
            One("std_return", "eval/std_return"),
            One("success_rate", "eval/success_rate"),
        ],
    ),
    (
        "timing",
        &[
            Each("parts", "time/"),
            One("other_s", "time/other"),
            One("wall_s", "time/wall"),
            Each("learner", "time/learner/"),
        ],
    ),
];

/// The kinds whose write flushes the event file, so a live TensorBoard
/// sees each interval; episodes wait in the buffer until then.
const TB_FLUSH: &[&str] = &["interval", "eval", "timing"];

/// A record's TensorBoard scalars, by [`TB_SCALARS`].
pub fn tb_scalars(record: &Value) -> Vec<(String, f32)> {
    let mut out = Vec::new();
    let Some((_, sources)) = TB_SCALARS
        .iter()
        .find(|(kind, _)| record["kind"].as_str() == Some(kind))
    else {
        return out;
    };
    for source in *sources {
        match source {
            One(key, tag) => {
                if let Some(x) = record[key].as_f64() {
                    out.push((tag.to_string(), x as f32));
                }
            }
            Each(key, prefix) => {
                for (name, x) in record[key].as_object().into_iter().flatten() {
                    if let Some(x) = x.as_f64() {
                        out.push((format!("{prefix}{name}"), x as f32));
                    }
                }
            }
        }
    }
    out
}

pub struct Metrics {
    file: File,
    tb: EventWriter,
    /// `(step, return)` of every finished training episode.
    pub episodes: Vec<(u64, f64)>,
    /// `(step, mean, std)` of every evaluation.
    pub evals: Vec<(u64, f64, f64)>,
}

impl Metrics {
    /// Opens (creating) the file, and a new event file in `tb/` beside it.
    /// With `resume_at`, lines after that step (from the part of a killed
    /// run that its checkpoint does not cover) are dropped, so the resumed
    /// run does not log them twice, and so are the older event files'
    /// points after it.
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
        let tb_dir = path.parent().unwrap_or(Path::new(".")).join(TB_DIR);
        if let Some(limit) = resume_at {
            tensorboard::trim_after(&tb_dir, limit)
                .with_context(|| format!("trim the event files in {}", tb_dir.display()))?;
        }
        let tb = EventWriter::create(&tb_dir)
            .with_context(|| format!("create an event file in {}", tb_dir.display()))?;
        let mut m = Metrics {
            file,
            tb,
            episodes: Vec::new(),
            evals: Vec::new(),
        };
        for v in &kept {
            m.remember(v);
        }
        Ok(m)
    }

    /// Appends one record (flushed at once, so a kill loses at most a
    /// line) and its scalars to the event file.
    pub fn write(&mut self, record: Value) -> Result<()> {
        self.remember(&record);
        let mut line = record.to_string();
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .context("write metrics.jsonl")?;
        self.write_tb(&record)
            .with_context(|| format!("write {}", self.tb.path().display()))
    }

    fn write_tb(&mut self, record: &Value) -> std::io::Result<()> {
        let Some(step) = record["step"].as_u64() else {
            return Ok(());
        };
        self.tb.scalars(step, &tb_scalars(record))?;
        if record["kind"]
            .as_str()
            .is_some_and(|kind| TB_FLUSH.contains(&kind))
        {
            self.tb.flush()?;
        }
        Ok(())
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

    fn tags(record: Value) -> Vec<(String, f32)> {
        tb_scalars(&record)
    }

    #[test]
    fn records_map_to_tensorboard_scalars() {
        let s = |t: &str, x: f32| (t.to_string(), x);
        assert_eq!(
            tags(json!({"kind": "episode", "step": 9, "return": 12.0, "length": 12, "actor": 0})),
            vec![s("episode/return", 12.0), s("episode/length", 12.0)]
        );
        assert_eq!(
            tags(json!({
                "kind": "interval", "step": 100, "loss": null, "mean_q": 0.5, "actor_loss": null,
                "noise_scale": null, "recent_return": 20.0, "env_steps_per_s": 900.0,
                "updates_per_s": 0.0, "updates": 0, "q_error": {"up": 0.25, "down": null},
            })),
            vec![
                s("train/mean_q", 0.5),
                s("train/recent_return", 20.0),
                s("perf/env_steps_per_s", 900.0),
                s("perf/updates_per_s", 0.0),
                s("train/q_error/up", 0.25),
            ]
        );
        assert_eq!(
            tags(
                json!({"kind": "eval", "step": 100, "mean_return": 9.5, "std_return": 0.5,
                        "min_return": 9.0, "success_rate": 1.0})
            ),
            vec![
                s("eval/mean_return", 9.5),
                s("eval/std_return", 0.5),
                s("eval/success_rate", 1.0)
            ]
        );
        assert_eq!(
            tags(
                json!({"kind": "timing", "step": 100, "wall_s": 2.0, "other_s": 0.25,
                        "parts": {"act": 1.0, "update": 0.75}, "learner": {"forward": 0.5}})
            ),
            vec![
                s("time/act", 1.0),
                s("time/update", 0.75),
                s("time/other", 0.25),
                s("time/wall", 2.0),
                s("time/learner/forward", 0.5),
            ]
        );
        assert!(tags(json!({"kind": "server", "step": 3, "event": "lost"})).is_empty());
    }

    #[test]
    fn every_open_starts_an_event_file_in_tb() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("metrics.jsonl");
        let files = || {
            let mut names: Vec<_> = std::fs::read_dir(tmp.path().join(TB_DIR))
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            names.sort();
            names
        };
        let mut m = Metrics::open(&path, None).unwrap();
        let first = files();
        assert_eq!(first.len(), 1);
        let head = std::fs::metadata(&first[0]).unwrap().len();
        m.write(json!({"kind": "episode", "step": 10, "return": 1.0, "length": 10}))
            .unwrap();
        // Buffered until an interval (or eval) record.
        assert_eq!(std::fs::metadata(&first[0]).unwrap().len(), head);
        m.write(json!({"kind": "interval", "step": 10, "loss": 0.5}))
            .unwrap();
        let flushed = std::fs::metadata(&first[0]).unwrap().len();
        assert!(flushed > head);
        drop(m);
        let _m = Metrics::open(&path, Some(10)).unwrap();
        assert_eq!(files().len(), 2, "a resumed run appends a file");
        assert_eq!(std::fs::metadata(&first[0]).unwrap().len(), flushed);
    }

    #[test]
    fn summary_of_returns() {
        assert_eq!(summary(&[1.0, 3.0]), (2.0, 1.0, 1.0, 3.0));
        assert!(summary(&[]).0.is_nan());
    }
}
