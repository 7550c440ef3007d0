//! SAC's log-likelihood against its closed form, the temperature's step,
//! acting inside the box, and checkpoints.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use super::*;
use crate::algo::actor_critic::ActorCriticConfig;

const OBS: usize = 3;

fn bounds() -> ActionBounds {
    ActionBounds::new(vec![-2.0, 0.0], vec![2.0, 1.0]).unwrap()
}

/// Narrow nets; `cfg` changes the rest.
fn sac_with(cfg: SacConfig, seed: u64) -> Sac {
    let cfg = SacConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        ..cfg
    };
    Sac::new(OBS, bounds(), &TdConfig::default(), &cfg, seed).unwrap()
}

fn sac(seed: u64) -> Sac {
    sac_with(SacConfig::default(), seed)
}

fn batch(rows: usize, seed: u64) -> Batch {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut b = Batch::new(OBS, ActionSpec::Continuous { dim: 2 });
    let mut actions = Vec::new();
    for i in 0..rows {
        b.push_random_row(i, &mut rng);
        b.terminated.push(i % 4 == 0);
        b.truncated.push(false);
        b.weights.push(1.0);
        actions.push(rng.random::<f32>() * 4.0 - 2.0);
        actions.push(rng.random::<f32>());
    }
    b.actions = Actions::Continuous {
        dim: 2,
        values: actions,
    };
    b
}

/// `log pi` of a draw is the Gaussian's log density at `u` minus
/// `log(1 - tanh(u)^2)`, summed over the action's values: recomputed here
/// from the mean, the log std and `u` alone.
#[test]
fn log_prob_is_the_squashed_gaussian_density() {
    let s = sac(1);
    let b = batch(5, 2);
    let out = s
        .actor
        .forward_t_no_grad(&s.actor.input(&b.obs, &[], 5).unwrap())
        .unwrap();
    let (mean, log_std) = s.gaussian(&out).unwrap();
    let draw = s.draw(&out, &mut Pcg64::seed_from_u64(3)).unwrap();
    let (mean, log_std) = (read(&mean).unwrap(), read(&log_std).unwrap());
    let (u, lp) = (read(&draw.u).unwrap(), read(&draw.log_prob).unwrap());
    for (i, &got) in lp.iter().enumerate() {
        let mut want = 0.0f64;
        for j in 0..2 {
            let k = j * 5 + i;
            let (m, ls, u) = (mean[k] as f64, log_std[k] as f64, u[k] as f64);
            let z = (u - m) / ls.exp();
            want += -0.5 * z * z - ls - 0.5 * (2.0 * std::f64::consts::PI).ln();
            want -= (1.0 - u.tanh().powi(2) + SQUASH_EPS as f64).ln();
        }
        assert!((got as f64 - want).abs() < 1e-4, "row {i}: {got} vs {want}");
    }
}

/// A learned temperature moves with every update; a fixed one never does.
#[test]
fn alpha_is_learned_unless_fixed() {
    let mut rng = Pcg64::seed_from_u64(4);
    let mut learned = sac(5);
    assert!((learned.alpha().unwrap() - 1.0).abs() < 1e-6);
    learned.update(&batch(16, 6), &mut rng).unwrap();
    assert_ne!(learned.alpha().unwrap(), 1.0);
    let fixed = SacConfig {
        ent_coef_init: 0.2,
        learn_ent_coef: false,
        ..SacConfig::default()
    };
    let mut fixed = sac_with(fixed, 5);
    for k in 0..3 {
        fixed.update(&batch(16, 7 + k), &mut rng).unwrap();
    }
    assert!((fixed.alpha().unwrap() - 0.2).abs() < 1e-6);
    assert_eq!(fixed.updates(), 3);
}

#[test]
fn actions_stay_in_the_box() {
    let mut s = sac(8);
    let mut rng = Pcg64::seed_from_u64(9);
    let b = batch(32, 10);
    let rows = Rows {
        vector: &b.obs,
        pixels: &[],
        rows: 32,
    };
    for how in [Exploration::Policy, Exploration::Uniform] {
        let Actions::Continuous { values, .. } = s.explore(rows, how, &mut rng).unwrap() else {
            panic!("continuous")
        };
        for (k, v) in values.iter().enumerate() {
            let (lo, hi) = [(-2.0, 2.0), (0.0, 1.0)][k % 2];
            assert!((lo..=hi).contains(v), "{how:?}: {v} outside [{lo}, {hi}]");
        }
    }
    assert!(s
        .explore(rows, Exploration::Epsilon(0.1), &mut rng)
        .is_err());
    assert_eq!(s.greedy(rows).unwrap(), s.greedy(rows).unwrap());
}

/// Save, load: the same greedy actions, and the same next update from the
/// same draws, bit for bit (actor, both critics, targets, alpha, Adams).
#[test]
fn checkpoint_round_trip_is_bit_identical() {
    let mut a = sac(11);
    let mut rng = Pcg64::seed_from_u64(12);
    for k in 0..4 {
        a.update(&batch(16, 20 + k), &mut rng).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sac.safetensors");
    a.save(&path).unwrap();
    let mut b = sac(99).restore(&path).unwrap();
    assert_eq!(b.updates(), 4);
    let probe = batch(8, 40);
    let rows = Rows {
        vector: &probe.obs,
        pixels: &[],
        rows: 8,
    };
    assert_eq!(a.greedy(rows).unwrap(), b.greedy(rows).unwrap());
    let next = batch(16, 41);
    let sa = a.update(&next, &mut Pcg64::seed_from_u64(13)).unwrap();
    let sb = b.update(&next, &mut Pcg64::seed_from_u64(13)).unwrap();
    assert_eq!(sa, sb);
    assert_eq!(a.alpha().unwrap(), b.alpha().unwrap());
    // Another kind of checkpoint is refused with its kind named.
    let wide = tempfile::tempdir().unwrap();
    let other = wide.path().join("x.safetensors");
    let ac = ActorCriticConfig::default();
    crate::algo::actor_critic::ActorCritic::new(
        crate::algo::actor_critic::Variant::Td3,
        OBS,
        bounds(),
        &TdConfig::default(),
        &ac,
        0,
    )
    .unwrap()
    .save(&other)
    .unwrap();
    let err = sac(0).restore(&other).err().expect("a TD3 file");
    assert!(err.to_string().contains("td3"), "{err}");
}

#[test]
fn settings_fill_their_defaults_and_refuse_unknown_keys() {
    let read = |text: &str| toml::from_str::<SacConfig>(text);
    assert_eq!(read("").unwrap(), SacConfig::default());
    assert_eq!(read("ent_coef_init = 0.5").unwrap().ent_coef_init, 0.5);
    assert!(read("nope = 1").is_err());
    let zero = read("ent_coef_init = 0.0").unwrap();
    assert!(zero.validate().is_err());
}
