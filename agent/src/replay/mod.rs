//! Experience replay for the off-policy learners (Algorithm 1, lines 5-9).
//!
//! One ring buffer of at most `N_m` transitions (`storage`) evicts the
//! oldest, and a sampler on top of it decides what the learner sees:
//! [`uniform`] (DQN), [`prioritized`] (PER DQN) and [`backtrack`] (BT DQN /
//! BT DDPG, optionally combined with PER). Costs of every operation are in
//! `agent/REPLAY.md`.
//!
//! Vector observations are stored twice, as `obs` and `next_obs`, instead of
//! being shared between consecutive transitions: with vector autoreset the
//! next observation of an episode's last step is not the next row's
//! observation, and storing both keeps every row self-contained (at 2x the
//! vector memory, which is small). Images are stored once (`frames`): a
//! transition's `next_pixels` and the same actor's next `pixels` share a
//! frame, and an episode's final image has a frame of its own.
//!
//! An observation is an f32 vector (a state task's whole observation, or the
//! proprioceptive part beside an image) and optionally a uint8 image (HWC,
//! frame stack in the channels): images stay uint8 in the buffer and in the
//! batch, and become f32 in [0, 1] only on the way into the net
//! (`net::conv::images`).

/// The [`Replay`] methods every sampler forwards to its `storage` field.
macro_rules! storage_accessors {
    () => {
        fn len(&self) -> usize {
            self.storage.len()
        }

        fn capacity(&self) -> usize {
            self.storage.capacity()
        }

        fn obs_dim(&self) -> usize {
            self.storage.obs_dim()
        }

        fn pixel_len(&self) -> usize {
            self.storage.pixel_len()
        }

        fn image_bytes(&self) -> usize {
            self.storage.image_bytes()
        }

        fn action_spec(&self) -> ActionSpec {
            self.storage.spec()
        }
    };
}

mod alias;
pub mod backtrack;
mod frames;
pub mod prioritized;
pub mod snapshot;
mod storage;
pub mod sum_tree;
pub mod uniform;

#[cfg(test)]
mod stats;

use rand::Rng;

use crate::array_file::ArrayFile;
pub use backtrack::{BacktrackConfig, BacktrackReplay};
pub use prioritized::{PerConfig, PrioritizedReplay, TdPriority};
pub use storage::EndKind;
pub use sum_tree::SumTree;
pub use uniform::UniformReplay;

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

    fn matches(&self, a: &Action) -> bool {
        match (self, a) {
            (Actions::Discrete(_), Action::Discrete(_)) => true,
            (Actions::Continuous { dim, .. }, Action::Continuous(v)) => v.len() == *dim,
            _ => false,
        }
    }

    /// Writes row `i`, appending when `i == len()`. The caller checked `matches`.
    fn set(&mut self, i: usize, a: &Action) {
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
    fn push_row(&mut self, src: &Batch, i: usize, weight: f32) {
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

    fn clear(&mut self) {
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

/// The interface the learner calls; every sampler owns its ring buffer.
///
/// The RNG is passed in (as `&mut dyn Rng`, so that the trait stays object
/// safe) so that the learner owns one seeded, serialisable stream.
pub trait Replay {
    /// Stores a transition of actor `actor` (0-based; any number of actors may
    /// interleave), evicting the oldest one when full. A terminated or
    /// truncated transition closes that actor's running episode. Returns the
    /// transition's id: a serial number, its slot is `id % capacity`.
    fn push(&mut self, actor: usize, t: &Transition) -> Result<u64, ReplayError>;

    /// Ends `actor`'s running episode as truncated: its last stored
    /// transition gets `truncated = true`, and the samplers see the episode
    /// end there. For an episode cut short outside its env (the env-server
    /// was lost); a no-op when the actor has no running episode.
    fn truncate(&mut self, actor: usize);

    /// Draws `batch_size` transitions (with replacement) into `out`, reusing
    /// its allocations.
    fn sample_into(
        &mut self,
        batch_size: usize,
        rng: &mut dyn Rng,
        progress: Progress,
        out: &mut Batch,
    ) -> Result<(), ReplayError>;

    /// Feeds back |TD error| per sampled id. A no-op for samplers without
    /// priorities; ids no longer in the buffer are skipped.
    fn update_priorities(&mut self, indices: &[u64], td_errors: &[f32]) -> Result<(), ReplayError>;

    /// The whole buffer, borrowed: rows, write position, each actor's
    /// running episode, the sampler's state ([`snapshot::save`]).
    fn snapshot(&self) -> snapshot::Snapshot<'_>;

    /// Reads what [`Replay::snapshot`] saved into this empty buffer, built
    /// alike ([`snapshot::load`] checks that first).
    fn restore(&mut self, file: &mut ArrayFile, meta: &snapshot::Meta) -> crate::Result<()>;

    /// Ends every actor's running episode where it stands, as a truncation:
    /// their envs restarted (a resumed run), so those episodes go no further.
    fn cut_episodes(&mut self);

    fn len(&self) -> usize;
    fn capacity(&self) -> usize;
    fn obs_dim(&self) -> usize;
    /// uint8 bytes of each stored image, 0 without images.
    fn pixel_len(&self) -> usize;
    /// Bytes of image frames allocated: the most frames ever in use at once
    /// (about `len * (1 + 1 / episode length)`, at most `2 * capacity`),
    /// `pixel_len` bytes each. The memory the images take now.
    fn image_bytes(&self) -> usize;
    fn action_spec(&self) -> ActionSpec;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// [`Replay::sample_into`] into a fresh batch.
    fn sample(
        &mut self,
        batch_size: usize,
        rng: &mut dyn Rng,
        progress: Progress,
    ) -> Result<Batch, ReplayError> {
        let layout = ObsLayout {
            vector: self.obs_dim(),
            pixels: self.pixel_len(),
        };
        let mut out = Batch::new(layout, self.action_spec());
        self.sample_into(batch_size, rng, progress, &mut out)?;
        Ok(out)
    }
}

/// The sampler half of an algorithm: which transitions the learner sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum SamplerKind {
    /// Uniform over the buffer.
    #[serde(rename = "uniform")]
    Uniform,
    /// Prioritized by TD error (PER).
    #[serde(rename = "per")]
    Per,
    /// Backtrack sampling: weights by distance to the episode's end.
    #[serde(rename = "bt")]
    Bt,
    /// Backtrack weights times TD-error priorities.
    #[serde(rename = "bt+per")]
    BtPer,
}

impl SamplerKind {
    pub const ALL: [SamplerKind; 4] = [
        SamplerKind::Uniform,
        SamplerKind::Per,
        SamplerKind::Bt,
        SamplerKind::BtPer,
    ];

    /// The config's name for it.
    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::Uniform => "uniform",
            SamplerKind::Per => "per",
            SamplerKind::Bt => "bt",
            SamplerKind::BtPer => "bt+per",
        }
    }
}

/// Builds the sampler `kind` over a buffer of `capacity` transitions, with
/// the PER and backtrack parameters it uses.
pub fn build(
    capacity: usize,
    layout: impl Into<ObsLayout>,
    spec: ActionSpec,
    kind: SamplerKind,
    per: &PerConfig,
    backtrack: &BacktrackConfig,
) -> Result<Box<dyn Replay + Send>, ReplayError> {
    let layout = layout.into();
    let bt = |p| BacktrackReplay::new(capacity, layout, spec, backtrack.clone(), p);
    Ok(match kind {
        SamplerKind::Uniform => Box::new(UniformReplay::new(capacity, layout, spec)?),
        SamplerKind::Per => Box::new(PrioritizedReplay::new(capacity, layout, spec, per.clone())?),
        SamplerKind::Bt => Box::new(bt(None)?),
        SamplerKind::BtPer => {
            per.validate()?;
            Box::new(bt(Some(per.priority()))?)
        }
    })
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

    /// Image rows go in and come out uint8, byte for byte beside their own
    /// vector, action and reward, through every sampler (evictions included);
    /// the net sees them only through `images`, scaled to [0, 1].
    #[test]
    fn pixel_rows_round_trip_through_every_sampler() {
        let layout = ObsLayout {
            vector: 1,
            pixels: 6,
        };
        let image = |id: u64, next: u8| -> Vec<u8> {
            (0..6)
                .map(|k| (id as u8 * 40 + next * 20 + k) ^ 0x80)
                .collect()
        };
        for kind in SamplerKind::ALL {
            let (per, bt) = (PerConfig::default(), BacktrackConfig::default());
            let mut r = build(4, layout, ActionSpec::Discrete, kind, &per, &bt).unwrap();
            for id in 0..6u64 {
                let t = Transition {
                    obs: vec![id as f32],
                    action: Action::Discrete(id as u32),
                    reward: id as f32,
                    next_obs: vec![id as f32 + 0.5],
                    pixels: image(id, 0),
                    next_pixels: image(id, 1),
                    terminated: id % 3 == 2,
                    truncated: false,
                };
                assert_eq!(r.push(0, &t).unwrap(), id);
            }
            assert_eq!(r.pixel_len(), 6);
            let mut rng = rand_pcg::Pcg64::new(3, 4);
            let b = r.sample(32, &mut rng, Progress::new(6, 10)).unwrap();
            assert_eq!(
                (b.pixel_len, b.pixels.len(), b.next_pixels.len()),
                (6, 192, 192)
            );
            for i in 0..b.len() {
                let id = b.indices[i];
                assert!(id >= 2, "{kind:?}: evicted transition {id} drawn");
                assert_eq!(b.obs[i], id as f32);
                assert_eq!(b.actions.as_discrete().unwrap()[i], id as u32);
                assert_eq!(&b.pixels[i * 6..(i + 1) * 6], &image(id, 0)[..]);
                assert_eq!(&b.next_pixels[i * 6..(i + 1) * 6], &image(id, 1)[..]);
            }
            let shape = crate::net::ImageShape {
                height: 1,
                width: 2,
                channels: 3,
            };
            let x = crate::net::images(&b.pixels, 32, shape).unwrap();
            let scaled: Vec<f32> = x.flatten_all().unwrap().to_vec1().unwrap();
            for (v, &p) in scaled.iter().zip(&b.pixels) {
                assert_eq!(*v, p as f32 / 255.0);
            }
            r.update_priorities(&b.indices, &[0.5; 32]).unwrap();

            let mut bad = Transition {
                obs: vec![0.0],
                action: Action::Discrete(0),
                reward: 0.0,
                next_obs: vec![0.0],
                pixels: vec![0; 5],
                next_pixels: vec![0; 6],
                terminated: false,
                truncated: false,
            };
            assert_eq!(
                r.push(0, &bad).unwrap_err(),
                ReplayError::PixelLen {
                    expected: 6,
                    got: 5
                }
            );
            bad.pixels = vec![0; 6];
            bad.next_pixels.clear();
            assert!(r.push(0, &bad).is_err());
        }
    }

    /// The `robotic-grasping` preset's buffer: 150,000 transitions of
    /// 84x84 RGB frames beside 4 floats, from 8 actors.
    #[test]
    fn bytes_at_capacity_of_the_grasp_buffer() {
        let layout = ObsLayout {
            vector: 4,
            pixels: 84 * 84 * 3,
        };
        assert_eq!(layout.frames_at_capacity(150_000, 50.0, 8), 153_008);
        let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
        let full = layout.bytes_at_capacity(150_000, 50.0, 8);
        assert_eq!(full, 150_000 * (32 + 8) + 153_008 * 21_168);
        assert!((gib(full) - 3.02).abs() < 0.01, "{}", gib(full));
        // Episodes of one step: every image twice, as before frames were shared.
        assert_eq!(layout.frames_at_capacity(150_000, 1.0, 8), 300_000);
        assert_eq!(ObsLayout::from(3).bytes_at_capacity(10, 5.0, 1), 10 * 24);
    }

    #[test]
    fn build_every_sampler() {
        for kind in SamplerKind::ALL {
            let (per, bt) = (PerConfig::default(), BacktrackConfig::default());
            let mut r = build(8, 2, ActionSpec::Continuous { dim: 1 }, kind, &per, &bt).unwrap();
            let t = Transition {
                obs: vec![0.0, 1.0],
                action: Action::Continuous(vec![0.5]),
                reward: 1.0,
                next_obs: vec![1.0, 2.0],
                pixels: Vec::new(),
                next_pixels: Vec::new(),
                terminated: true,
                truncated: false,
            };
            r.push(0, &t).unwrap();
            let mut rng = rand_pcg::Pcg64::new(1, 2);
            let b = r.sample(4, &mut rng, Progress::new(0, 10)).unwrap();
            assert_eq!(b.len(), 4);
            assert_eq!(b.obs, [0.0, 1.0].repeat(4));
            assert_eq!(b.next_obs, [1.0, 2.0].repeat(4));
            assert_eq!(b.actions.as_continuous(), Some((&[0.5f32; 4][..], 1)));
            assert_eq!(b.weights, vec![1.0; 4]);
            r.update_priorities(&b.indices, &[0.1; 4]).unwrap();
        }
    }
}
