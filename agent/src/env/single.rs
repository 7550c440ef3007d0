//! One env instance for evaluation.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use protocol::{Client, CreateInstance, ObservationConfig, Reset, Tensor};

use super::decode::{split, stacked, Observations};
use super::shape::{ActionSpace, EnvShape};
use crate::replay::Action;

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
