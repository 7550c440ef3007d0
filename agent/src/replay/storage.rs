//! The ring buffer under every sampler, and each actor's running episode.
//!
//! Slots fill `0..N_m` in order, then the oldest is overwritten, so the id of
//! a transition (a serial number) gives its slot as `id % capacity` and the
//! occupied slots are always `0..len`.

use std::collections::VecDeque;

use super::snapshot::{Meta, Shape, Snapshot};
use super::{ActionSpec, Actions, Batch, ObsLayout, ReplayError, SamplerKind, Transition};
use crate::array_file::{Array, ArrayFile};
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
}

#[derive(Debug)]
pub(crate) struct Storage {
    capacity: usize,
    /// The stored rows by slot: `indices` holds their ids, `weights` stays empty.
    rows: Batch,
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
        let mut rows = Batch::new(layout, spec);
        // Exactly the capacity: doubling growth could reserve up to twice the
        // frames a full buffer holds. Pages are only touched when written.
        rows.pixels.reserve_exact(capacity * layout.pixels);
        rows.next_pixels.reserve_exact(capacity * layout.pixels);
        Ok(Storage {
            capacity,
            rows,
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
        self.rows.pixel_len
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
            r.pixels[slot * p..(slot + 1) * p].copy_from_slice(&t.pixels);
            r.next_pixels[slot * p..(slot + 1) * p].copy_from_slice(&t.next_pixels);
            r.rewards[slot] = t.reward;
            r.terminated[slot] = t.terminated;
            r.truncated[slot] = t.truncated;
            r.indices[slot] = id;
            self.actors[slot] = actor32;
        } else {
            let r = &mut self.rows;
            r.obs.extend_from_slice(&t.obs);
            r.next_obs.extend_from_slice(&t.next_obs);
            r.pixels.extend_from_slice(&t.pixels);
            r.next_pixels.extend_from_slice(&t.next_pixels);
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
        let arrays = vec![
            ("rows.ids", Array::of(&r.indices)),
            ("rows.obs", Array::of(&r.obs)),
            ("rows.next_obs", Array::of(&r.next_obs)),
            ("rows.pixels", Array::of(&r.pixels)),
            ("rows.next_pixels", Array::of(&r.next_pixels)),
            ("rows.actions", actions),
            ("rows.rewards", Array::of(&r.rewards)),
            ("rows.terminated", Array::bools(&r.terminated)),
            ("rows.truncated", Array::bools(&r.truncated)),
            ("rows.actors", Array::of(&self.actors)),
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
            },
            arrays,
        }
    }

    /// Reads what [`Storage::snapshot`] wrote into this empty storage, and
    /// checks that it holds together (a slot per id, episodes of stored slots).
    pub fn restore(&mut self, file: &mut ArrayFile, meta: &Meta) -> Result<()> {
        let r = &mut self.rows;
        file.read_into("rows.ids", &mut r.indices)?;
        file.read_into("rows.obs", &mut r.obs)?;
        file.read_into("rows.next_obs", &mut r.next_obs)?;
        file.read_into("rows.pixels", &mut r.pixels)?;
        file.read_into("rows.next_pixels", &mut r.next_pixels)?;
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
        let (d, p, a) = (self.obs_dim(), self.pixel_len(), self.rows.actions.len());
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
            && [r.pixels.len(), r.next_pixels.len()]
                .iter()
                .all(|&l| l == n * p)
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
            })
            .collect();
        Ok(())
    }

    /// Ends every actor's running episode where it stands, as truncated.
    pub fn cut_episodes(&mut self) -> Vec<EndedEpisode> {
        (0..self.episodes.len())
            .filter_map(|actor| self.truncate(actor))
            .collect()
    }

    /// Appends the transition in `slot` to `out`, with IS weight `weight`.
    pub fn gather(&self, slot: usize, weight: f32, out: &mut Batch) {
        out.push_row(&self.rows, slot, weight);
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
    use super::*;
    use crate::replay::Action;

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
