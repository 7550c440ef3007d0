//! The K actor copies: one vector instance per server.

use anyhow::{ensure, Context, Result};
use protocol::{Client, CreateInstance, ObservationConfig, Reset, Vectorization};

use super::decode::{split, stacked, Observations};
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
