//! The grid world's Q-approximation error (the paper's Fig. 1): mean
//! |Q(s, a) - Q*(s, a)| over the non-terminal cells, one number per action
//! class (Up, Down, Left, Right), with Q* from the server's value iteration.

use anyhow::{ensure, Context, Result};
use protocol::QStar;

use crate::algo::learner::Learner;
use crate::run::obs_norm::ObsNorm;

/// Q* of one layout, kept for repeated comparisons.
pub struct QTable {
    /// Action names, in action order (`up`, `down`, `left`, `right`).
    pub actions: Vec<String>,
    /// `[S * obs_dim]`, non-terminal cells only.
    obs: Vec<f32>,
    /// `[S * A]`.
    q: Vec<f64>,
    rows: usize,
}

impl QTable {
    pub fn new(q_star: &QStar) -> Result<QTable> {
        let shape = q_star.q.shape();
        ensure!(shape.len() == 2, "Q* is not [S, A]: {shape:?}");
        let (s, a) = (shape[0], shape[1]);
        let obs_all = q_star.observations.to_f32();
        ensure!(
            s > 0 && obs_all.len().is_multiple_of(s),
            "Q* observations are not [S, obs_dim]"
        );
        let dim = obs_all.len() / s;
        let q_all = q_star.q.to_f64();
        let (mut obs, mut q) = (Vec::new(), Vec::new());
        for i in 0..s {
            if q_star.terminal.get(i).copied().unwrap_or(false) {
                continue;
            }
            obs.extend_from_slice(&obs_all[i * dim..(i + 1) * dim]);
            q.extend_from_slice(&q_all[i * a..(i + 1) * a]);
        }
        let rows = q.len() / a.max(1);
        ensure!(rows > 0, "Q* has no non-terminal cell");
        let actions = if q_star.actions.len() == a {
            q_star.actions.clone()
        } else {
            (0..a).map(|i| format!("action_{i}")).collect()
        };
        Ok(QTable {
            actions,
            obs,
            q,
            rows,
        })
    }

    /// Mean |Q - Q*| per action, in action order; `None` for a learner
    /// without Q values of states alone (the actor-critics).
    pub fn errors(
        &self,
        learner: &dyn Learner,
        norm: Option<&ObsNorm>,
    ) -> Option<Result<Vec<f64>>> {
        let mut obs = self.obs.clone();
        if let Some(n) = norm {
            n.apply(&mut obs);
        }
        let q = learner.q_values(&obs, self.rows)?;
        Some(
            q.context("Q values of the Q* cells")
                .map(|q| abs_errors(&q, &self.q, self.actions.len())),
        )
    }
}

/// Column means of |q - q_star| for row-major `[S, A]` tables.
pub fn abs_errors(q: &[f32], q_star: &[f64], actions: usize) -> Vec<f64> {
    let rows = q_star.len() / actions;
    let mut sums = vec![0.0; actions];
    for (i, (&x, &y)) in q.iter().zip(q_star).enumerate() {
        sums[i % actions] += (x as f64 - y).abs();
    }
    sums.into_iter().map(|s| s / rows as f64).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_action_means() {
        let q = [1.0f32, 2.0, 3.0, 4.0];
        let q_star = [0.0, 2.0, 5.0, 3.0];
        assert_eq!(abs_errors(&q, &q_star, 2), vec![1.5, 0.5]);
    }
}
