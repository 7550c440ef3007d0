//! The ring buffer under every sampler, and each actor's running episode.
//!
//! Slots fill `0..N_m` in order, then the oldest is overwritten, so the id of
//! a transition (a serial number) gives its slot as `id % capacity` and the
//! occupied slots are always `0..len`.
//!
//! Images are not in the rows: each slot points at its `pixels` and
//! `next_pixels` frames in [`Frames`], where an actor's transitions of one
//! episode share the frame one ends on and the next starts from.

use std::collections::VecDeque;

use super::frames::Frames;
use super::snapshot::{Meta, Shape, Snapshot};
use super::{ActionSpec, Actions, Batch, ObsLayout, ReplayError, SamplerKind, Transition};
use crate::replay::array_file::{Array, ArrayFile};
use crate::Result;

/// How an episode ended. Termination wins when both flags are set: the
/// state is absorbing whatever the time limit says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EndKind {
    Terminated,
    Truncated,
}

/// The surviving transitions of an episode that has just ended, oldest first:
/// they are consecutive steps ending at the last one, so the slot at position
/// `k` has backtrack distance `slots.len() - 1 - k`.
#[derive(Debug)]
pub(crate) struct EndedEpisode {
    pub slots: Vec<usize>,
    pub kind: EndKind,
}

/// What one push did, for the sampler to mirror.
#[derive(Debug)]
pub(crate) struct Pushed {
    pub slot: usize,
    pub id: u64,
    /// The slot held an older transition, now gone.
    pub evicted: bool,
    pub ended: Option<EndedEpisode>,
}

#[derive(Debug, Default)]
struct RunningEpisode {
    /// Slots of this episode's transitions still stored, oldest first.
    slots: VecDeque<usize>,
    /// Steps taken so far, evicted ones included.
    steps: u64,
    /// The id of the actor's latest transition (of this episode or the one
    /// before): the next may start from its `next_pixels` frame.
    last: Option<u64>,
}

#[derive(Debug)]
pub(crate) struct Storage {
    capacity: usize,
    /// The stored rows by slot, images aside: `indices` holds their ids,
    /// `weights`, `pixels` and `next_pixels` stay empty.
    rows: Batch,
    /// uint8 bytes per image, 0 without images.
    pixel_len: usize,
    /// The images, each stored once.
    frames: Frames,
    /// Per slot, the frame of its `pixels` (empty without images).
    frame: Vec<u32>,
    /// Per slot, the frame of its `next_pixels` (empty without images).
    next_frame: Vec<u32>,
    actors: Vec<u32>,
    next_id: u64,
    episodes: Vec<RunningEpisode>,
    longest_episode: u64,
}

impl Storage {
    pub fn new(capacity: usize, layout: ObsLayout, spec: ActionSpec) -> Result<Self, ReplayError> {
        if capacity == 0 || capacity > u32::MAX as usize {
            return Err(ReplayError::Capacity(capacity));
        }
        if layout.pixels > 0 && 2 * capacity > u32::MAX as usize {
            // Frame numbers are u32, and up to two frames per slot are in use.
            return Err(ReplayError::Config(format!(
                "a buffer of images holds at most {} transitions, not {capacity}",
                u32::MAX / 2
            )));
        }
        let rows = Batch::new(
            ObsLayout {
                vector: layout.vector,
                pixels: 0,
            },
            spec,
        );
        // The frames' reserve is taken once: at most two per slot are ever
        // in use, and pages are only touched when written (frames.rs).
        let (frame, next_frame) = if layout.pixels > 0 {
            (Vec::with_capacity(capacity), Vec::with_capacity(capacity))
        } else {
            (Vec::new(), Vec::new())
        };
        Ok(Storage {
            capacity,
            rows,
            pixel_len: layout.pixels,
            frames: Frames::new(layout.pixels, 2 * capacity),
            frame,
            next_frame,
            actors: Vec::new(),
            next_id: 0,
            episodes: Vec::new(),
            longest_episode: 0,
        })
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn obs_dim(&self) -> usize {
        self.rows.obs_dim
    }

    pub fn pixel_len(&self) -> usize {
        self.pixel_len
    }

    /// Bytes of frames allocated: the most ever in use at once, each
    /// `pixel_len` bytes (at most `2 * capacity` of them).
    pub fn image_bytes(&self) -> usize {
        self.frames.bytes_len()
    }

    pub fn spec(&self) -> ActionSpec {
        self.rows.actions.spec()
    }

    /// Length (in steps) of the longest episode that has ended so far, 0 if none.
    pub fn longest_episode(&self) -> u64 {
        self.longest_episode
    }

    /// Ids of the stored transitions, oldest first.
    #[cfg(test)]
    pub fn stored_ids(&self) -> std::ops::Range<u64> {
        self.next_id - self.len() as u64..self.next_id
    }

    /// The slot of `id` if that transition is still stored.
    pub fn slot_of(&self, id: u64) -> Option<usize> {
        let slot = (id % self.capacity as u64) as usize;
        (self.rows.indices.get(slot) == Some(&id)).then_some(slot)
    }

    pub fn push(&mut self, actor: usize, t: &Transition) -> Result<Pushed, ReplayError> {
        let d = self.obs_dim();
        for got in [t.obs.len(), t.next_obs.len()] {
            if got != d {
                return Err(ReplayError::ObsDim { expected: d, got });
            }
        }
        let p = self.pixel_len();
        for got in [t.pixels.len(), t.next_pixels.len()] {
            if got != p {
                return Err(ReplayError::PixelLen { expected: p, got });
            }
        }
        if !self.rows.actions.matches(&t.action) {
            return Err(ReplayError::ActionMismatch {
                expected: self.spec(),
            });
        }
        let actor32 = u32::try_from(actor)
            .map_err(|_| ReplayError::Config(format!("actor id {actor} exceeds u32")))?;
        if actor >= self.episodes.len() {
            self.episodes
                .resize_with(actor + 1, RunningEpisode::default);
        }

        let id = self.next_id;
        self.next_id += 1;
        let slot = (id % self.capacity as u64) as usize;
        let evicted = slot < self.len();
        if p > 0 {
            self.store_images(actor, slot, evicted, t);
        }
        if evicted {
            // The globally oldest transition is also the oldest of its
            // episode, so if that episode still runs it sits at the front.
            let old = &mut self.episodes[self.actors[slot] as usize];
            if old.slots.front() == Some(&slot) {
                old.slots.pop_front();
            }
            let r = &mut self.rows;
            r.obs[slot * d..(slot + 1) * d].copy_from_slice(&t.obs);
            r.next_obs[slot * d..(slot + 1) * d].copy_from_slice(&t.next_obs);
            r.rewards[slot] = t.reward;
            r.terminated[slot] = t.terminated;
            r.truncated[slot] = t.truncated;
            r.indices[slot] = id;
            self.actors[slot] = actor32;
        } else {
            let r = &mut self.rows;
            r.obs.extend_from_slice(&t.obs);
            r.next_obs.extend_from_slice(&t.next_obs);
            r.rewards.push(t.reward);
            r.terminated.push(t.terminated);
            r.truncated.push(t.truncated);
            r.indices.push(id);
            self.actors.push(actor32);
        }
        self.rows.actions.set(slot, &t.action);

        let ep = &mut self.episodes[actor];
        ep.slots.push_back(slot);
        ep.steps += 1;
        ep.last = Some(id);
        let ended = t.ends_episode().then(|| {
            let kind = if t.terminated {
                EndKind::Terminated
            } else {
                EndKind::Truncated
            };
            self.longest_episode = self.longest_episode.max(ep.steps);
            ep.steps = 0;
            EndedEpisode {
                slots: ep.slots.drain(..).collect(),
                kind,
            }
        });
        Ok(Pushed {
            slot,
            id,
            evicted,
            ended,
        })
    }

    /// Points `slot` at `t`'s images, before its row is overwritten. Its
    /// `pixels` share the frame of the actor's latest `next_pixels` when
    /// that transition is still stored and the bytes are equal (the same
    /// episode going on), else get a frame of their own; its `next_pixels`
    /// always get a new one. The old tenant's frames are released before
    /// any is added, so at most `2 * capacity` are ever in use.
    fn store_images(&mut self, actor: usize, slot: usize, evicted: bool, t: &Transition) {
        let shared = self.episodes[actor]
            .last
            .and_then(|id| self.slot_of(id))
            .map(|q| self.next_frame[q])
            .filter(|&f| self.frames.get(f) == t.pixels.as_slice());
        if let Some(f) = shared {
            // Counted before the old tenant lets go: it may be the actor's latest.
            self.frames.share(f);
        }
        if evicted {
            self.frames.release(self.frame[slot]);
            self.frames.release(self.next_frame[slot]);
        }
        let obs = shared.unwrap_or_else(|| self.frames.add(&t.pixels));
        let next = self.frames.add(&t.next_pixels);
        if evicted {
            self.frame[slot] = obs;
            self.next_frame[slot] = next;
        } else {
            self.frame.push(obs);
            self.next_frame.push(next);
        }
    }

    /// Ends `actor`'s running episode as truncated at its last stored
    /// transition, which is marked so: the episode was cut short outside
    /// the env (its server was lost). `None` if the actor has no running
    /// episode, or none of it is still stored (then it just ends).
    pub fn truncate(&mut self, actor: usize) -> Option<EndedEpisode> {
        let ep = self.episodes.get_mut(actor)?;
        if ep.steps == 0 {
            return None;
        }
        self.longest_episode = self.longest_episode.max(ep.steps);
        ep.steps = 0;
        let &last = ep.slots.back()?;
        self.rows.truncated[last] = true;
        Some(EndedEpisode {
            slots: ep.slots.drain(..).collect(),
            kind: EndKind::Truncated,
        })
    }

    /// The shape of this buffer under sampler `sampler` (the sampler adds its own settings).
    pub fn shape(&self, sampler: SamplerKind) -> Shape {
        Shape {
            sampler: sampler.name().into(),
            capacity: self.capacity,
            obs_dim: self.obs_dim(),
            pixel_len: self.pixel_len(),
            action_dim: match self.spec() {
                ActionSpec::Discrete => None,
                ActionSpec::Continuous { dim } => Some(dim),
            },
            alpha: None,
            buckets: None,
        }
    }

    /// The rows, the write position and each actor's running episode.
    pub fn snapshot(&self, shape: Shape) -> Snapshot<'_> {
        let r = &self.rows;
        let actions = match &r.actions {
            Actions::Discrete(v) => Array::of(v),
            Actions::Continuous { values, .. } => Array::of(values),
        };
        let slots = |e: &RunningEpisode| e.slots.iter().map(|&s| s as u32).collect::<Vec<_>>();
        let (frames, free) = self.frames.arrays();
        let arrays = vec![
            ("rows.ids", Array::of(&r.indices)),
            ("rows.obs", Array::of(&r.obs)),
            ("rows.next_obs", Array::of(&r.next_obs)),
            ("rows.frame", Array::of(&self.frame)),
            ("rows.next_frame", Array::of(&self.next_frame)),
            ("rows.actions", actions),
            ("rows.rewards", Array::of(&r.rewards)),
            ("rows.terminated", Array::bools(&r.terminated)),
            ("rows.truncated", Array::bools(&r.truncated)),
            ("rows.actors", Array::of(&self.actors)),
            ("frames.pixels", Array::of(frames)),
            ("frames.free", Array::of(free)),
            (
                "episodes.lengths",
                Array::owned(self.episodes.iter().map(|e| e.slots.len() as u32).collect()),
            ),
            (
                "episodes.slots",
                Array::owned(self.episodes.iter().flat_map(slots).collect()),
            ),
            (
                "episodes.steps",
                Array::owned(self.episodes.iter().map(|e| e.steps).collect()),
            ),
        ];
        Snapshot {
            meta: Meta {
                shape,
                len: self.len(),
                next_id: self.next_id,
                longest_episode: self.longest_episode,
                max_raw_bits: None,
                td_fall_bits: None,
            },
            arrays,
        }
    }

    /// Reads what [`Storage::snapshot`] wrote into this empty storage, and
    /// checks that it holds together (a slot per id, episodes of stored
    /// slots, frames of stored slots). A snapshot of the layout before
    /// frames were shared (`rows.pixels` and `rows.next_pixels`, each slot's
    /// images whole) is converted as it is read.
    pub fn restore(&mut self, file: &mut ArrayFile, meta: &Meta) -> Result<()> {
        let r = &mut self.rows;
        file.read_into("rows.ids", &mut r.indices)?;
        file.read_into("rows.obs", &mut r.obs)?;
        file.read_into("rows.next_obs", &mut r.next_obs)?;
        match &mut r.actions {
            Actions::Discrete(v) => file.read_into("rows.actions", v)?,
            Actions::Continuous { values, .. } => file.read_into("rows.actions", values)?,
        }
        file.read_into("rows.rewards", &mut r.rewards)?;
        r.terminated = file.read_bools("rows.terminated")?;
        r.truncated = file.read_bools("rows.truncated")?;
        file.read_into("rows.actors", &mut self.actors)?;
        let lengths: Vec<u32> = file.read("episodes.lengths")?;
        let slots: Vec<u32> = file.read("episodes.slots")?;
        let steps: Vec<u64> = file.read("episodes.steps")?;
        self.next_id = meta.next_id;
        self.longest_episode = meta.longest_episode;
        let n = meta.len;
        let (d, a) = (self.obs_dim(), self.rows.actions.len());
        let r = &self.rows;
        let rows_fit = n <= self.capacity
            && [
                r.indices.len(),
                r.rewards.len(),
                r.terminated.len(),
                r.truncated.len(),
            ]
            .iter()
            .chain([&self.actors.len(), &a])
            .all(|&l| l == n)
            && [r.obs.len(), r.next_obs.len()].iter().all(|&l| l == n * d)
            && r.indices.iter().enumerate().all(|(slot, &id)| {
                id < self.next_id && (id % self.capacity as u64) as usize == slot
            });
        let episodes_fit = lengths.len() == steps.len()
            && lengths.iter().map(|&l| l as usize).sum::<usize>() == slots.len()
            && slots.iter().all(|&s| (s as usize) < n)
            && self.actors.iter().all(|&a| (a as usize) < lengths.len());
        if !(rows_fit && episodes_fit) {
            return Err(file.corrupt("the buffer's rows or episodes do not hold together"));
        }
        let mut rest = slots.iter().map(|&s| s as usize);
        self.episodes = lengths
            .iter()
            .zip(steps)
            .map(|(&l, steps)| RunningEpisode {
                slots: rest.by_ref().take(l as usize).collect(),
                steps,
                last: None,
            })
            .collect();
        // Each actor's latest transition is its stored one of the largest
        // id: if it was evicted, so were all the actor's others.
        for (slot, &actor) in self.actors.iter().enumerate() {
            let last = &mut self.episodes[actor as usize].last;
            let id = self.rows.indices[slot];
            *last = Some(last.map_or(id, |l| l.max(id)));
        }
        if file.contains("rows.next_pixels") {
            self.convert_images(file, n)
        } else {
            self.restore_images(file, n)
        }
    }

    /// The frames and each slot's pointers into them, as saved.
    fn restore_images(&mut self, file: &mut ArrayFile, n: usize) -> Result<()> {
        file.read_into("rows.frame", &mut self.frame)?;
        file.read_into("rows.next_frame", &mut self.next_frame)?;
        file.read_into("frames.pixels", self.frames.bytes_mut())?;
        let free: Vec<u32> = file.read("frames.free")?;
        let rows = if self.pixel_len > 0 { n } else { 0 };
        if self.frame.len() != rows || self.next_frame.len() != rows {
            return Err(file.corrupt("the buffer's frame pointers are not one per slot"));
        }
        let pointers = self.frame.iter().chain(&self.next_frame).copied();
        self.frames
            .rebuild(pointers, free)
            .map_err(|msg| file.corrupt(msg))
    }

    /// A snapshot of the layout before frames were shared: `rows.pixels`
    /// become frames 0..n (slot i's is frame i), then each
    /// `rows.next_pixels` row, streamed, shares the frame of the same
    /// actor's next stored transition when the bytes are equal, or gets its
    /// own. The batches are the saved buffer's; the frames are at most
    /// those of today's layout, as if its pushes had been made here.
    fn convert_images(&mut self, file: &mut ArrayFile, n: usize) -> Result<()> {
        let (p, frames) = (self.pixel_len, &mut self.frames);
        let rows = if p > 0 { n } else { 0 };
        file.read_rows("rows.pixels", rows, p, |slot, row| {
            // A fresh pool hands out frames 0, 1, ...: frame i is slot i's.
            let f = frames.add(row);
            debug_assert_eq!(f as usize, slot);
            Ok(())
        })?;
        if p == 0 {
            return file.read_rows("rows.next_pixels", 0, 0, |_, _| Ok(()));
        }
        self.frame = (0..n as u32).collect();
        // The same actor's next stored transition, by slot.
        let mut next_of = vec![None; n];
        let mut latest: Vec<Option<usize>> = vec![None; self.episodes.len()];
        let first = self.next_id.checked_sub(n as u64);
        for id in first.into_iter().flat_map(|f| f..self.next_id) {
            let slot = (id % self.capacity as u64) as usize;
            if self.rows.indices[slot] != id {
                return Err(file.corrupt("the buffer's ids are not the latest ones"));
            }
            let latest = &mut latest[self.actors[slot] as usize];
            if let Some(q) = latest.replace(slot) {
                next_of[q] = Some(slot as u32);
            }
        }
        let (frames, next_frame) = (&mut self.frames, &mut self.next_frame);
        next_frame.clear();
        file.read_rows("rows.next_pixels", n, p, |slot, row| {
            let f = match next_of[slot] {
                Some(j) if frames.get(j) == row => {
                    frames.share(j);
                    j
                }
                _ => frames.add(row),
            };
            next_frame.push(f);
            Ok(())
        })
    }

    /// Ends every actor's running episode where it stands, as truncated.
    pub fn cut_episodes(&mut self) -> Vec<EndedEpisode> {
        (0..self.episodes.len())
            .filter_map(|actor| self.truncate(actor))
            .collect()
    }

    /// The reward of the transition in `slot`.
    pub fn reward(&self, slot: usize) -> f32 {
        self.rows.rewards[slot]
    }

    /// The id of the transition in `slot`.
    pub fn id_of(&self, slot: usize) -> u64 {
        self.rows.indices[slot]
    }

    /// Appends the transition in `slot` to `out`, with IS weight `weight`.
    pub fn gather(&self, slot: usize, weight: f32, out: &mut Batch) {
        out.push_row(&self.rows, slot, weight);
        if self.pixel_len > 0 {
            out.pixels
                .extend_from_slice(self.frames.get(self.frame[slot]));
            out.next_pixels
                .extend_from_slice(self.frames.get(self.next_frame[slot]));
        }
    }

    /// Checks the frames against the slots' pointers: counts, free list,
    /// the reserve untouched.
    #[cfg(test)]
    pub fn check_frames(&self) {
        let pointers: Vec<u32> = self.frame.iter().chain(&self.next_frame).copied().collect();
        self.frames.check(&pointers);
        assert!(self.frames.count() <= 2 * self.capacity);
        assert_eq!(
            self.frames.max(),
            2 * self.capacity * (self.pixel_len > 0) as usize
        );
        assert_eq!(self.frames.reserved(), self.frames.max() * self.pixel_len);
    }

    /// Resets `out` for a batch of this buffer's shape and returns how many
    /// transitions are stored; [`ReplayError::Empty`] (with `out` untouched)
    /// if none.
    pub fn prepare(&self, out: &mut Batch) -> Result<usize, ReplayError> {
        if self.len() == 0 {
            return Err(ReplayError::Empty);
        }
        out.clear();
        out.obs_dim = self.obs_dim();
        out.pixel_len = self.pixel_len();
        if out.actions.spec() != self.spec() {
            out.actions = Actions::new(self.spec());
        }
        Ok(self.len())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use std::collections::HashMap;

    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    use super::*;
    use crate::replay::Action;

    /// Transitions of several actors as vector envs give them: within an
    /// episode an actor's `pixels` are its previous `next_pixels`; after an
    /// episode ends (autoreset), after [`Envs::restart`] (a lost server, a
    /// resumed run) and now and then mid-episode (a caller breaking the
    /// rule: sharing goes by the bytes) they are a fresh image. Bytes are
    /// drawn from two values, so unrelated equal images occur too. The
    /// vector holds a serial number.
    pub struct Envs {
        layout: ObsLayout,
        spec: ActionSpec,
        current: Vec<Vec<u8>>,
        serial: u64,
        /// Per step, the chance of a termination and of a truncation.
        pub ends: (f64, f64),
    }

    impl Envs {
        pub fn new(layout: ObsLayout, spec: ActionSpec, actors: usize, rng: &mut Pcg64) -> Self {
            let current = (0..actors).map(|_| image(layout, rng)).collect();
            Envs {
                layout,
                spec,
                current,
                serial: 0,
                ends: (0.06, 0.04),
            }
        }

        pub fn actors(&self) -> usize {
            self.current.len()
        }

        /// Actor `a`'s next transition.
        pub fn step(&mut self, a: usize, rng: &mut Pcg64) -> Transition {
            self.serial += 1;
            let d = self.layout.vector;
            let vector = |rng: &mut Pcg64, serial: u64| -> Vec<f32> {
                let mut v: Vec<f32> = (0..d).map(|_| rng.random()).collect();
                if let Some(x) = v.first_mut() {
                    *x = serial as f32;
                }
                v
            };
            if rng.random_bool(0.02) {
                self.current[a] = image(self.layout, rng);
            }
            let next_pixels = image(self.layout, rng);
            let u: f64 = rng.random();
            let t = Transition {
                obs: vector(rng, self.serial),
                action: match self.spec {
                    ActionSpec::Discrete => Action::Discrete(rng.random_range(0..3)),
                    ActionSpec::Continuous { dim } => {
                        Action::Continuous((0..dim).map(|_| rng.random()).collect())
                    }
                },
                reward: rng.random(),
                next_obs: vector(rng, self.serial),
                pixels: std::mem::replace(&mut self.current[a], next_pixels.clone()),
                next_pixels,
                terminated: u < self.ends.0,
                truncated: (self.ends.0..self.ends.0 + self.ends.1).contains(&u),
            };
            if t.ends_episode() {
                self.restart(a, rng);
            }
            t
        }

        /// Actor `a`'s env starts a new episode.
        pub fn restart(&mut self, a: usize, rng: &mut Pcg64) {
            self.current[a] = image(self.layout, rng);
        }
    }

    fn image(layout: ObsLayout, rng: &mut Pcg64) -> Vec<u8> {
        (0..layout.pixels).map(|_| rng.random_range(0..2)).collect()
    }

    /// The frames hold together, there is one per stored transition plus
    /// one per stored transition that starts a chain (no stored predecessor
    /// of its actor ending on its image), and every slot reads back exactly
    /// what was pushed there, as the rows of images stored whole did.
    fn check_against(s: &Storage, pushed: &HashMap<u64, Transition>) {
        s.check_frames();
        let mut previous: HashMap<u32, u64> = HashMap::new();
        let mut heads = 0;
        for id in s.stored_ids() {
            let slot = s.slot_of(id).unwrap();
            let t = &pushed[&id];
            let actor = s.actors[slot];
            let shared = previous
                .insert(actor, id)
                .is_some_and(|p| pushed[&p].next_pixels == t.pixels);
            heads += !shared as usize;
            let mut b = Batch::new(
                ObsLayout {
                    vector: s.obs_dim(),
                    pixels: s.pixel_len(),
                },
                s.spec(),
            );
            s.gather(slot, 1.0, &mut b);
            assert_eq!(b.indices, [id]);
            assert_eq!((&b.obs, &b.next_obs), (&t.obs, &t.next_obs));
            assert_eq!((&b.pixels, &b.next_pixels), (&t.pixels, &t.next_pixels));
            assert_eq!(b.actions.get(0), t.action);
            assert_eq!(b.rewards, [t.reward]);
            assert_eq!(
                (b.terminated[0], b.truncated[0]),
                (t.terminated, t.truncated)
            );
        }
        let p = s.pixel_len();
        if p > 0 {
            assert_eq!(s.frames.in_use(), s.len() + heads);
            assert_eq!(s.image_bytes(), s.frames.count() * p);
        }
    }

    /// Several actors interleaved, episode ends of both kinds, `truncate`,
    /// `cut_episodes`, images breaking the chain, and eviction (capacities
    /// from 1): after every operation each stored transition reads back as
    /// pushed, and the frames are counted and freed exactly.
    #[test]
    fn images_stored_once_read_back_as_pushed() {
        let layout = ObsLayout {
            vector: 2,
            pixels: 5,
        };
        let mut rng = Pcg64::seed_from_u64(11);
        for capacity in [1, 2, 3, 7, 40] {
            let mut s = Storage::new(capacity, layout, ActionSpec::Discrete).unwrap();
            let mut envs = Envs::new(layout, ActionSpec::Discrete, 4, &mut rng);
            let mut pushed = HashMap::new();
            let mark = |s: &Storage, pushed: &mut HashMap<u64, Transition>, e: &EndedEpisode| {
                let &last = e.slots.last().unwrap();
                pushed.get_mut(&s.rows.indices[last]).unwrap().truncated = true;
            };
            for _ in 0..2000 {
                let a = rng.random_range(0..envs.actors());
                match rng.random_range(0..100) {
                    0 => {
                        for e in s.cut_episodes() {
                            mark(&s, &mut pushed, &e);
                        }
                        (0..envs.actors()).for_each(|a| envs.restart(a, &mut rng));
                    }
                    1..=2 => {
                        if let Some(e) = s.truncate(a) {
                            mark(&s, &mut pushed, &e);
                        }
                        envs.restart(a, &mut rng);
                    }
                    _ => {
                        let t = envs.step(a, &mut rng);
                        let id = s.push(a, &t).unwrap().id;
                        pushed.insert(id, t);
                    }
                }
                check_against(&s, &pushed);
            }
        }
    }

    /// Long episodes of few actors take about one frame per transition.
    #[test]
    fn long_episodes_take_a_frame_per_transition() {
        let layout = ObsLayout {
            vector: 1,
            pixels: 64,
        };
        let mut rng = Pcg64::seed_from_u64(2);
        let mut s = Storage::new(1000, layout, ActionSpec::Discrete).unwrap();
        let mut envs = Envs::new(layout, ActionSpec::Discrete, 2, &mut rng);
        envs.ends = (0.0, 0.0);
        for i in 0..5000 {
            let a = i % 2;
            let mut t = envs.step(a, &mut rng);
            // 50-step episodes, the last truncated.
            t.truncated = (i / 2) % 50 == 49;
            if t.truncated {
                envs.restart(a, &mut rng);
            }
            s.push(a, &t).unwrap();
        }
        s.check_frames();
        // 1000 next images, 20 episode starts, the odd broken chain (2%).
        let frames = s.image_bytes() / 64;
        assert!((1020..1060).contains(&frames), "{frames} frames");
        assert!(frames <= layout.frames_at_capacity(1000, 50.0, 2) + 40);
    }

    /// Episodes of one step: every image is distinct, two frames per slot,
    /// the most the reserve holds (and today's layout took).
    #[test]
    fn one_step_episodes_fill_the_reserve_exactly() {
        let layout = ObsLayout {
            vector: 2,
            pixels: 3,
        };
        let mut s = Storage::new(5, layout, ActionSpec::Discrete).unwrap();
        for i in 0..40u8 {
            let t = Transition {
                pixels: vec![i, 0, 0],
                next_pixels: vec![i, 1, 0],
                ..step(0, i as usize, true, false)
            };
            s.push(0, &t).unwrap();
            s.check_frames();
        }
        assert_eq!(s.image_bytes(), 2 * 5 * 3);
        assert_eq!(layout.frames_at_capacity(5, 1.0, 1), 10);
    }

    /// A transition whose observation encodes `(actor, step)` for checks.
    pub fn step(actor: usize, t: usize, terminated: bool, truncated: bool) -> Transition {
        Transition {
            obs: vec![actor as f32, t as f32],
            action: Action::Discrete(t as u32 % 3),
            reward: t as f32,
            next_obs: vec![actor as f32, t as f32 + 1.0],
            pixels: Vec::new(),
            next_pixels: Vec::new(),
            terminated,
            truncated,
        }
    }

    #[test]
    fn rejects_wrong_shapes() {
        let mut s = Storage::new(4, 2.into(), ActionSpec::Discrete).unwrap();
        let mut t = step(0, 0, false, false);
        t.obs.push(1.0);
        assert_eq!(
            s.push(0, &t).unwrap_err(),
            ReplayError::ObsDim {
                expected: 2,
                got: 3
            }
        );
        let mut t = step(0, 0, false, false);
        t.action = Action::Continuous(vec![1.0]);
        assert!(matches!(
            s.push(0, &t),
            Err(ReplayError::ActionMismatch { .. })
        ));
        assert_eq!(s.len(), 0);
        assert!(Storage::new(0, 2.into(), ActionSpec::Discrete).is_err());
        let images = ObsLayout {
            vector: 0,
            pixels: 1,
        };
        let most = (u32::MAX / 2) as usize;
        assert!(Storage::new(most + 1, images, ActionSpec::Discrete).is_err());
    }

    #[test]
    fn ring_evicts_oldest_and_ids_map_to_slots() {
        let mut s = Storage::new(3, 2.into(), ActionSpec::Discrete).unwrap();
        for t in 0..5 {
            let p = s.push(0, &step(0, t, false, false)).unwrap();
            assert_eq!(p.id, t as u64);
            assert_eq!(p.slot, t % 3);
            assert_eq!(p.evicted, t >= 3);
        }
        assert_eq!(s.len(), 3);
        assert_eq!(s.slot_of(1), None);
        assert_eq!(s.slot_of(4), Some(1));
        let mut b = Batch::new(2, ActionSpec::Discrete);
        s.gather(1, 0.5, &mut b);
        assert_eq!(b.obs, vec![0.0, 4.0]);
        assert_eq!(b.next_obs, vec![0.0, 5.0]);
        assert_eq!(b.actions.as_discrete(), Some(&[1u32][..]));
        assert_eq!((b.rewards[0], b.weights[0], b.indices[0]), (4.0, 0.5, 4));
    }

    #[test]
    fn interleaved_actors_close_their_own_episodes() {
        let mut s = Storage::new(16, 2.into(), ActionSpec::Discrete).unwrap();
        s.push(0, &step(0, 0, false, false)).unwrap();
        s.push(1, &step(1, 0, false, false)).unwrap();
        s.push(0, &step(0, 1, false, false)).unwrap();
        s.push(1, &step(1, 1, false, false)).unwrap();
        let end1 = s.push(1, &step(1, 2, false, true)).unwrap().ended.unwrap();
        assert_eq!((end1.slots, end1.kind), (vec![1, 3, 4], EndKind::Truncated));
        let end0 = s.push(0, &step(0, 2, true, true)).unwrap().ended.unwrap();
        assert_eq!(
            (end0.slots, end0.kind),
            (vec![0, 2, 5], EndKind::Terminated)
        );
        assert_eq!(s.longest_episode(), 3);
        // A new episode of actor 0 starts empty.
        let end = s.push(0, &step(0, 0, true, false)).unwrap().ended.unwrap();
        assert_eq!(end.slots, vec![6]);
    }

    #[test]
    fn truncate_ends_the_running_episode_at_its_last_transition() {
        let mut s = Storage::new(4, 2.into(), ActionSpec::Discrete).unwrap();
        assert!(s.truncate(0).is_none(), "no episode yet");
        s.push(0, &step(0, 0, false, false)).unwrap();
        s.push(1, &step(1, 0, false, false)).unwrap();
        s.push(0, &step(0, 1, false, false)).unwrap();
        let end = s.truncate(0).unwrap();
        assert_eq!((end.slots, end.kind), (vec![0, 2], EndKind::Truncated));
        assert_eq!(s.rows.truncated, vec![false, false, true]);
        assert_eq!(s.rows.terminated, vec![false; 3]);
        assert_eq!(s.longest_episode(), 2);
        assert!(s.truncate(0).is_none(), "already ended");
        // Actor 1's episode runs on; a new one of actor 0 starts empty.
        let end = s.push(0, &step(0, 0, true, false)).unwrap().ended.unwrap();
        assert_eq!(end.slots, vec![3]);
        // An episode evicted whole still ends, with nothing to mark.
        for t in 1..5 {
            s.push(0, &step(0, t, false, false)).unwrap();
        }
        assert!(s.truncate(1).is_none());
        assert!(s.rows.truncated.iter().all(|&t| !t));
    }

    #[test]
    fn eviction_of_a_running_episode_keeps_its_suffix() {
        let mut s = Storage::new(4, 2.into(), ActionSpec::Discrete).unwrap();
        for t in 0..6 {
            assert!(s
                .push(0, &step(0, t, false, false))
                .unwrap()
                .ended
                .is_none());
        }
        let end = s.push(0, &step(0, 6, true, false)).unwrap().ended.unwrap();
        // Steps 3..=6 survive, in slots 3, 0, 1, 2; the episode had 7 steps.
        assert_eq!(end.slots, vec![3, 0, 1, 2]);
        assert_eq!(s.longest_episode(), 7);
    }
}
