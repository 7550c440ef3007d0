//! What the replay buffers take and give: transitions in, batches out,
//! actions of either kind, the run's progress for the samplers' schedules,
//! and their errors.

/// Errors of the replay buffers: wrong shapes from the caller, bad configs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    #[error("observation has {got} values, the buffer stores {expected}")]
    ObsDim { expected: usize, got: usize },
    #[error("image has {got} bytes, the buffer stores {expected}")]
    PixelLen { expected: usize, got: usize },
    #[error("action does not match the buffer's action spec {expected:?}")]
    ActionMismatch { expected: ActionSpec },
    #[error("cannot sample from an empty replay buffer")]
    Empty,
    #[error("capacity must be in 1..=u32::MAX, got {0}")]
    Capacity(usize),
    #[error("{indices} indices but {td_errors} TD errors")]
    LengthMismatch { indices: usize, td_errors: usize },
    #[error("TD error {0} is not finite")]
    NonFiniteTdError(f32),
    #[error("invalid replay config: {0}")]
    Config(String),
}

/// Checks that a priority update has one TD error per id.
pub(crate) fn check_lengths(indices: &[u64], td_errors: &[f32]) -> Result<(), ReplayError> {
    if indices.len() != td_errors.len() {
        return Err(ReplayError::LengthMismatch {
            indices: indices.len(),
            td_errors: td_errors.len(),
        });
    }
    Ok(())
}

/// What the buffer stores per observation: `vector` f32 values and an
/// image of `pixels` uint8 values (0: none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsLayout {
    pub vector: usize,
    pub pixels: usize,
}

impl ObsLayout {
    /// Image frames a full buffer of `capacity` transitions from `actors`
    /// actors holds when its stored episodes average `episode_len` steps:
    /// one per transition (its `next_pixels`), one per episode begun (its
    /// first `pixels`) and at most one per actor (an episode whose start was
    /// evicted); never more than `2 * capacity`. 0 without images.
    pub fn frames_at_capacity(&self, capacity: usize, episode_len: f64, actors: usize) -> usize {
        if self.pixels == 0 {
            return 0;
        }
        let starts = (capacity as f64 / episode_len.max(1.0)).ceil() as usize;
        (capacity + starts + actors).min(2 * capacity)
    }

    /// Bytes of observations in a full buffer (as
    /// [`ObsLayout::frames_at_capacity`]): the f32 vectors twice (`obs`,
    /// `next_obs`), the frames, and two u32 frame pointers per transition.
    /// The frames' most is `2 * capacity` (episodes of one step), as many
    /// as when each image was stored twice.
    pub fn bytes_at_capacity(&self, capacity: usize, episode_len: f64, actors: usize) -> u64 {
        let frames = self.frames_at_capacity(capacity, episode_len, actors) as u64;
        let pointers = if self.pixels > 0 { 8 } else { 0 };
        let n = capacity as u64;
        n * (8 * self.vector as u64 + pointers) + frames * self.pixels as u64
    }
}

impl From<usize> for ObsLayout {
    /// A vector observation of `vector` values, no image.
    fn from(vector: usize) -> Self {
        ObsLayout { vector, pixels: 0 }
    }
}

/// What the buffer stores per action: one index, or `dim` floats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionSpec {
    Discrete,
    Continuous { dim: usize },
}

/// One action, as the actor took it.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    Discrete(u32),
    Continuous(Vec<f32>),
}

/// A column of actions, flat: used by the ring buffer and by [`Batch`] so that
/// DQN and DDPG share one storage layout.
#[derive(Debug, Clone, PartialEq)]
pub enum Actions {
    Discrete(Vec<u32>),
    /// Row-major, `values.len() == rows * dim`.
    Continuous {
        dim: usize,
        values: Vec<f32>,
    },
}

impl Actions {
    pub fn new(spec: ActionSpec) -> Self {
        match spec {
            ActionSpec::Discrete => Actions::Discrete(Vec::new()),
            ActionSpec::Continuous { dim } => Actions::Continuous {
                dim,
                values: Vec::new(),
            },
        }
    }

    pub fn spec(&self) -> ActionSpec {
        match self {
            Actions::Discrete(_) => ActionSpec::Discrete,
            Actions::Continuous { dim, .. } => ActionSpec::Continuous { dim: *dim },
        }
    }

    pub fn len(&self) -> usize {
        match self {
            Actions::Discrete(v) => v.len(),
            Actions::Continuous { dim, values } => values.len().checked_div(*dim).unwrap_or(0),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn clear(&mut self) {
        match self {
            Actions::Discrete(v) => v.clear(),
            Actions::Continuous { values, .. } => values.clear(),
        }
    }

    /// The discrete indices, or `None` for continuous actions.
    pub fn as_discrete(&self) -> Option<&[u32]> {
        match self {
            Actions::Discrete(v) => Some(v),
            Actions::Continuous { .. } => None,
        }
    }

    /// The flat continuous values and their row width, or `None`.
    pub fn as_continuous(&self) -> Option<(&[f32], usize)> {
        match self {
            Actions::Discrete(_) => None,
            Actions::Continuous { dim, values } => Some((values, *dim)),
        }
    }

    /// Row `i` as an owned [`Action`].
    pub fn get(&self, i: usize) -> Action {
        match self {
            Actions::Discrete(v) => Action::Discrete(v[i]),
            Actions::Continuous { dim, values } => {
                Action::Continuous(values[i * dim..(i + 1) * dim].to_vec())
            }
        }
    }

    pub(super) fn matches(&self, a: &Action) -> bool {
        match (self, a) {
            (Actions::Discrete(_), Action::Discrete(_)) => true,
            (Actions::Continuous { dim, .. }, Action::Continuous(v)) => v.len() == *dim,
            _ => false,
        }
    }

    /// Writes row `i`, appending when `i == len()`. The caller checked `matches`.
    pub(super) fn set(&mut self, i: usize, a: &Action) {
        match (self, a) {
            (Actions::Discrete(v), Action::Discrete(x)) => {
                if i == v.len() {
                    v.push(*x)
                } else {
                    v[i] = *x
                }
            }
            (Actions::Continuous { dim, values }, Action::Continuous(x)) => {
                if i * *dim == values.len() {
                    values.extend_from_slice(x)
                } else {
                    values[i * *dim..(i + 1) * *dim].copy_from_slice(x)
                }
            }
            _ => unreachable!("action kind checked before set"),
        }
    }

    /// Appends row `i` of `src` (same spec).
    pub fn push_row_of(&mut self, src: &Actions, i: usize) {
        match (self, src) {
            (Actions::Discrete(v), Actions::Discrete(s)) => v.push(s[i]),
            (Actions::Continuous { values, .. }, Actions::Continuous { dim, values: s }) => {
                values.extend_from_slice(&s[i * dim..(i + 1) * dim])
            }
            _ => unreachable!("batch actions share the buffer's spec"),
        }
    }
}

/// One environment step as an actor saw it.
///
/// `terminated` and `truncated` stay apart: only termination zeroes the
/// bootstrap; either one ends the actor's episode in the buffer. `next_obs`
/// must be the step's own final observation, never the first observation of
/// the episode a vector env autoreset into.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub obs: Vec<f32>,
    pub action: Action,
    pub reward: f32,
    pub next_obs: Vec<f32>,
    /// The image of `obs` (uint8, HWC), empty without one.
    pub pixels: Vec<u8>,
    /// The image of `next_obs`.
    pub next_pixels: Vec<u8>,
    pub terminated: bool,
    pub truncated: bool,
}

impl Transition {
    /// Whether this step ends its episode (by either cause).
    pub fn ends_episode(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Where the learner stands: step `l` of `L`. Drives beta annealing and the
/// backtrack horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub step: u64,
    pub total: u64,
}

impl Progress {
    pub fn new(step: u64, total: u64) -> Self {
        Progress { step, total }
    }

    /// `min(1, l / (part * L))`; 1 when `part * L` is 0 (schedule already done).
    pub fn fraction_of(&self, part: f64) -> f64 {
        let span = part * self.total as f64;
        if span > 0.0 {
            (self.step as f64 / span).min(1.0)
        } else {
            1.0
        }
    }

    /// Beta annealed linearly from `beta0` to 1 over the whole run.
    pub fn beta(&self, beta0: f64) -> f64 {
        beta0 + (1.0 - beta0) * self.fraction_of(1.0)
    }
}

/// A mini-batch of `M` transitions in flat, row-major arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Transition ids (see [`Replay::push`]); hand them back to
    /// [`Replay::update_priorities`]. Ids of transitions evicted meanwhile
    /// are ignored there.
    pub indices: Vec<u64>,
    pub obs_dim: usize,
    /// `[M * obs_dim]`.
    pub obs: Vec<f32>,
    /// `[M * obs_dim]`.
    pub next_obs: Vec<f32>,
    /// uint8 bytes per image, 0 without images.
    pub pixel_len: usize,
    /// `[M * pixel_len]`, uint8 as stored.
    pub pixels: Vec<u8>,
    /// `[M * pixel_len]`.
    pub next_pixels: Vec<u8>,
    pub actions: Actions,
    pub rewards: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// Importance-sampling weights, max-normalised (1 for uniform replay).
    pub weights: Vec<f32>,
}

impl Batch {
    pub fn new(layout: impl Into<ObsLayout>, spec: ActionSpec) -> Self {
        let layout = layout.into();
        Batch {
            indices: Vec::new(),
            obs_dim: layout.vector,
            obs: Vec::new(),
            next_obs: Vec::new(),
            pixel_len: layout.pixels,
            pixels: Vec::new(),
            next_pixels: Vec::new(),
            actions: Actions::new(spec),
            rewards: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            weights: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.indices.len()
    }

    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// Appends row `i` of `src` (same shape), with IS weight `weight`.
    pub(super) fn push_row(&mut self, src: &Batch, i: usize, weight: f32) {
        let d = src.obs_dim;
        self.indices.push(src.indices[i]);
        self.obs.extend_from_slice(&src.obs[i * d..(i + 1) * d]);
        self.next_obs
            .extend_from_slice(&src.next_obs[i * d..(i + 1) * d]);
        let p = src.pixel_len;
        self.pixels
            .extend_from_slice(&src.pixels[i * p..(i + 1) * p]);
        self.next_pixels
            .extend_from_slice(&src.next_pixels[i * p..(i + 1) * p]);
        self.actions.push_row_of(&src.actions, i);
        self.rewards.push(src.rewards[i]);
        self.terminated.push(src.terminated[i]);
        self.truncated.push(src.truncated[i]);
        self.weights.push(weight);
    }

    pub(super) fn clear(&mut self) {
        self.indices.clear();
        self.obs.clear();
        self.next_obs.clear();
        self.pixels.clear();
        self.next_pixels.clear();
        self.actions.clear();
        self.rewards.clear();
        self.terminated.clear();
        self.truncated.clear();
        self.weights.clear();
    }
}

#[cfg(test)]
impl Batch {
    /// Learner tests: appends id `i` with `obs`, `next_obs` and the reward
    /// drawn uniform in [-1, 1), in that order, then random images when the
    /// batch has them; the caller adds the flags,
    /// the weight and the action.
    pub(crate) fn push_random_row(&mut self, i: usize, rng: &mut impl rand::RngExt) {
        let d = self.obs_dim;
        self.indices.push(i as u64);
        self.obs
            .extend((0..d).map(|_| rng.random::<f32>() * 2.0 - 1.0));
        self.next_obs
            .extend((0..d).map(|_| rng.random::<f32>() * 2.0 - 1.0));
        self.rewards.push(rng.random::<f32>() * 2.0 - 1.0);
        let p = self.pixel_len;
        self.pixels.extend((0..p).map(|_| rng.random::<u8>()));
        self.next_pixels.extend((0..p).map(|_| rng.random::<u8>()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_schedules() {
        let p = Progress::new(25, 100);
        assert_eq!(p.fraction_of(1.0), 0.25);
        assert_eq!(p.fraction_of(0.5), 0.5);
        assert_eq!(Progress::new(80, 100).fraction_of(0.5), 1.0);
        assert_eq!(Progress::new(3, 0).fraction_of(1.0), 1.0);
        assert_eq!(p.fraction_of(0.0), 1.0);
        assert!((p.beta(0.4) - 0.55).abs() < 1e-12);
        assert_eq!(Progress::new(200, 100).beta(0.4), 1.0);
    }

    #[test]
    fn actions_round_trip_both_kinds() {
        let mut d = Actions::new(ActionSpec::Discrete);
        d.set(0, &Action::Discrete(3));
        d.set(1, &Action::Discrete(1));
        d.set(0, &Action::Discrete(2));
        assert_eq!(d.as_discrete(), Some(&[2u32, 1][..]));
        assert!(!d.matches(&Action::Continuous(vec![0.0])));

        let mut c = Actions::new(ActionSpec::Continuous { dim: 2 });
        c.set(0, &Action::Continuous(vec![1.0, 2.0]));
        c.set(1, &Action::Continuous(vec![3.0, 4.0]));
        c.set(0, &Action::Continuous(vec![5.0, 6.0]));
        assert_eq!(c.len(), 2);
        assert_eq!(c.get(0), Action::Continuous(vec![5.0, 6.0]));
        assert!(!c.matches(&Action::Continuous(vec![1.0])));
        assert!(!c.matches(&Action::Discrete(0)));
    }
}
