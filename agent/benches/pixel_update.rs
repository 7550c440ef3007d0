//! Pixel actor-critic micro-benchmark: one learner update (critic TD step,
//! actor step, soft targets) of DDPG and TD3 on Table VI's conv nets, batch
//! 32 of 64x64x3 uint8 frames beside a 4-vector (the `grasp-ddpg`
//! experiment's RobotGrasp-v0 input), with the actor on its own conv stack
//! (Table VI) and on critic 0's (`shared_encoder`, with `head_norm`).
//!
//! `cargo bench -p agent --bench pixel_update`; threads from
//! `RAYON_NUM_THREADS` (default 1), iterations from `BENCH_ITERS`; `--
//! shared` (any part of a name) runs the matching cases only. Lines as in
//! the conv bench: wall-clock and on-CPU time per update.

mod common;

use agent::algo::actor_critic::{ActorCritic, Variant};
use agent::algo::learner::ActionBounds;
use agent::nets::ImageShape;
use agent::replay::{ActionSpec, Actions, Batch, ObsLayout};
use agent::run::presets;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

const BATCH: usize = 32;
const PROPRIO: usize = 4;
const ACTION: usize = 4;
const IMAGE: ImageShape = common::rgb(64);

fn batch(rng: &mut Pcg64) -> Batch {
    let layout = ObsLayout {
        vector: PROPRIO,
        pixels: IMAGE.len(),
    };
    let mut b = Batch::new(layout, ActionSpec::Continuous { dim: ACTION });
    let n = BATCH * IMAGE.len();
    b.pixels = (0..n).map(|_| rng.random()).collect();
    b.next_pixels = (0..n).map(|_| rng.random()).collect();
    let mut actions = Vec::with_capacity(BATCH * ACTION);
    for i in 0..BATCH {
        b.indices.push(i as u64);
        b.obs.extend((0..PROPRIO).map(|_| rng.random::<f32>()));
        b.next_obs.extend((0..PROPRIO).map(|_| rng.random::<f32>()));
        actions.extend((0..ACTION).map(|_| rng.random::<f32>() * 2.0 - 1.0));
        b.rewards.push(-1.0);
        b.terminated.push(false);
        b.truncated.push(false);
        b.weights.push(1.0);
    }
    b.actions = Actions::Continuous {
        dim: ACTION,
        values: actions,
    };
    b
}

fn main() {
    let iters = common::setup(30);
    println!(
        "candle pixel actor-critic bench: threads {}, batch {BATCH}, 64x64x3 uint8 + {PROPRIO}, \
         Table VI nets, Adam",
        candle_core::utils::get_num_threads()
    );
    let base = presets::defaults_for("RobotGrasp-v0")
        .and_then(|c| c.merged(&presets::find("robotic-grasping")?.table()))
        .expect("robotic-grasping preset");
    let bounds = ActionBounds::new(vec![-1.0; ACTION], vec![1.0; ACTION]).expect("bounds");
    let mut rng = Pcg64::seed_from_u64(1);
    let batches: Vec<Batch> = (0..4).map(|_| batch(&mut rng)).collect();
    let only = common::only();
    for (variant, shared, name) in [
        (Variant::Ddpg, false, "ddpg, own encoders"),
        (Variant::Ddpg, true, "ddpg, shared encoder"),
        (Variant::Td3, true, "td3, shared encoder"),
    ] {
        if only.as_ref().is_some_and(|o| !name.contains(o.as_str())) {
            continue;
        }
        let mut cfg = base.actor_critic.clone();
        cfg.shared_encoder = shared;
        cfg.head_norm = shared;
        let (b, td) = (bounds.clone(), &base.td);
        let mut ac = ActorCritic::pixels(variant, IMAGE, PROPRIO, b, td, &cfg, 0).expect("learner");
        let ms = common::time(iters, |i| {
            let stats = ac.update(&batches[i % batches.len()], &mut rng);
            std::hint::black_box(stats.expect("update"));
        });
        common::report(&format!("update (batch 32), {name}"), ms);
    }
}
