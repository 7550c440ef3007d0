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
//! (`nets::conv::images`).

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
pub mod array_file;
pub mod backtrack;
mod data;
mod frames;
pub mod prioritized;
pub mod snapshot;
mod storage;
pub mod sum_tree;
pub mod uniform;

#[cfg(test)]
mod stats;

use rand::Rng;

use crate::replay::array_file::ArrayFile;
pub use backtrack::{BacktrackConfig, BacktrackReplay, HorizonBy, IsNorm};
use data::check_lengths;
pub use data::{Action, ActionSpec, Actions, Batch, ObsLayout, Progress, ReplayError, Transition};
pub use prioritized::{PerConfig, PrioritizedReplay, TdPriority};
pub use storage::EndKind;
pub use sum_tree::SumTree;
pub use uniform::UniformReplay;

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
            let shape = crate::nets::ImageShape {
                height: 1,
                width: 2,
                channels: 3,
            };
            let x = crate::nets::images(&b.pixels, 32, shape).unwrap();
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
