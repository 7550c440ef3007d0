//! K env copies: one vector instance per server (the actors; the
//! evaluation's episodes).

use anyhow::{ensure, Context, Result};
use protocol::{Client, CreateInstance, Info, ObservationConfig, Reset, Tensor, Vectorization};

use super::decode::{split, stacked, Observations};
use super::keep_alive::Idle;
use super::shape::{ActionSpace, EnvShape};
use crate::net::conv::ImageShape;
use crate::replay::Actions;

/// One vector step of all K copies, copy-major.
#[derive(Debug, Clone, Default)]
pub struct VecStep {
    /// `[K * obs_dim]` (and `[K * image bytes]`): the step's own observation
    /// (an episode's real last one where it ended; the next episode's first
    /// where `autoreset`).
    pub obs: Observations,
    /// As the server sent it: an evaluation sums returns in f64.
    pub reward: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// The copy reset on this step: not a transition.
    pub autoreset: Vec<bool>,
    /// `info["is_success"]` per copy, where the env reports it
    /// (gymnasium-robotics' and Stable-Baselines3's convention).
    pub success: Vec<Option<bool>>,
}

struct Shard {
    client: Client,
    id: String,
    copies: usize,
}

/// K copies: one vector instance per server, next-step autoreset.
pub struct VecEnv {
    shards: Vec<Shard>,
    pub shape: EnvShape,
    pub actors: usize,
    stacked: bool,
    idle: Idle,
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
        let mut idle_timeouts_s = Vec::new();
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
            idle_timeouts_s.push(instance.idle_timeout_s);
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
            idle: Idle::new(idle_timeouts_s),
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
        self.idle.used();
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
        self.idle.used();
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
            out.reward.extend(&r.reward);
            out.terminated.extend(&r.terminated);
            out.truncated.extend(&r.truncated);
            out.autoreset.extend(&r.autoreset);
            out.success.extend(successes(&r.info, shard.copies)?);
        }
        Ok(out)
    }

    /// The frame of copy `copy`.
    pub async fn render(&self, copy: usize) -> Result<Tensor> {
        self.idle.used();
        let (shard, index) = self.shard_of(copy);
        shard
            .client
            .render(&shard.id, index)
            .await
            .context("render a frame")
    }

    /// The base URL of the server that steps copy `copy`.
    pub fn server(&self, copy: usize) -> &str {
        self.shard_of(copy).0.client.base_url()
    }

    /// Q* of the env's layout (copies share their kwargs), for an env that
    /// has one.
    pub async fn q_star(&self, env_id: &str, gamma: f64) -> Result<Option<protocol::QStar>> {
        let shard = &self.shards[0];
        if !shard.client.env(env_id).await?.summary.has_q_star {
            return Ok(None);
        }
        self.idle.used();
        let q = shard.client.q_star(&shard.id, gamma).await;
        Ok(Some(q.context("fetch Q*")?))
    }

    /// Touches the instances once half the server's idle timeout has passed
    /// unused (the evaluation env waits `eval_interval` steps between uses).
    pub async fn keep_alive(&self) -> Result<()> {
        if !self.idle.due() {
            return Ok(());
        }
        self.idle.used();
        for shard in &self.shards {
            shard
                .client
                .instance(&shard.id)
                .await
                .context("keep the env instances alive")?;
        }
        Ok(())
    }

    fn shard_of(&self, copy: usize) -> (&Shard, usize) {
        let mut first = 0;
        for shard in &self.shards {
            if copy < first + shard.copies {
                return (shard, copy - first);
            }
            first += shard.copies;
        }
        panic!("copy {copy} of {}", self.actors)
    }

    /// Closes the instances (the server would reap them when idle anyway).
    pub async fn close(&self) {
        for shard in &self.shards {
            let _ = shard.client.close_instance(&shard.id).await;
        }
    }
}

/// `info["is_success"]` of `n` copies: gymnasium's vector layout, the values
/// beside a `_is_success` mask of the copies that reported one.
fn successes(info: &Info, n: usize) -> Result<Vec<Option<bool>>> {
    let Some(values) = info.get("is_success") else {
        return Ok(vec![None; n]);
    };
    let flags = |v: &serde_json::Value| -> Result<Vec<bool>> {
        let t: Tensor = serde_json::from_value(v.clone()).context("info is_success")?;
        ensure!(t.len() == n, "info is_success of {} copies, not {n}", t.len());
        Ok(t.to_bool())
    };
    let values = flags(values)?;
    let mask = match info.get("_is_success") {
        Some(m) => flags(m)?,
        None => vec![true; n],
    };
    Ok(values
        .into_iter()
        .zip(mask)
        .map(|(v, m)| m.then_some(v))
        .collect())
}
