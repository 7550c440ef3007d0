//! The env connection: a local env-server started for the run (or the
//! `--env-url` servers), one vector instance of the K actor copies spread
//! over the servers, and a single instance for evaluation.
//!
//! A [`Servers`] owns its local child: dropping it (a normal exit, `?`, a
//! panic, a Ctrl-C that ends the run future) stops the server, and the
//! server's `--exit-with-parent` covers a SIGKILL of the agent.

use std::path::Path;

use anyhow::{bail, ensure, Context, Result};
use protocol::local::LocalServer;
use protocol::{Client, CreateInstance, Reset, Tensor, Value, Vectorization};

use crate::replay::{Action, ActionSpec, Actions};

/// The servers a run talks to; a local one lives as long as this value.
pub struct Servers {
    local: Option<LocalServer>,
    pub clients: Vec<Client>,
}

impl Servers {
    /// The `urls` given, or a local server on a free loopback port when there
    /// are none (its stderr appended to `log_file` when given).
    pub fn connect(urls: &[String], log_file: Option<&Path>) -> Result<Servers> {
        if !urls.is_empty() {
            let clients = urls
                .iter()
                .map(|u| Client::new(u.as_str()).with_context(|| format!("client for {u}")))
                .collect::<Result<_>>()?;
            return Ok(Servers {
                local: None,
                clients,
            });
        }
        let mut builder = LocalServer::builder().arg("--log-level").arg("warning");
        if let Some(path) = log_file {
            builder = builder.log_file(path);
        }
        let local = builder.start().context(
            "start the local env-server (is the project's .venv set up? `make run` does it)",
        )?;
        tracing::info!(url = local.url(), pid = local.pid(), "env-server started");
        let clients = vec![local.client()?];
        Ok(Servers {
            local: Some(local),
            clients,
        })
    }

    /// The local server's pid, when this run started one.
    pub fn local_pid(&self) -> Option<u32> {
        self.local.as_ref().map(LocalServer::pid)
    }

    pub fn local_url(&self) -> Option<&str> {
        self.local.as_ref().map(LocalServer::url)
    }
}

/// Resolves when the process gets Ctrl-C (SIGINT) or SIGTERM.
pub async fn shutdown_signal() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => tokio::select! {
                _ = tokio::signal::ctrl_c() => "interrupted (Ctrl-C)",
                _ = term.recv() => "terminated (SIGTERM)",
            },
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
                "interrupted (Ctrl-C)"
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
        "interrupted (Ctrl-C)"
    }
}

/// What the learner needs to know of an env: flat observation width and
/// its action space.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvShape {
    pub obs_dim: usize,
    pub action: ActionSpace,
}

/// The env's action space, as the learners see it.
#[derive(Debug, Clone, PartialEq)]
pub enum ActionSpace {
    /// Indices `0..n`; the server's are `start..start + n`.
    Discrete { n: usize, start: i64 },
    /// A finite box, one `low`/`high` per action dimension.
    Box { low: Vec<f32>, high: Vec<f32> },
}

impl ActionSpace {
    fn from_protocol(space: &protocol::Space) -> Result<ActionSpace> {
        match space {
            protocol::Space::Discrete { n, start } => Ok(ActionSpace::Discrete {
                n: *n as usize,
                start: *start,
            }),
            protocol::Space::Box { .. } => {
                let (low, high) = space.bounds_f32().expect("a box has bounds");
                ensure!(
                    low.iter().chain(&high).all(|x| x.is_finite()),
                    "the action box {low:?}..{high:?} is unbounded; the actor's tanh needs finite bounds"
                );
                Ok(ActionSpace::Box { low, high })
            }
            other => bail!("action space {other:?} is neither Discrete nor Box"),
        }
    }

    /// What the replay buffer stores per action.
    pub fn spec(&self) -> ActionSpec {
        match self {
            ActionSpace::Discrete { .. } => ActionSpec::Discrete,
            ActionSpace::Box { low, .. } => ActionSpec::Continuous { dim: low.len() },
        }
    }

    /// One action as the server's JSON value.
    fn value(&self, action: &Action) -> Result<Value> {
        Ok(match (self, action) {
            (ActionSpace::Discrete { start, .. }, Action::Discrete(a)) => {
                Value::Int(*a as i64 + start)
            }
            (ActionSpace::Box { .. }, Action::Continuous(v)) => {
                Value::Tensor(Tensor::from_slice(&[v.len()], v)?)
            }
            _ => bail!("action {action:?} does not fit the action space {self}"),
        })
    }

    /// `rows` actions (a vector step) as the server's JSON value.
    fn batch_value(&self, actions: &Actions, range: std::ops::Range<usize>) -> Result<Value> {
        let n = range.len();
        Ok(match (self, actions) {
            (ActionSpace::Discrete { start, .. }, Actions::Discrete(a)) => {
                let batch: Vec<i64> = a[range].iter().map(|&x| x as i64 + start).collect();
                Value::Tensor(Tensor::from_slice(&[n], &batch)?)
            }
            (ActionSpace::Box { .. }, Actions::Continuous { dim, values }) => Value::Tensor(
                Tensor::from_slice(&[n, *dim], &values[range.start * dim..range.end * dim])?,
            ),
            _ => bail!("actions do not fit the action space {self}"),
        })
    }
}

impl std::fmt::Display for ActionSpace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ActionSpace::Discrete { n, .. } => write!(f, "Discrete({n})"),
            ActionSpace::Box { low, high } => {
                write!(f, "Box({},) in [{low:?}, {high:?}]", low.len())
            }
        }
    }
}

/// One vector step of all K copies, copy-major.
#[derive(Debug, Clone, Default)]
pub struct VecStep {
    /// `[K * obs_dim]`: the step's own observation (an episode's real last
    /// one where it ended; the next episode's first where `autoreset`).
    pub obs: Vec<f32>,
    pub reward: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// The copy reset on this step: not a transition.
    pub autoreset: Vec<bool>,
}

struct Shard {
    client: Client,
    id: String,
    copies: usize,
}

/// The K actors: one vector instance per server, next-step autoreset.
pub struct VecEnv {
    shards: Vec<Shard>,
    pub shape: EnvShape,
    pub actors: usize,
}

impl VecEnv {
    /// Spreads `actors` copies over `clients` (the first servers get one more
    /// when it does not divide) and resets them with seeds `seed + i`.
    pub async fn create(
        clients: &[Client],
        env_id: &str,
        kwargs: &serde_json::Map<String, serde_json::Value>,
        actors: usize,
        seed: u64,
    ) -> Result<(VecEnv, Vec<f32>)> {
        ensure!(!clients.is_empty(), "no env-server to use");
        let servers = clients.len().min(actors);
        let mut shards = Vec::new();
        let mut action = None;
        for (s, client) in clients.iter().take(servers).enumerate() {
            let copies = actors / servers + usize::from(s < actors % servers);
            let request = CreateInstance {
                kwargs: kwargs.clone(),
                num_envs: Some(copies),
                vectorization: Vectorization::Sync,
                ..CreateInstance::new(env_id)
            };
            let instance = client
                .create_instance(&request)
                .await
                .with_context(|| format!("create {copies} x {env_id} on {}", client.base_url()))?;
            action = Some(ActionSpace::from_protocol(&instance.action_space)?);
            shards.push(Shard {
                client: client.clone(),
                id: instance.instance_id,
                copies,
            });
        }
        let mut env = VecEnv {
            shards,
            shape: EnvShape {
                obs_dim: 0,
                action: action.expect("at least one shard"),
            },
            actors,
        };
        let obs = env.reset(seed).await?;
        env.shape.obs_dim = obs.len() / actors;
        Ok((env, obs))
    }

    /// Resets every copy (copy `i` seeded `seed + i`); `[K * obs_dim]`.
    pub async fn reset(&self, seed: u64) -> Result<Vec<f32>> {
        let mut obs = Vec::new();
        let mut offset = 0;
        for shard in &self.shards {
            let r = shard
                .client
                .reset(&shard.id, &Reset::seeded(seed + offset as u64))
                .await
                .context("reset the actors' envs")?;
            for row in rows(&r.observation, shard.copies)? {
                obs.extend(row);
            }
            offset += shard.copies;
        }
        Ok(obs)
    }

    /// Steps all copies with one action each; servers step concurrently.
    pub async fn step(&self, actions: &Actions) -> Result<VecStep> {
        ensure!(actions.len() == self.actors, "one action per actor");
        let mut handles = Vec::new();
        let mut offset = 0;
        for shard in &self.shards {
            let action = self
                .shape
                .action
                .batch_value(actions, offset..offset + shard.copies)?;
            offset += shard.copies;
            let (client, id) = (shard.client.clone(), shard.id.clone());
            handles.push(tokio::spawn(async move {
                client.step_vector(&id, &action).await
            }));
        }
        let mut out = VecStep::default();
        for (shard, handle) in self.shards.iter().zip(handles) {
            let r = handle
                .await
                .context("the step task failed")?
                .context("step the actors' envs")?;
            for row in rows(&r.observation, shard.copies)? {
                out.obs.extend(row);
            }
            out.reward.extend(r.reward.iter().map(|&x| x as f32));
            out.terminated.extend(&r.terminated);
            out.truncated.extend(&r.truncated);
            out.autoreset.extend(&r.autoreset);
        }
        Ok(out)
    }

    /// Closes the instances (the server would reap them when idle anyway).
    pub async fn close(&self) {
        for shard in &self.shards {
            let _ = shard.client.close_instance(&shard.id).await;
        }
    }
}

/// A single env instance: evaluation episodes, frames, Q*.
pub struct SingleEnv {
    pub client: Client,
    pub id: String,
    pub shape: EnvShape,
}

impl SingleEnv {
    pub async fn create(
        client: &Client,
        env_id: &str,
        kwargs: &serde_json::Map<String, serde_json::Value>,
        seed: u64,
    ) -> Result<(SingleEnv, Vec<f32>)> {
        let request = CreateInstance {
            kwargs: kwargs.clone(),
            ..CreateInstance::new(env_id)
        };
        let instance = client
            .create_instance(&request)
            .await
            .with_context(|| format!("create {env_id} on {}", client.base_url()))?;
        let mut env = SingleEnv {
            client: client.clone(),
            id: instance.instance_id,
            shape: EnvShape {
                obs_dim: 0,
                action: ActionSpace::from_protocol(&instance.action_space)?,
            },
        };
        let obs = env.reset(seed).await?;
        env.shape.obs_dim = obs.len();
        Ok((env, obs))
    }

    pub async fn reset(&self, seed: u64) -> Result<Vec<f32>> {
        let r = self
            .client
            .reset(&self.id, &Reset::seeded(seed))
            .await
            .context("reset the env")?;
        Ok(rows(&r.observation, 1)?.remove(0))
    }

    /// `(obs, reward, terminated, truncated)`.
    pub async fn step(&self, action: &Action) -> Result<(Vec<f32>, f64, bool, bool)> {
        let a = self.shape.action.value(action)?;
        let r = self
            .client
            .step(&self.id, &a)
            .await
            .context("step the env")?;
        let obs = rows(&r.observation, 1)?.remove(0);
        Ok((obs, r.reward, r.terminated, r.truncated))
    }

    pub async fn render(&self) -> Result<Tensor> {
        self.client
            .render(&self.id, 0)
            .await
            .context("render a frame")
    }

    pub async fn close(&self) {
        let _ = self.client.close_instance(&self.id).await;
    }
}

/// Splits an observation value of `n` copies into flat `f32` rows: tensors
/// by their leading axis, dict and tuple values concatenated per copy in
/// key order, a discrete observation as its index.
pub fn rows(value: &Value, n: usize) -> Result<Vec<Vec<f32>>> {
    Ok(match value {
        Value::Int(i) => {
            ensure!(n == 1, "an integer observation for {n} copies");
            vec![vec![*i as f32]]
        }
        Value::Tensor(t) => {
            let flat = t.to_f32();
            ensure!(
                n > 0 && flat.len() % n == 0,
                "observation of {} values does not split into {n} copies",
                flat.len()
            );
            flat.chunks(flat.len() / n).map(<[f32]>::to_vec).collect()
        }
        Value::Dict(entries) => concat_rows(entries.values(), n)?,
        Value::Tuple(items) => concat_rows(items.iter(), n)?,
    })
}

fn concat_rows<'a>(parts: impl Iterator<Item = &'a Value>, n: usize) -> Result<Vec<Vec<f32>>> {
    let mut out = vec![Vec::new(); n];
    for part in parts {
        for (row, add) in out.iter_mut().zip(rows(part, n)?) {
            row.extend(add);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_split_batched_values() {
        let t = Tensor::from_slice(&[2, 3], &[1f32, 2., 3., 4., 5., 6.]).unwrap();
        assert_eq!(
            rows(&Value::Tensor(t.clone()), 2).unwrap(),
            vec![vec![1., 2., 3.], vec![4., 5., 6.]]
        );
        let v = Tensor::from_slice(&[2], &[7f32, 8.]).unwrap();
        let d = Value::Dict(
            [
                ("a".to_string(), Value::Tensor(t)),
                ("b".to_string(), Value::Tensor(v)),
            ]
            .into_iter()
            .collect(),
        );
        assert_eq!(
            rows(&d, 2).unwrap(),
            vec![vec![1., 2., 3., 7.], vec![4., 5., 6., 8.]]
        );
        assert!(rows(&Value::Int(3), 2).is_err());
    }
}
