//! The replay buffer in a checkpoint (`checkpoint_buffer = true`): the ring's
//! rows, its write position and each actor's running episode, and the
//! sampler's state (PER's priorities and largest priority; backtrack's
//! groups, distances and, with PER, their priorities), as one safetensors
//! file of plain arrays ([`crate::replay::array_file`]). A restored buffer samples
//! exactly the batches the saved one would have, given the same RNG.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::Replay;
use crate::replay::array_file::{self, Array, ArrayFile};
use crate::{Error, Result};

/// The buffer's file in a checkpoint directory.
pub const FILE: &str = "replay.safetensors";

/// What gives the saved arrays their meaning: a buffer restores only into
/// one built alike (a resumed run may change other settings).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shape {
    pub sampler: String,
    pub capacity: usize,
    pub obs_dim: usize,
    pub pixel_len: usize,
    /// `None` for discrete actions.
    pub action_dim: Option<usize>,
    /// The TD-priority exponent the saved priorities were raised to (PER, BT + PER).
    pub alpha: Option<f64>,
    /// Backtrack's `[exact_distances, buckets_per_octave]`, which fix its groups.
    pub buckets: Option<[u32; 2]>,
}

/// The scalars beside the arrays.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Meta {
    pub shape: Shape,
    pub len: usize,
    pub next_id: u64,
    pub longest_episode: u64,
    /// The largest raw TD priority seen (PER, BT + PER), as `f64::to_bits`:
    /// serde_json does not read every f64 back to the same bits, and a
    /// restored buffer must prioritise exactly as the saved one.
    pub max_raw_bits: Option<u64>,
    /// `horizon_by = "td_error"`'s first and recent mean |TD error|, as bits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub td_fall_bits: Option<[u64; 2]>,
}

impl Meta {
    /// The largest raw TD priority of a PER buffer's file (`what` names it
    /// in the error where the file has none).
    pub fn max_raw(&self, file: &ArrayFile, what: &str) -> Result<f64> {
        self.max_raw_bits
            .map(f64::from_bits)
            .ok_or_else(|| file.corrupt(&format!("no largest {what} priority")))
    }
}

/// A buffer's whole state, borrowed from it.
pub struct Snapshot<'a> {
    pub meta: Meta,
    pub arrays: Vec<(&'static str, Array<'a>)>,
}

/// What [`save`] wrote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saved {
    pub transitions: usize,
    pub bytes: u64,
}

/// Writes `buffer` to `path` atomically.
pub fn save(buffer: &dyn Replay, path: &Path) -> Result<Saved> {
    let snapshot = buffer.snapshot();
    let bytes = array_file::save(path, &snapshot.arrays, &snapshot.meta)?;
    Ok(Saved {
        transitions: snapshot.meta.len,
        bytes,
    })
}

/// Restores the buffer saved at `path` into `buffer`, an empty one built
/// alike; returns how many transitions it holds. A file of another
/// [`Shape`] is refused before anything is read into `buffer`.
pub fn load(buffer: &mut dyn Replay, path: &Path) -> Result<usize> {
    let (mut file, meta): (ArrayFile, Meta) = ArrayFile::open(path)?;
    let want = buffer.snapshot().meta.shape;
    if meta.shape != want {
        return Err(Error::Checkpoint {
            path: path.display().to_string(),
            msg: format!(
                "holds a buffer of {:?}, the config builds {want:?}",
                meta.shape
            ),
        });
    }
    buffer.restore(&mut file, &meta)?;
    Ok(meta.len)
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    use super::*;
    use crate::replay::storage::tests::Envs;
    use crate::replay::{
        build, ActionSpec, BacktrackConfig, Batch, HorizonBy, ObsLayout, PerConfig, Progress,
        SamplerKind, Transition,
    };

    const LAYOUTS: [(ObsLayout, ActionSpec); 2] = [
        (
            ObsLayout {
                vector: 3,
                pixels: 0,
            },
            ActionSpec::Continuous { dim: 2 },
        ),
        (
            ObsLayout {
                vector: 1,
                pixels: 12,
            },
            ActionSpec::Discrete,
        ),
    ];

    fn buffer(kind: SamplerKind, layout: ObsLayout, spec: ActionSpec) -> Box<dyn Replay + Send> {
        buffer_with(kind, layout, spec, &small_groups())
    }

    fn buffer_with(
        kind: SamplerKind,
        layout: ObsLayout,
        spec: ActionSpec,
        bt: &BacktrackConfig,
    ) -> Box<dyn Replay + Send> {
        build(40, layout, spec, kind, &PerConfig::default(), bt).unwrap()
    }

    fn small_groups() -> BacktrackConfig {
        BacktrackConfig {
            exact_distances: 4,
            buckets_per_octave: 2,
            ..BacktrackConfig::default()
        }
    }

    /// The variant search's keys that keep state between batches.
    fn variants() -> [BacktrackConfig; 2] {
        [
            BacktrackConfig {
                horizon_by: HorizonBy::TdError,
                ..small_groups()
            },
            // Mostly uniform, so that the queue still holds some at the save.
            BacktrackConfig {
                sweep: true,
                rho: 0.9,
                ..small_groups()
            },
        ]
    }

    /// Three actors' interleaved episodes of random lengths and ends, with
    /// evictions; each actor's last episode still runs. Images chain as an
    /// env's do (`Envs`), so frames are shared.
    fn fill(r: &mut dyn Replay, steps: usize, rng: &mut Pcg64) {
        let layout = ObsLayout {
            vector: r.obs_dim(),
            pixels: r.pixel_len(),
        };
        let mut envs = Envs::new(layout, r.action_spec(), 3, rng);
        for _ in 0..steps {
            let a = rng.random_range(0..3);
            r.push(a, &envs.step(a, rng)).unwrap();
        }
    }

    /// Samples, then feeds back random TD errors, `rounds` times.
    fn learn(r: &mut dyn Replay, rng: &mut Pcg64, rounds: usize) -> Vec<Batch> {
        (0..rounds)
            .map(|i| {
                let b = r
                    .sample(16, rng, Progress::new(100 + i as u64, 400))
                    .unwrap();
                let td: Vec<f32> = (0..b.len())
                    .map(|_| rng.random::<f32>() * 4.0 - 2.0)
                    .collect();
                r.update_priorities(&b.indices, &td).unwrap();
                b
            })
            .collect()
    }

    /// Every sampler, vector and pixel rows: the restored buffer writes the
    /// same file, draws the same batches (rows, ids, IS weights) from the same
    /// RNG and takes the same priority updates, before and after more pushes.
    /// Backtrack with the variants' state (the TD clock, the sweep's queue)
    /// too.
    #[test]
    fn a_restored_buffer_samples_what_the_saved_one_would() {
        let dir = tempfile::tempdir().unwrap();
        let cases = SamplerKind::ALL
            .map(|kind| (kind, small_groups()))
            .into_iter()
            .chain(
                [SamplerKind::Bt, SamplerKind::BtPer]
                    .into_iter()
                    .flat_map(|kind| variants().map(|bt| (kind, bt))),
            );
        for (kind, bt) in cases {
            for (layout, spec) in LAYOUTS {
                let mut rng = Pcg64::seed_from_u64(5);
                let mut saved = buffer_with(kind, layout, spec, &bt);
                fill(saved.as_mut(), 97, &mut rng);
                learn(saved.as_mut(), &mut rng, 5);
                let path =
                    dir.path()
                        .join(format!("{}-{}.safetensors", kind.name(), layout.pixels));
                let written = save(saved.as_ref(), &path).unwrap();
                assert_eq!(written.transitions, 40);

                let mut restored = buffer_with(kind, layout, spec, &bt);
                assert_eq!(load(restored.as_mut(), &path).unwrap(), 40);
                let again = dir.path().join("again.safetensors");
                save(restored.as_ref(), &again).unwrap();
                assert!(
                    std::fs::read(&path).unwrap() == std::fs::read(&again).unwrap(),
                    "{kind:?}: the restored buffer's file differs"
                );
                let (a, b) = (saved.as_mut(), restored.as_mut());
                let mut rb = rng.clone();
                assert_eq!(learn(a, &mut rng, 4), learn(b, &mut rb, 4), "{kind:?}");
                fill(a, 23, &mut rng);
                fill(b, 23, &mut rb);
                assert_eq!(learn(a, &mut rng, 4), learn(b, &mut rb, 4), "{kind:?}");
            }
        }
    }

    /// Writes `buffer` as today's binary did before frames were shared:
    /// each slot's images whole in `rows.pixels` and `rows.next_pixels`,
    /// from the transitions `pushed` by id, every other array as it is.
    fn save_legacy(buffer: &dyn Replay, pushed: &HashMap<u64, Transition>, path: &Path) {
        let s = buffer.snapshot();
        let ids: Vec<u64> = s
            .arrays
            .iter()
            .find(|(name, _)| *name == "rows.ids")
            .map(|(_, a)| bytemuck::pod_collect_to_vec(a.data()))
            .unwrap();
        let rows = |next: bool| {
            let rows = ids.iter().flat_map(|id| {
                let t = &pushed[id];
                if next { &t.next_pixels } else { &t.pixels }.clone()
            });
            Array::owned(rows.collect::<Vec<u8>>())
        };
        let mut arrays = Vec::new();
        for (name, a) in s.arrays {
            match name {
                "rows.frame" | "frames.pixels" | "frames.free" => {}
                "rows.next_frame" => {
                    arrays.push(("rows.pixels", rows(false)));
                    arrays.push(("rows.next_pixels", rows(true)));
                }
                _ => arrays.push((name, a)),
            }
        }
        array_file::save(path, &arrays, &s.meta).unwrap();
    }

    /// A snapshot of the layout before frames were shared loads, every
    /// sampler: the restored buffer samples what the saved one would, holds
    /// no more frames, and saves the new layout, which loads again. One
    /// whose image rows do not fit is refused, saying which.
    #[test]
    fn a_snapshot_of_images_stored_whole_is_converted() {
        let dir = tempfile::tempdir().unwrap();
        let (layout, spec) = LAYOUTS[1];
        for kind in SamplerKind::ALL {
            let mut rng = Pcg64::seed_from_u64(9);
            let mut saved = buffer(kind, layout, spec);
            let mut envs = Envs::new(layout, spec, 3, &mut rng);
            let mut pushed = HashMap::new();
            for _ in 0..97 {
                let a = rng.random_range(0..3);
                let t = envs.step(a, &mut rng);
                pushed.insert(saved.push(a, &t).unwrap(), t);
            }
            learn(saved.as_mut(), &mut rng, 3);
            let legacy = dir.path().join("legacy.safetensors");
            save_legacy(saved.as_ref(), &pushed, &legacy);
            let (file, _): (ArrayFile, Meta) = ArrayFile::open(&legacy).unwrap();
            assert!(file.contains("rows.next_pixels") && !file.contains("frames.pixels"));

            // One image row short.
            let mut short = pushed.clone();
            let last = saved.snapshot().meta.next_id - 1;
            short.get_mut(&last).unwrap().next_pixels.pop();
            let bad = dir.path().join("short.safetensors");
            save_legacy(saved.as_ref(), &short, &bad);
            let mut refused = buffer(kind, layout, spec);
            let err = load(refused.as_mut(), &bad).unwrap_err().to_string();
            assert!(err.contains("rows.next_pixels holds 479 bytes"), "{err}");

            let mut restored = buffer(kind, layout, spec);
            assert_eq!(load(restored.as_mut(), &legacy).unwrap(), 40);
            let frames = restored.image_bytes() / 12;
            assert!(
                frames <= saved.image_bytes() / 12 && frames < 60,
                "{kind:?}: {frames}"
            );
            let again = dir.path().join("again.safetensors");
            save(restored.as_ref(), &again).unwrap();
            let mut reloaded = buffer(kind, layout, spec);
            load(reloaded.as_mut(), &again).unwrap();
            let mut rb = rng.clone();
            let mut rc = rng.clone();
            let a = learn(saved.as_mut(), &mut rng, 4);
            assert_eq!(a, learn(restored.as_mut(), &mut rb, 4), "{kind:?}");
            assert_eq!(a, learn(reloaded.as_mut(), &mut rc, 4), "{kind:?}");
            let more = |r: &mut dyn Replay, rng: &mut Pcg64| {
                fill(r, 23, rng);
                learn(r, rng, 4)
            };
            let (mut rb, mut rc) = (rng.clone(), rng.clone());
            let a = more(saved.as_mut(), &mut rng);
            assert_eq!(a, more(restored.as_mut(), &mut rb), "{kind:?}");
            assert_eq!(a, more(reloaded.as_mut(), &mut rc), "{kind:?}");
        }
    }

    /// A file of another shape is refused and leaves the buffer empty.
    #[test]
    fn a_buffer_of_another_shape_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.safetensors");
        let (layout, spec) = LAYOUTS[0];
        let mut saved = buffer(SamplerKind::Per, layout, spec);
        fill(saved.as_mut(), 10, &mut Pcg64::seed_from_u64(1));
        save(saved.as_ref(), &path).unwrap();
        for kind in [SamplerKind::Uniform, SamplerKind::BtPer] {
            let mut other = buffer(kind, layout, spec);
            let err = load(other.as_mut(), &path).unwrap_err().to_string();
            assert!(err.contains("holds a buffer of"), "{err}");
            assert!(other.is_empty());
        }
        let mut wider = buffer(SamplerKind::Per, LAYOUTS[1].0, LAYOUTS[1].1);
        assert!(load(wider.as_mut(), &path).is_err());
    }
}
