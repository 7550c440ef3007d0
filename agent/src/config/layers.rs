//! How a run's config is resolved from layers: tuned per-env defaults <
//! `--preset` < `--config FILE` < CLI flags < `--set key=value`. Layers
//! are partial TOML tables merged key by key, so a file or a preset only
//! names what it changes. `algo = NAME` in any layer sets both `learner`
//! and `sampler`.

use anyhow::{bail, Context, Result};

use super::{Algo, TrainConfig};
use crate::learner::LearnerKind;

impl TrainConfig {
    /// Reads a full table back (a run's `config.toml`, or a merge), checking
    /// every key and value.
    pub fn from_table(mut table: toml::Table) -> Result<TrainConfig> {
        expand_algo(&mut table)?;
        let mut config: TrainConfig = toml::Value::Table(table)
            .try_into()
            .context("the config has a wrong field")?;
        config.families = config.resolve_families()?;
        config.validate()?;
        Ok(config)
    }

    /// The family tables with their defaults filled in, the learner's own
    /// included. serde hands a flattened map every key that no named field
    /// took, the flattened sections' keys too, and those sections cannot
    /// refuse unknown keys themselves (`deny_unknown_fields` does not work
    /// through `flatten`): so what the sections do not serialise back must
    /// be a family's table.
    fn resolve_families(&self) -> Result<toml::Table> {
        let sections = TrainConfig {
            families: toml::Table::new(),
            ..self.clone()
        }
        .to_table()?;
        let mut out = toml::Table::new();
        for (name, value) in &self.families {
            if sections.contains_key(name) {
                continue;
            }
            let Some(resolve) = LearnerKind::find(name)
                .ok()
                .and_then(|l| l.family().options)
            else {
                let fields: Vec<&String> = sections.keys().collect();
                bail!("the config has an unknown field {name:?}; the fields are {fields:?}");
            };
            let table = value
                .as_table()
                .with_context(|| format!("{name} must be a table"))?;
            let resolved = resolve(table).with_context(|| format!("in [{name}]"))?;
            out.insert(name.clone(), resolved.into());
        }
        if let Some(resolve) = self.learner.family().options {
            if !out.contains_key(self.learner.name()) {
                out.insert(
                    self.learner.name().into(),
                    resolve(&toml::Table::new())?.into(),
                );
            }
        }
        Ok(out)
    }

    /// This config with `layer`'s keys (a partial table) laid over it.
    pub fn merged(&self, layer: &toml::Table) -> Result<TrainConfig> {
        let mut layer = layer.clone();
        expand_algo(&mut layer)?;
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
        in_context(TrainConfig::from_table(table))
    }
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
