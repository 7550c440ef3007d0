//! The ring buffer's images, each stored once: a pool of frames that slots
//! point into, with a count of the slots that use each frame.
//!
//! A slot points at two frames, its `pixels` and its `next_pixels`. When an
//! actor's next transition starts from the image its previous one ended on
//! (the same episode going on), both point at one frame; an episode's first
//! image and its final one (terminal, truncated, or the last before a vector
//! autoreset) have frames of their own. A frame is freed when no stored slot
//! points at it any more.
//!
//! Every frame in use is pointed at by a stored slot, and a slot points at
//! two, so at most `2 * capacity` frames are in use: that is the reserve,
//! taken once (as today's two rows were), so the pool never reallocates.
//! Freed frames are reused before the pool grows, so the pages touched are
//! those of the most frames ever in use at once: `capacity` plus one per
//! episode begun among the stored transitions, plus at most one per actor
//! (`ObsLayout::frames_at_capacity`).

use std::ops::Range;

/// Frames of `len` bytes in one flat allocation.
#[derive(Debug)]
pub(crate) struct Frames {
    /// Bytes per frame (0: no images; nothing is ever stored).
    len: usize,
    /// Most frames ever in use at once: the reserve.
    max: usize,
    /// Frames `0..count`, `count = bytes.len() / len`; never beyond `max`.
    bytes: Vec<u8>,
    /// Per frame, the stored slots that point at it (0: free).
    refs: Vec<u8>,
    /// The free frames, the last freed reused first.
    free: Vec<u32>,
}

impl Frames {
    /// A pool for at most `max` frames of `len` bytes, reserved now (pages
    /// are only touched when written).
    pub fn new(len: usize, max: usize) -> Self {
        let max = if len == 0 { 0 } else { max };
        let mut bytes = Vec::new();
        bytes.reserve_exact(max * len);
        let mut refs = Vec::new();
        refs.reserve_exact(max);
        Frames {
            len,
            max,
            bytes,
            refs,
            free: Vec::new(),
        }
    }

    /// Frames allocated so far: the most ever in use at once.
    pub fn count(&self) -> usize {
        self.refs.len()
    }

    /// Frames pointed at by a stored slot.
    #[cfg(test)]
    pub fn in_use(&self) -> usize {
        self.count() - self.free.len()
    }

    /// Bytes of frames allocated (the pages touched).
    pub fn bytes_len(&self) -> usize {
        self.bytes.len()
    }

    fn range(&self, f: u32) -> Range<usize> {
        let f = f as usize;
        f * self.len..(f + 1) * self.len
    }

    pub fn get(&self, f: u32) -> &[u8] {
        &self.bytes[self.range(f)]
    }

    /// Stores `image` in a free frame (or a new one), used by one slot.
    pub fn add(&mut self, image: &[u8]) -> u32 {
        debug_assert_eq!(image.len(), self.len);
        if let Some(f) = self.free.pop() {
            let r = self.range(f);
            self.bytes[r].copy_from_slice(image);
            self.refs[f as usize] = 1;
            f
        } else {
            assert!(
                self.count() < self.max,
                "frame pool past its reserve of {} frames",
                self.max
            );
            self.bytes.extend_from_slice(image);
            self.refs.push(1);
            (self.count() - 1) as u32
        }
    }

    /// One more slot points at frame `f`.
    pub fn share(&mut self, f: u32) {
        let r = &mut self.refs[f as usize];
        debug_assert!(*r > 0, "sharing free frame {f}");
        *r += 1;
    }

    /// One slot fewer points at frame `f`; freed at none.
    pub fn release(&mut self, f: u32) {
        let r = &mut self.refs[f as usize];
        debug_assert!(*r > 0, "releasing free frame {f}");
        *r -= 1;
        if *r == 0 {
            self.free.push(f);
        }
    }

    /// The frames' bytes and the free list, as a snapshot saves them.
    pub fn arrays(&self) -> (&[u8], &[u32]) {
        (&self.bytes, &self.free)
    }

    /// The bytes buffer to read a snapshot's frames into (its reserve kept).
    pub fn bytes_mut(&mut self) -> &mut Vec<u8> {
        &mut self.bytes
    }

    /// After `bytes` was filled: counts each of `pointers` (the slots'
    /// frames) and takes `free` as the free list. `Err` unless the bytes are
    /// whole frames within the reserve, every pointer is a frame, and `free`
    /// holds exactly the frames nothing points at, once each.
    pub fn rebuild(
        &mut self,
        mut pointers: impl Iterator<Item = u32>,
        free: Vec<u32>,
    ) -> Result<(), &'static str> {
        if self.len == 0 {
            return if self.bytes.is_empty() && pointers.next().is_none() && free.is_empty() {
                Ok(())
            } else {
                Err("frames saved for a buffer without images")
            };
        }
        if !self.bytes.len().is_multiple_of(self.len) || self.bytes.len() / self.len > self.max {
            return Err("the frames are not whole, or more than the pool's reserve");
        }
        let count = self.bytes.len() / self.len;
        self.refs.clear();
        self.refs.resize(count, 0);
        for f in pointers {
            let r = self
                .refs
                .get_mut(f as usize)
                .ok_or("a slot points past the frames")?;
            *r = r.checked_add(1).ok_or("a frame has too many slots")?;
        }
        let mut seen = vec![false; count];
        for &f in &free {
            match (self.refs.get(f as usize), seen.get_mut(f as usize)) {
                (Some(0), Some(s)) if !*s => *s = true,
                _ => return Err("the free list holds a used, repeated or missing frame"),
            }
        }
        if free.len() != self.refs.iter().filter(|&&r| r == 0).count() {
            return Err("a frame nothing points at is not free");
        }
        self.free = free;
        Ok(())
    }

    /// The reserve (frames): how far the pool may grow.
    #[cfg(test)]
    pub fn max(&self) -> usize {
        self.max
    }

    /// Bytes reserved.
    #[cfg(test)]
    pub fn reserved(&self) -> usize {
        self.bytes.capacity()
    }

    /// Checks the counts against `pointers` (the slots' frames).
    #[cfg(test)]
    pub fn check(&self, pointers: &[u32]) {
        let mut refs = vec![0u8; self.count()];
        for &f in pointers {
            refs[f as usize] += 1;
        }
        assert_eq!(refs, self.refs, "frame counts");
        let mut free = self.free.clone();
        free.sort_unstable();
        let unused: Vec<u32> = (0..self.count() as u32)
            .filter(|&f| refs[f as usize] == 0)
            .collect();
        assert_eq!(free, unused, "free list");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frees_and_reuses_within_the_reserve() {
        let mut f = Frames::new(2, 3);
        let a = f.add(&[1, 2]);
        let b = f.add(&[3, 4]);
        f.share(a);
        assert_eq!((f.count(), f.in_use()), (2, 2));
        f.release(a);
        assert_eq!(f.in_use(), 2);
        f.release(a);
        assert_eq!(f.in_use(), 1);
        // The freed frame is reused before the pool grows.
        let c = f.add(&[5, 6]);
        assert_eq!((c, f.count()), (a, 2));
        assert_eq!((f.get(b), f.get(c)), (&[3, 4][..], &[5, 6][..]));
        f.add(&[7, 8]);
        assert_eq!(f.reserved(), 6);
        f.check(&[b, c, 2]);
    }

    #[test]
    #[should_panic(expected = "past its reserve")]
    fn never_grows_past_the_reserve() {
        let mut f = Frames::new(1, 1);
        f.add(&[0]);
        f.add(&[1]);
    }

    #[test]
    fn rebuild_checks_what_a_snapshot_holds() {
        let mut f = Frames::new(1, 4);
        f.bytes_mut().extend_from_slice(&[9, 8, 7]);
        let mut rebuild =
            |pointers: &[u32], free: &[u32]| f.rebuild(pointers.iter().copied(), free.to_vec());
        assert!(rebuild(&[0, 3], &[1, 2]).is_err(), "past the frames");
        assert!(rebuild(&[0, 2], &[]).is_err(), "1 not free");
        assert!(rebuild(&[0, 2], &[1, 1]).is_err(), "1 twice");
        assert!(rebuild(&[0, 1, 2], &[1]).is_err(), "1 used");
        assert!(rebuild(&[0, 0, 2], &[1]).is_ok());
        assert_eq!((f.in_use(), f.get(2)), (2, &[7][..]));
        f.bytes_mut().extend_from_slice(&[0, 0]);
        assert!(
            f.rebuild([].into_iter(), vec![0, 1, 2, 3, 4]).is_err(),
            "past the reserve"
        );
    }
}
