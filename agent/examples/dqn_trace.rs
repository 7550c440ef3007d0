//! Our DQN's updates on given batches, traced for a step-by-step comparison
//! with another implementation (scripts/sb3/compare_update.py runs this and
//! SB3's `DQN.train()` on the same batches from the same weights):
//!
//!     cargo run --release -p agent --example dqn_trace -- BATCHES OUT_DIR \
//!         --lr 2.3e-3 --gamma 0.99 --target-every 128 --max-grad-norm 10 --seed 0
//!
//! BATCHES is a safetensors file of `obs` and `next_obs` `[K, M, obs_dim]`
//! f32, `actions` `[K, M]` u32, `rewards` `[K, M]` f32, `terminated` `[K, M]`
//! u8; the learner has 2 hidden layers of 256 and `obs_dim` inputs. OUT_DIR
//! gets `init.safetensors` (the learner before any update, as `Dqn::save`
//! writes it), `step{k}.safetensors` after the updates named by `--save`,
//! and `trace.safetensors`: per update the loss, the mean Q and every row's
//! TD error `y - Q(s, a)`, all measured before the step.

use std::collections::HashMap;
use std::path::PathBuf;

use agent::algo::dqn::{Dqn, DqnConfig};
use agent::algo::td::{Loss, TargetKind, TdConfig};
use agent::replay::{ActionSpec, Actions, Batch};
use candle_core::{DType, Device, Tensor};
use clap::Parser;

#[derive(Parser)]
struct Args {
    batches: PathBuf,
    out: PathBuf,
    #[arg(long)]
    lr: f64,
    #[arg(long)]
    gamma: f64,
    #[arg(long)]
    target_every: u64,
    #[arg(long)]
    max_grad_norm: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Updates after which the learner is saved (1-based counts).
    #[arg(long, value_delimiter = ',', default_value = "1,2,128,129,256")]
    save: Vec<usize>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let cpu = Device::Cpu;
    let t = candle_core::safetensors::load(&args.batches, &cpu)?;
    let get = |name: &str| t.get(name).ok_or_else(|| anyhow::anyhow!("{name} missing"));
    let obs = get("obs")?;
    let (k, m, obs_dim) = obs.dims3()?;
    let next_obs = get("next_obs")?;
    let actions = get("actions")?;
    let rewards = get("rewards")?;
    let terminated = get("terminated")?.to_dtype(DType::U32)?;

    let td = TdConfig {
        gamma: args.gamma,
        loss: Loss::Huber,
        target_update: TargetKind::Hard,
        target_eta: 1.0,
        target_every: args.target_every,
        max_grad_norm: Some(args.max_grad_norm),
    };
    let cfg = DqnConfig {
        lr: args.lr,
        hidden: vec![256, 256],
        ..DqnConfig::default()
    };
    let mut dqn = Dqn::new(obs_dim, 2, &td, &cfg, args.seed)?;
    std::fs::create_dir_all(&args.out)?;
    dqn.save(&args.out.join("init.safetensors"))?;

    let (mut loss, mut mean_q, mut td_errors) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..k {
        let rows =
            |x: &Tensor| -> candle_core::Result<Vec<f32>> { x.get(i)?.flatten_all()?.to_vec1() };
        let mut b = Batch::new(obs_dim, ActionSpec::Discrete);
        b.obs = rows(obs)?;
        b.next_obs = rows(next_obs)?;
        b.actions = Actions::Discrete(actions.get(i)?.to_vec1()?);
        b.rewards = rows(rewards)?;
        b.terminated = terminated
            .get(i)?
            .to_vec1::<u32>()?
            .iter()
            .map(|&x| x != 0)
            .collect();
        b.truncated = vec![false; m];
        b.weights = vec![1.0; m];
        b.indices = (0..m as u64).collect();
        let stats = dqn.update(&b)?;
        loss.push(stats.loss);
        mean_q.push(stats.mean_q);
        td_errors.extend(stats.td_errors);
        if args.save.contains(&(i + 1)) {
            dqn.save(&args.out.join(format!("step{}.safetensors", i + 1)))?;
        }
    }
    let trace = HashMap::from([
        ("loss".to_string(), Tensor::new(loss, &cpu)?),
        ("mean_q".to_string(), Tensor::new(mean_q, &cpu)?),
        (
            "td_errors".to_string(),
            Tensor::from_vec(td_errors, (k, m), &cpu)?,
        ),
    ]);
    candle_core::safetensors::save(&trace, args.out.join("trace.safetensors"))?;
    Ok(())
}
