//! The paper's presets (Tables III and VIII) and the tuned per-env defaults:
//! TOML files under `agent/presets/`, each a partial table laid over
//! `TrainConfig::default()`. A file may name shared files in `extends`,
//! merged before its own values (which never repeat theirs, so the printed
//! chain is itself one table); a preset says what it is in `about`.
//!
//! A "training epoch" of Tables III and VIII is read as one episode: a preset sets
//! `total_episodes` to the epoch count and `total_steps` to a cap of epochs x
//! the env's longest episode, so the episode count ends the run and epsilon
//! (`1 - progress`) reaches 0 with it.

use anyhow::{bail, Context, Result};

use crate::run::config::{merge, TrainConfig};

/// Every file under `agent/presets/`, by its path there, compiled in.
macro_rules! files {
    ($($path:literal),* $(,)?) => {
        &[$(($path, include_str!(concat!("../../presets/", $path)))),*]
    };
}

const FILES: &[(&str, &str)] = files![
    "shared/actor-critic.toml",
    "shared/epoch-schedule.toml",
    "shared/table-iii.toml",
    "shared/table-viii-dm-control.toml",
    "shared/tuned-actor-critic.toml",
    "grid-world.toml",
    "classic-control.toml",
    "robot-2d.toml",
    "dm-control.toml",
    "robotic-grasping.toml",
    "sac.toml",
    "env/CartPole-v1.toml",
    "env/LunarLander-v3.toml",
    "env/RobotGridWorld-v0.toml",
    "env/Pendulum-v1.toml",
    "env/Robot2DReach-v0.toml",
    "env/dm_control-reacher-easy.toml",
    "env/BipedalWalker-v3.toml",
];

/// A preset of the paper's tables (or ours), `--preset NAME`: `NAME.toml`.
pub struct Preset(&'static str);

/// Tables III and VIII, with the values they leave open filled in (marked "ours").
pub const PRESETS: &[Preset] = &[
    Preset("grid-world"),
    Preset("classic-control"),
    Preset("robot-2d"),
    Preset("dm-control"),
    Preset("robotic-grasping"),
    Preset("sac"),
];

/// Env ids with tuned defaults of their own, and their files (`/` is not a
/// file name's).
pub const TUNED_ENVS: &[(&str, &str)] = &[
    ("CartPole-v1", "env/CartPole-v1.toml"),
    ("LunarLander-v3", "env/LunarLander-v3.toml"),
    ("RobotGridWorld-v0", "env/RobotGridWorld-v0.toml"),
    ("Pendulum-v1", "env/Pendulum-v1.toml"),
    ("Robot2DReach-v0", "env/Robot2DReach-v0.toml"),
    (
        "dm_control/reacher/easy",
        "env/dm_control-reacher-easy.toml",
    ),
    ("BipedalWalker-v3", "env/BipedalWalker-v3.toml"),
];

/// Keys of a file that describe it rather than set config values.
const ABOUT: &str = "about";
const EXTENDS: &str = "extends";

fn source(path: &str) -> Result<&'static str> {
    FILES
        .iter()
        .find(|(p, _)| *p == path)
        .map(|(_, text)| *text)
        .with_context(|| format!("no preset file {path:?}"))
}

/// A file's own table (its `about` and `extends` taken out) and its bases.
fn parse(path: &str) -> Result<(toml::Table, Vec<String>)> {
    let mut own: toml::Table = source(path)?
        .parse()
        .with_context(|| format!("agent/presets/{path} is not TOML"))?;
    own.remove(ABOUT);
    let bases = match own.remove(EXTENDS) {
        None => Vec::new(),
        Some(toml::Value::Array(names)) => names
            .into_iter()
            .map(|n| match n {
                toml::Value::String(s) => Ok(s),
                other => bail!("agent/presets/{path}: extends holds {other}, not a file name"),
            })
            .collect::<Result<_>>()?,
        Some(other) => bail!("agent/presets/{path}: extends is {other}, not a list of files"),
    };
    Ok((own, bases))
}

/// A file's values with its bases' merged in; `Err` if it repeats a key of
/// theirs (the printed chain would then not be one table).
fn resolve(path: &str) -> Result<toml::Table> {
    let (own, bases) = parse(path)?;
    let mut table = toml::Table::new();
    for base in &bases {
        let values = resolve(base)?;
        if let Some(key) = values.keys().find(|k| table.contains_key(*k)) {
            bail!("agent/presets/{path}: {key} is set by two of its bases");
        }
        merge(&mut table, &values);
    }
    if let Some(key) = own.keys().find(|k| table.contains_key(*k)) {
        bail!("agent/presets/{path}: {key} repeats a value of its bases");
    }
    merge(&mut table, &own);
    Ok(table)
}

/// A file's text as `agent presets` shows it: its bases' first, then its
/// own lines, without `about` and `extends`.
fn text(path: &str) -> Result<String> {
    let (_, bases) = parse(path)?;
    let mut out = String::new();
    for base in &bases {
        out += &text(base)?;
    }
    for line in source(path)?.lines() {
        let key = line.split('=').next().map(str::trim);
        if !(key == Some(ABOUT) || key == Some(EXTENDS)) {
            out += line;
            out.push('\n');
        }
    }
    Ok(out)
}

pub fn find(name: &str) -> Result<&'static Preset> {
    PRESETS.iter().find(|p| p.name() == name).with_context(|| {
        let names: Vec<_> = PRESETS.iter().map(|p| p.name()).collect();
        format!("no preset {name:?}; there are {}", names.join(", "))
    })
}

impl Preset {
    pub fn name(&self) -> &'static str {
        self.0
    }

    fn file(&self) -> String {
        format!("{}.toml", self.0)
    }

    /// Its values, bases merged in.
    pub fn table(&self) -> toml::Table {
        resolve(&self.file()).unwrap_or_else(|e| panic!("preset {}: {e:#}", self.0))
    }

    /// Its `about` line.
    pub fn about(&self) -> String {
        let file = self.file();
        let table: toml::Table = source(&file)
            .and_then(|s| Ok(s.parse()?))
            .unwrap_or_else(|e| panic!("preset {}: {e:#}", self.0));
        table
            .get(ABOUT)
            .and_then(|v| v.as_str())
            .unwrap_or_else(|| panic!("agent/presets/{file} has no about"))
            .to_string()
    }

    /// Its values as the file and its bases write them, comments included.
    pub fn text(&self) -> String {
        text(&self.file()).unwrap_or_else(|e| panic!("preset {}: {e:#}", self.0))
    }
}

fn env_file(env_id: &str) -> Option<&'static str> {
    TUNED_ENVS
        .iter()
        .find(|(env, _)| *env == env_id)
        .map(|(_, file)| *file)
}

/// Tuned defaults for `env_id` (what `train` uses when no preset is named)
/// as their files write them; empty for an env without its own.
pub fn env_defaults(env_id: &str) -> String {
    env_file(env_id)
        .map(|f| text(f).unwrap_or_else(|e| panic!("{env_id}: {e:#}")))
        .unwrap_or_default()
}

/// `TrainConfig::default()` with the tuned values for `env_id`.
pub fn defaults_for(env_id: &str) -> Result<TrainConfig> {
    let mut layer = match env_file(env_id) {
        Some(file) => resolve(file)?,
        None => toml::Table::new(),
    };
    layer.insert("env_id".into(), toml::Value::String(env_id.into()));
    TrainConfig::default().merged(&layer)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every file parses, resolves with its bases and is used: by a preset,
    /// an env's defaults or another file's `extends`.
    #[test]
    fn every_preset_file_parses_resolves_and_is_used() {
        let mut used: Vec<String> = PRESETS.iter().map(|p| p.file()).collect();
        used.extend(TUNED_ENVS.iter().map(|(_, f)| f.to_string()));
        for (path, _) in FILES {
            let (_, bases) = parse(path).unwrap();
            resolve(path).unwrap_or_else(|e| panic!("{e:#}"));
            used.extend(bases);
        }
        for (path, _) in FILES {
            assert!(used.iter().any(|u| u == path), "{path} is used by nothing");
        }
        for p in PRESETS {
            TrainConfig::default().merged(&p.table()).unwrap();
            assert!(!p.about().is_empty());
            let shown: toml::Table = p.text().parse().unwrap();
            assert_eq!(
                shown,
                p.table(),
                "{}: the printed chain is its table",
                p.name()
            );
        }
        for (env, file) in TUNED_ENVS {
            defaults_for(env).unwrap();
            let shown: toml::Table = env_defaults(env).parse().unwrap();
            assert_eq!(shown, resolve(file).unwrap(), "{env}");
        }
        assert_eq!(env_defaults("Acrobot-v1"), "");
        assert!(resolve("shared/missing.toml").is_err());
    }

    #[test]
    fn presets_and_defaults_resolve() {
        for p in ["grid-world", "classic-control"].map(|n| find(n).unwrap()) {
            let c = defaults_for("CartPole-v1")
                .unwrap()
                .merged(&p.table())
                .unwrap();
            assert_eq!(c.batch_size, 64, "{}", p.name());
            assert_eq!(c.dqn.lr, 1e-4);
            assert_eq!(c.buffer_size, 10_000);
            assert_eq!(
                (c.dqn.eps_start, c.dqn.eps_end, c.dqn.eps_fraction),
                (1.0, 0.0, 1.0)
            );
        }
        let gw = defaults_for("CartPole-v1")
            .unwrap()
            .merged(&find("grid-world").unwrap().table())
            .unwrap();
        assert_eq!((gw.td.gamma, gw.total_episodes), (0.9, 7000));
        assert_eq!(gw.env_id, "RobotGridWorld-v0");
        let cc = find("classic-control").unwrap().table();
        assert_eq!(cc["total_episodes"].as_integer(), Some(3000));
        for env in [
            "CartPole-v1",
            "LunarLander-v3",
            "RobotGridWorld-v0",
            "Pendulum-v1",
        ] {
            assert_eq!(defaults_for(env).unwrap().env_id, env);
        }
        let cp = defaults_for("CartPole-v1").unwrap();
        assert_eq!(
            (cp.dqn.lr, cp.train_freq, cp.gradient_steps),
            (2.3e-3, 256, 128)
        );
        assert!(find("nope").is_err());
    }

    #[test]
    fn sac_preset_is_stable_baselines3s_defaults() {
        let c = defaults_for("Pendulum-v1")
            .unwrap()
            .merged(&find("sac").unwrap().table())
            .unwrap();
        assert_eq!(c.algo().to_string(), "sac");
        assert_eq!(
            (c.sac.actor_lr, c.sac.critic_lr, c.batch_size),
            (3e-4, 3e-4, 256)
        );
        assert_eq!(c.env_id, "Pendulum-v1", "any Box env");
        assert_eq!(c.sac.ent_coef_init, 1.0);
        let text = c.to_toml().unwrap();
        assert!(text.contains("[sac]"), "{text}");
        assert_eq!(TrainConfig::from_toml(&text).unwrap(), c);
    }

    #[test]
    fn actor_critic_presets_follow_table_viii() {
        let base = defaults_for("Pendulum-v1").unwrap();
        let r2 = base.merged(&find("robot-2d").unwrap().table()).unwrap();
        assert_eq!(r2.env_id, "Robot2DReach-v0");
        assert_eq!(
            (
                r2.td.gamma,
                r2.total_episodes,
                r2.actor_critic.actor_lr,
                r2.actor_critic.critic_lr
            ),
            (0.9, 3000, 1e-4, 1e-4)
        );
        assert_eq!((r2.buffer_size, r2.batch_size), (5000, 64));
        assert_eq!(
            (
                r2.actor_critic.actor_hidden.clone(),
                r2.actor_critic.critic_hidden.clone()
            ),
            (vec![40, 30], vec![40, 30])
        );
        let dm = base.merged(&find("dm-control").unwrap().table()).unwrap();
        assert_eq!(dm.env_id, "dm_control/reacher/easy");
        assert_eq!(
            (dm.td.gamma, dm.total_episodes, dm.actor_critic.actor_lr),
            (0.99, 3000, 1e-3)
        );
        assert_eq!((dm.buffer_size, dm.batch_size), (1_000_000, 100));
        assert_eq!(dm.actor_critic.critic_hidden, vec![256, 256]);
        for c in [&r2, &dm, &base] {
            assert!(c.learner.family().continuous, "{}", c.env_id);
        }
        for (env, _) in TUNED_ENVS {
            assert_eq!(defaults_for(env).unwrap().env_id, *env);
        }
    }

    /// Table VIII's grasping column, from pixels, with the buffer capped so
    /// that its frames fit in 8 GiB even at their most (two a transition,
    /// one-step episodes).
    #[test]
    fn robotic_grasping_preset_is_pixels_within_8_gib() {
        let g = TrainConfig::default()
            .merged(&find("robotic-grasping").unwrap().table())
            .unwrap();
        assert_eq!(
            (g.env_id.as_str(), g.algo().to_string().as_str()),
            ("RobotGrasp-v0", "bt-ddpg")
        );
        assert_eq!(
            (
                g.td.gamma,
                g.total_episodes,
                g.dqn.lr,
                g.actor_critic.actor_lr,
                g.actor_critic.critic_lr,
                g.batch_size
            ),
            (0.99, 5000, 1e-3, 1e-3, 1e-3, 100)
        );
        assert_eq!(g.observation, crate::run::config::ObservationKind::Both);
        assert_eq!(g.env_kwargs["observe_block"].as_bool(), Some(false));
        let frame = (g.pixel_size * g.pixel_size * 3 * g.frame_stack) as usize;
        let bytes = g.buffer_size * 2 * frame;
        assert!(bytes < 8 << 30, "{bytes} bytes of frames");
        let obs = g.observation_config();
        assert_eq!((obs.width, obs.height, obs.frame_stack), (84, 84, 1));
        assert_eq!(
            TrainConfig::default().observation_config(),
            protocol::ObservationConfig::default(),
            "state runs send the request they always sent"
        );
    }
}
