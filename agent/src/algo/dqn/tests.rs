//! Hand-checked TD targets, losses, target updates and checkpoints.

use super::*;
use crate::algo::td::{Loss, TargetKind};
use crate::replay::{ActionSpec, Actions};
use candle_core::Var;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

const OBS: usize = 3;
const ACTS: usize = 3;

/// A learner's two configs: the TD settings and the DQN's own.
#[derive(Debug, Clone, Default)]
struct Cfg {
    td: TdConfig,
    dqn: DqnConfig,
}

fn cfg(target: TargetUpdate, double_dqn: bool, loss: Loss) -> Cfg {
    let (target_update, target_eta, target_every) = match target {
        TargetUpdate::Soft { eta, every } => (TargetKind::Soft, eta, every),
        TargetUpdate::Hard { every } => (TargetKind::Hard, 1.0, every),
    };
    Cfg {
        td: TdConfig {
            gamma: 0.9,
            loss,
            target_update,
            target_eta,
            target_every,
            max_grad_norm: None,
        },
        dqn: DqnConfig {
            lr: 1e-3,
            hidden: vec![16, 16],
            double_dqn,
            ..DqnConfig::default()
        },
    }
}

fn new(c: &Cfg, seed: u64) -> Result<Dqn> {
    Dqn::new(OBS, ACTS, &c.td, &c.dqn, seed)
}

/// Never updates the target within a test, so target and online differ.
const FROZEN: TargetUpdate = TargetUpdate::Hard { every: 1_000_000 };

fn batch(rows: usize, seed: u64) -> Batch {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut b = Batch::new(OBS, ActionSpec::Discrete);
    for i in 0..rows {
        b.push_random_row(i, &mut rng);
        b.terminated.push(rng.random::<f32>() < 0.3);
        b.truncated.push(false);
        b.weights.push(1.0);
    }
    b.actions = Actions::Discrete((0..rows).map(|i| (i % ACTS) as u32).collect());
    b
}

/// A learner whose online net has moved away from its target.
fn trained(c: &Cfg, steps: usize) -> Dqn {
    let mut d = new(c, 11).unwrap();
    for k in 0..steps {
        d.update(&batch(32, 100 + k as u64)).unwrap();
    }
    d
}

fn values(net: &Mlp) -> Vec<Vec<f32>> {
    net.named_vars()
        .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
        .collect()
}

/// The gradient of `var` in `grads`, flattened.
fn flat_grad(grads: &GradStore, var: &Var) -> Vec<f32> {
    let g = grads.get(var.as_tensor()).unwrap();
    g.flatten_all().unwrap().to_vec1().unwrap()
}

/// The same three transitions, ended by termination, by truncation, or not at all.
fn end_kinds_batch() -> Batch {
    let mut b = batch(3, 5);
    let (o, n) = (b.obs[..OBS].to_vec(), b.next_obs[..OBS].to_vec());
    b.obs = o.repeat(3);
    b.next_obs = n.repeat(3);
    b.rewards = vec![0.5; 3];
    b.actions = Actions::Discrete(vec![1; 3]);
    b.terminated = vec![true, false, false];
    b.truncated = vec![false, true, false];
    b
}

#[test]
fn td_target_terminated_zeroes_bootstrap_truncated_does_not() {
    for double in [false, true] {
        let mut d = trained(&cfg(FROZEN, double, Loss::Huber), 5);
        let b = end_kinds_batch();
        let q = d.q_values(&b.obs[..OBS], 1).unwrap();
        let qt = d.target_q_values(&b.next_obs[..OBS], 1).unwrap();
        let qo = d.q_values(&b.next_obs[..OBS], 1).unwrap();
        let boot = if double {
            qt[argmax(&qo) as usize]
        } else {
            qt.iter().copied().fold(f32::MIN, f32::max)
        };
        let stats = d.update(&b).unwrap();
        let td = &stats.td_errors;
        assert_eq!(td[0], 0.5 - q[1], "terminated: y = r");
        assert!(
            (td[1] - (0.5 + 0.9 * boot - q[1])).abs() < 1e-6,
            "truncated bootstraps"
        );
        assert_eq!(td[1], td[2], "truncation is invisible to the target");
        assert_ne!(td[0], td[1]);
    }
}

#[test]
fn double_dqn_values_the_online_argmax_with_the_target_net() {
    // Find a row where the online and the target nets disagree on a', so the
    // two targets must differ there.
    let mut double = trained(&cfg(FROZEN, true, Loss::Huber), 20);
    let mut b = batch(64, 9);
    b.terminated = vec![false; 64];
    let qt = double.target_q_values(&b.next_obs, 64).unwrap();
    let qo = double.q_values(&b.next_obs, 64).unwrap();
    let q = double.q_values(&b.obs, 64).unwrap();
    let a = b.actions.as_discrete().unwrap().to_vec();
    let mut disagree = 0;
    let stats = double.update(&b).unwrap();
    for i in 0..64 {
        let row = |v: &[f32]| v[i * ACTS..(i + 1) * ACTS].to_vec();
        let (t, o) = (row(&qt), row(&qo));
        let pick = argmax(&o) as usize;
        disagree += usize::from(pick != argmax(&t) as usize);
        let want = b.rewards[i] + 0.9 * t[pick] - q[i * ACTS + a[i] as usize];
        assert!((stats.td_errors[i] - want).abs() < 1e-6);
    }
    assert!(
        disagree > 0,
        "test batch never separates double from plain DQN"
    );
}

fn huber(x: f32) -> f32 {
    if x.abs() <= 1.0 {
        0.5 * x * x
    } else {
        x.abs() - 0.5
    }
}

#[test]
fn loss_value_and_is_weights_match_hand_computation() {
    for loss in [Loss::Huber, Loss::Mse] {
        let mut d = trained(&cfg(FROZEN, false, loss), 3);
        let mut b = batch(4, 21);
        b.terminated = vec![true; 4];
        // Rewards far from Q on two rows so both Huber branches are used.
        b.rewards = vec![3.0, -0.2, 0.1, -4.0];
        b.weights = vec![1.0, 0.5, 0.25, 0.125];
        let q = d.q_values(&b.obs, 4).unwrap();
        let a = b.actions.as_discrete().unwrap().to_vec();
        let stats = d.update(&b).unwrap();
        let mut want = 0.0;
        let mut sum_q = 0.0;
        for i in 0..4 {
            let q_sa = q[i * ACTS + a[i] as usize];
            let td = b.rewards[i] - q_sa;
            assert_eq!(stats.td_errors[i], td);
            let l = match loss {
                Loss::Huber => huber(td),
                Loss::Mse => td * td,
            };
            want += b.weights[i] * l / 4.0;
            sum_q += q_sa / 4.0;
        }
        assert!(
            (stats.loss - want).abs() < 1e-5,
            "{loss:?}: {} vs {want}",
            stats.loss
        );
        assert!((stats.mean_q - sum_q).abs() < 1e-6);
    }
}

/// The surrogate's gradients equal those of the loss written out with tensor
/// ops (gather, Huber, IS weights, mean) and differentiated by candle.
#[test]
fn gradients_match_autograd_of_the_written_out_loss() {
    for (loss, double) in [(Loss::Huber, false), (Loss::Mse, true)] {
        let mut d = trained(&cfg(FROZEN, double, loss), 3);
        let mut b = batch(16, 33);
        b.weights = (0..16).map(|i| 1.0 / (1 + i % 4) as f32).collect();
        b.rewards.iter_mut().step_by(3).for_each(|r| *r *= 5.0);
        let (grads, stats) = d.gradients(&b).unwrap();

        let dev = Device::Cpu;
        let q_sa: Vec<f32> = {
            let q = d.q_values(&b.obs, 16).unwrap();
            let a = b.actions.as_discrete().unwrap();
            (0..16).map(|i| q[i * ACTS + a[i] as usize]).collect()
        };
        let y: Vec<f32> = q_sa
            .iter()
            .zip(&stats.td_errors)
            .map(|(q, td)| q + td)
            .collect();
        let y = Tensor::from_slice(&y, 16, &dev).unwrap();
        let a = Tensor::from_slice(b.actions.as_discrete().unwrap(), (16, 1), &dev).unwrap();
        let w = Tensor::from_slice(&b.weights, 16, &dev).unwrap();
        let obs = Tensor::from_slice(&b.obs, (16, OBS), &dev).unwrap();
        // The reference runs candle-nn's own `Linear::forward`, row-major.
        use candle_nn::Module;
        let layers = d.q.online.layers();
        let mut q = layers[0].forward(&obs).unwrap();
        for l in &layers[1..] {
            q = l.forward(&q.relu().unwrap()).unwrap();
        }
        let q_sa = q.gather(&a, 1).unwrap().squeeze(1).unwrap();
        let diff = (&y - &q_sa).unwrap();
        let per = match loss {
            Loss::Huber => {
                let ab = diff.abs().unwrap();
                let c = ab.clamp(0f32, 1f32).unwrap();
                ((c.sqr().unwrap() * 0.5).unwrap() + (ab - &c).unwrap()).unwrap()
            }
            Loss::Mse => diff.sqr().unwrap(),
        };
        let l = (per * &w).unwrap().mean_all().unwrap();
        assert!((l.to_scalar::<f32>().unwrap() - stats.loss).abs() < 1e-5);
        let want = l.backward().unwrap();
        for (name, var) in d.q.online.named_vars() {
            let g = flat_grad(&grads, var);
            let h = flat_grad(&want, var);
            let scale = h.iter().fold(1e-6f32, |m, x| m.max(x.abs()));
            for (g, h) in g.iter().zip(&h) {
                assert!((g - h).abs() <= 1e-4 * scale, "{loss:?} {name}: {g} vs {h}");
            }
        }
    }
}

#[test]
fn soft_update_blends_every_n_updates() {
    let c = cfg(
        TargetUpdate::Soft { eta: 0.1, every: 2 },
        false,
        Loss::Huber,
    );
    let mut d = new(&c, 3).unwrap();
    let t0 = values(&d.q.target);
    assert_eq!(t0, values(&d.q.online), "the target starts as a copy");
    d.update(&batch(32, 1)).unwrap();
    assert_eq!(
        values(&d.q.target),
        t0,
        "no blend after update 1 of every 2"
    );
    assert_ne!(values(&d.q.online), t0);
    d.update(&batch(32, 2)).unwrap();
    let online = values(&d.q.online);
    for (got, (o, t)) in values(&d.q.target).iter().zip(online.iter().zip(&t0)) {
        for (g, (o, t)) in got.iter().zip(o.iter().zip(t)) {
            assert!(
                (g - (0.1 * o + 0.9 * t)).abs() < 1e-7,
                "{g} vs blend of {o}, {t}"
            );
        }
    }
}

#[test]
fn hard_update_copies_every_n_updates() {
    let c = cfg(TargetUpdate::Hard { every: 3 }, false, Loss::Huber);
    let mut d = new(&c, 3).unwrap();
    let t0 = values(&d.q.target);
    for k in 1..=2 {
        d.update(&batch(32, k)).unwrap();
        assert_eq!(values(&d.q.target), t0);
    }
    d.update(&batch(32, 3)).unwrap();
    assert_eq!(values(&d.q.target), values(&d.q.online));
    assert_ne!(values(&d.q.target), t0);
    assert_eq!(d.updates(), 3);
}

#[test]
fn checkpoint_round_trip_restores_values_and_the_next_update() {
    let c = cfg(
        TargetUpdate::Soft {
            eta: 0.05,
            every: 1,
        },
        true,
        Loss::Huber,
    );
    let mut a = trained(&c, 7);
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let path = dir.join("learner.safetensors");
    a.save(&path).unwrap();
    let mut b = Dqn::load(&path, OBS, ACTS, &c.td, &c.dqn).unwrap();
    assert_eq!(b.updates(), 7);
    assert_eq!(b.q.adam.steps(), 7);
    let probe = batch(10, 77);
    assert_eq!(
        a.q_values(&probe.obs, 10).unwrap(),
        b.q_values(&probe.obs, 10).unwrap()
    );
    assert_eq!(
        a.target_q_values(&probe.obs, 10).unwrap(),
        b.target_q_values(&probe.obs, 10).unwrap()
    );
    // Optimizer state restored: the next update is bit-identical.
    let next = batch(32, 78);
    assert_eq!(a.update(&next).unwrap(), b.update(&next).unwrap());
    assert_eq!(values(&a.q.online), values(&b.q.online));
    assert_eq!(values(&a.q.target), values(&b.q.target));
    let moments = |d: &Dqn| -> Vec<Vec<f32>> {
        let all: Vec<&Var> =
            d.q.adam
                .first_moments()
                .iter()
                .chain(d.q.adam.second_moments())
                .collect();
        all.iter()
            .map(|v| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    };
    assert_eq!(moments(&a), moments(&b));
    // A fresh learner from the same seed differs: the load did the work.
    let fresh = new(&c, 11).unwrap();
    assert_ne!(
        fresh.q_values(&probe.obs, 10).unwrap(),
        b.q_values(&probe.obs, 10).unwrap()
    );

    // The layer sizes must match the config.
    let wider = DqnConfig {
        hidden: vec![32, 16],
        ..c.dqn.clone()
    };
    assert!(matches!(
        Dqn::load(&path, OBS, ACTS, &c.td, &wider),
        Err(Error::Checkpoint { .. })
    ));
    assert!(Dqn::load(&path, OBS + 1, ACTS, &c.td, &c.dqn).is_err());
}

#[test]
fn the_learner_can_move_to_another_thread() {
    fn send<T: Send>() {}
    send::<Dqn>();
}

#[test]
fn init_is_deterministic_from_the_seed() {
    let c = Cfg::default();
    let probe = batch(8, 4).obs;
    let q = |seed| new(&c, seed).unwrap().q_values(&probe, 8).unwrap();
    assert_eq!(q(42), q(42));
    assert_ne!(q(42), q(43));
    // And so is training.
    let run = || {
        let mut d = new(&c, 42).unwrap();
        (0..3)
            .map(|k| d.update(&batch(64, k)).unwrap().loss)
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn loss_decreases_on_a_fixed_regression_batch() {
    // All rows terminated: y = r, a plain regression of Q(s, a) on r.
    let c = cfg(
        TargetUpdate::Soft {
            eta: 0.01,
            every: 1,
        },
        false,
        Loss::Mse,
    );
    let mut d = new(&c, 5).unwrap();
    let mut b = batch(64, 8);
    b.terminated = vec![true; 64];
    b.rewards = b.obs.chunks(OBS).map(|o| o[0] - 0.5 * o[1] + 0.3).collect();
    let first = d.update(&b).unwrap().loss;
    let mut last = first;
    for _ in 0..300 {
        last = d.update(&b).unwrap().loss;
    }
    assert!(last < 0.05 * first, "loss {first} -> {last}");
}

#[test]
fn greedy_is_the_row_argmax_for_any_number_of_rows() {
    let d = trained(&cfg(FROZEN, false, Loss::Huber), 3);
    for rows in [1, 2, 17] {
        let obs = batch(rows, rows as u64).obs;
        let q = d.q_values(&obs, rows).unwrap();
        assert_eq!(q.len(), rows * ACTS);
        let want: Vec<u32> = q.chunks(ACTS).map(argmax).collect();
        assert_eq!(d.greedy(&obs, rows).unwrap(), want);
    }
    assert_eq!(argmax(&[1.0, 3.0, 3.0]), 1, "ties go to the lowest index");
    assert!(d.q_values(&[0.0; 4], 1).is_err());
    assert!(d.greedy(&[], 0).is_err());
}

#[test]
fn rejects_bad_batches_and_configs() {
    let mut d = new(&Cfg::default(), 0).unwrap();
    let good = batch(4, 1);
    let mut b = good.clone();
    b.weights.pop();
    assert!(matches!(d.update(&b), Err(Error::Shape(_))));
    let mut b = good.clone();
    b.actions = Actions::Discrete(vec![0, 1, 2, 3]);
    assert!(d.update(&b).is_err(), "action out of range");
    let mut b = good.clone();
    b.actions = Actions::Continuous {
        dim: 1,
        values: vec![0.0; 4],
    };
    assert!(d.update(&b).is_err());
    assert!(d.update(&Batch::new(OBS, ActionSpec::Discrete)).is_err());
    assert_eq!(d.updates(), 0, "failed updates do not count");

    let base = Cfg::default();
    let td = |td: TdConfig| Cfg { td, ..base.clone() };
    for bad in [
        td(TdConfig {
            gamma: 1.5,
            ..base.td.clone()
        }),
        Cfg {
            dqn: DqnConfig {
                lr: 0.0,
                ..base.dqn.clone()
            },
            ..base.clone()
        },
        td(TdConfig {
            target_eta: 0.0,
            ..base.td.clone()
        }),
        td(TdConfig {
            target_update: TargetKind::Hard,
            target_every: 0,
            ..base.td.clone()
        }),
        td(TdConfig {
            max_grad_norm: Some(-1.0),
            ..base.td.clone()
        }),
    ] {
        assert!(new(&bad, 0).is_err(), "{bad:?}");
    }
}

#[test]
fn grad_norm_clipping_bounds_the_first_step() {
    // With a tiny clip the first Adam step is unchanged in size (Adam is scale
    // invariant) but the moments see the clipped gradient.
    let mut c = cfg(FROZEN, false, Loss::Mse);
    c.td.max_grad_norm = Some(1e-3);
    let mut d = new(&c, 1).unwrap();
    let mut b = batch(32, 2);
    b.rewards = vec![10.0; 32];
    d.update(&b).unwrap();
    let sq: f32 =
        d.q.adam
            .first_moments()
            .iter()
            .map(|m| {
                m.as_tensor()
                    .sqr()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
            })
            .sum();
    // m = 0.1 * clipped g, so |m| = 0.1 * 1e-3.
    assert!((sq.sqrt() - 1e-4).abs() < 1e-6, "{}", sq.sqrt());
}

/// Pixel DQN on a 36 x 36 grey image (the smallest Table VII takes) with a
/// 2-vector beside it.
mod pixels {
    use super::*;
    use crate::nets::ConvNet;
    use crate::replay::ObsLayout;

    const IMAGE: ImageShape = ImageShape {
        height: 36,
        width: 36,
        channels: 1,
    };
    const PROPRIO: usize = 2;

    fn pixel_batch(rows: usize, seed: u64) -> Batch {
        let mut rng = Pcg64::seed_from_u64(seed);
        let layout = ObsLayout {
            vector: PROPRIO,
            pixels: IMAGE.len(),
        };
        let mut b = Batch::new(layout, ActionSpec::Discrete);
        for i in 0..rows {
            b.push_random_row(i, &mut rng);
            b.terminated.push(i % 4 == 3);
            b.truncated.push(false);
            b.weights.push(1.0);
        }
        b.actions = Actions::Discrete((0..rows).map(|i| (i % ACTS) as u32).collect());
        b
    }

    fn buffers(net: &ConvNet) -> Vec<Vec<f32>> {
        ConvNet::named_buffers(net)
            .iter()
            .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    }

    fn soft() -> Cfg {
        cfg(
            TargetUpdate::Soft {
                eta: 0.25,
                every: 1,
            },
            true,
            Loss::Huber,
        )
    }

    /// Acting (and double DQN's choice of a') runs BatchNorm in evaluation
    /// mode: running statistics stay. An update runs the online net in
    /// training mode (its statistics move) and the target in evaluation
    /// mode: the target's statistics move only by the soft blend.
    #[test]
    fn batch_norm_trains_only_in_updates() {
        let mut d = Dqn::pixels(IMAGE, PROPRIO, ACTS, &soft().td, &soft().dqn, 5).unwrap();
        let b = pixel_batch(8, 1);
        let (online0, target0) = (buffers(d.online()), buffers(d.target()));
        let q0 = d.q_values_on(&b.obs, &b.pixels, 8).unwrap();
        d.greedy_on(&b.obs, &b.pixels, 8).unwrap();
        assert_eq!(
            (buffers(d.online()), buffers(d.target())),
            (online0.clone(), target0.clone()),
            "acting moved the running statistics"
        );
        assert_eq!(d.q_values_on(&b.obs, &b.pixels, 8).unwrap(), q0);

        let stats = d.update(&b).unwrap();
        assert!(stats.loss.is_finite() && stats.td_errors.len() == 8);
        let online1 = buffers(d.online());
        assert_ne!(
            online1, online0,
            "the update's online pass is in training mode"
        );
        for ((t1, o1), t0) in buffers(d.target()).iter().zip(&online1).zip(&target0) {
            for ((t1, o1), t0) in t1.iter().zip(o1).zip(t0) {
                assert!(
                    (t1 - (0.25 * o1 + 0.75 * t0)).abs() < 1e-6,
                    "{t1} {o1} {t0}"
                );
            }
        }
        assert!(d.update(&batch(8, 1)).is_err(), "a batch without images");
    }

    /// Save, load: the same Q values bit for bit (running statistics
    /// included) and the same next update.
    #[test]
    fn checkpoint_round_trip_is_bit_identical() {
        let mut d = Dqn::pixels(IMAGE, PROPRIO, ACTS, &soft().td, &soft().dqn, 5).unwrap();
        for k in 0..3 {
            d.update(&pixel_batch(8, 10 + k)).unwrap();
        }
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let path = dir.join("dqn.safetensors");
        d.save(&path).unwrap();
        let mut l = Dqn::pixels(IMAGE, PROPRIO, ACTS, &soft().td, &soft().dqn, 0)
            .unwrap()
            .restore(&path)
            .unwrap();
        let b = pixel_batch(8, 20);
        assert_eq!(
            l.q_values_on(&b.obs, &b.pixels, 8).unwrap(),
            d.q_values_on(&b.obs, &b.pixels, 8).unwrap()
        );
        assert_eq!(buffers(l.online()), buffers(d.online()));
        assert_eq!(buffers(l.target()), buffers(d.target()));
        assert_eq!(l.updates(), 3);
        assert_eq!(l.update(&b).unwrap(), d.update(&b).unwrap());
        assert_eq!(buffers(l.online()), buffers(d.online()));
        assert!(
            Dqn::load(&path, PROPRIO, ACTS, &soft().td, &soft().dqn).is_err(),
            "a pixel checkpoint is no MLP checkpoint"
        );
    }
}
