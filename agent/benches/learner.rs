//! Learner micro-benchmark: one DQN update (batch 64, obs 4 -> 256 -> 256 -> 2,
//! Adam, Huber, soft target update) and batch-1 greedy action latency.
//! `scripts/bench_learner_torch.py` times the same in PyTorch.
//!
//! `cargo bench -p agent --bench learner`; threads from `RAYON_NUM_THREADS`
//! (default 1 here, to compare with `torch.set_num_threads(1)`), iterations
//! from `BENCH_ITERS`.

#[allow(dead_code)] // the timing helpers are the other benches'
mod common;

use std::time::Instant;

use agent::algo::dqn::{Dqn, DqnConfig};
use agent::algo::td::TdConfig;
use agent::replay::{ActionSpec, Actions, Batch};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

// The allocator matters: candle allocates a fresh buffer per op, and glibc
// malloc made the update ~3x slower in the measurement.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

const OBS: usize = 4;
const ACTIONS: usize = 2;
const BATCH: usize = 64;

fn batch(rng: &mut Pcg64) -> Batch {
    let mut b = Batch::new(OBS, ActionSpec::Discrete);
    let mut actions = Vec::with_capacity(BATCH);
    for i in 0..BATCH {
        b.indices.push(i as u64);
        b.obs
            .extend((0..OBS).map(|_| rng.random::<f32>() * 2.0 - 1.0));
        b.next_obs
            .extend((0..OBS).map(|_| rng.random::<f32>() * 2.0 - 1.0));
        b.rewards.push(1.0);
        b.terminated.push(rng.random::<f32>() < 0.05);
        b.truncated.push(false);
        b.weights.push(rng.random::<f32>() * 0.5 + 0.5);
        actions.push(rng.random_range(0..ACTIONS as u32));
    }
    b.actions = Actions::Discrete(actions);
    b
}

fn report(name: &str, mut us: Vec<f64>) {
    us.sort_by(f64::total_cmp);
    let mean = us.iter().sum::<f64>() / us.len() as f64;
    let p = |q: f64| us[((us.len() - 1) as f64 * q) as usize];
    println!(
        "{name:<24} p50 {:>8.1} us  mean {:>8.1} us  p90 {:>8.1} us  (n = {})",
        p(0.5),
        mean,
        p(0.9),
        us.len()
    );
}

fn main() {
    let iters = common::setup(2000);
    println!(
        "candle learner bench: threads {}, batch {BATCH}, {OBS}-256-256-{ACTIONS}, Adam",
        candle_core::utils::get_num_threads()
    );
    // The defaults are the setup above: 256-256, Huber, soft update every
    // step; no gradient clip.
    let td = TdConfig {
        max_grad_norm: None,
        ..TdConfig::default()
    };
    let mut dqn = Dqn::new(OBS, ACTIONS, &td, &DqnConfig::default(), 0).expect("learner");
    let mut rng = Pcg64::seed_from_u64(1);
    let batches: Vec<Batch> = (0..16).map(|_| batch(&mut rng)).collect();

    let warmup = iters / 10 + 10;
    let mut times = Vec::with_capacity(iters);
    for i in 0..warmup + iters {
        let t = Instant::now();
        let stats = dqn.update(&batches[i % batches.len()]).expect("update");
        std::hint::black_box(&stats);
        if i >= warmup {
            times.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    report("update (batch 64)", times);

    let obs: Vec<Vec<f32>> = (0..64)
        .map(|_| (0..OBS).map(|_| rng.random::<f32>()).collect())
        .collect();
    let mut times = Vec::with_capacity(iters);
    for i in 0..warmup + iters {
        let t = Instant::now();
        let a = dqn.greedy(&obs[i % obs.len()], 1).expect("greedy");
        std::hint::black_box(&a);
        if i >= warmup {
            times.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    report("greedy (batch 1)", times);
}
