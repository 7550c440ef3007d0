//! Greedy episodes in lockstep: one vector instance per server, copy `i`
//! reset with seed `seed + i`, every copy stepped by one request per server
//! until each has ended its episode (a copy that has ended is masked: its
//! next step is its autoreset and what follows is not counted). More
//! episodes than copies are played in rounds: round `r` resets copy `i`
//! with `seed + r * K + i`, so episode `j` always has seed `seed + j`.

use std::path::Path;
use std::time::Duration;

use anyhow::{bail, ensure, Context, Result};
use protocol::{Client, CreateInstance, ObservationConfig};

use super::Evaluation;
use crate::algo::learner::{Learner, Rows};
use crate::env::{Failover, VecEnv};
use crate::replay::Actions;
use crate::run::obs_norm::ObsNorm;

/// No env of ours runs this long; a guard against an env without a time limit.
const MAX_EPISODE_STEPS: usize = 1_000_000;

/// One greedy episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// `i` of `seed + i`.
    pub index: usize,
    pub seed: u64,
    pub ret: f64,
    pub length: u64,
    /// `info["is_success"]` at its last step, where the env reports it.
    pub success: Option<bool>,
    /// The base URL of the server that played it.
    pub server: String,
}

/// The copies that play `episodes` on `clients`: all of them at once
/// where every server takes its share in one vector instance
/// (`limits.max_num_envs`) or in single instances (`max_num_envs: 1`), else
/// balanced rounds.
pub async fn copies_for(clients: &[Client], episodes: usize) -> Result<usize> {
    ensure!(!clients.is_empty(), "no env-server to use");
    ensure!(episodes > 0, "no episodes to play");
    let servers = clients.len().min(episodes);
    let mut per_server = usize::MAX;
    for client in &clients[..servers] {
        let info = client
            .info()
            .await
            .with_context(|| format!("read the limits of {}", client.base_url()))?;
        // A server of max_num_envs 1 plays its share in single instances at once.
        let most = match info.limits.max_num_envs {
            0 | 1 => usize::MAX,
            n => n,
        };
        per_server = per_server.min(most);
    }
    let most = episodes.min(servers.saturating_mul(per_server));
    let rounds = episodes.div_ceil(most);
    Ok(episodes.div_ceil(rounds))
}

/// The evaluation env: [`copies_for`] `episodes` copies of `env_id` on
/// `clients`.
pub async fn create(
    clients: &[Client],
    env_id: &str,
    kwargs: &serde_json::Map<String, serde_json::Value>,
    observation: &ObservationConfig,
    episodes: usize,
    seed: u64,
) -> Result<VecEnv> {
    let copies = copies_for(clients, episodes).await?;
    let request = CreateInstance {
        kwargs: kwargs.clone(),
        observation: observation.clone(),
        ..CreateInstance::new(env_id)
    };
    // A lost server ends an evaluation, which its caller plays again: the
    // env never makes its copies again itself, so no retry time.
    let failover = Failover::new(clients, Duration::ZERO);
    let (env, _) = VecEnv::create(failover, request, copies, seed).await?;
    Ok(env)
}

/// Plays `episodes` greedy episodes on `env` (episode `i` reset with seed
/// `seed + i`), with the observations normalised by `norm`. With `frames`,
/// episode 0 is rendered to `frames/frame-NNNNN.png`, one PNG per
/// observation.
pub async fn greedy_episodes(
    env: &VecEnv,
    learner: &dyn Learner,
    norm: Option<&ObsNorm>,
    episodes: usize,
    seed: u64,
    frames: Option<&Path>,
) -> Result<Evaluation> {
    let k = env.actors;
    let mut played = Vec::with_capacity(episodes);
    for first in (0..episodes).step_by(k) {
        let copies = k.min(episodes - first);
        let dump = frames.filter(|_| first == 0);
        let round = round(env, learner, norm, copies, seed + first as u64, dump).await?;
        played.extend(round.into_iter().enumerate().map(|(i, mut e)| {
            e.index = first + i;
            e
        }));
    }
    Ok(Evaluation { episodes: played })
}

/// One round: copies `0..copies` play an episode each (the rest of the
/// `K` step along, masked from the start).
async fn round(
    env: &VecEnv,
    learner: &dyn Learner,
    norm: Option<&ObsNorm>,
    copies: usize,
    seed: u64,
    frames: Option<&Path>,
) -> Result<Vec<Episode>> {
    let mut obs = env.reset(seed).await?;
    let mut episodes: Vec<Episode> = (0..copies)
        .map(|i| Episode {
            index: i,
            seed: seed + i as u64,
            ret: 0.0,
            length: 0,
            success: None,
            server: env.server(i).to_string(),
        })
        .collect();
    let mut running = copies;
    let mut ended = vec![false; copies];
    let mut scratch = Vec::with_capacity(obs.vector.len());
    for t in 0..MAX_EPISODE_STEPS {
        let dump = frames.filter(|_| !ended[0]);
        if let Some(dir) = dump {
            write_frame(&env.render(0).await?, &frame_path(dir, t))?;
        }
        scratch.clear();
        scratch.extend_from_slice(&obs.vector);
        if let Some(n) = norm {
            n.apply(&mut scratch);
        }
        let actions = greedy_rows(env, learner, &scratch, &obs.pixels, &ended)?;
        let step = env.step(&actions).await?;
        for (i, e) in episodes.iter_mut().enumerate() {
            if ended[i] {
                continue;
            }
            ensure!(
                !step.autoreset[i],
                "copy {i} reset in the middle of its episode"
            );
            e.ret += step.reward[i];
            e.length += 1;
            if step.terminated[i] || step.truncated[i] {
                e.success = step.success[i];
                ended[i] = true;
                running -= 1;
            }
        }
        if let (Some(dir), true) = (dump, ended[0]) {
            // Next-step autoreset: copy 0 still shows its episode's end.
            write_frame(&env.render(0).await?, &frame_path(dir, t + 1))?;
        }
        if running == 0 {
            return Ok(episodes);
        }
        obs = step.obs;
    }
    bail!("an episode ran past {MAX_EPISODE_STEPS} steps")
}

/// One action per copy: a playing copy's greedy action computed on its
/// own row (a matmul of more rows rounds differently, and the returns must
/// be those of one episode at a time); a masked copy (ended, or beyond the
/// round's episodes) repeats the first playing copy's.
fn greedy_rows(
    env: &VecEnv,
    learner: &dyn Learner,
    vector: &[f32],
    pixels: &[u8],
    ended: &[bool],
) -> Result<Actions> {
    let (d, p) = (env.shape.obs_dim, env.shape.layout().pixels);
    let playing: Vec<Option<Actions>> = (0..env.actors)
        .map(|i| {
            if ended.get(i).is_none_or(|&e| e) {
                return Ok(None);
            }
            let row = Rows {
                vector: &vector[i * d..(i + 1) * d],
                pixels: &pixels[i * p..(i + 1) * p],
                rows: 1,
            };
            learner.greedy(row).map(Some)
        })
        .collect::<crate::Result<_>>()?;
    let first = playing
        .iter()
        .flatten()
        .next()
        .context("no copy is playing")?;
    let mut actions = Actions::new(learner.action_spec());
    for own in &playing {
        actions.push_row_of(own.as_ref().unwrap_or(first), 0);
    }
    Ok(actions)
}

fn frame_path(dir: &Path, t: usize) -> std::path::PathBuf {
    dir.join(format!("frame-{t:05}.png"))
}

fn write_frame(frame: &protocol::Tensor, path: &Path) -> Result<()> {
    let shape = frame.shape();
    ensure!(
        shape.len() == 3 && shape[2] == 3,
        "a frame is [H, W, 3], got {shape:?}"
    );
    let image = image::RgbImage::from_raw(shape[1] as u32, shape[0] as u32, frame.to_u8())
        .context("frame size does not match its data")?;
    image
        .save(path)
        .with_context(|| format!("write {}", path.display()))
}
