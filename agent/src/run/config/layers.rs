//! How a run's config is resolved from layers: tuned per-env defaults <
//! `--preset` < `--config FILE` < CLI flags < `--set key=value`. Layers
//! are partial TOML tables merged key by key, so a file or a preset only
//! names what it changes. Two older spellings still load, in any layer:
//! `algo = NAME` sets both `learner` and `sampler`, and a learner setting
//! at the top (`lr`, `actor_lr`, every config written before the learner
//! tables) goes into each learner table that has it.

use anyhow::{bail, Context, Result};

use super::{Algo, TrainConfig};
use crate::algo::FAMILIES;

impl TrainConfig {
    /// Reads a full table back (a run's `config.toml`, or a merge), checking
    /// every key and value.
    pub fn from_table(mut table: toml::Table) -> Result<TrainConfig> {
        expand_algo(&mut table)?;
        expand_flat(&mut table)?;
        let config: TrainConfig = toml::Value::Table(table.clone())
            .try_into()
            .context("the config has a wrong field")?;
        // `td` is flattened into the top, and serde's `flatten` cannot
        // refuse unknown keys: what does not serialise back is one.
        check_known(&table, &config.to_table()?, "")?;
        config.validate()?;
        Ok(config)
    }

    /// This config with `layer`'s keys (a partial table) laid over it.
    pub fn merged(&self, layer: &toml::Table) -> Result<TrainConfig> {
        let mut layer = layer.clone();
        expand_algo(&mut layer)?;
        expand_flat(&mut layer)?;
        let mut table = self.to_table()?;
        merge(&mut table, &layer);
        TrainConfig::from_table(table)
    }

    /// Applies `key=value` (dotted keys reach nested tables: `backtrack.rho=0.1`).
    /// The value is read as TOML (`hidden=[64, 64]`, `algo="dqn"`), else as
    /// a bare string (`algo=dqn`); `none` removes an optional field.
    pub fn set(&self, assignment: &str) -> Result<TrainConfig> {
        let (key, raw) = assignment
            .split_once('=')
            .with_context(|| format!("--set wants key=value, got {assignment:?}"))?;
        let (key, raw) = (key.trim(), raw.trim());
        let in_context = |r: Result<TrainConfig>| r.with_context(|| format!("--set {assignment}"));
        if key == "algo" {
            let layer = toml::Table::from_iter([(key.to_owned(), parse_value(raw))]);
            return in_context(self.merged(&layer));
        }
        let mut table = self.to_table()?;
        for key in aliases(&table, key) {
            let path: Vec<&str> = key.split('.').collect();
            let (last, parents) = path.split_last().expect("split yields one item");
            let mut node = &mut table;
            for part in parents {
                node = node
                    .get_mut(*part)
                    .and_then(toml::Value::as_table_mut)
                    .with_context(|| format!("--set {key}: no table {part:?} in the config"))?;
            }
            if raw == "none" {
                node.remove(*last);
            } else {
                let value = float_if(node.get(*last), parse_value(raw));
                node.insert((*last).to_owned(), value);
            }
        }
        in_context(TrainConfig::from_table(table))
    }
}

/// The learner tables, in the order of [`FAMILIES`], each once.
fn learner_tables() -> Vec<&'static str> {
    let mut tables = Vec::new();
    for family in FAMILIES {
        if !tables.contains(&family.table) {
            tables.push(family.table);
        }
    }
    tables
}

/// The tables of `full` (a whole config) where a top-level `key` that names
/// no field there lives now: `actor_lr` is `actor_critic.actor_lr` and
/// `sac.actor_lr`. Empty for a key at the top or one no table has.
fn homes(full: &toml::Table, key: &str) -> Vec<&'static str> {
    if full.contains_key(key) {
        return Vec::new();
    }
    learner_tables()
        .into_iter()
        .filter(|t| full.get(*t).and_then(|v| v.get(key)).is_some())
        .collect()
}

/// The dotted keys a `--set` key stands for: itself, or an older flat name's
/// places in the learner tables.
fn aliases(full: &toml::Table, key: &str) -> Vec<String> {
    match homes(full, key).as_slice() {
        [] => vec![key.to_owned()],
        tables => tables.iter().map(|t| format!("{t}.{key}")).collect(),
    }
}

/// Moves a layer's flat learner settings into their tables, under any the
/// layer names itself (a preset's `[sac] actor_lr` over its flat one).
fn expand_flat(layer: &mut toml::Table) -> Result<()> {
    let full = TrainConfig::default().to_table()?;
    let keys: Vec<String> = layer.keys().cloned().collect();
    for key in keys {
        let tables = homes(&full, &key);
        if tables.is_empty() {
            continue;
        }
        let value = layer.remove(&key).expect("listed");
        for t in tables {
            let table = layer
                .entry(t)
                .or_insert_with(|| toml::Table::new().into())
                .as_table_mut()
                .with_context(|| format!("{t} must be a table"))?;
            table.entry(&key).or_insert_with(|| value.clone());
        }
    }
    Ok(())
}

/// Fails on a key of `given` that `known` (what the config serialises back
/// to) lacks; `env_kwargs` are the env's own.
fn check_known(given: &toml::Table, known: &toml::Table, at: &str) -> Result<()> {
    for (key, value) in given {
        let Some(back) = known.get(key) else {
            let fields: Vec<&String> = known.keys().collect();
            bail!("the config has an unknown field \"{at}{key}\"; the fields are {fields:?}");
        };
        if let (toml::Value::Table(g), toml::Value::Table(k)) = (value, back) {
            if key != "env_kwargs" {
                check_known(g, k, &format!("{at}{key}."))?;
            }
        }
    }
    Ok(())
}

/// Replaces an `algo = NAME` key by the `learner` and `sampler` it names.
fn expand_algo(table: &mut toml::Table) -> Result<()> {
    let Some(value) = table.remove("algo") else {
        return Ok(());
    };
    if table.contains_key("learner") || table.contains_key("sampler") {
        bail!("algo names the learner and the sampler: give algo, or learner and sampler");
    }
    let name = value
        .as_str()
        .with_context(|| format!("algo must be a name, got {value}"))?;
    let algo: Algo = name.parse()?;
    table.insert("learner".into(), algo.learner.name().into());
    table.insert("sampler".into(), algo.sampler.name().into());
    Ok(())
}

/// Lays `layer` over `base`: tables merge key by key, anything else replaces.
pub fn merge(base: &mut toml::Table, layer: &toml::Table) {
    for (key, value) in layer {
        // env_kwargs replace as a whole: kwargs of another env must not leak in.
        if let (Some(toml::Value::Table(b)), toml::Value::Table(l)) = (base.get_mut(key), value) {
            if key != "env_kwargs" {
                merge(b, l);
                continue;
            }
        }
        let value = float_if(base.get(key), value.clone());
        base.insert(key.clone(), value);
    }
}

/// Integers given for float fields are fine in TOML terms but not to serde.
fn float_if(old: Option<&toml::Value>, value: toml::Value) -> toml::Value {
    match (old, value) {
        (Some(toml::Value::Float(_)), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
        (_, v) => v,
    }
}

/// A `--set` value: TOML if it parses as one, else the bare string.
fn parse_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match doc.parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").expect("parsed key v"),
        Err(_) => toml::Value::String(raw.to_owned()),
    }
}
