//! The K actor copies: one vector instance per server, made again on a
//! live server when one is lost.

use anyhow::{ensure, Context, Result};
use protocol::{Client, CreateInstance, Instance, Reset};

use super::decode::{split, stacked, Observations, Split};
use super::failover::{Failover, Loss, Role, ServerEvent};
use super::shape::{ActionSpace, EnvShape};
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
    /// The server the copy's instance was lost on in this step: not a
    /// transition either; the copy was made again and reset elsewhere.
    pub lost: Vec<Option<String>>,
}

/// One vector instance: copies `first..first + copies` of the K, on server
/// `server` of the failover's list.
struct Shard {
    server: usize,
    id: String,
    first: usize,
    copies: usize,
}

/// The K actors: one vector instance per server, next-step autoreset. A
/// shard whose instance is lost is made again on a live server
/// ([`Failover`]).
pub struct VecEnv {
    shards: Vec<Shard>,
    failover: Failover,
    /// What each shard's instance is made from (`num_envs` set per shard).
    request: CreateInstance,
    pub shape: EnvShape,
    pub actors: usize,
    stacked: bool,
}

impl VecEnv {
    /// Spreads `actors` copies over the failover's servers (the first
    /// servers get one more when it does not divide), each shard one
    /// instance of `request`, and resets them with seeds `seed + i`.
    pub async fn create(
        failover: Failover,
        request: CreateInstance,
        actors: usize,
        seed: u64,
    ) -> Result<(VecEnv, Observations)> {
        let clients = failover.servers();
        ensure!(!clients.is_empty(), "no env-server to use");
        let servers = clients.len().min(actors);
        let stacked = stacked(&request.observation);
        let mut shards = Vec::new();
        let mut action = None;
        let mut obs = Observations::default();
        let mut image = None;
        for (server, client) in clients.iter().take(servers).enumerate() {
            let copies = actors / servers + usize::from(server < actors % servers);
            let first = shards.iter().map(|s: &Shard| s.copies).sum();
            let (instance, split) =
                start_shard(client, &request, copies, seed + first as u64, stacked).await?;
            action = Some(ActionSpace::from_protocol(&instance.action_space)?);
            image = split.image;
            obs.extend(split);
            shards.push(Shard {
                server,
                id: instance.instance_id,
                first,
                copies,
            });
        }
        let env = VecEnv {
            shards,
            failover,
            request,
            shape: EnvShape {
                obs_dim: obs.vector.len() / actors,
                image,
                action: action.expect("at least one shard"),
            },
            actors,
            stacked,
        };
        Ok((env, obs))
    }

    /// Steps all copies with one action each; servers step concurrently. A
    /// shard whose instance was lost is made again, its copies reset with
    /// seeds `fresh_seed + i` (copy `i` of the K): their entries are then
    /// the reset's observations, `lost` names the server, and they are no
    /// transition. The other shards' steps are as usual.
    pub async fn step(&mut self, actions: &Actions, fresh_seed: u64) -> Result<VecStep> {
        ensure!(actions.len() == self.actors, "one action per actor");
        let mut handles = Vec::new();
        for shard in &self.shards {
            let action = self
                .shape
                .action
                .batch_value(actions, shard.first..shard.first + shard.copies)?;
            let client = self.failover.servers()[shard.server].clone();
            let id = shard.id.clone();
            handles.push(tokio::spawn(async move {
                client.step_vector(&id, &action).await
            }));
        }
        let mut out = VecStep::default();
        for (s, handle) in handles.into_iter().enumerate() {
            let copies = self.shards[s].copies;
            match handle.await.context("the step task failed")? {
                Ok(r) => {
                    out.obs
                        .extend(split(&r.observation, copies, true, self.stacked)?);
                    out.reward.extend(r.reward.iter().map(|&x| x as f32));
                    out.terminated.extend(&r.terminated);
                    out.truncated.extend(&r.truncated);
                    out.autoreset.extend(&r.autoreset);
                    out.lost.extend(std::iter::repeat_n(None, copies));
                }
                Err(e) => {
                    let e = anyhow::Error::new(e).context("step the actors' envs");
                    let Some(loss) = Loss::of(&e) else {
                        return Err(e);
                    };
                    let server = self.failover.servers()[self.shards[s].server]
                        .base_url()
                        .to_owned();
                    out.obs.extend(self.replace(s, loss, &e, fresh_seed).await?);
                    out.reward.extend(std::iter::repeat_n(0.0, copies));
                    for flags in [&mut out.terminated, &mut out.truncated, &mut out.autoreset] {
                        flags.extend(std::iter::repeat_n(false, copies));
                    }
                    out.lost.extend(std::iter::repeat_n(Some(server), copies));
                }
            }
        }
        Ok(out)
    }

    /// Makes shard `s` again after `err` lost it, resetting its copies
    /// with seeds `fresh_seed + i`; their observations.
    async fn replace(
        &mut self,
        s: usize,
        loss: Loss,
        err: &anyhow::Error,
        fresh_seed: u64,
    ) -> Result<Split> {
        let (from, copies, first) = {
            let shard = &self.shards[s];
            (shard.server, shard.copies, shard.first)
        };
        let role = Role::Actors(first..first + copies);
        self.failover.lost(from, &role, loss, err);
        // The old instance may live on (a timeout, a dead worker): free it
        // if its server answers, without waiting for that.
        let old = (
            self.failover.servers()[from].clone(),
            self.shards[s].id.clone(),
        );
        tokio::spawn(async move { old.0.close_instance(&old.1).await });
        let (request, stacked) = (&self.request, self.stacked);
        let seed = fresh_seed + first as u64;
        let ((instance, split), server) = self
            .failover
            .replace(
                from,
                loss,
                &role,
                |(i, _): &(Instance, Split)| i.instance_id.clone(),
                async |client| start_shard(client, request, copies, seed, stacked).await,
            )
            .await?;
        ensure!(
            split
                .vector
                .iter()
                .all(|row| row.len() == self.shape.obs_dim)
                && split.image == self.shape.image,
            "the recreated {role} observe differently from the rest"
        );
        self.shards[s].server = server;
        self.shards[s].id = instance.instance_id;
        Ok(split)
    }

    /// The server events since the last call ([`Failover::take_events`]).
    pub fn take_events(&mut self) -> Vec<ServerEvent> {
        self.failover.take_events()
    }

    /// Closes the instances (the server would reap them when idle anyway).
    pub async fn close(&self) {
        for shard in &self.shards {
            let client = &self.failover.servers()[shard.server];
            let _ = client.close_instance(&shard.id).await;
        }
    }
}

/// One shard's instance of `copies` copies, made on `client` and reset
/// with seeds `seed + i`; an instance whose reset fails is closed.
async fn start_shard(
    client: &Client,
    request: &CreateInstance,
    copies: usize,
    seed: u64,
    stacked: bool,
) -> Result<(Instance, Split)> {
    let request = CreateInstance {
        num_envs: Some(copies),
        ..request.clone()
    };
    let instance = client.create_instance(&request).await.with_context(|| {
        format!(
            "create {copies} x {} on {}",
            request.env_id,
            client.base_url()
        )
    })?;
    let reset = client
        .reset(&instance.instance_id, &Reset::seeded(seed))
        .await
        .context("reset the actors' envs");
    let r = match reset {
        Ok(r) => r,
        Err(e) => {
            let _ = client.close_instance(&instance.instance_id).await;
            return Err(e);
        }
    };
    let split = split(&r.observation, copies, true, stacked)?;
    Ok((instance, split))
}
