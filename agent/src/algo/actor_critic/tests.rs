//! Hand-checked targets (terminated vs truncated), TD3's clipped double Q
//! and smoothing, target schedules, the policy gradient and checkpoints.

use super::*;
use crate::algo::noise::NoiseKind;
use crate::algo::td::{Loss, TargetKind};
use crate::nets::target_net::Net;
use crate::nets::ImageShape;
use crate::replay::{ActionSpec, Actions};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

const OBS: usize = 3;
const DIM: usize = 2;

/// Never updates the targets within a test, so they differ from the nets.
const FROZEN: TargetUpdate = TargetUpdate::Hard { every: 1_000_000 };

/// gamma 0.9, MSE, no gradient clip, and `target`.
fn td(target: TargetUpdate) -> TdConfig {
    let (target_update, target_eta, target_every) = match target {
        TargetUpdate::Soft { eta, every } => (TargetKind::Soft, eta, every),
        TargetUpdate::Hard { every } => (TargetKind::Hard, 1.0, every),
    };
    TdConfig {
        gamma: 0.9,
        loss: Loss::Mse,
        target_update,
        target_eta,
        target_every,
        max_grad_norm: None,
    }
}

/// Small nets; the defaults for everything else.
fn cfg() -> ActorCriticConfig {
    ActorCriticConfig {
        actor_hidden: vec![16, 16],
        critic_hidden: vec![16, 16],
        ..ActorCriticConfig::default()
    }
}

fn bounds() -> ActionBounds {
    ActionBounds::new(vec![-2.0, 0.0], vec![2.0, 1.0]).unwrap()
}

fn learner(variant: Variant, c: &ActorCriticConfig) -> ActorCritic {
    learner_td(variant, c, &td(FROZEN))
}

fn learner_td(variant: Variant, c: &ActorCriticConfig, td: &TdConfig) -> ActorCritic {
    ActorCritic::new(variant, OBS, bounds(), td, c, 5).unwrap()
}

fn batch(rows: usize, seed: u64) -> Batch {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut b = Batch::new(OBS, ActionSpec::Continuous { dim: DIM });
    let mut actions = Vec::new();
    for i in 0..rows {
        b.push_random_row(i, &mut rng);
        b.terminated.push(i % 3 == 0);
        b.truncated.push(i % 3 == 1);
        b.weights.push(0.5 + 0.5 * rng.random::<f32>());
        actions.push(rng.random::<f32>() * 4.0 - 2.0);
        actions.push(rng.random::<f32>());
    }
    b.actions = Actions::Continuous {
        dim: DIM,
        values: actions,
    };
    b
}

fn values(net: &crate::nets::Mlp) -> Vec<Vec<f32>> {
    net.named_vars()
        .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
        .collect()
}

fn batch_actions(b: &Batch) -> &[f32] {
    b.actions.as_continuous().unwrap().0
}

/// DDPG's TD errors are `r + gamma (1 - terminated) Q'(s', mu'(s')) - Q(s, a)`,
/// worked out from the nets' own outputs: a truncated row bootstraps, a
/// terminated one does not.
#[test]
fn ddpg_targets_bootstrap_through_truncation_only() {
    let c = cfg();
    let mut ac = learner(Variant::Ddpg, &c);
    let b = batch(6, 1);
    let q = ac.q_values(0, &b.obs, batch_actions(&b), 6).unwrap();
    let (mu_next, next_input) = ac.target_actions(&b).unwrap();
    let q_next = ac.target_q(0, &b, &mu_next, &next_input).unwrap();
    let stats = ac.update(&b, &mut Pcg64::seed_from_u64(0)).unwrap();
    for i in 0..6 {
        let boot = if b.terminated[i] {
            0.0
        } else {
            0.9 * q_next[i]
        };
        let want = b.rewards[i] + boot - q[i];
        assert!((stats.td_errors[i] - want).abs() < 1e-5, "row {i}");
        if b.truncated[i] {
            assert!(q_next[i].abs() > 1e-4, "a truncated row must bootstrap");
        }
    }
    // The loss is the IS-weighted MSE of those errors, before the step.
    let want: f32 = (0..6)
        .map(|i| b.weights[i] * stats.td_errors[i].powi(2))
        .sum::<f32>()
        / 6.0;
    assert!((stats.loss - want).abs() < 1e-5);
    let mean_q = q.iter().sum::<f32>() / 6.0;
    assert!((stats.mean_q - mean_q).abs() < 1e-6);
    assert!(stats.actor_loss.is_some());
    assert_eq!((ac.updates(), ac.actor_updates()), (1, 1));
}

/// TD3 without smoothing noise: `y = r + gamma (1 - terminated) min(Q1', Q2')`.
#[test]
fn td3_targets_take_the_smaller_critic() {
    let c = ActorCriticConfig {
        target_noise: 0.0,
        ..cfg()
    };
    let mut ac = learner(Variant::Td3, &c);
    let b = batch(6, 2);
    let q = ac.q_values(0, &b.obs, batch_actions(&b), 6).unwrap();
    let (mu_next, next_input) = ac.target_actions(&b).unwrap();
    let q1 = ac.target_q(0, &b, &mu_next, &next_input).unwrap();
    let q2 = ac.target_q(1, &b, &mu_next, &next_input).unwrap();
    assert_ne!(q1, q2, "the critics start from different seeds");
    let stats = ac.update(&b, &mut Pcg64::seed_from_u64(0)).unwrap();
    for i in 0..6 {
        let boot = if b.terminated[i] {
            0.0
        } else {
            0.9 * q1[i].min(q2[i])
        };
        let want = b.rewards[i] + boot - q[i];
        assert!((stats.td_errors[i] - want).abs() < 1e-5, "row {i}");
    }
    assert_eq!(
        update::clipped_double_q(&[1.0, -2.0], &[0.5, 3.0]),
        [0.5, -2.0]
    );
}

/// The smoothing noise moves each target action by at most
/// `target_noise_clip` half ranges, and the result stays in the box.
#[test]
fn td3_smoothing_noise_is_clipped() {
    let c = ActorCriticConfig {
        target_noise: 100.0,
        target_noise_clip: 0.25,
        ..cfg()
    };
    let ac = learner(Variant::Td3, &c);
    let mut rng = Pcg64::seed_from_u64(3);
    let centre = [0.0f32, 0.5].repeat(500);
    let mut a = centre.clone();
    update::smooth(&ac, &mut a, &mut rng);
    let half = [2.0f32, 0.5];
    let mut at_clip = 0;
    for (k, (x, c)) in a.iter().zip(&centre).enumerate() {
        let moved = (x - c).abs();
        let limit = 0.25 * half[k % 2];
        assert!(moved <= limit + 1e-6, "{moved} > {limit}");
        at_clip += usize::from((moved - limit).abs() < 1e-6);
    }
    // sigma 100 against a clip of 0.25: almost every draw hits the clip.
    assert!(at_clip > 990, "{at_clip}");
    // Near a bound, the box clip wins.
    let mut edge = vec![2.0f32, 1.0];
    update::smooth(&ac, &mut edge, &mut rng);
    assert!(edge[0] <= 2.0 && edge[1] <= 1.0);
}

/// TD3 steps the actor and the targets on every second update only.
#[test]
fn td3_delays_the_actor_and_the_targets() {
    let (c, t) = (cfg(), td(TargetUpdate::Soft { eta: 0.5, every: 1 }));
    let mut ac = learner_td(Variant::Td3, &c, &t);
    let mut rng = Pcg64::seed_from_u64(4);
    let (actor0, target0) = (values(&ac.actor.online), values(&ac.critics[0].target));
    let s1 = ac.update(&batch(8, 5), &mut rng).unwrap();
    assert_eq!(s1.actor_loss, None);
    assert_eq!(values(&ac.actor.online), actor0);
    assert_eq!(values(&ac.critics[0].target), target0);
    assert_ne!(
        values(&ac.critics[0].online),
        target0,
        "critics step every update"
    );
    let s2 = ac.update(&batch(8, 6), &mut rng).unwrap();
    assert!(s2.actor_loss.is_some());
    assert_ne!(values(&ac.actor.online), actor0);
    assert_ne!(values(&ac.critics[0].target), target0);
    assert_eq!((ac.updates(), ac.actor_updates()), (2, 1));
}

/// Soft update every 2nd update with eta 0.1: after update 2 every target
/// parameter is `0.1 * online + 0.9 * old target`, computed here by hand.
#[test]
fn soft_target_update_is_the_hand_computed_blend() {
    let (c, t) = (cfg(), td(TargetUpdate::Soft { eta: 0.1, every: 2 }));
    let mut ac = learner_td(Variant::Ddpg, &c, &t);
    let mut rng = Pcg64::seed_from_u64(0);
    let (actor_t0, critic_t0) = (values(&ac.actor.target), values(&ac.critics[0].target));
    ac.update(&batch(8, 7), &mut rng).unwrap();
    assert_eq!(values(&ac.actor.target), actor_t0, "not due after update 1");
    ac.update(&batch(8, 8), &mut rng).unwrap();
    for (net, t0) in [(&ac.actor, &actor_t0), (&ac.critics[0], &critic_t0)] {
        let (online, target) = (values(&net.online), values(&net.target));
        for ((o, t), old) in online.iter().zip(&target).zip(t0) {
            for ((o, t), old) in o.iter().zip(t).zip(old) {
                assert!((t - (0.1 * o + 0.9 * old)).abs() < 1e-6);
            }
        }
    }
}

/// The deterministic policy gradient raises the critic's value of the
/// actor's actions on the batch it stepped on.
#[test]
fn actor_step_climbs_the_critic() {
    let c = cfg();
    let mut ac = learner(Variant::Ddpg, &c);
    let b = batch(32, 9);
    let q_of_mu = |ac: &ActorCritic| {
        let mu = ac.greedy(&b.obs, 32).unwrap();
        let q = ac.q_values(0, &b.obs, &mu, 32).unwrap();
        q.iter().sum::<f32>() / 32.0
    };
    let critic0 = values(&ac.critics[0].online);
    let before = q_of_mu(&ac);
    let loss = ac.actor_step(&b).unwrap();
    assert!((loss + before).abs() < 1e-5, "loss is -mean Q(s, mu(s))");
    assert!(q_of_mu(&ac) > before);
    assert_eq!(
        values(&ac.critics[0].online),
        critic0,
        "the critic is untouched"
    );
}

/// The action penalty is the mean square of the actor's pre-tanh outputs,
/// and it pulls them toward the box's centre, against a critic that pays
/// nothing for any action.
#[test]
fn the_action_penalty_pulls_actions_to_the_centre() {
    let b = batch(32, 9);
    let spread = |action_l2: f64| {
        let c = ActorCriticConfig { action_l2, ..cfg() };
        let mut ac = learner(Variant::Ddpg, &c);
        for (_, v) in ac.critics[0].online.named_vars() {
            v.set(&v.as_tensor().zeros_like().unwrap()).unwrap();
        }
        let actor = &ac.actor.online;
        let z = actor.forward_t_no_grad(&actor.input(&b.obs, &[], 32).unwrap());
        let z: Vec<f32> = z.unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let mean_sq =
            |f: fn(f32) -> f32| z.iter().map(|&v| f(v).powi(2)).sum::<f32>() / (32 * DIM) as f32;
        let (z_sq, tanh_sq) = (mean_sq(|v| v), mean_sq(f32::tanh));
        assert!((z_sq - tanh_sq).abs() > 1e-3 * z_sq, "{z_sq} {tanh_sq}");
        let first = ac.actor_step(&b).unwrap();
        assert!(
            (first - action_l2 as f32 * z_sq).abs() <= 1e-6 * z_sq,
            "{first} vs {z_sq}"
        );
        for _ in 0..50 {
            ac.actor_step(&b).unwrap();
        }
        let (low, half) = (ac.bounds.low().to_vec(), ac.bounds.half().to_vec());
        let mu = ac.greedy(&b.obs, 32).unwrap();
        // The mean square of the tanh outputs behind the greedy actions.
        let tanh_sq = mu
            .chunks(DIM)
            .flat_map(|a| (0..DIM).map(|j| ((a[j] - low[j]) / half[j] - 1.0).powi(2)));
        (first, tanh_sq.sum::<f32>() / (32 * DIM) as f32)
    };
    let (loss0, free) = spread(0.0);
    let (loss1, penalised) = spread(1.0);
    assert_eq!(loss0, 0.0, "a critic of zeros gives the plain loss nothing");
    assert!(loss1 > 0.0, "the penalty is in the loss");
    assert!(penalised < 0.5 * free, "{penalised} vs {free}");
}

#[test]
fn exploration_stays_in_the_box() {
    let c = ActorCriticConfig {
        noise: NoiseConfig {
            noise: NoiseKind::Ou,
            ..NoiseConfig::default()
        },
        ..cfg()
    };
    let mut ac = learner(Variant::Ddpg, &c);
    let mut rng = Pcg64::seed_from_u64(10);
    let b = batch(4, 11);
    let greedy = ac.greedy(&b.obs, 4).unwrap();
    assert_eq!(ac.explore(&b.obs, &[], 4, 0.0, &mut rng).unwrap(), greedy);
    for _ in 0..50 {
        let a = ac.explore(&b.obs, &[], 4, 5.0, &mut rng).unwrap();
        let u = ac.bounds().uniform(4, &mut rng);
        for x in [a, u] {
            for (k, v) in x.iter().enumerate() {
                let (lo, hi) = [(-2.0, 2.0), (0.0, 1.0)][k % 2];
                assert!((lo..=hi).contains(v), "{v} outside [{lo}, {hi}]");
            }
        }
    }
    assert_ne!(ac.explore(&b.obs, &[], 4, 0.3, &mut rng).unwrap(), greedy);
}

/// Save, load: the same actions and Q values, bit for bit, and the same
/// next update (TD3, so both critics, the delay counter and Adam's steps).
#[test]
fn checkpoint_round_trip_is_bit_identical() {
    let (c, t) = (
        cfg(),
        td(TargetUpdate::Soft {
            eta: 0.05,
            every: 1,
        }),
    );
    let mut a = learner_td(Variant::Td3, &c, &t);
    let mut rng = Pcg64::seed_from_u64(12);
    for k in 0..5 {
        a.update(&batch(16, 20 + k), &mut rng).unwrap();
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let path = dir.join("td3.safetensors");
    a.save(&path).unwrap();
    let mut b = ActorCritic::load(&path, Variant::Td3, OBS, bounds(), &t, &c).unwrap();
    assert_eq!((b.updates(), b.actor_updates()), (5, 2));
    let probe = batch(10, 40);
    assert_eq!(
        a.greedy(&probe.obs, 10).unwrap(),
        b.greedy(&probe.obs, 10).unwrap()
    );
    for critic in 0..2 {
        assert_eq!(
            a.q_values(critic, &probe.obs, batch_actions(&probe), 10)
                .unwrap(),
            b.q_values(critic, &probe.obs, batch_actions(&probe), 10)
                .unwrap()
        );
    }
    let next = batch(16, 41);
    let (mut ra, mut rb) = (rng.clone(), rng);
    assert_eq!(
        a.update(&next, &mut ra).unwrap(),
        b.update(&next, &mut rb).unwrap()
    );
    assert_eq!(
        a.update(&next, &mut ra).unwrap(),
        b.update(&next, &mut rb).unwrap()
    );
    assert_eq!(values(&a.actor.target), values(&b.actor.target));
    assert_eq!(values(&a.critics[1].online), values(&b.critics[1].online));

    // DDPG cannot read a TD3 file, and the sizes must match the config.
    assert!(matches!(
        ActorCritic::load(&path, Variant::Ddpg, OBS, bounds(), &t, &c),
        Err(Error::Checkpoint { .. })
    ));
    let wider = ActorCriticConfig {
        critic_hidden: vec![32, 16],
        ..c.clone()
    };
    assert!(ActorCritic::load(&path, Variant::Td3, OBS, bounds(), &t, &wider).is_err());
}

#[test]
fn rejects_discrete_or_misshapen_batches_and_bad_configs() {
    let c = cfg();
    let mut ac = learner(Variant::Ddpg, &c);
    let mut rng = Pcg64::seed_from_u64(0);
    let mut b = batch(4, 1);
    b.actions = Actions::Discrete(vec![0; 4]);
    assert!(matches!(ac.update(&b, &mut rng), Err(Error::Shape(_))));
    let mut b = batch(4, 1);
    b.rewards.pop();
    assert!(matches!(ac.update(&b, &mut rng), Err(Error::Shape(_))));
    assert_eq!(ac.updates(), 0);
    let bad = ActorCriticConfig {
        policy_delay: 0,
        ..c.clone()
    };
    assert!(ActorCritic::new(Variant::Td3, OBS, bounds(), &td(FROZEN), &bad, 0).is_err());
    let bad = ActorCriticConfig { actor_lr: 0.0, ..c };
    assert!(ActorCritic::new(Variant::Ddpg, OBS, bounds(), &td(FROZEN), &bad, 0).is_err());
}

/// DDPG and TD3 on a 36 x 36 grey image with a 3-vector beside it.
mod pixels {
    use super::*;

    const IMAGE: ImageShape = ImageShape {
        height: 36,
        width: 36,
        channels: 1,
    };

    fn pixel_batch(rows: usize, seed: u64) -> Batch {
        let mut b = batch(rows, seed);
        let mut rng = Pcg64::seed_from_u64(seed + 1000);
        b.pixel_len = IMAGE.len();
        b.pixels = (0..rows * IMAGE.len()).map(|_| rng.random()).collect();
        b.next_pixels = (0..rows * IMAGE.len()).map(|_| rng.random()).collect();
        b
    }

    fn buffers(net: &ConvNet) -> Vec<Vec<f32>> {
        values(Net::named_buffers(net))
    }

    /// Every net's running statistics, actor first, online then target.
    fn all_buffers(ac: &ActorCritic<ConvNet>) -> Vec<Vec<Vec<f32>>> {
        std::iter::once(&ac.actor)
            .chain(&ac.critics)
            .flat_map(|n| [buffers(&n.online), buffers(&n.target)])
            .collect()
    }

    fn conv_td() -> TdConfig {
        td(TargetUpdate::Soft { eta: 0.5, every: 1 })
    }

    fn conv_cfg(shared_encoder: bool) -> ActorCriticConfig {
        ActorCriticConfig {
            shared_encoder,
            ..cfg()
        }
    }

    fn conv_learner(variant: Variant, shared_encoder: bool) -> ActorCritic<ConvNet> {
        ActorCritic::pixels(
            variant,
            IMAGE,
            OBS,
            bounds(),
            &conv_td(),
            &conv_cfg(shared_encoder),
            5,
        )
        .unwrap()
    }

    fn values(vars: Vec<(String, candle_core::Var)>) -> Vec<Vec<f32>> {
        vars.iter()
            .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    }

    /// With `shared_encoder` the actor's update moves its head only; the
    /// encoder moves by critic 0's TD step, and the actor (online and
    /// target) runs critic 0's (online and target) stack.
    #[test]
    fn a_shared_encoder_is_trained_by_the_critic_alone() {
        for variant in [Variant::Ddpg, Variant::Td3] {
            let mut ac = conv_learner(variant, true);
            let own = conv_learner(variant, false);
            let actor_head = ac.actor.online.named_params().len();
            assert_eq!(actor_head, own.actor.online.head().named_vars().count());

            let b = pixel_batch(6, 1);
            let conv = |ac: &ActorCritic<ConvNet>| values(ac.critics[0].online.conv().named_vars());
            let before = conv(&ac);
            let y = ac.td_targets(&b, &[0.0; 6]);
            ac.critic_step(0, &b, &y).unwrap();
            let after_critic = conv(&ac);
            assert_ne!(
                after_critic, before,
                "{variant:?}: the TD step trains the encoder"
            );
            ac.actor_step(&b).unwrap();
            assert_eq!(
                conv(&ac),
                after_critic,
                "{variant:?}: the actor trained the encoder"
            );

            assert_eq!(
                values(ac.actor.online.conv().named_vars()),
                conv(&ac),
                "{variant:?}: the actor runs critic 0's stack"
            );
            assert_eq!(
                values(ac.actor.target.conv().named_vars()),
                values(ac.critics[0].target.conv().named_vars()),
            );
        }
    }

    /// `head_norm` makes every head's first hidden layer LayerNorm + tanh,
    /// online and target, actor and critics, with either actor; its
    /// checkpoints round-trip and load into no ReLU learner, nor theirs
    /// into it.
    #[test]
    fn head_norm_reaches_every_head_and_has_its_own_format() {
        use crate::nets::FirstHidden;
        for (variant, shared) in [(Variant::Ddpg, true), (Variant::Td3, false)] {
            let make = |head_norm: bool| {
                let c = ActorCriticConfig {
                    head_norm,
                    ..conv_cfg(shared)
                };
                ActorCritic::pixels(variant, IMAGE, OBS, bounds(), &conv_td(), &c, 5).unwrap()
            };
            let firsts = |ac: &ActorCritic<ConvNet>| -> Vec<FirstHidden> {
                std::iter::once(&ac.actor)
                    .chain(&ac.critics)
                    .flat_map(|n| {
                        [
                            n.online.head().first_hidden(),
                            n.target.head().first_hidden(),
                        ]
                    })
                    .collect()
            };
            let (mut normed, relu) = (make(true), make(false));
            assert!(firsts(&normed).iter().all(|&f| f == FirstHidden::NormTanh));
            assert!(firsts(&relu).iter().all(|&f| f == FirstHidden::Relu));
            let b = pixel_batch(6, 1);
            assert_ne!(
                normed.greedy_on(&b.obs, &b.pixels, 6).unwrap(),
                relu.greedy_on(&b.obs, &b.pixels, 6).unwrap(),
                "{variant:?}: the same weights, another function"
            );
            normed.update(&b, &mut Pcg64::seed_from_u64(0)).unwrap();
            let tmp = tempfile::tempdir().unwrap();
            let dir = tmp.path();
            let (norm_path, relu_path) =
                (dir.join("norm.safetensors"), dir.join("relu.safetensors"));
            normed.save(&norm_path).unwrap();
            relu.save(&relu_path).unwrap();
            let back = make(true).restore(&norm_path).unwrap();
            assert_eq!(
                back.greedy_on(&b.obs, &b.pixels, 6).unwrap(),
                normed.greedy_on(&b.obs, &b.pixels, 6).unwrap()
            );
            assert!(make(false).restore(&norm_path).is_err());
            assert!(make(true).restore(&relu_path).is_err());
        }
    }

    /// `shared_encoder` and `head_norm` need a conv encoder.
    #[test]
    fn an_mlp_learner_refuses_the_pixel_settings() {
        let shared = ActorCriticConfig {
            shared_encoder: true,
            ..cfg()
        };
        let normed = ActorCriticConfig {
            head_norm: true,
            ..cfg()
        };
        for c in [shared, normed] {
            assert!(matches!(
                ActorCritic::new(Variant::Ddpg, OBS, bounds(), &conv_td(), &c, 0),
                Err(Error::Config(_))
            ));
        }
    }

    /// Acting runs BatchNorm in evaluation mode (no statistics move); an
    /// update moves the online actor's and critics' statistics (training
    /// mode), and the targets' only by the blend.
    #[test]
    fn batch_norm_trains_only_in_updates() {
        for variant in [Variant::Ddpg, Variant::Td3] {
            let mut ac = conv_learner(variant, false);
            let b = pixel_batch(6, 1);
            let before = all_buffers(&ac);
            let a = ac.greedy_on(&b.obs, &b.pixels, 6).unwrap();
            assert_eq!(a.len(), 6 * DIM);
            ac.explore(&b.obs, &b.pixels, 6, 0.3, &mut Pcg64::seed_from_u64(0))
                .unwrap();
            ac.q_values_on(0, &b.obs, &b.pixels, &a, 6).unwrap();
            assert_eq!(all_buffers(&ac), before, "{variant:?}: acting moved them");

            // TD3's second update steps the actor too (policy_delay 2).
            let mut rng = Pcg64::seed_from_u64(0);
            ac.update(&b, &mut rng).unwrap();
            let stats = ac.update(&b, &mut rng).unwrap();
            assert!(stats.actor_loss.is_some() && stats.loss.is_finite());
            let after = all_buffers(&ac);
            for net in (0..after.len()).step_by(2) {
                assert_ne!(after[net], before[net], "{variant:?}: online net {net}");
                assert_ne!(after[net + 1], before[net + 1], "{variant:?}: target {net}");
            }
        }
    }

    /// Both actors, their own stack or critic 0's; a checkpoint of one
    /// does not load into the other.
    #[test]
    fn checkpoint_round_trip_is_bit_identical() {
        for (variant, shared) in [Variant::Ddpg, Variant::Td3]
            .into_iter()
            .flat_map(|v| [(v, false), (v, true)])
        {
            let mut ac = conv_learner(variant, shared);
            let mut rng = Pcg64::seed_from_u64(3);
            for k in 0..3 {
                ac.update(&pixel_batch(6, 10 + k), &mut rng).unwrap();
            }
            let tmp = tempfile::tempdir().unwrap();
            let dir = tmp.path();
            let path = dir.join("ac.safetensors");
            ac.save(&path).unwrap();
            let c = conv_cfg(shared);
            let mut l = ActorCritic::pixels(variant, IMAGE, OBS, bounds(), &conv_td(), &c, 0)
                .unwrap()
                .restore(&path)
                .unwrap();
            assert_eq!(all_buffers(&l), all_buffers(&ac));
            let b = pixel_batch(6, 20);
            assert_eq!(
                l.greedy_on(&b.obs, &b.pixels, 6).unwrap(),
                ac.greedy_on(&b.obs, &b.pixels, 6).unwrap()
            );
            let mut r1 = rng.clone();
            assert_eq!(
                l.update(&b, &mut r1).unwrap(),
                ac.update(&b, &mut rng).unwrap()
            );
            assert_eq!(all_buffers(&l), all_buffers(&ac));
            assert!(ActorCritic::load(&path, variant, OBS, bounds(), &conv_td(), &cfg()).is_err());
            let other = ActorCritic::pixels(
                variant,
                IMAGE,
                OBS,
                bounds(),
                &conv_td(),
                &conv_cfg(!shared),
                0,
            );
            assert!(
                other.unwrap().restore(&path).is_err(),
                "{variant:?} shared {shared}"
            );
        }
    }
}
