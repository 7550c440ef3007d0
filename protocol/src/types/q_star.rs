use serde::{Deserialize, Serialize};

use crate::tensor::Tensor;

/// `GET /v1/instances/{id}/q_star`: exact optimal action values of the
/// instance's own layout, one row per free cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QStar {
    pub gamma: f64,
    pub actions: Vec<String>,
    /// `[S, obs_dim]` float32: the observation the env gives in each cell.
    pub observations: Tensor,
    /// `[S, A]` float64.
    pub q: Tensor,
    /// `[S, 2]` int64 `(row, col)`.
    pub cells: Tensor,
    /// Marks the goal cells.
    pub terminal: Vec<bool>,
}
