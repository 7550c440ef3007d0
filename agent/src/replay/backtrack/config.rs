//! Parameters of backtrack sampling (docs/BACKTRACK.md), the config's
//! `[backtrack]` table.
//!
//! The defaults follow the reference's intent (start next to the episode end,
//! widen backwards, never starve anything); none of them is measured yet and
//! each must be tuned on the grid world and CartPole before it is trusted.

use serde::{Deserialize, Serialize};

use crate::replay::{Progress, ReplayError};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BacktrackConfig {
    /// Horizon at the start of training, in steps. Default 2: most of the
    /// backtrack mass on the last few steps, whose targets are exact.
    pub h0: f64,
    /// Horizon once the curriculum is done. `None` (default): the length of
    /// the longest episode that has ended so far (h0 until one has).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h_max: Option<f64>,
    /// Fraction of training over which `h` moves from `h0` to `h_max`.
    /// Default 0.5: the second half trains at the full horizon.
    pub kappa: f64,
    /// Uniform share of the mixture, so that no transition is starved
    /// (running episodes are reachable only through it). Default 0.2.
    pub rho: f64,
    /// Scale of the weights of truncated episodes, in [0, 1]: their last
    /// target still bootstraps, so it is less exact. Default 0.5.
    pub lambda_trunc: f64,
    /// IS exponent at the start, annealed linearly to 1. Default 0.4 (PER's).
    pub beta0: f64,
    /// Distances below this get a group each (exact weights). Default 64.
    pub exact_distances: u32,
    /// Beyond `exact_distances`, groups are log-spaced with this many per
    /// doubling of distance. Default 16: a bucket spans 4.4% of its
    /// distance; measured error against the exact P: total variation
    /// about 0.06 / S (0.4%), worst single transition about 1.3-1.5 / S (8%).
    pub buckets_per_octave: u32,
    /// The variant search's changes (docs/notes/bt-variant-search.md), each
    /// off by default: backtrack only episodes that end in a success.
    #[serde(default)]
    pub success_only: bool,
    /// What the IS weights are divided by. Default `max`.
    #[serde(default)]
    pub is_norm: IsNorm,
    /// What moves the horizon from `h0` to `h_max`. Default `steps`.
    #[serde(default)]
    pub horizon_by: HorizonBy,
    /// Replace the backtrack draws by a backward sweep over each ended
    /// episode (each success, with `success_only`), as Episodic Backward
    /// Update. Default false.
    #[serde(default)]
    pub sweep: bool,
}

/// The divisor of the IS weights `(N P(i))^-beta`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IsNorm {
    /// Their largest over the transitions that can be drawn (PER's rule).
    #[default]
    Max,
    /// Their mean over the batch: weights average 1, rare draws weigh more.
    BatchMean,
}

/// The horizon's clock.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HorizonBy {
    /// The run's progress, over the first `kappa` of it.
    #[default]
    Steps,
    /// The fall of the batches' mean |TD error| (an average over about the
    /// last 100 batches) from its first batch's value: `1 - now / first`.
    TdError,
}

impl Default for BacktrackConfig {
    fn default() -> Self {
        BacktrackConfig {
            h0: 2.0,
            h_max: None,
            kappa: 0.5,
            rho: 0.2,
            lambda_trunc: 0.5,
            beta0: 0.4,
            exact_distances: 64,
            buckets_per_octave: 16,
            success_only: false,
            is_norm: IsNorm::Max,
            horizon_by: HorizonBy::Steps,
            sweep: false,
        }
    }
}

impl BacktrackConfig {
    pub fn validate(&self) -> Result<(), ReplayError> {
        let bad = |what: &str| Err(ReplayError::Config(what.to_string()));
        if !(self.h0 > 0.0 && self.h0.is_finite()) {
            return bad("h0 must be finite and > 0");
        }
        if let Some(h) = self.h_max {
            if !(h > 0.0 && h.is_finite()) {
                return bad("h_max must be finite and > 0");
            }
        }
        if !(self.kappa >= 0.0 && self.kappa.is_finite()) {
            return bad("kappa must be finite and >= 0");
        }
        for (name, v) in [
            ("rho", self.rho),
            ("lambda_trunc", self.lambda_trunc),
            ("beta0", self.beta0),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(ReplayError::Config(format!(
                    "{name} must be in [0, 1], got {v}"
                )));
            }
        }
        if self.exact_distances == 0 || self.buckets_per_octave == 0 {
            return bad("exact_distances and buckets_per_octave must be >= 1");
        }
        Ok(())
    }

    /// `h(l) = h0 + (h_max - h0) * min(1, l / (kappa L))`, with `longest`
    /// (the longest episode seen, 0 if none) standing in for `h_max = None`.
    pub fn horizon(&self, progress: Progress, longest: u64) -> f64 {
        self.horizon_at(progress.fraction_of(self.kappa), longest)
    }

    /// `h0 + (h_max - h0) * fraction`, `h_max` as in [`Self::horizon`].
    pub fn horizon_at(&self, fraction: f64, longest: u64) -> f64 {
        let h_max = self
            .h_max
            .unwrap_or(if longest > 0 { longest as f64 } else { self.h0 });
        self.h0 + (h_max - self.h0) * fraction
    }
}
