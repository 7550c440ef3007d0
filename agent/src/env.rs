//! The env connection: a local env-server started for the run (or the
//! `--env-url` servers), one vector instance of the K actor copies spread
//! over the servers, and a single instance for evaluation.
//!
//! A [`Servers`] owns its local child: dropping it (a normal exit, `?`, a
//! panic, a Ctrl-C that ends the run future) stops the server, and the
//! server's `--exit-with-parent` covers a SIGKILL of the agent.

use std::path::Path;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{bail, ensure, Context, Result};
use protocol::local::LocalServer;
use protocol::{
    Client, CreateInstance, DType, ObservationConfig, ObservationMode, Reset, Tensor, Value,
    Vectorization,
};

use crate::net::conv::ImageShape;
use crate::replay::{Action, ActionSpec, Actions, ObsLayout};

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

/// What the learner needs to know of an env: flat observation width, the
/// image beside it (if the observation has one) and its action space.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvShape {
    /// f32 values per observation (all of it, or the proprioceptive part
    /// beside the image).
    pub obs_dim: usize,
    pub image: Option<ImageShape>,
    pub action: ActionSpace,
}

impl EnvShape {
    /// What the replay buffer stores per observation.
    pub fn layout(&self) -> ObsLayout {
        ObsLayout {
            vector: self.obs_dim,
            pixels: self.image.map_or(0, |i| i.len()),
        }
    }
}

/// Observations of some rows, row-major: f32 vectors and, when the env
/// sends an image, its uint8 bytes (HWC, frame stack in the channels).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Observations {
    pub vector: Vec<f32>,
    /// Empty without an image.
    pub pixels: Vec<u8>,
}

impl Observations {
    fn extend(&mut self, split: Split) {
        for row in split.vector {
            self.vector.extend(row);
        }
        for row in split.pixels {
            self.pixels.extend(row);
        }
    }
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
    /// `[K * obs_dim]` (and `[K * image bytes]`): the step's own observation
    /// (an episode's real last one where it ended; the next episode's first
    /// where `autoreset`).
    pub obs: Observations,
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
    stacked: bool,
}

impl VecEnv {
    /// Spreads `actors` copies over `clients` (the first servers get one more
    /// when it does not divide) and resets them with seeds `seed + i`.
    pub async fn create(
        clients: &[Client],
        env_id: &str,
        kwargs: &serde_json::Map<String, serde_json::Value>,
        observation: &ObservationConfig,
        actors: usize,
        seed: u64,
    ) -> Result<(VecEnv, Observations)> {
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
                observation: observation.clone(),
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
                image: None,
                action: action.expect("at least one shard"),
            },
            actors,
            stacked: stacked(observation),
        };
        let (obs, image) = env.reset_with_image(seed).await?;
        env.shape.obs_dim = obs.vector.len() / actors;
        env.shape.image = image;
        Ok((env, obs))
    }

    /// Resets every copy (copy `i` seeded `seed + i`); `[K * obs_dim]`.
    pub async fn reset(&self, seed: u64) -> Result<Observations> {
        Ok(self.reset_with_image(seed).await?.0)
    }

    async fn reset_with_image(&self, seed: u64) -> Result<(Observations, Option<ImageShape>)> {
        let mut obs = Observations::default();
        let mut image = None;
        let mut offset = 0;
        for shard in &self.shards {
            let r = shard
                .client
                .reset(&shard.id, &Reset::seeded(seed + offset as u64))
                .await
                .context("reset the actors' envs")?;
            let split = split(&r.observation, shard.copies, true, self.stacked)?;
            image = split.image;
            obs.extend(split);
            offset += shard.copies;
        }
        Ok((obs, image))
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
            out.obs
                .extend(split(&r.observation, shard.copies, true, self.stacked)?);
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

/// One step of a [`SingleEnv`].
pub struct SingleStep {
    pub obs: Observations,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    /// `info["is_success"]`, where the env reports it (gymnasium-robotics' and
    /// Stable-Baselines3's convention).
    pub success: Option<bool>,
}

/// A single env instance: evaluation episodes, frames, Q*.
pub struct SingleEnv {
    pub client: Client,
    pub id: String,
    pub shape: EnvShape,
    stacked: bool,
    /// The server closes an instance unused this long (none: never).
    idle_timeout: Option<Duration>,
    last_used: Mutex<Instant>,
}

impl SingleEnv {
    pub async fn create(
        client: &Client,
        env_id: &str,
        kwargs: &serde_json::Map<String, serde_json::Value>,
        observation: &ObservationConfig,
        seed: u64,
    ) -> Result<(SingleEnv, Observations)> {
        let request = CreateInstance {
            kwargs: kwargs.clone(),
            observation: observation.clone(),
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
                image: None,
                action: ActionSpace::from_protocol(&instance.action_space)?,
            },
            stacked: stacked(observation),
            idle_timeout: (instance.idle_timeout_s > 0.0)
                .then(|| Duration::from_secs_f64(instance.idle_timeout_s)),
            last_used: Mutex::new(Instant::now()),
        };
        let r = env.reset_value(seed).await?;
        let split = split(&r.observation, 1, false, env.stacked)?;
        env.shape.obs_dim = split.vector[0].len();
        env.shape.image = split.image;
        let mut obs = Observations::default();
        obs.extend(split);
        Ok((env, obs))
    }

    pub async fn reset(&self, seed: u64) -> Result<Observations> {
        let r = self.reset_value(seed).await?;
        let mut obs = Observations::default();
        obs.extend(split(&r.observation, 1, false, self.stacked)?);
        Ok(obs)
    }

    async fn reset_value(&self, seed: u64) -> Result<protocol::ResetResult> {
        self.used();
        self.client
            .reset(&self.id, &Reset::seeded(seed))
            .await
            .context("reset the env")
    }

    pub async fn step(&self, action: &Action) -> Result<SingleStep> {
        let a = self.shape.action.value(action)?;
        self.used();
        let r = self
            .client
            .step(&self.id, &a)
            .await
            .context("step the env")?;
        let mut obs = Observations::default();
        obs.extend(split(&r.observation, 1, false, self.stacked)?);
        Ok(SingleStep {
            obs,
            reward: r.reward,
            terminated: r.terminated,
            truncated: r.truncated,
            success: r
                .info
                .get("is_success")
                .and_then(serde_json::Value::as_bool),
        })
    }

    pub async fn render(&self) -> Result<Tensor> {
        self.used();
        self.client
            .render(&self.id, 0)
            .await
            .context("render a frame")
    }

    pub async fn close(&self) {
        let _ = self.client.close_instance(&self.id).await;
    }

    /// Touches the instance once half its idle timeout has passed unused, so
    /// that the server does not close it between two uses far apart (the
    /// evaluation env of a slow run).
    pub async fn keep_alive(&self) -> Result<()> {
        let Some(timeout) = self.idle_timeout else {
            return Ok(());
        };
        if self.last_used.lock().unwrap().elapsed() < timeout / 2 {
            return Ok(());
        }
        self.used();
        self.client
            .instance(&self.id)
            .await
            .context("keep the evaluation env alive")?;
        Ok(())
    }

    fn used(&self) {
        *self.last_used.lock().unwrap() = Instant::now();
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

/// Whether the server puts a leading frame-stack axis on every array.
fn stacked(observation: &ObservationConfig) -> bool {
    observation.mode != ObservationMode::State && observation.frame_stack > 1
}

/// An observation value of `n` copies split into f32 rows and uint8 image rows.
#[derive(Debug, Default)]
struct Split {
    vector: Vec<Vec<f32>>,
    /// One row per copy, empty without an image.
    pixels: Vec<Vec<u8>>,
    image: Option<ImageShape>,
}

/// Splits an observation of `n` copies (`batched`: a vector instance's
/// leading axis of `n`; `stacked`: a frame-stack axis next) into rows: the
/// uint8 tensor, if any, is the image (at most one), everything else goes
/// into the f32 rows exactly as [`rows`] would put it.
fn split(value: &Value, n: usize, batched: bool, stacked: bool) -> Result<Split> {
    let mut out = Split {
        vector: vec![Vec::new(); n],
        ..Split::default()
    };
    walk(value, n, batched, stacked, &mut out)?;
    Ok(out)
}

fn walk(value: &Value, n: usize, batched: bool, stacked: bool, out: &mut Split) -> Result<()> {
    match value {
        Value::Tensor(t) if t.dtype() == DType::Uint8 => {
            ensure!(
                out.image.is_none(),
                "the observation has two uint8 images; the conv nets take one"
            );
            let (image, pixels) = image_rows(t, n, batched, stacked)?;
            out.image = Some(image);
            out.pixels = pixels;
        }
        Value::Dict(entries) => {
            for v in entries.values() {
                walk(v, n, batched, stacked, out)?;
            }
        }
        Value::Tuple(items) => {
            for v in items {
                walk(v, n, batched, stacked, out)?;
            }
        }
        other => {
            for (row, add) in out.vector.iter_mut().zip(rows(other, n)?) {
                row.extend(add);
            }
        }
    }
    Ok(())
}

/// A uint8 image tensor of `n` copies as HWC rows: `[H, W]` or `[H, W, C]`
/// per copy, after the frame-stack axis `k` when `stacked`, which moves into
/// the channels (frame-major: channel `s * C + c` is frame `s`'s colour `c`).
fn image_rows(
    t: &Tensor,
    n: usize,
    batched: bool,
    stacked: bool,
) -> Result<(ImageShape, Vec<Vec<u8>>)> {
    let shape = t.shape();
    let per = if batched {
        ensure!(shape.first() == Some(&n), "image {shape:?} for {n} copies");
        &shape[1..]
    } else {
        shape
    };
    let (k, h, w, c) = match (stacked, per) {
        (false, &[h, w]) => (1, h, w, 1),
        (false, &[h, w, c]) => (1, h, w, c),
        (true, &[k, h, w]) => (k, h, w, 1),
        (true, &[k, h, w, c]) => (k, h, w, c),
        _ => bail!("image of shape {per:?} per copy is not [(k,) H, W(, C)]"),
    };
    let image = ImageShape {
        height: h,
        width: w,
        channels: k * c,
    };
    let rows = t
        .bytes()
        .chunks_exact(image.len())
        .map(|frames| {
            if k == 1 {
                return frames.to_vec();
            }
            let mut hwc = vec![0u8; frames.len()];
            for (s, frame) in frames.chunks_exact(h * w * c).enumerate() {
                for (p, colours) in frame.chunks_exact(c).enumerate() {
                    let at = p * k * c + s * c;
                    hwc[at..at + c].copy_from_slice(colours);
                }
            }
            hwc
        })
        .collect();
    Ok((image, rows))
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

    /// `both` with a frame stack of 2: the state goes to the f32 rows, the
    /// image's stack axis into its channels, frame-major.
    #[test]
    fn split_moves_images_apart_and_stacks_into_channels() {
        // 2 copies, k = 2 frames of 1 x 2 pixels, 1 grey channel.
        let px = Tensor::from_slice(&[2, 2, 1, 2], &[1u8, 2, 3, 4, 5, 6, 7, 8]).unwrap();
        let state = Tensor::from_slice(&[2, 1], &[0.5f32, 1.5]).unwrap();
        let d = Value::Dict(
            [
                ("pixels".to_string(), Value::Tensor(px)),
                ("state".to_string(), Value::Tensor(state)),
            ]
            .into_iter()
            .collect(),
        );
        let s = split(&d, 2, true, true).unwrap();
        assert_eq!(s.vector, vec![vec![0.5], vec![1.5]]);
        assert_eq!(
            s.image,
            Some(ImageShape {
                height: 1,
                width: 2,
                channels: 2
            })
        );
        // Copy 0: frame 0 = [1, 2], frame 1 = [3, 4] -> pixel 0 (1, 3), pixel 1 (2, 4).
        assert_eq!(s.pixels, vec![vec![1, 3, 2, 4], vec![5, 7, 6, 8]]);
        // A single instance's RGB frame, no stack: kept as it is.
        let rgb = Tensor::from_slice(&[1, 2, 3], &[9u8, 8, 7, 6, 5, 4]).unwrap();
        let s = split(&Value::Tensor(rgb), 1, false, false).unwrap();
        assert_eq!(s.pixels, vec![vec![9, 8, 7, 6, 5, 4]]);
        assert_eq!(s.vector, vec![Vec::<f32>::new()]);
        assert_eq!(s.image.unwrap().channels, 3);
    }
}
