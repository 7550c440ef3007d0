//! Transitions grouped by (distance bucket, end kind), plus one group for
//! running episodes, so that a batch is drawn group-first without touching
//! every transition when the horizon changes.
//!
//! Membership is a vector per group with each slot's position beside it:
//! insert and remove (swap-remove) are O(1), a uniform member O(1). In BT +
//! PER mode each group also keeps a sum tree over its members' priorities
//! (indexed by position), making those operations O(log n).

use crate::replay::array_file::{Array, ArrayFile};
use crate::replay::sum_tree::SumTree;
use crate::replay::EndKind;
use crate::Result;

/// The group of transitions of episodes still running (weight 0).
pub(crate) const RUNNING: usize = 0;
const NONE: u32 = u32::MAX;
const MIN_TREE: usize = 16;

/// Distance to bucket: `d` itself below `exact`, then `per_octave` buckets per
/// doubling, bucket `exact + floor(per_octave * log2(d / exact))`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Buckets {
    pub exact: u32,
    pub per_octave: u32,
}

impl Buckets {
    pub fn bucket(&self, d: u32) -> usize {
        if d < self.exact {
            d as usize
        } else {
            let octaves = (d as f64 / self.exact as f64).log2();
            self.exact as usize + (self.per_octave as f64 * octaves).floor() as usize
        }
    }

    /// The group of a distance and end kind.
    pub fn group(&self, d: u32, kind: EndKind) -> usize {
        1 + 2 * self.bucket(d) + usize::from(kind == EndKind::Truncated)
    }
}

/// The end kind of a group other than [`RUNNING`].
pub(crate) fn kind_of(group: usize) -> EndKind {
    debug_assert_ne!(group, RUNNING);
    if group % 2 == 1 {
        EndKind::Terminated
    } else {
        EndKind::Truncated
    }
}

#[derive(Debug, Clone)]
struct Group {
    members: Vec<u32>,
    dist_sum: u64,
    /// Priorities `q` by member position (BT + PER only).
    tree: Option<SumTree>,
}

#[derive(Debug)]
pub(crate) struct Groups {
    groups: Vec<Group>,
    slot_group: Vec<u32>,
    slot_pos: Vec<u32>,
    slot_dist: Vec<u32>,
    prioritized: bool,
}

impl Groups {
    pub fn new(capacity: usize, prioritized: bool) -> Self {
        let mut g = Groups {
            groups: Vec::new(),
            slot_group: vec![NONE; capacity],
            slot_pos: vec![0; capacity],
            slot_dist: vec![0; capacity],
            prioritized,
        };
        g.ensure(RUNNING);
        g
    }

    fn ensure(&mut self, group: usize) {
        while self.groups.len() <= group {
            let tree = self.prioritized.then(|| SumTree::new(MIN_TREE));
            self.groups.push(Group {
                members: Vec::new(),
                dist_sum: 0,
                tree,
            });
        }
    }

    /// Number of group slots (empty ones included): the O(groups) of a batch.
    pub fn len(&self) -> usize {
        self.groups.len()
    }

    pub fn count(&self, group: usize) -> usize {
        self.groups[group].members.len()
    }

    /// Mean backtrack distance of the members: the group's representative.
    pub fn mean_distance(&self, group: usize) -> f64 {
        let g = &self.groups[group];
        g.dist_sum as f64 / g.members.len().max(1) as f64
    }

    /// Sum of the members' priorities (BT + PER), else the member count.
    pub fn mass(&self, group: usize) -> f64 {
        let g = &self.groups[group];
        g.tree
            .as_ref()
            .map_or(g.members.len() as f64, SumTree::total)
    }

    /// Smallest member priority (BT + PER), else 1; `+inf` when empty.
    pub fn min_priority(&self, group: usize) -> f64 {
        let g = &self.groups[group];
        match &g.tree {
            _ if g.members.is_empty() => f64::INFINITY,
            Some(t) => t.min_positive(),
            None => 1.0,
        }
    }

    /// The group a slot belongs to, `None` for an empty slot.
    pub fn group_of(&self, slot: usize) -> Option<usize> {
        let g = self.slot_group[slot];
        (g != NONE).then_some(g as usize)
    }

    pub fn distance_of(&self, slot: usize) -> u32 {
        self.slot_dist[slot]
    }

    /// The slot's priority (BT + PER), else 1.
    pub fn priority_of(&self, slot: usize) -> f64 {
        let g = &self.groups[self.slot_group[slot] as usize];
        g.tree
            .as_ref()
            .map_or(1.0, |t| t.get(self.slot_pos[slot] as usize))
    }

    /// Member `index` of `group` (uniform draws).
    pub fn member(&self, group: usize, index: usize) -> usize {
        self.groups[group].members[index] as usize
    }

    /// The member whose priority range holds `prefix` in `[0, mass)` (BT + PER).
    pub fn member_by_priority(&self, group: usize, prefix: f64) -> usize {
        let g = &self.groups[group];
        let pos = g.tree.as_ref().expect("priorities are on").find(prefix);
        g.members[pos] as usize
    }

    pub fn insert(&mut self, slot: usize, group: usize, distance: u32, priority: f64) {
        debug_assert_eq!(
            self.slot_group[slot], NONE,
            "slot {slot} is already grouped"
        );
        self.ensure(group);
        let g = &mut self.groups[group];
        let pos = g.members.len();
        g.members.push(slot as u32);
        g.dist_sum += distance as u64;
        if let Some(t) = &mut g.tree {
            if pos == t.capacity() {
                t.resize(2 * pos);
            }
            t.set(pos, priority);
        }
        self.slot_group[slot] = group as u32;
        self.slot_pos[slot] = pos as u32;
        self.slot_dist[slot] = distance;
    }

    /// Takes `slot` out of its group; returns its priority.
    pub fn remove(&mut self, slot: usize) -> f64 {
        let group = self.slot_group[slot];
        assert_ne!(group, NONE, "slot {slot} is in no group");
        let pos = self.slot_pos[slot] as usize;
        let g = &mut self.groups[group as usize];
        let last = g.members.len() - 1;
        let moved = g.members.swap_remove(pos);
        debug_assert_eq!(moved as usize, slot);
        g.dist_sum -= self.slot_dist[slot] as u64;
        let mut priority = 1.0;
        if let Some(t) = &mut g.tree {
            priority = t.get(pos);
            if pos != last {
                t.set(pos, t.get(last));
            }
            t.set(last, 0.0);
            // Shrink so that the trees' total size stays O(N).
            if t.capacity() > MIN_TREE && 4 * last < t.capacity() {
                t.resize(t.capacity() / 2);
            }
        }
        if pos != last {
            self.slot_pos[g.members[pos] as usize] = pos as u32;
        }
        self.slot_group[slot] = NONE;
        priority
    }

    pub fn set_priority(&mut self, slot: usize, priority: f64) {
        let g = &mut self.groups[self.slot_group[slot] as usize];
        if let Some(t) = &mut g.tree {
            t.set(self.slot_pos[slot] as usize, priority);
        }
    }

    /// The members of every group, each slot's distance and (BT + PER) the
    /// groups' priority trees, for a checkpoint.
    pub fn snapshot<'a>(&'a self, arrays: &mut Vec<(&'static str, Array<'a>)>) {
        let g = &self.groups;
        arrays.push((
            "bt.group_sizes",
            Array::owned(g.iter().map(|g| g.members.len() as u32).collect()),
        ));
        arrays.push((
            "bt.members",
            Array::owned(g.iter().flat_map(|g| g.members.iter().copied()).collect()),
        ));
        arrays.push(("bt.distances", Array::of(&self.slot_dist)));
        if self.prioritized {
            let trees = || g.iter().filter_map(|g| g.tree.as_ref());
            arrays.push((
                "bt.tree_sizes",
                Array::owned(trees().map(|t| t.capacity() as u32).collect()),
            ));
            arrays.push((
                "bt.priorities",
                Array::owned(trees().flat_map(|t| t.leaves().iter().copied()).collect()),
            ));
        }
    }

    /// Reads what [`Groups::snapshot`] wrote into these empty groups;
    /// `stored` slots must each be in exactly one group.
    pub fn restore(&mut self, file: &mut ArrayFile, stored: usize) -> Result<()> {
        let sizes: Vec<u32> = file.read("bt.group_sizes")?;
        let members: Vec<u32> = file.read("bt.members")?;
        let distances: Vec<u32> = file.read("bt.distances")?;
        let capacity = self.slot_group.len();
        let fits = !sizes.is_empty()
            && sizes.iter().map(|&s| s as usize).sum::<usize>() == members.len()
            && members.len() == stored
            && members.iter().all(|&m| (m as usize) < stored)
            && distances.len() == capacity;
        if !fits {
            return Err(file.corrupt("the backtrack groups do not hold together"));
        }
        let (tree_sizes, priorities): (Vec<u32>, Vec<f64>) = if self.prioritized {
            (file.read("bt.tree_sizes")?, file.read("bt.priorities")?)
        } else {
            (Vec::new(), Vec::new())
        };
        let mut leaves = priorities.as_slice();
        let mut rest = members.iter().copied();
        self.slot_dist = distances;
        self.groups.clear();
        for (gi, &size) in sizes.iter().enumerate() {
            let members: Vec<u32> = rest.by_ref().take(size as usize).collect();
            let tree = match self.prioritized {
                false => None,
                true => {
                    let n = *tree_sizes.get(gi).unwrap_or(&0) as usize;
                    let tree = (n >= members.len() && n <= leaves.len())
                        .then(|| SumTree::from_leaves(&leaves[..n]))
                        .flatten()
                        .ok_or_else(|| file.corrupt("a backtrack priority tree does not fit"))?;
                    leaves = &leaves[n..];
                    Some(tree)
                }
            };
            let mut dist_sum = 0;
            for (pos, &slot) in members.iter().enumerate() {
                let s = slot as usize;
                if self.slot_group[s] != NONE {
                    return Err(file.corrupt("a slot in two backtrack groups"));
                }
                self.slot_group[s] = gi as u32;
                self.slot_pos[s] = pos as u32;
                dist_sum += self.slot_dist[s] as u64;
            }
            self.groups.push(Group {
                members,
                dist_sum,
                tree,
            });
        }
        if self.prioritized && (tree_sizes.len() != sizes.len() || !leaves.is_empty()) {
            return Err(file.corrupt("the backtrack priority trees do not fit"));
        }
        Ok(())
    }

    /// Checks every index against the others (tests).
    #[cfg(test)]
    pub fn check(&self, stored: usize) {
        let mut seen = 0;
        for (gi, g) in self.groups.iter().enumerate() {
            let mut dist_sum = 0;
            for (pos, &s) in g.members.iter().enumerate() {
                let s = s as usize;
                assert_eq!(self.slot_group[s] as usize, gi);
                assert_eq!(self.slot_pos[s] as usize, pos);
                dist_sum += self.slot_dist[s] as u64;
                if gi == RUNNING {
                    assert_eq!(self.slot_dist[s], 0);
                }
            }
            assert_eq!(dist_sum, g.dist_sum);
            if let Some(t) = &g.tree {
                assert!((g.members.len()..t.capacity()).all(|p| t.get(p) == 0.0));
                assert!((0..g.members.len()).all(|p| t.get(p) > 0.0));
            }
            seen += g.members.len();
        }
        assert_eq!(seen, stored);
        assert_eq!(
            self.slot_group.iter().filter(|&&g| g != NONE).count(),
            stored
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_exact_then_log_spaced() {
        let b = Buckets {
            exact: 64,
            per_octave: 8,
        };
        assert!((0..64).all(|d| b.bucket(d) == d as usize));
        assert_eq!(b.bucket(64), 64);
        assert_eq!(b.bucket(69), 64); // 64 * 2^(1/8) = 69.8
        assert_eq!(b.bucket(70), 65);
        assert_eq!(b.bucket(128), 72);
        assert_eq!(b.bucket(255), 79);
        assert_eq!(b.bucket(256), 80);
        // Monotone, and each log bucket spans under 2^(1/8) - 1 = 9.05% of its start.
        let mut start = 64u32;
        for d in 65..100_000u32 {
            assert!(b.bucket(d) >= b.bucket(d - 1));
            if b.bucket(d) != b.bucket(d - 1) {
                assert!(
                    (d - start) as f64 <= 0.0906 * start as f64 + 1.0,
                    "bucket at {start}..{d}"
                );
                start = d;
            }
        }
        assert_eq!(
            kind_of(b.group(3, EndKind::Terminated)),
            EndKind::Terminated
        );
        assert_eq!(kind_of(b.group(3, EndKind::Truncated)), EndKind::Truncated);
        assert_eq!(b.group(0, EndKind::Terminated), 1);
    }

    #[test]
    fn swap_remove_keeps_indices_and_priorities() {
        let mut g = Groups::new(40, true);
        for s in 0..40 {
            g.insert(s, 3, s as u32, 1.0 + s as f64);
        }
        g.check(40);
        assert_eq!(g.mass(3), (1..=40).sum::<usize>() as f64);
        for s in (0..40).step_by(3) {
            assert_eq!(g.remove(s), 1.0 + s as f64);
        }
        g.check(26);
        assert_eq!(g.count(3), 26);
        assert_eq!(g.min_priority(3), 2.0);
        for s in (0..40).filter(|s| s % 3 != 0) {
            assert_eq!(g.priority_of(s), 1.0 + s as f64);
            g.remove(s);
        }
        g.check(0);
        assert_eq!((g.mass(3), g.min_priority(3)), (0.0, f64::INFINITY));
    }
}
