//! The open instances: creation within the limits, lookup, deletion.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use super::budget::{space_bytes, Budget};
use super::instance::{Instance, Setup};
use super::kwargs::Kwargs;
use super::observation;
use super::problem::ApiProblem;
use super::registry::EnvEntry;
use super::rng::entropy;
use super::time_limit::TimeLimit;
use super::vector::{Envs, VectorEnv};
use protocol::types::{CreateInstance, Limits, ObservationConfig, ObservationMode, Vectorization};
use protocol::ProblemCode;

pub(crate) struct Instances {
    map: Mutex<HashMap<String, Arc<Instance>>>,
    /// Slots held by instances still being built.
    creating: AtomicUsize,
    limits: Limits,
    budget: Budget,
}

impl Instances {
    pub fn new(limits: Limits, budget: Budget) -> Self {
        Instances {
            map: Mutex::new(HashMap::new()),
            creating: AtomicUsize::new(0),
            limits,
            budget,
        }
    }

    /// `ServerInfo.budget` now.
    pub fn budget(&self) -> serde_json::Value {
        let open = self.map().len() + self.creating.load(Ordering::SeqCst);
        self.budget.to_json(open)
    }

    fn map(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<Instance>>> {
        self.map.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// `request` validated, its kwargs resolved (kwargs.rs).
    pub async fn create(
        &self,
        entry: &EnvEntry,
        request: CreateInstance,
    ) -> Result<Arc<Instance>, ApiProblem> {
        let limit = self.limits.max_instances;
        {
            let map = self.map();
            if map.len() + self.creating.load(Ordering::SeqCst) >= limit {
                let detail = format!("{limit} instances are open");
                return Err(
                    ApiProblem::new(ProblemCode::TooManyInstances, detail).with("limit", limit)
                );
            }
            // Costed from the request before anything is built (the frames it
            // asks for), and again from the built observation space below.
            let copies = request.num_envs.unwrap_or(1) as u64;
            let open = map.len() + self.creating.load(Ordering::SeqCst);
            self.budget
                .check(requested_bytes(&request.observation) * copies, open)?;
            self.creating.fetch_add(1, Ordering::SeqCst);
        }
        let built = build(
            entry.clone(),
            request.kwargs.clone(),
            request.num_envs,
            request.vectorization,
            request.observation,
        )
        .await;
        self.creating.fetch_sub(1, Ordering::SeqCst);
        let (envs, vectorization, observation_space, action_space) = built?;
        let observation_bytes =
            space_bytes(&observation_space) * request.num_envs.unwrap_or(1) as u64;
        let setup = Setup {
            id: format!("{:016x}", entropy()),
            env_id: entry.id().to_owned(),
            max_episode_steps: entry.time_limit(&request.kwargs),
            kwargs: request.kwargs,
            num_envs: request.num_envs,
            vectorization,
            seed: request.seed,
            encoding: request.tensor_encoding,
            observation_space,
            action_space,
            reward_range: entry.reward_range,
            render_fps: entry.render_fps,
            idle_timeout_s: self.limits.idle_timeout_s,
            heavy: entry.heavy,
            supports_pixels: entry.summary.supports_pixels,
            has_q_star: entry.summary.has_q_star,
            observation_bytes,
        };
        let instance = Arc::new(Instance::new(setup, envs)?);
        let mut map = self.map();
        self.budget.reserve(observation_bytes, map.len())?;
        map.insert(instance.setup.id.clone(), instance.clone());
        Ok(instance)
    }

    /// Removes an instance from the map and gives its budget back.
    fn remove(&self, id: &str) -> Option<Arc<Instance>> {
        let removed = self.map().remove(id);
        if let Some(instance) = &removed {
            self.budget.release(instance.setup.observation_bytes);
        }
        removed
    }

    /// The instance, marked used now.
    pub fn get(&self, id: &str) -> Result<Arc<Instance>, ApiProblem> {
        let instance = self
            .map()
            .get(id)
            .cloned()
            .ok_or_else(|| ApiProblem::unknown_instance(id))?;
        instance.touch();
        Ok(instance)
    }

    pub fn list(&self) -> Vec<Arc<Instance>> {
        let mut all: Vec<_> = self.map().values().cloned().collect();
        all.sort_by(|a, b| a.setup.id.cmp(&b.setup.id));
        all
    }

    pub async fn delete(&self, id: &str) -> Result<(), ApiProblem> {
        let instance = self.get(id)?;
        instance.close().await; // lets a running call finish first
        self.remove(id);
        Ok(())
    }

    /// Closes instances unused for `timeout_s`; busy ones are left alone.
    pub async fn reap(&self, timeout_s: f64) {
        let now = super::instance::now();
        let idle: Vec<Arc<Instance>> = self
            .map()
            .values()
            .filter(|i| i.idle_s(now) > timeout_s && !i.busy())
            .cloned()
            .collect();
        for instance in idle {
            let id = &instance.setup.id;
            if self.remove(id).is_some() {
                tracing::info!("closing instance {id}: idle for {timeout_s:.1} s");
                instance.close().await;
            }
        }
    }
}

type Built = (Envs, Vectorization, protocol::Space, protocol::Space);

/// The env or its copies, each under its time limit and then the observation
/// wrappers; built on the blocking pool when heavy. A constructor's `Err` is
/// `invalid_kwargs`.
async fn build(
    entry: EnvEntry,
    kwargs: Kwargs,
    num_envs: Option<usize>,
    vectorization: Vectorization,
    config: ObservationConfig,
) -> Result<Built, ApiProblem> {
    let heavy = entry.heavy;
    let make = move || -> Result<Built, ApiProblem> {
        let limit = entry.time_limit(&kwargs);
        let one = || {
            let env = entry.build(&kwargs).map_err(|why| {
                let detail = format!(
                    "{} rejected kwargs {}: {why}",
                    entry.id(),
                    serde_json::Value::Object(kwargs.clone())
                );
                ApiProblem::new(ProblemCode::InvalidKwargs, detail).with("field", "kwargs")
            })?;
            observation::wrap(Box::new(TimeLimit::new(env, limit)), &config).map_err(|why| {
                ApiProblem::internal(format!(
                    "wrapping {} for its observation: {why}",
                    entry.id()
                ))
            })
        };
        match num_envs {
            None => {
                let env = one()?;
                let spaces = (env.observation_space(), env.action_space());
                Ok((Envs::Single(env), Vectorization::None, spaces.0, spaces.1))
            }
            Some(n) => {
                let copies = (0..n).map(|_| one()).collect::<Result<Vec<_>, _>>()?;
                let spaces = (copies[0].observation_space(), copies[0].action_space());
                let parallel = match vectorization {
                    Vectorization::Auto => heavy,
                    Vectorization::Async => true,
                    Vectorization::Sync | Vectorization::None => false,
                };
                let reported = if parallel {
                    Vectorization::Async
                } else {
                    Vectorization::Sync
                };
                Ok((
                    Envs::Vector(Box::new(VectorEnv::new(copies, parallel))),
                    reported,
                    spaces.0,
                    spaces.1,
                ))
            }
        }
    };
    if !heavy {
        return make();
    }
    tokio::task::spawn_blocking(make).await.unwrap_or_else(|e| {
        Err(ApiProblem::internal(format!(
            "building the env failed: {e}"
        )))
    })
}

/// The frames a create asks for (a state part is not known before the env
/// exists); the built observation space is costed again.
fn requested_bytes(config: &ObservationConfig) -> u64 {
    if config.mode == ObservationMode::State {
        return 0;
    }
    let channels = if config.grayscale { 1 } else { 3 };
    let frames = u64::from(config.frame_stack.max(1));
    u64::from(config.height) * u64::from(config.width) * channels * frames
}
