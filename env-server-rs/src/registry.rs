//! The envs a server offers: each id with its metadata and a constructor.

use std::sync::Arc;

use indexmap::IndexMap;

use super::env::Env;
use super::kwargs::Kwargs;
use protocol::types::{EnvSummary, KwargSpec, Source};

type Make = dyn Fn(&Kwargs) -> Result<Box<dyn Env>, String> + Send + Sync;

/// One env id: what `GET /v1/envs` lists about it and how to build it from
/// its resolved kwargs (an `Err` from the constructor is `invalid_kwargs`).
#[derive(Clone)]
pub struct EnvEntry {
    pub(crate) summary: EnvSummary,
    pub(crate) max_episode_steps: Option<u64>,
    pub(crate) reward_range: (f64, f64),
    pub(crate) render_fps: Option<f64>,
    pub(crate) heavy: bool,
    make: Arc<Make>,
}

impl EnvEntry {
    /// An entry with no kwargs, no time limit, an unbounded reward range and
    /// source `rust`.
    pub fn new(
        id: impl Into<String>,
        make: impl Fn(&Kwargs) -> Result<Box<dyn Env>, String> + Send + Sync + 'static,
    ) -> Self {
        EnvEntry {
            summary: EnvSummary {
                id: id.into(),
                source: Source::Other("rust".into()),
                description: String::new(),
                kwargs: IndexMap::new(),
                supports_pixels: false,
                has_q_star: false,
            },
            max_episode_steps: None,
            reward_range: (f64::NEG_INFINITY, f64::INFINITY),
            render_fps: None,
            heavy: false,
            make: Arc::new(make),
        }
    }

    pub fn description(mut self, text: impl Into<String>) -> Self {
        self.summary.description = text.into();
        self
    }

    pub fn source(mut self, source: Source) -> Self {
        self.summary.source = source;
        self
    }

    /// Declares a kwarg; a kwarg named `max_episode_steps` sets the time limit.
    pub fn kwarg(mut self, name: impl Into<String>, spec: KwargSpec) -> Self {
        self.summary.kwargs.insert(name.into(), spec);
        self
    }

    /// gymnasium's `TimeLimit`: the step that reaches it is `truncated`.
    pub fn max_episode_steps(mut self, steps: u64) -> Self {
        self.max_episode_steps = Some(steps);
        self
    }

    pub fn reward_range(mut self, low: f64, high: f64) -> Self {
        self.reward_range = (low, high);
        self
    }

    /// The env implements [`Env::render`].
    pub fn renders(mut self) -> Self {
        self.summary.supports_pixels = true;
        self
    }

    /// gymnasium's `metadata["render_fps"]` of an env that renders, which
    /// clients declare in their own metadata.
    pub fn render_fps(mut self, fps: f64) -> Self {
        self.render_fps = Some(fps);
        self
    }

    /// The env implements [`Env::q_star`].
    pub fn q_star(mut self) -> Self {
        self.summary.has_q_star = true;
        self
    }

    /// Steps take long enough to leave the async runtime for them: they run on
    /// tokio's blocking pool, and a vector instance steps its copies in parallel.
    pub fn heavy(mut self) -> Self {
        self.heavy = true;
        self
    }

    pub fn id(&self) -> &str {
        &self.summary.id
    }

    pub(crate) fn build(&self, kwargs: &Kwargs) -> Result<Box<dyn Env>, String> {
        (self.make)(kwargs)
    }

    /// The time limit of an instance with these kwargs.
    pub(crate) fn time_limit(&self, kwargs: &Kwargs) -> Option<u64> {
        kwargs
            .get("max_episode_steps")
            .and_then(serde_json::Value::as_u64)
            .or(self.max_episode_steps)
    }
}

/// The envs of one server, by id.
#[derive(Clone, Default)]
pub struct Registry {
    entries: IndexMap<String, EnvEntry>,
}

impl Registry {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an entry (replacing one of the same id).
    pub fn register(mut self, entry: EnvEntry) -> Self {
        self.entries.insert(entry.id().to_owned(), entry);
        self.entries.sort_keys();
        self
    }

    pub fn get(&self, id: &str) -> Option<&EnvEntry> {
        self.entries.get(id)
    }

    pub fn entries(&self) -> impl Iterator<Item = &EnvEntry> {
        self.entries.values()
    }
}
