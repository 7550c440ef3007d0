use super::*;
use crate::algo::learner::{Exploration, Learner, RunPoint};

#[test]
fn toml_round_trip() {
    let mut c = TrainConfig::default();
    c.env_kwargs.insert("rows".into(), toml::Value::Integer(5));
    c.backtrack.h_max = Some(50.0);
    let back = TrainConfig::from_toml(&c.to_toml().unwrap()).unwrap();
    assert_eq!(back, c);
}

#[test]
fn set_reaches_nested_and_typed_fields() {
    let c = TrainConfig::default();
    let c = c.set("backtrack.rho=0.1").unwrap();
    assert_eq!(c.backtrack.rho, 0.1);
    let c = c.set("algo=per-dqn").unwrap();
    assert_eq!(c.algo().to_string(), "per-dqn");
    let c = c.set("hidden=[64, 32]").unwrap();
    assert_eq!(c.dqn.hidden, vec![64, 32]);
    let c = c.set("lr=1").unwrap();
    assert_eq!(c.dqn.lr, 1.0);
    let c = c.set("max_grad_norm=none").unwrap();
    assert_eq!(c.td.max_grad_norm, None);
    let c = c.set("backtrack.h_max=20").unwrap();
    assert_eq!(c.backtrack.h_max, Some(20.0));
    let c = c.set("sampler=bt+per").unwrap().set("learner=td3").unwrap();
    let sac = c.with_algo("sac".parse().unwrap()).unwrap();
    assert_eq!(
        sac.set("sac.ent_coef_init=0.5").unwrap().sac.ent_coef_init,
        0.5
    );
    assert!(c.set("algo=bt-sac").unwrap().set("sac.nope=1").is_err());
    assert_eq!(c.algo().to_string(), "bt-per-td3");
    for bad in [
        "no_such_field=1",
        "gamma=2",
        "gamma=1",
        "per.nope=1",
        "backtrack.nope=1",
        "batch_size",
        "algo=sac-bt",
        "learner=a2c",
        "sampler=bt-per",
    ] {
        assert!(c.set(bad).is_err(), "{bad}");
    }
    let err = format!("{:#}", c.set("no_such_field=1").unwrap_err());
    assert!(
        err.contains("no_such_field") && err.contains("gamma"),
        "{err}"
    );
}

/// Configs written with one `algo` field (every run directory, preset and
/// result before the learner and sampler were apart) read as the pair.
#[test]
fn algo_is_an_alias_for_the_pair() {
    let mut table = TrainConfig::default().to_table().unwrap();
    table.remove("learner");
    table.remove("sampler");
    table.insert("algo".into(), "bt-td3".into());
    let c = TrainConfig::from_table(table.clone()).unwrap();
    assert_eq!((c.learner.name(), c.sampler), ("td3", SamplerKind::Bt));
    let text = c.to_toml().unwrap();
    assert!(text.contains("learner = \"td3\"") && text.contains("sampler = \"bt\""));
    assert!(!text.contains("algo"), "{text}");
    // A layer's algo replaces both halves of the config under it.
    let layer: toml::Table = "algo = \"dqn\"".parse().unwrap();
    assert_eq!(c.merged(&layer).unwrap().algo().to_string(), "dqn");
    // One layer naming the algorithm twice is refused.
    table.insert("learner".into(), "dqn".into());
    assert!(TrainConfig::from_table(table).is_err());
}

#[test]
fn merge_is_partial() {
    let c = TrainConfig::default();
    let layer: toml::Table = "gamma = 0.9\n[backtrack]\nrho = 0.5\n".parse().unwrap();
    let m = c.merged(&layer).unwrap();
    assert_eq!(m.td.gamma, 0.9);
    assert_eq!(m.backtrack.rho, 0.5);
    assert_eq!(m.backtrack.h0, c.backtrack.h0);
    assert_eq!(m.dqn.lr, c.dqn.lr);
}

#[test]
fn epsilon_schedule() {
    let c = TrainConfig::default().dqn;
    assert_eq!(c.epsilon(0.0), 1.0);
    assert!((c.epsilon(0.25) - 0.75).abs() < 1e-12);
    let c = DqnConfig {
        eps_end: 0.04,
        eps_fraction: 0.16,
        ..c
    };
    assert!((c.epsilon(0.08) - 0.52).abs() < 1e-12);
    assert!((c.epsilon(0.5) - 0.04).abs() < 1e-12);
}

fn learner_for(c: &TrainConfig, env: crate::env::EnvShape) -> Box<dyn Learner> {
    (c.learner.family().build)(&c.setup(&env, 0).unwrap()).unwrap()
}

fn pendulum() -> crate::env::EnvShape {
    crate::env::EnvShape {
        obs_dim: 3,
        image: None,
        action: crate::env::ActionSpace::Box {
            low: vec![-2.0],
            high: vec![2.0],
        },
    }
}

#[test]
fn actor_critic_fields_and_exploration() {
    let c = TrainConfig::default()
        .set("algo=bt-td3")
        .unwrap()
        .set("noise=ou")
        .unwrap()
        .set("noise_sigma=0.4")
        .unwrap()
        .set("noise_sigma_final=0.1")
        .unwrap()
        .set("noise_fraction=0.5")
        .unwrap()
        .set("critic_hidden=[400, 300]")
        .unwrap();
    assert_eq!((c.learner.name(), c.sampler), ("td3", SamplerKind::Bt));
    assert_eq!(
        c.actor_critic.noise.noise,
        crate::algo::noise::NoiseKind::Ou
    );
    assert_eq!(c.actor_critic.critic_hidden, vec![400, 300]);
    let ac = learner_for(&c, pendulum());
    let at = |progress, learning| RunPoint { progress, learning };
    assert_eq!(
        ac.exploration(at(0.0, false)),
        Exploration::Uniform,
        "before learning_starts"
    );
    assert_eq!(ac.exploration(at(0.0, true)), Exploration::Noise(0.4));
    for (progress, want) in [(0.25, 0.25), (0.5, 0.1), (0.9, 0.1)] {
        let Exploration::Noise(sigma) = ac.exploration(at(progress, true)) else {
            panic!("noise after learning_starts")
        };
        assert!((sigma - want).abs() < 1e-12, "{sigma} at {progress}");
    }
    let dqn = TrainConfig::default();
    let cart_pole = crate::env::EnvShape {
        obs_dim: 4,
        image: None,
        action: crate::env::ActionSpace::Discrete { n: 2, start: 0 },
    };
    let q = learner_for(&dqn, cart_pole);
    assert_eq!(q.exploration(at(0.25, false)), Exploration::Epsilon(0.75));
    assert!(c.set("policy_delay=0").is_err());
    assert!(c.set("ou_theta=-1").is_err());
    assert!(c.set("noise=pink").is_err());
    assert!(c.set("head_norm=true").unwrap().actor_critic.head_norm);
    let err = dqn.set("head_norm=true").unwrap_err();
    assert!(
        format!("{err:#}").contains("actor-critic settings"),
        "{err:#}"
    );
}

/// The config as a learner sees it: the other learners' tables left out.
fn for_its_learner(c: &TrainConfig) -> toml::Table {
    let mut table = c.to_table().unwrap();
    for family in crate::algo::FAMILIES {
        if family.table != c.learner.family().table {
            table.remove(family.table);
        }
    }
    table
}

/// A `config.toml` of 8ef107e and the run's flags.
struct Written {
    text: &'static str,
    env: &'static str,
    algo: &'static str,
    preset: Option<&'static str>,
    sets: &'static [&'static str],
}

/// Run configs written with the learners' settings flat at the top (and
/// `--set` with those flat names) read into the learner tables: each file
/// is the config its flags give today
/// (`tests/fixtures/configs-8ef107e/README.md`).
#[test]
fn flat_configs_of_8ef107e_load_into_the_learner_tables() {
    use crate::run::presets::{defaults_for, find};
    let quiet = [
        "learning_starts=0",
        "eval_interval=0",
        "checkpoint_interval=0",
        "eval_episodes=1",
    ];
    let cases = [
        Written {
            text: include_str!("../../../tests/fixtures/configs-8ef107e/bt-dqn.toml"),
            env: "CartPole-v1",
            algo: "bt-dqn",
            preset: None,
            // `--lr 5e-4` is the first three.
            sets: &[
                "lr=5e-4",
                "actor_lr=5e-4",
                "critic_lr=5e-4",
                "hidden=[32]",
                "double_dqn=true",
            ],
        },
        Written {
            text: include_str!("../../../tests/fixtures/configs-8ef107e/per-td3.toml"),
            env: "Pendulum-v1",
            algo: "per-td3",
            preset: None,
            sets: &["actor_hidden=[8,8]", "critic_lr=2e-3", "policy_delay=3"],
        },
        Written {
            text: include_str!("../../../tests/fixtures/configs-8ef107e/bt-ddpg.toml"),
            env: "Pendulum-v1",
            algo: "bt-ddpg",
            preset: None,
            sets: &["noise=ou", "noise_sigma=0.3"],
        },
        Written {
            text: include_str!("../../../tests/fixtures/configs-8ef107e/sac.toml"),
            env: "Pendulum-v1",
            algo: "sac",
            preset: Some("sac"),
            sets: &["sac.ent_coef_init=0.5", "critic_hidden=[64]"],
        },
    ];
    for Written {
        text,
        env,
        algo,
        preset,
        sets,
    } in &cases
    {
        let old = TrainConfig::from_toml(text).unwrap();
        let mut want = defaults_for(env).unwrap();
        if let Some(p) = *preset {
            want = want.merged(&find(p).unwrap().table()).unwrap();
        }
        want = want.with_algo(algo.parse().unwrap()).unwrap();
        want.total_steps = 1;
        for s in sets.iter().chain(&quiet) {
            want = want.set(s).unwrap();
        }
        assert_eq!(for_its_learner(&old), for_its_learner(&want), "{algo}");
        let text = old.to_toml().unwrap();
        assert_eq!(TrainConfig::from_toml(&text).unwrap(), old, "{algo}");
        let top = text.split("\n[").next().unwrap();
        assert!(!top.contains("lr = "), "{algo}: {text}");
    }
    let sac = TrainConfig::from_toml(cases[3].text).unwrap().sac;
    assert_eq!(
        (sac.actor_lr, sac.critic_hidden, sac.ent_coef_init),
        (3e-4, vec![64], 0.5)
    );
    let dqn = TrainConfig::from_toml(cases[0].text).unwrap().dqn;
    assert_eq!((dqn.lr, dqn.hidden, dqn.double_dqn), (5e-4, vec![32], true));
}
