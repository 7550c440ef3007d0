//! Backtrack sampling (BT DQN / BT DDPG), as defined in `docs/BACKTRACK.md`:
//!
//! - when an episode ends, each of its stored transitions gets its backtrack
//!   distance `d_i = T_e - t_i` and the end kind;
//! - `w_i(l) = exp(-d_i / h(l))`, times `lambda_trunc` if truncated, 0 while
//!   the episode runs; `h(l)` from [`BacktrackConfig::horizon`];
//! - `P(i) = (1 - rho) w_i / sum_j w_j + rho / N`;
//! - `u_i = (N P(i))^-beta / max_j (N P(j))^-beta`, beta from `beta0` to 1.
//!
//! Choices the reference leaves open, made here:
//!
//! - Distances `>= exact_distances` share log-spaced buckets; a bucket's
//!   members all get the weight of the bucket's *mean* distance (tracked
//!   exactly as members come and go). The sampler's `P` is therefore exact
//!   below `exact_distances` and approximate beyond; the IS weights use the
//!   sampler's own `P`, so they correct exactly what is drawn. Measured
//!   against the exact definition (tests): total variation about 0.06 / S,
//!   worst transition about 1.3-1.5 / S, for S buckets per octave (default
//!   16: 0.4% and 8%).
//! - If no stored transition has positive weight yet (no episode ended, or
//!   only truncated ones with `lambda_trunc = 0`), `P` is uniform.
//! - `max_j u_j` is over transitions that can be drawn (`P(j) > 0`); with
//!   `rho = 0` running transitions have `P = 0` and would make it infinite.
//! - BT + PER: `P(i) = (1 - rho) w_i q_i / sum_j w_j q_j + rho / N` with
//!   `q_i = (|delta_i| + epsilon)^alpha`, new transitions at the largest
//!   priority seen. A batch draws a group by `w_g * sum q`, then a member by
//!   `q` from that group's sum tree, so it is exact in `q` and bucketed in
//!   `w` like the pure sampler, at O(groups + M log N) per batch.
//! - The variant search's keys (`success_only`, `is_norm`, `horizon_by`,
//!   `sweep`) change one step each, in `variants`.

mod config;
mod groups;
#[cfg(test)]
mod tests;
mod variants;

use rand::{Rng, RngExt};

pub use self::config::{BacktrackConfig, HorizonBy, IsNorm};
use self::groups::{kind_of, Buckets, Groups, RUNNING};
use self::variants::{is_success, Sweep, TdFall};
use super::alias::AliasTable;
use super::snapshot::{Meta, Snapshot};
use super::storage::{EndedEpisode, Storage};
use super::{
    check_lengths, ActionSpec, Batch, EndKind, ObsLayout, Progress, Replay, ReplayError,
    SamplerKind, TdPriority, Transition,
};
use crate::replay::array_file::{Array, ArrayFile};

/// Where a stored transition stands in its episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeState {
    Running,
    Ended { distance: u32, kind: EndKind },
}

#[derive(Debug)]
pub struct BacktrackReplay {
    storage: Storage,
    config: BacktrackConfig,
    /// BT + PER: each backtrack weight times the TD-error priority.
    per: Option<TdPriority>,
    buckets: Buckets,
    groups: Groups,
    /// Largest raw TD priority seen (BT + PER), given to new transitions.
    max_raw: f64,
    alias: AliasTable,
    masses: Vec<f64>,
    /// `horizon_by = "td_error"`'s clock.
    td_fall: TdFall,
    /// `sweep`'s queue.
    sweep: Sweep,
}

/// One batch's view of the distribution: per-member weights and totals.
struct Mixture {
    /// `w_g` per group (per member, before priorities).
    weights: Vec<f64>,
    /// `sum_j w_j q_j`.
    total: f64,
    /// The uniform share actually used: `rho`, or 1 when `total` is 0.
    rho: f64,
    n: f64,
}

impl Mixture {
    fn probability(&self, weight: f64, priority: f64) -> f64 {
        let backtrack = if self.total > 0.0 {
            weight * priority / self.total
        } else {
            0.0
        };
        (1.0 - self.rho) * backtrack + self.rho / self.n
    }
}

impl BacktrackReplay {
    pub fn new(
        capacity: usize,
        layout: impl Into<ObsLayout>,
        spec: ActionSpec,
        config: BacktrackConfig,
        per: Option<TdPriority>,
    ) -> Result<Self, ReplayError> {
        config.validate()?;
        if let Some(p) = &per {
            p.validate()?;
        }
        let storage = Storage::new(capacity, layout.into(), spec)?;
        Ok(BacktrackReplay {
            buckets: Buckets {
                exact: config.exact_distances,
                per_octave: config.buckets_per_octave,
            },
            groups: Groups::new(capacity, per.is_some()),
            storage,
            config,
            per,
            max_raw: 1.0,
            alias: AliasTable::default(),
            masses: Vec::new(),
            td_fall: TdFall::default(),
            sweep: Sweep::default(),
        })
    }

    pub fn config(&self) -> &BacktrackConfig {
        &self.config
    }

    /// `h(l)` at this point of training.
    pub fn horizon(&self, progress: Progress) -> f64 {
        let longest = self.storage.longest_episode();
        match self.config.horizon_by {
            HorizonBy::Steps => self.config.horizon(progress, longest),
            HorizonBy::TdError => self.config.horizon_at(self.td_fall.fraction(), longest),
        }
    }

    /// Length of the longest episode that has ended (the default `h_max`).
    pub fn longest_episode(&self) -> u64 {
        self.storage.longest_episode()
    }

    /// Number of group slots a batch walks (the "groups" in its cost).
    pub fn group_count(&self) -> usize {
        self.groups.len()
    }

    /// The state of a stored transition, `None` if it was evicted.
    pub fn episode_state(&self, id: u64) -> Option<EpisodeState> {
        let slot = self.storage.slot_of(id)?;
        Some(match self.groups.group_of(slot)? {
            RUNNING => EpisodeState::Running,
            g => EpisodeState::Ended {
                distance: self.groups.distance_of(slot),
                kind: kind_of(g),
            },
        })
    }

    /// The sampler's `P(i)` of a stored transition. O(groups): diagnostics.
    pub fn probability(&self, id: u64, progress: Progress) -> Option<f64> {
        let slot = self.storage.slot_of(id)?;
        let mix = self.mixture(self.horizon(progress));
        let g = self.groups.group_of(slot)?;
        Some(mix.probability(mix.weights[g], self.groups.priority_of(slot)))
    }

    /// Per-member weight of a group: `lambda * exp(-mean d / h)`, 0 if running.
    fn group_weight(&self, group: usize, h: f64) -> f64 {
        if group == RUNNING || self.groups.count(group) == 0 {
            return 0.0;
        }
        let scale = match kind_of(group) {
            EndKind::Terminated => 1.0,
            EndKind::Truncated => self.config.lambda_trunc,
        };
        scale * (-self.groups.mean_distance(group) / h).exp()
    }

    fn mixture(&self, h: f64) -> Mixture {
        let weights: Vec<f64> = (0..self.groups.len())
            .map(|g| self.group_weight(g, h))
            .collect();
        let total = weights
            .iter()
            .enumerate()
            .map(|(g, w)| w * self.groups.mass(g))
            .sum::<f64>();
        let rho = if total > 0.0 { self.config.rho } else { 1.0 };
        Mixture {
            weights,
            total,
            rho,
            n: self.storage.len() as f64,
        }
    }

    /// Gives an ended episode's stored transitions their distances. O(T), O(T log N) with PER.
    /// With `success_only`, any other episode stays weighted as a running one.
    fn close(&mut self, end: EndedEpisode) {
        if self.config.success_only {
            let rewards: Vec<f32> = end.slots.iter().map(|&s| self.storage.reward(s)).collect();
            if !is_success(end.kind, &rewards) {
                return;
            }
        }
        if self.config.sweep {
            self.sweep
                .add(end.slots.iter().map(|&s| self.storage.id_of(s)));
        }
        let last = end.slots.len().saturating_sub(1);
        for (k, &slot) in end.slots.iter().enumerate() {
            let d = u32::try_from(last - k).unwrap_or(u32::MAX);
            let q = self.groups.remove(slot);
            self.groups
                .insert(slot, self.buckets.group(d, end.kind), d, q);
        }
    }

    /// Smallest `P(j)` over transitions that can be drawn. O(groups).
    fn min_probability(&self, mix: &Mixture) -> f64 {
        (0..self.groups.len())
            .filter(|&g| self.groups.count(g) > 0)
            .map(|g| mix.probability(mix.weights[g], self.groups.min_priority(g)))
            .filter(|&p| p > 0.0)
            .fold(f64::INFINITY, f64::min)
    }

    /// `sweep`: each draw the next queued transition (uniform with
    /// probability `rho`, or once the queue is empty), IS weight 1.
    fn sweep_into(&mut self, batch_size: usize, rng: &mut dyn Rng, n: usize, out: &mut Batch) {
        for _ in 0..batch_size {
            let swept = if rng.random::<f64>() < self.config.rho {
                None
            } else {
                self.sweep.next(&self.storage)
            };
            let slot = swept.unwrap_or_else(|| rng.random_range(0..n));
            self.storage.gather(slot, 1.0, out);
        }
    }
}

/// `is_norm = "batch_mean"`: the batch's weights over their mean.
fn divide_by_mean(weights: &mut [f32]) {
    let mean = weights.iter().map(|&w| f64::from(w)).sum::<f64>() / weights.len() as f64;
    for w in weights {
        *w = (f64::from(*w) / mean) as f32;
    }
}

impl Replay for BacktrackReplay {
    /// O(obs_dim) plus, when the push ends an episode, O(T) over its stored
    /// transitions (O(T log N) in BT + PER): amortised O(1) per transition.
    fn push(&mut self, actor: usize, t: &Transition) -> Result<u64, ReplayError> {
        let pushed = self.storage.push(actor, t)?;
        if pushed.evicted {
            self.groups.remove(pushed.slot);
        }
        let priority = match &self.per {
            Some(p) => self.max_raw.powf(p.alpha),
            None => 1.0,
        };
        self.groups.insert(pushed.slot, RUNNING, 0, priority);
        if let Some(end) = pushed.ended {
            self.close(end);
        }
        Ok(pushed.id)
    }

    fn truncate(&mut self, actor: usize) {
        if let Some(end) = self.storage.truncate(actor) {
            self.close(end);
        }
    }

    /// O(groups + M) (pure) or O(groups + M log N) (BT + PER), plus the copy.
    fn sample_into(
        &mut self,
        batch_size: usize,
        rng: &mut dyn Rng,
        progress: Progress,
        out: &mut Batch,
    ) -> Result<(), ReplayError> {
        let n = self.storage.prepare(out)?;
        if self.config.sweep {
            self.sweep_into(batch_size, rng, n, out);
            return Ok(());
        }
        let mix = self.mixture(self.horizon(progress));
        let beta = progress.beta(self.config.beta0);
        let p_min = self.min_probability(&mix);
        let prioritized = self.per.is_some();
        if mix.rho < 1.0 {
            self.masses.clear();
            self.masses.extend(
                mix.weights
                    .iter()
                    .enumerate()
                    .map(|(g, w)| w * self.groups.mass(g)),
            );
            self.alias.rebuild(&self.masses);
        }
        for _ in 0..batch_size {
            let slot = if mix.rho >= 1.0 || rng.random::<f64>() < mix.rho {
                rng.random_range(0..n)
            } else {
                let g = self.alias.draw(rng);
                if prioritized {
                    self.groups
                        .member_by_priority(g, rng.random::<f64>() * self.groups.mass(g))
                } else {
                    self.groups
                        .member(g, rng.random_range(0..self.groups.count(g)))
                }
            };
            let g = self
                .groups
                .group_of(slot)
                .expect("stored slots are grouped");
            let p = mix.probability(mix.weights[g], self.groups.priority_of(slot));
            let weight = (p / p_min).powf(-beta);
            self.storage.gather(slot, weight as f32, out);
        }
        if self.config.is_norm == IsNorm::BatchMean {
            divide_by_mean(&mut out.weights);
        }
        Ok(())
    }

    /// BT + PER: O(k log N) for k ids. Pure backtrack: checks lengths only.
    fn update_priorities(&mut self, indices: &[u64], td_errors: &[f32]) -> Result<(), ReplayError> {
        check_lengths(indices, td_errors)?;
        if self.config.horizon_by == HorizonBy::TdError {
            self.td_fall.add(td_errors);
        }
        let Some(per) = self.per else {
            return Ok(());
        };
        per.check(indices, td_errors)?;
        for (&id, &td) in indices.iter().zip(td_errors) {
            if let Some(slot) = self.storage.slot_of(id) {
                let raw = per.raw(td)?;
                self.max_raw = self.max_raw.max(raw);
                self.groups.set_priority(slot, raw.powf(per.alpha));
            }
        }
        Ok(())
    }

    fn snapshot(&self) -> Snapshot<'_> {
        let kind = match self.per {
            Some(_) => SamplerKind::BtPer,
            None => SamplerKind::Bt,
        };
        let mut shape = self.storage.shape(kind);
        shape.alpha = self.per.map(|p| p.alpha);
        shape.buckets = Some([self.buckets.exact, self.buckets.per_octave]);
        let mut s = self.storage.snapshot(shape);
        s.meta.max_raw_bits = self.per.map(|_| self.max_raw.to_bits());
        s.meta.td_fall_bits = self.td_fall.bits();
        self.groups.snapshot(&mut s.arrays);
        if self.config.sweep {
            s.arrays.push(("bt.sweep", Array::owned(self.sweep.ids())));
        }
        s
    }

    fn restore(&mut self, file: &mut ArrayFile, meta: &Meta) -> crate::Result<()> {
        self.storage.restore(file, meta)?;
        self.groups.restore(file, self.storage.len())?;
        if self.per.is_some() {
            self.max_raw = meta.max_raw(file, "TD")?;
        }
        self.td_fall = TdFall::from_bits(meta.td_fall_bits);
        if self.config.sweep && file.contains("bt.sweep") {
            self.sweep.restore(file.read("bt.sweep")?);
        }
        Ok(())
    }

    fn cut_episodes(&mut self) {
        for end in self.storage.cut_episodes() {
            self.close(end);
        }
    }

    storage_accessors!();
}
