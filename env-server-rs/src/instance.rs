//! One live instance: its envs behind one lock (requests to it run one at a
//! time, in arrival order: tokio's mutex is fair), and the status rules.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;
use serde_json::Value as Json;
use tokio::sync::OwnedMutexGuard;

use super::action;
use super::encode::EncodedValue;
use super::env::EnvError;
use super::kwargs::Kwargs;
use super::problem::ApiProblem;
use super::vector::Envs;
use protocol::types::{
    Info, Instance as InstanceBody, InstanceStatus, Seed, TensorEncoding, Vectorization,
};
use protocol::Lenient;
use protocol::ProblemCode;
use protocol::Space;
use protocol::{Encoded, Tensor};

pub(crate) fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// What a creation fixed about an instance.
pub(crate) struct Setup {
    pub id: String,
    pub env_id: String,
    pub kwargs: Kwargs,
    pub num_envs: Option<usize>,
    pub vectorization: Vectorization,
    pub seed: Option<u64>,
    pub encoding: TensorEncoding,
    pub observation_space: Space,
    pub action_space: Space,
    pub max_episode_steps: Option<u64>,
    pub reward_range: (f64, f64),
    pub render_fps: Option<f64>,
    pub idle_timeout_s: f64,
    pub heavy: bool,
    pub supports_pixels: bool,
    pub has_q_star: bool,
    /// What its observations take of the server's budget.
    pub observation_bytes: u64,
}

#[derive(Default)]
struct Flags {
    was_reset: bool,
    ended: bool,
    broken: bool,
    closed: bool,
    episode_steps: u64,
}

pub(crate) struct Instance {
    pub setup: Setup,
    /// What actions are read against: the action space, batched for a vector.
    action_space: Space,
    created_at: f64,
    last_used: AtomicU64,
    flags: Mutex<Flags>,
    envs: Arc<tokio::sync::Mutex<Envs>>,
}

type Guard = OwnedMutexGuard<Envs>;

impl Instance {
    pub fn new(setup: Setup, envs: Envs) -> Result<Self, ApiProblem> {
        let action_space = match setup.num_envs {
            Some(n) => setup
                .action_space
                .batch(n)
                .map_err(|e| ApiProblem::internal(e.to_string()))?,
            None => setup.action_space.clone(),
        };
        let created_at = now();
        Ok(Instance {
            setup,
            action_space,
            created_at,
            last_used: AtomicU64::new(created_at.to_bits()),
            flags: Mutex::new(Flags::default()),
            envs: Arc::new(tokio::sync::Mutex::new(envs)),
        })
    }

    pub fn touch(&self) {
        self.last_used.store(now().to_bits(), Ordering::Relaxed);
    }

    pub fn idle_s(&self, now: f64) -> f64 {
        now - f64::from_bits(self.last_used.load(Ordering::Relaxed))
    }

    /// Whether a request holds or waits for the instance (the reaper leaves it alone).
    pub fn busy(&self) -> bool {
        self.envs.try_lock().is_err()
    }

    fn flags(&self) -> std::sync::MutexGuard<'_, Flags> {
        self.flags.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn to_body(&self) -> InstanceBody {
        let s = &self.setup;
        let flags = self.flags();
        let status = if flags.broken {
            InstanceStatus::Broken
        } else if flags.was_reset && !flags.ended {
            InstanceStatus::Running
        } else {
            InstanceStatus::NeedsReset
        };
        InstanceBody {
            instance_id: s.id.clone(),
            env_id: s.env_id.clone(),
            kwargs: s.kwargs.clone(),
            num_envs: s.num_envs,
            vectorization: s.vectorization,
            observation_space: s.observation_space.clone(),
            action_space: s.action_space.clone(),
            max_episode_steps: s.max_episode_steps,
            reward_range: s.reward_range,
            status,
            episode_steps: flags.episode_steps,
            created_at: self.created_at,
            last_used_at: f64::from_bits(self.last_used.load(Ordering::Relaxed)),
            idle_timeout_s: s.idle_timeout_s,
            autoreset_mode: super::AUTORESET_MODE.to_owned(),
            render_fps: s.render_fps,
        }
    }

    fn check_usable(&self) -> Result<(), ApiProblem> {
        let flags = self.flags();
        if flags.closed {
            return Err(ApiProblem::unknown_instance(&self.setup.id));
        }
        if flags.broken {
            return Err(self.problem(
                ProblemCode::InstanceBroken,
                format!(
                    "instance {} is broken: its env raised earlier",
                    self.setup.id
                ),
            ));
        }
        Ok(())
    }

    fn problem(&self, code: ProblemCode, detail: String) -> ApiProblem {
        ApiProblem::new(code, detail).with("instance_id", self.setup.id.clone())
    }

    /// Calls into the envs under the held lock: on the blocking pool for a heavy
    /// env, inline otherwise. A panic is an env error like any other.
    async fn call<R: Send + 'static>(
        &self,
        mut guard: Guard,
        f: impl FnOnce(&mut Envs) -> Result<R, EnvError> + Send + 'static,
    ) -> (Guard, Result<R, EnvError>) {
        let run = move |envs: &mut Envs| {
            catch_unwind(AssertUnwindSafe(|| f(envs))).unwrap_or_else(|panic| {
                let why = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "a panic".to_owned());
                Err(EnvError::Failed(format!("panicked: {why}")))
            })
        };
        if !self.setup.heavy {
            let result = run(&mut guard);
            return (guard, result);
        }
        match tokio::task::spawn_blocking(move || {
            let result = run(&mut guard);
            (guard, result)
        })
        .await
        {
            Ok(done) => done,
            Err(e) => panic!("a blocking env call was lost: {e}"),
        }
    }

    /// An env error breaks the instance (`env_error`).
    fn broke(&self, e: EnvError) -> ApiProblem {
        self.flags().broken = true;
        let what = format!("instance {} ({})", self.setup.id, self.setup.env_id);
        tracing::error!("{what} raised: {e}");
        self.problem(ProblemCode::EnvError, format!("{what} raised: {e}"))
    }

    pub async fn reset(
        &self,
        seed: Option<Seed>,
        options: Option<Json>,
    ) -> Result<Vec<u8>, ApiProblem> {
        let guard = self.envs.clone().lock_owned().await;
        self.check_usable()?;
        let n = self.setup.num_envs;
        let seed = match (seed, n) {
            (Some(Seed::PerCopy(_)), None) => {
                return Err(ApiProblem::field(
                    "seed",
                    "seed must be an integer for a single env",
                ))
            }
            (Some(Seed::PerCopy(seeds)), Some(n)) if seeds.len() != n => {
                return Err(ApiProblem::field(
                    "seed",
                    format!("seed lists {} seeds for {n} copies", seeds.len()),
                ))
            }
            (None, _) if !self.flags().was_reset => self.setup.seed.map(Seed::One),
            (seed, _) => seed,
        };
        let seeds: Vec<Option<u64>> = match seed {
            None => vec![None; n.unwrap_or(1)],
            Some(Seed::One(s)) => (0..n.unwrap_or(1) as u64)
                .map(|i| Some(s.wrapping_add(i)))
                .collect(),
            Some(Seed::PerCopy(seeds)) => seeds,
        };
        let shown = options.clone();
        let (_guard, result) = self
            .call(guard, move |envs| match envs {
                Envs::Single(env) => env.reset(seeds[0], options.as_ref()),
                Envs::Vector(vector) => vector.reset(&seeds, options.as_ref()),
            })
            .await;
        match result {
            Ok((observation, info)) => {
                let mut flags = self.flags();
                (flags.was_reset, flags.ended, flags.episode_steps) = (true, false, 0);
                drop(flags);
                #[derive(Serialize)]
                struct Body<'a> {
                    observation: EncodedValue<'a>,
                    info: &'a Info,
                }
                let body = Body {
                    observation: EncodedValue(&observation, self.setup.encoding),
                    info: &info,
                };
                to_json(&body)
            }
            Err(EnvError::InvalidOptions(why)) => {
                // Not broken: a reset with good options starts afresh. But the env
                // may have begun this reset: no stepping on.
                self.flags().ended = true;
                let options = shown.unwrap_or(Json::Null);
                Err(self
                    .problem(
                        ProblemCode::InvalidOptions,
                        format!(
                            "{} rejected the reset options {options}: {why}",
                            self.setup.env_id
                        ),
                    )
                    .with("field", "options"))
            }
            Err(e) => Err(self.broke(e)),
        }
    }

    pub async fn step(&self, action: &Json) -> Result<Vec<u8>, ApiProblem> {
        let guard = self.envs.clone().lock_owned().await;
        self.check_usable()?;
        {
            let flags = self.flags();
            if !flags.was_reset {
                return Err(self.problem(
                    ProblemCode::NotReset,
                    "reset the instance before stepping".into(),
                ));
            }
            if flags.ended {
                return Err(self.problem(
                    ProblemCode::EpisodeEnded,
                    "the episode ended (or a reset was refused); reset before stepping again"
                        .into(),
                ));
            }
        }
        let value = action::decode(action, &self.action_space, "action")?;
        let encoding = self.setup.encoding;
        let (_guard, result) = self
            .call(guard, move |envs| match envs {
                Envs::Single(env) => env.step(&value).map(Stepped::Single),
                Envs::Vector(vector) => vector.step(value).map(Stepped::Vector),
            })
            .await;
        let stepped = result.map_err(|e| self.broke(e))?;
        let mut flags = self.flags();
        flags.episode_steps += 1;
        match stepped {
            Stepped::Single(t) => {
                if t.terminated || t.truncated {
                    flags.ended = true;
                }
                drop(flags);
                #[derive(Serialize)]
                struct Body<'a> {
                    observation: EncodedValue<'a>,
                    reward: Lenient,
                    terminated: bool,
                    truncated: bool,
                    info: &'a Info,
                }
                to_json(&Body {
                    observation: EncodedValue(&t.observation, encoding),
                    reward: Lenient(t.reward),
                    terminated: t.terminated,
                    truncated: t.truncated,
                    info: &t.info,
                })
            }
            Stepped::Vector(v) => {
                drop(flags);
                let reward = Tensor::from_slice(&[v.reward.len()], &v.reward)
                    .map_err(|e| ApiProblem::internal(e.to_string()))?;
                #[derive(Serialize)]
                struct Body<'a> {
                    observation: EncodedValue<'a>,
                    reward: Encoded<'a>,
                    terminated: &'a [bool],
                    truncated: &'a [bool],
                    autoreset: &'a [bool],
                    info: &'a Info,
                }
                to_json(&Body {
                    observation: EncodedValue(&v.observation, encoding),
                    reward: Encoded(&reward, encoding),
                    terminated: &v.terminated,
                    truncated: &v.truncated,
                    autoreset: &v.autoreset,
                    info: &v.info,
                })
            }
        }
    }

    pub async fn render(&self, index: usize) -> Result<Vec<u8>, ApiProblem> {
        let guard = self.envs.clone().lock_owned().await;
        if !self.setup.supports_pixels {
            let detail = format!("{} cannot render", self.setup.env_id);
            return Err(ApiProblem::new(ProblemCode::PixelsUnsupported, detail)
                .with("env_id", self.setup.env_id.clone()));
        }
        self.check_usable()?;
        let copies = self.setup.num_envs.unwrap_or(1);
        if index >= copies {
            return Err(ApiProblem::field(
                "index",
                format!("index must be in [0, {copies})"),
            ));
        }
        if !self.flags().was_reset {
            return Err(self.problem(ProblemCode::NotReset, "reset the instance first".into()));
        }
        let (_guard, result) = self
            .call(guard, move |envs| match envs {
                Envs::Single(env) => env.render(),
                Envs::Vector(vector) => vector.render(index),
            })
            .await;
        let frame = result.map_err(|e| self.broke(e))?;
        #[derive(Serialize)]
        struct Body<'a> {
            frame: Encoded<'a>,
        }
        to_json(&Body {
            frame: Encoded(&frame, self.setup.encoding),
        })
    }

    pub async fn q_star(&self, gamma: f64) -> Result<Vec<u8>, ApiProblem> {
        let guard = self.envs.clone().lock_owned().await;
        if !self.setup.has_q_star {
            let detail = format!("{} has no Q*", self.setup.env_id);
            return Err(ApiProblem::new(ProblemCode::NoQStar, detail)
                .with("env_id", self.setup.env_id.clone()));
        }
        self.check_usable()?;
        let (_guard, result) = self
            .call(guard, move |envs| match envs {
                Envs::Single(env) => env.q_star(gamma),
                Envs::Vector(vector) => vector.q_star(gamma),
            })
            .await;
        let q = result.map_err(|e| self.broke(e))?;
        let encoding = self.setup.encoding;
        #[derive(Serialize)]
        struct Body<'a> {
            gamma: f64,
            actions: &'a [String],
            observations: Encoded<'a>,
            q: Encoded<'a>,
            cells: Encoded<'a>,
            terminal: &'a [bool],
        }
        to_json(&Body {
            gamma,
            actions: &q.actions,
            observations: Encoded(&q.observations, encoding),
            q: Encoded(&q.q, encoding),
            cells: Encoded(&q.cells, encoding),
            terminal: &q.terminal,
        })
    }

    /// Waits for a running call to finish, then marks the instance closed.
    pub async fn close(&self) {
        let _guard = self.envs.lock().await;
        self.flags().closed = true;
    }
}

enum Stepped {
    Single(super::env::Transition),
    Vector(super::vector::VectorStep),
}

pub(crate) fn to_json(body: &impl Serialize) -> Result<Vec<u8>, ApiProblem> {
    // Room for a single step's answer at once (serde_json starts at 128 bytes).
    let mut out = Vec::with_capacity(512);
    serde_json::to_writer(&mut out, body)
        .map_err(|e| ApiProblem::internal(format!("unwritable body: {e}")))?;
    Ok(out)
}
