//! K env copies: one vector instance per server (the actors, made again on
//! a live server when one is lost; the evaluation's episodes). A server whose
//! `limits.max_num_envs` is below its share gets several vector instances,
//! or, at `max_num_envs: 1`, one single instance per copy, stepped with the
//! same next-step autoreset as a vector's copies.

use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{ensure, Context, Result};
use protocol::{Client, CreateInstance, Info, Instance, Reset, Tensor, VectorStepResult};

use super::decode::{split, stacked, Observations, Split};
use super::failover::{Failover, Loss, Role, ServerEvent};
use super::keep_alive::Idle;
use super::shape::{ActionSpace, EnvShape};
use crate::replay::Actions;

/// One vector step of all K copies, copy-major.
#[derive(Debug, Clone, Default)]
pub struct VecStep {
    /// `[K * obs_dim]` (and `[K * image bytes]`): the step's own observation
    /// (an episode's real last one where it ended; the next episode's first
    /// where `autoreset`).
    pub obs: Observations,
    pub reward: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// The copy reset on this step: not a transition.
    pub autoreset: Vec<bool>,
    /// The server the copy's instance was lost on in this step: not a
    /// transition either; the copy was made again and reset elsewhere.
    pub lost: Vec<Option<String>>,
    /// `info["is_success"]` per copy, where the env reports it
    /// (gymnasium-robotics' and Stable-Baselines3's convention).
    pub success: Vec<Option<bool>>,
}

/// One instance: copies `first..first + copies` of the K, on server
/// `server` of the failover's list.
struct Shard {
    server: usize,
    id: String,
    first: usize,
    copies: usize,
    /// A single instance (one copy, values unbatched) rather than a vector one.
    single: bool,
    /// A single instance's episode ended on the last step: it resets on the
    /// next, as a vector copy autoresets.
    pending: AtomicBool,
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
    idle: Idle,
}

impl VecEnv {
    /// Spreads `actors` copies over the failover's servers (the first
    /// servers get one more when it does not divide), each server's share in
    /// instances of `request` of at most its `max_num_envs` copies (single
    /// instances where that is 1), and resets them with seeds `seed + i`.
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
        let mut idle_timeouts_s = Vec::new();
        for (server, client) in clients.iter().take(servers).enumerate() {
            let share = actors / servers + usize::from(server < actors % servers);
            let most = client
                .info()
                .await
                .with_context(|| format!("read the limits of {}", client.name()))?
                .limits
                .max_num_envs
                .max(1);
            let single = most == 1;
            for copies in chunks(share, most) {
                let first = shards.iter().map(|s: &Shard| s.copies).sum();
                let (instance, split) = start_shard(
                    client,
                    &request,
                    copies,
                    seed + first as u64,
                    stacked,
                    single,
                )
                .await?;
                action = Some(ActionSpace::from_protocol(&instance.action_space)?);
                idle_timeouts_s.push(instance.idle_timeout_s);
                image = split.image;
                obs.extend(split);
                shards.push(Shard {
                    server,
                    id: instance.instance_id,
                    first,
                    copies,
                    single,
                    pending: AtomicBool::new(false),
                });
            }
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
            idle: Idle::new(idle_timeouts_s),
        };
        Ok((env, obs))
    }

    /// Resets every copy (copy `i` seeded `seed + i`); `[K * obs_dim]`.
    pub async fn reset(&self, seed: u64) -> Result<Observations> {
        self.idle.used();
        let mut obs = Observations::default();
        for shard in &self.shards {
            let r = self.failover.servers()[shard.server]
                .reset(&shard.id, &Reset::seeded(seed + shard.first as u64))
                .await
                .context("reset the envs")?;
            shard.pending.store(false, Ordering::Relaxed);
            obs.extend(split(
                &r.observation,
                shard.copies,
                !shard.single,
                self.stacked,
            )?);
        }
        Ok(obs)
    }

    /// Steps all copies with one action each; servers step concurrently. A
    /// lost instance is an error here, as any other (an evaluation is
    /// played again from its start instead: `Failover::rerun`).
    pub async fn step(&self, actions: &Actions) -> Result<VecStep> {
        let mut out = VecStep::default();
        for (s, result) in self.send(actions).await?.into_iter().enumerate() {
            self.push(&mut out, s, result.context("step the envs")?)?;
        }
        Ok(out)
    }

    /// As [`VecEnv::step`], but a shard whose instance was lost is made
    /// again, its copies reset with seeds `fresh_seed + i` (copy `i` of the
    /// K): their entries are then the reset's observations, `lost` names the
    /// server, and they are no transition. The other shards' steps are as
    /// usual.
    pub async fn step_replacing_lost(
        &mut self,
        actions: &Actions,
        fresh_seed: u64,
    ) -> Result<VecStep> {
        let mut out = VecStep::default();
        let http = crate::run::timing::span(crate::run::timing::Part::EnvHttp);
        let results = self.send(actions).await?;
        drop(http);
        for (s, result) in results.into_iter().enumerate() {
            let e = match result {
                Ok(r) => {
                    self.push(&mut out, s, r)?;
                    continue;
                }
                Err(e) => anyhow::Error::new(e).context("step the actors' envs"),
            };
            let Some(loss) = Loss::of(&e) else {
                return Err(e);
            };
            let copies = self.shards[s].copies;
            let server = self.failover.servers()[self.shards[s].server]
                .name()
                .to_owned();
            out.obs.extend(self.replace(s, loss, &e, fresh_seed).await?);
            out.reward.extend(std::iter::repeat_n(0.0, copies));
            for flags in [&mut out.terminated, &mut out.truncated, &mut out.autoreset] {
                flags.extend(std::iter::repeat_n(false, copies));
            }
            out.lost.extend(std::iter::repeat_n(Some(server), copies));
            out.success.extend(std::iter::repeat_n(None, copies));
        }
        Ok(out)
    }

    /// Sends each shard its actions, all at once; each shard's answer.
    async fn send(&self, actions: &Actions) -> Result<Vec<protocol::Result<VectorStepResult>>> {
        ensure!(actions.len() == self.actors, "one action per copy");
        self.idle.used();
        let mut handles = Vec::new();
        for shard in &self.shards {
            let client = self.failover.servers()[shard.server].clone();
            let id = shard.id.clone();
            if shard.single {
                let action = self.shape.action.single_value(actions, shard.first)?;
                let pending = shard.pending.load(Ordering::Relaxed);
                handles.push(tokio::spawn(async move {
                    step_single(&client, &id, &action, pending).await
                }));
                continue;
            }
            let action = self
                .shape
                .action
                .batch_value(actions, shard.first..shard.first + shard.copies)?;
            handles.push(tokio::spawn(async move {
                client.step_vector(&id, &action).await
            }));
        }
        let mut results = Vec::with_capacity(handles.len());
        for handle in handles {
            results.push(handle.await.context("the step task failed")?);
        }
        Ok(results)
    }

    /// Appends shard `s`'s step to `out`.
    fn push(&self, out: &mut VecStep, s: usize, r: VectorStepResult) -> Result<()> {
        let shard = &self.shards[s];
        let copies = shard.copies;
        if shard.single {
            let ended = r.terminated[0] || r.truncated[0];
            shard.pending.store(ended, Ordering::Relaxed);
            let success = r
                .info
                .get("is_success")
                .and_then(serde_json::Value::as_bool);
            out.success.push(success);
        } else {
            out.success.extend(successes(&r.info, copies)?);
        }
        out.obs
            .extend(split(&r.observation, copies, !shard.single, self.stacked)?);
        out.reward.extend(&r.reward);
        out.terminated.extend(&r.terminated);
        out.truncated.extend(&r.truncated);
        out.autoreset.extend(&r.autoreset);
        out.lost.extend(std::iter::repeat_n(None, copies));
        Ok(())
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
        let (from, copies, first, single) = {
            let shard = &self.shards[s];
            (shard.server, shard.copies, shard.first, shard.single)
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
                async |client| start_shard(client, request, copies, seed, stacked, single).await,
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
        self.shards[s].pending.store(false, Ordering::Relaxed);
        Ok(split)
    }

    /// The server events since the last call ([`Failover::take_events`]).
    pub fn take_events(&mut self) -> Vec<ServerEvent> {
        self.failover.take_events()
    }

    /// The frame of copy `copy`.
    pub async fn render(&self, copy: usize) -> Result<Tensor> {
        self.idle.used();
        let (shard, index) = self.shard_of(copy);
        self.failover.servers()[shard.server]
            .render(&shard.id, index)
            .await
            .context("render a frame")
    }

    /// The base URL of the server that steps copy `copy`.
    pub fn server(&self, copy: usize) -> &str {
        self.failover.servers()[self.shard_of(copy).0.server].name()
    }

    /// Q* of the env's layout (copies share their kwargs), for an env that
    /// has one.
    pub async fn q_star(&self, env_id: &str, gamma: f64) -> Result<Option<protocol::QStar>> {
        let shard = &self.shards[0];
        let client = &self.failover.servers()[shard.server];
        if !client.env(env_id).await?.summary.has_q_star {
            return Ok(None);
        }
        self.idle.used();
        let q = client.q_star(&shard.id, gamma).await;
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
            self.failover.servers()[shard.server]
                .instance(&shard.id)
                .await
                .context("keep the env instances alive")?;
        }
        Ok(())
    }

    fn shard_of(&self, copy: usize) -> (&Shard, usize) {
        let shard = self
            .shards
            .iter()
            .find(|s| copy < s.first + s.copies)
            .unwrap_or_else(|| panic!("copy {copy} of {}", self.actors));
        (shard, copy - shard.first)
    }

    /// Closes the instances (the server would reap them when idle anyway).
    pub async fn close(&self) {
        for shard in &self.shards {
            let client = &self.failover.servers()[shard.server];
            let _ = client.close_instance(&shard.id).await;
        }
    }
}

/// `share` copies in instances of at most `most` copies, as even as may be.
fn chunks(share: usize, most: usize) -> Vec<usize> {
    let n = share.div_ceil(most);
    (0..n)
        .map(|i| share / n + usize::from(i < share % n))
        .collect()
}

/// One shard's instance of `copies` copies (a single instance of one copy
/// where `single`), made on `client` and reset with seeds `seed + i`; an
/// instance whose reset fails is closed.
async fn start_shard(
    client: &Client,
    request: &CreateInstance,
    copies: usize,
    seed: u64,
    stacked: bool,
    single: bool,
) -> Result<(Instance, Split)> {
    let request = CreateInstance {
        num_envs: (!single).then_some(copies),
        ..request.clone()
    };
    let instance = client
        .create_instance(&request)
        .await
        .with_context(|| format!("create {copies} x {} on {}", request.env_id, client.name()))?;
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
    let split = split(&r.observation, copies, !single, stacked)?;
    Ok((instance, split))
}

/// One step of a single instance with a vector copy's next-step autoreset:
/// after its episode ended (`pending`), it ignores the action and resets.
/// The result is one copy's, its observation unbatched.
async fn step_single(
    client: &Client,
    id: &str,
    action: &protocol::Value,
    pending: bool,
) -> protocol::Result<VectorStepResult> {
    if pending {
        let r = client.reset(id, &Reset::default()).await?;
        return Ok(VectorStepResult {
            observation: r.observation,
            reward: vec![0.0],
            terminated: vec![false],
            truncated: vec![false],
            autoreset: vec![true],
            info: r.info,
        });
    }
    let r = client.step(id, action).await?;
    Ok(VectorStepResult {
        observation: r.observation,
        reward: vec![r.reward],
        terminated: vec![r.terminated],
        truncated: vec![r.truncated],
        autoreset: vec![false],
        info: r.info,
    })
}

/// `info["is_success"]` of `n` copies: gymnasium's vector layout, the values
/// beside a `_is_success` mask of the copies that reported one.
fn successes(info: &Info, n: usize) -> Result<Vec<Option<bool>>> {
    let Some(values) = info.get("is_success") else {
        return Ok(vec![None; n]);
    };
    let flags = |v: &serde_json::Value| -> Result<Vec<bool>> {
        let t: Tensor = serde_json::from_value(v.clone()).context("info is_success")?;
        ensure!(
            t.len() == n,
            "info is_success of {} copies, not {n}",
            t.len()
        );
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
