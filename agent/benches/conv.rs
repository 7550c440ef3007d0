//! Conv-net micro-benchmark: one training step of the Table II Q-net (batch
//! 32, 84x84x3 uint8 frames: scale, forward in training mode, Huber loss on
//! Q(s, a) against a fixed target, backward, Adam), with candle's `conv2d`
//! and with ours (`net::im2col`), and the evaluation-mode forward of the
//! same batch. `scripts/bench_conv_torch.py` times the same in PyTorch.
//!
//! `cargo bench -p agent --bench conv`; threads from `RAYON_NUM_THREADS`
//! (default 1 here, to compare with `torch.set_num_threads(1)`), iterations
//! from `BENCH_ITERS`; `-- candle` or `-- im2col` runs one convolution only.
//! Each line gives wall-clock and on-CPU time per call (all the process's
//! threads, from `/proc/self/task/*/schedstat`, as `time.process_time_ns()`
//! in the Python twin; candle runs some ops on its rayon pool even with one
//! thread): on a shared machine the CPU time is the steadier figure.

mod common;

use agent::nets::adam::{Adam, AdamConfig};
use agent::nets::{images, ConvKernel, ConvNet, ImageShape, Mode};
use candle_core::{Device, Tensor};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

// candle allocates a buffer per op: glibc malloc costs a lot (see the learner bench).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

const BATCH: usize = 32;
const ACTIONS: usize = 4;
const IMAGE: ImageShape = common::rgb(84);

struct Batch {
    pixels: Vec<u8>,
    actions: Vec<usize>,
    y: Vec<f32>,
}

fn batch(rng: &mut Pcg64) -> Batch {
    Batch {
        pixels: (0..BATCH * IMAGE.len())
            .map(|_| rng.random::<u8>())
            .collect(),
        actions: (0..BATCH).map(|_| rng.random_range(0..ACTIONS)).collect(),
        y: (0..BATCH)
            .map(|_| rng.random::<f32>() * 2.0 - 1.0)
            .collect(),
    }
}

/// Forward (training mode), mean Huber loss of Q(s, a) against `y`,
/// backward, Adam. The loss head is computed on the host and backprop runs
/// from `sum(Q * dL/dQ)`, as `Dqn::update` does.
fn train_step(net: &ConvNet, adam: &mut Adam, b: &Batch) -> f32 {
    let x = images(&b.pixels, BATCH, IMAGE).expect("images");
    let q = net.forward(&x, None, Mode::Train).expect("forward");
    let qv: Vec<Vec<f32>> = q.to_vec2().expect("q");
    let mut dq = vec![0f32; BATCH * ACTIONS];
    let mut loss = 0f32;
    for i in 0..BATCH {
        let td = qv[i][b.actions[i]] - b.y[i];
        let (l, d) = if td.abs() <= 1.0 {
            (0.5 * td * td, td)
        } else {
            (td.abs() - 0.5, td.signum())
        };
        loss += l / BATCH as f32;
        dq[i * ACTIONS + b.actions[i]] = d / BATCH as f32;
    }
    let dq = Tensor::from_vec(dq, (BATCH, ACTIONS), &Device::Cpu).expect("dq");
    let grads = q
        .mul(&dq)
        .and_then(|s| s.sum_all())
        .and_then(|s| s.backward());
    adam.step(&grads.expect("backward")).expect("adam");
    loss
}

fn main() {
    let iters = common::setup(50);
    println!(
        "candle conv bench: threads {}, batch {BATCH}, 84x84x3 uint8, Table II net, Adam",
        candle_core::utils::get_num_threads()
    );
    let mut rng = Pcg64::seed_from_u64(1);
    let batches: Vec<Batch> = (0..4).map(|_| batch(&mut rng)).collect();
    let only = common::only();
    for (kernel, name) in [
        (ConvKernel::Candle, "candle conv2d"),
        (ConvKernel::Im2col, "im2col"),
    ] {
        if only.as_ref().is_some_and(|o| !name.contains(o.as_str())) {
            continue;
        }
        let net = ConvNet::q_net(IMAGE, 0, ACTIONS, 0)
            .expect("net")
            .with_kernel(kernel);
        let cfg = AdamConfig {
            lr: 1e-4,
            ..Default::default()
        };
        let mut adam = Adam::new(net.vars(), cfg).expect("adam");
        let ms = common::time(iters, |i| {
            std::hint::black_box(train_step(&net, &mut adam, &batches[i % batches.len()]));
        });
        common::report(&format!("train step (batch 32), {name}"), ms);
        let ms = common::time(iters, |i| {
            let b = &batches[i % batches.len()];
            let x = images(&b.pixels, BATCH, IMAGE).expect("images");
            std::hint::black_box(net.forward_no_grad(&x, None).expect("forward"));
        });
        common::report(&format!("eval forward (batch 32), {name}"), ms);
    }
}
