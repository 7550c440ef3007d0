//! Pixel replay micro-benchmark: the `robotic-grasping` preset's buffer
//! rows (84x84 RGB uint8 frames beside a 4-vector, 4 continuous actions),
//! filled by 8 interleaved actors with 50-step episodes whose frames chain
//! as an env's do (a step starts from the frame the one before ended on).
//! Times a push into the full buffer (evicting) and a batch of 100 drawn
//! by the uniform and the backtrack sampler, and reports the process's
//! resident memory once the buffer is full (the frames dominate it).
//!
//! `cargo bench -p agent --bench replay_pixels [-- uniform|bt]` (one
//! sampler per process measures its memory best); `BENCH_CAPACITY`
//! transitions (default 20,000; the preset's is 150,000), `BENCH_ITERS`
//! pushes and batches to time (default 20,000 and 2,000). Uses only the
//! public `Replay` API, so the same file runs against an older layout.

use std::hint::black_box;
use std::time::Instant;

use agent::replay::{
    build, Action, ActionSpec, BacktrackConfig, Batch, ObsLayout, PerConfig, Progress, SamplerKind,
    Transition,
};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

const SIDE: usize = 84;
const PROPRIO: usize = 4;
const ACTION: usize = 4;
const ACTORS: usize = 8;
const EPISODE: usize = 50;
const BATCH: usize = 100;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// Each actor's episode, replayed over and over: `EPISODE + 1` distinct
/// frames, step k going from frame k to frame k + 1, the last truncated.
fn episodes(rng: &mut Pcg64) -> Vec<Vec<Transition>> {
    let layout = ObsLayout {
        vector: PROPRIO,
        pixels: SIDE * SIDE * 3,
    };
    (0..ACTORS)
        .map(|_| {
            let frames: Vec<Vec<u8>> = (0..=EPISODE)
                .map(|_| (0..layout.pixels).map(|_| rng.random()).collect())
                .collect();
            (0..EPISODE)
                .map(|k| Transition {
                    obs: (0..PROPRIO).map(|_| rng.random()).collect(),
                    action: Action::Continuous((0..ACTION).map(|_| rng.random()).collect()),
                    reward: -1.0,
                    next_obs: (0..PROPRIO).map(|_| rng.random()).collect(),
                    pixels: frames[k].clone(),
                    next_pixels: frames[k + 1].clone(),
                    terminated: false,
                    truncated: k + 1 == EPISODE,
                })
                .collect()
        })
        .collect()
}

fn rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    let kib: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .expect("VmRSS");
    kib / 1024.0
}

fn main() {
    let capacity = env_usize("BENCH_CAPACITY", 20_000);
    let pushes = env_usize("BENCH_ITERS", 20_000);
    let batches = pushes / 10;
    let layout = ObsLayout {
        vector: PROPRIO,
        pixels: SIDE * SIDE * 3,
    };
    let spec = ActionSpec::Continuous { dim: ACTION };
    let mut rng = Pcg64::seed_from_u64(1);
    let eps = episodes(&mut rng);
    let only = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    println!(
        "replay pixel bench: capacity {capacity}, {SIDE}x{SIDE}x3 uint8 + {PROPRIO}, \
         {ACTORS} actors, {EPISODE}-step episodes, batch {BATCH}"
    );
    for kind in [SamplerKind::Uniform, SamplerKind::Bt] {
        if only.as_ref().is_some_and(|o| kind.name() != o) {
            continue;
        }
        let base = rss_mib();
        let bt = BacktrackConfig::default();
        let mut r = build(capacity, layout, spec, kind, &PerConfig::default(), &bt).unwrap();
        let mut step = 0usize;
        let mut push = |r: &mut dyn agent::replay::Replay| {
            let a = step % ACTORS;
            let k = (step / ACTORS) % EPISODE;
            step += 1;
            black_box(r.push(a, &eps[a][k]).unwrap());
        };
        let t = Instant::now();
        for _ in 0..capacity {
            push(r.as_mut());
        }
        let fill = t.elapsed().as_secs_f64();
        let full = rss_mib() - base;
        let t = Instant::now();
        for _ in 0..pushes {
            push(r.as_mut());
        }
        let push_us = t.elapsed().as_secs_f64() * 1e6 / pushes as f64;
        let mut out = Batch::new(layout, spec);
        let t = Instant::now();
        for i in 0..batches {
            let p = Progress::new(i as u64, batches as u64);
            r.sample_into(BATCH, &mut rng, p, &mut out).unwrap();
            black_box(&out);
        }
        let sample_us = t.elapsed().as_secs_f64() * 1e6 / batches as f64;
        println!(
            "{:<8} fill {fill:>6.2} s  push {push_us:>7.2} us  sample {sample_us:>8.1} us/batch  \
             rss full {full:>8.0} MiB ({:.0} bytes/transition)",
            kind.name(),
            full * (1u64 << 20) as f64 / capacity as f64,
        );
        drop(r);
    }
}
