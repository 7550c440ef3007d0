//! Greedy evaluation: episodes with each learner's greedy actions (argmax
//! Q, the actor without noise, SAC's mean), played in lockstep on vector
//! instances, for the training loop's periodic evaluation and for `agent
//! eval`.
//!
//! - `batched`: the episodes themselves (seeds, masking, rounds, frames);
//! - `stats`: mean, spread, IQM and the bootstrap interval of the mean;
//! - `report`: the per-episode records, the summary (JSON, Markdown);
//! - `harness`: `agent eval`, checkpoints x envs, and its exit status.

mod batched;
mod harness;
mod report;
pub mod stats;

pub use batched::{copies_for, create, greedy_episodes, Episode};
pub use harness::{run, BelowMinReturn, EvalArgs};

/// What greedy episodes gave.
pub struct Evaluation {
    pub episodes: Vec<Episode>,
}

impl Evaluation {
    pub fn returns(&self) -> Vec<f64> {
        self.episodes.iter().map(|e| e.ret).collect()
    }

    /// The fraction of the episodes that the env reported on that ended in
    /// success (`info["is_success"]` at the last step); none where it never
    /// reports.
    pub fn success_rate(&self) -> Option<f64> {
        let reported: Vec<bool> = self.episodes.iter().filter_map(|e| e.success).collect();
        let n = reported.len();
        (n > 0).then(|| reported.iter().filter(|&&s| s).count() as f64 / n as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::{Episode, Evaluation};

    #[test]
    fn success_rate_counts_only_what_the_env_reported() {
        let played = |successes: &[Option<bool>]| Evaluation {
            episodes: successes
                .iter()
                .enumerate()
                .map(|(i, &success)| Episode {
                    index: i,
                    seed: i as u64,
                    ret: 0.0,
                    length: 1,
                    success,
                    server: String::new(),
                })
                .collect(),
        };
        let t = Some(true);
        let f = Some(false);
        assert_eq!(played(&[t, f, t, t]).success_rate(), Some(0.75));
        assert_eq!(played(&[f; 4]).success_rate(), Some(0.0));
        assert_eq!(played(&[None; 4]).success_rate(), None);
    }
}
