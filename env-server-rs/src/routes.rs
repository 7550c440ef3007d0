//! The `/v1` routes of PROTOCOL.md; their bodies are read by extract.rs.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::{RawQuery, State};
use axum::http::{header, HeaderValue, Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, MethodRouter};
use axum::Router;
use serde_json::{Map, Value as Json};

use super::budget::Budget;
use super::extract::{Body, Id};
use super::instance::to_json;
use super::instances::Instances;
use super::problem::ApiProblem;
use super::registry::Registry;
use super::requests::Action;
use protocol::types::{CreateInstance, EnvSpec, Limits, ObservationMode, Reset};
use protocol::ProblemCode;

pub(crate) struct App {
    pub registry: Registry,
    pub instances: Instances,
    pub limits: Limits,
    pub body_timeout: Duration,
    /// `/v1/info` but its `budget`, which changes.
    pub info: Json,
    pub openapi: Vec<u8>,
    specs: Mutex<HashMap<String, Vec<u8>>>,
}

impl App {
    pub fn new(
        registry: Registry,
        limits: Limits,
        budget: Budget,
        body_timeout: Duration,
        info: Json,
        openapi: Vec<u8>,
    ) -> Self {
        App {
            registry,
            instances: Instances::new(limits.clone(), budget),
            limits,
            body_timeout,
            info,
            openapi,
            specs: Mutex::new(HashMap::new()),
        }
    }
}

type Shared = State<Arc<App>>;
type Answer = Result<Response, ApiProblem>;

fn json(status: StatusCode, body: Vec<u8>) -> Response {
    (
        status,
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        body,
    )
        .into_response()
}

fn ok(body: Vec<u8>) -> Answer {
    Ok(json(StatusCode::OK, body))
}

/// 405 for the methods a route lacks, naming those it has.
fn only(route: MethodRouter<Arc<App>>, allowed: &'static [&'static str]) -> MethodRouter<Arc<App>> {
    route.fallback(move |method: Method, uri: Uri| async move {
        ApiProblem::new(
            ProblemCode::MethodNotAllowed,
            format!("{method} is not allowed on {}", uri.path()),
        )
        .with("allowed", allowed.to_vec())
    })
}

pub(crate) fn router(app: Arc<App>) -> Router {
    Router::new()
        .route(
            "/v1/health",
            only(
                get(|| async { ok(br#"{"status":"ok"}"#.to_vec()) }),
                &["GET"],
            ),
        )
        .route(
            "/v1/info",
            only(
                get(|State(app): Shared| async move {
                    let mut info = app.info.clone();
                    info["budget"] = app.instances.budget();
                    ok(to_json(&info)?)
                }),
                &["GET"],
            ),
        )
        .route(
            "/v1/openapi.json",
            only(
                get(|State(app): Shared| async move { ok(app.openapi.clone()) }),
                &["GET"],
            ),
        )
        .route("/v1/envs", only(get(list_envs), &["GET"]))
        .route("/v1/envs/{*env_id}", only(get(env_spec), &["GET"]))
        .route(
            "/v1/instances",
            only(get(list_instances).post(create), &["GET", "POST"]),
        )
        .route(
            "/v1/instances/{id}",
            only(get(get_instance).delete(delete), &["DELETE", "GET"]),
        )
        .route("/v1/instances/{id}/reset", only(post(reset), &["POST"]))
        .route("/v1/instances/{id}/step", only(post(step), &["POST"]))
        .route("/v1/instances/{id}/render", only(get(render), &["GET"]))
        .route("/v1/instances/{id}/q_star", only(get(q_star), &["GET"]))
        .fallback(|uri: Uri| async move {
            ApiProblem::new(ProblemCode::NotFound, format!("no route {}", uri.path()))
        })
        .with_state(app)
}

async fn list_envs(State(app): Shared) -> Answer {
    let envs: Vec<_> = app.registry.entries().map(|e| &e.summary).collect();
    ok(to_json(&serde_json::json!({ "envs": envs }))?)
}

fn unknown_env(env_id: &str) -> ApiProblem {
    ApiProblem::new(
        ProblemCode::UnknownEnv,
        format!("{env_id:?} is not on this server's allowlist"),
    )
    .with("env_id", env_id)
}

async fn env_spec(State(app): Shared, Id(env_id): Id) -> Answer {
    let entry = app
        .registry
        .get(&env_id)
        .ok_or_else(|| unknown_env(&env_id))?;
    if let Some(spec) = app
        .specs
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .get(&env_id)
    {
        return ok(spec.clone());
    }
    let kwargs = super::kwargs::resolve(&env_id, &entry.summary.kwargs, &Map::new())?;
    let env = entry.build(&kwargs).map_err(|why| {
        ApiProblem::new(
            ProblemCode::EnvError,
            format!("building {env_id} raised: {why}"),
        )
        .with("env_id", env_id.clone())
    })?;
    let spec = to_json(&EnvSpec {
        summary: entry.summary.clone(),
        observation_space: env.observation_space(),
        action_space: env.action_space(),
        max_episode_steps: entry.time_limit(&kwargs),
        reward_range: entry.reward_range,
        render_fps: entry.render_fps,
    })?;
    app.specs
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .insert(env_id, spec.clone());
    ok(spec)
}

async fn list_instances(State(app): Shared) -> Answer {
    let listed: Vec<_> = app.instances.list().iter().map(|i| i.to_body()).collect();
    ok(to_json(&serde_json::json!({ "instances": listed }))?)
}

async fn create(State(app): Shared, Body(request): Body<CreateInstance>) -> Answer {
    let env_id = &request.env_id;
    let entry = app
        .registry
        .get(env_id)
        .ok_or_else(|| unknown_env(env_id))?;
    let kwargs = super::kwargs::resolve(env_id, &entry.summary.kwargs, &request.kwargs)?;
    if request.observation.mode != ObservationMode::State && !entry.summary.supports_pixels {
        let detail = format!("{env_id} cannot render rgb_array frames");
        return Err(
            ApiProblem::new(ProblemCode::PixelsUnsupported, detail).with("env_id", env_id.clone())
        );
    }
    let request = CreateInstance { kwargs, ..request };
    let instance = app.instances.create(entry, request).await?;
    Ok(json(StatusCode::CREATED, to_json(&instance.to_body())?))
}

async fn get_instance(State(app): Shared, Id(id): Id) -> Answer {
    ok(to_json(&app.instances.get(&id)?.to_body())?)
}

async fn delete(State(app): Shared, Id(id): Id) -> Answer {
    app.instances.delete(&id).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

async fn reset(State(app): Shared, Id(id): Id, Body(reset): Body<Reset>) -> Answer {
    let instance = app.instances.get(&id)?;
    ok(instance.reset(reset.seed, reset.options).await?)
}

async fn step(State(app): Shared, Id(id): Id, Body(Action(action)): Body<Action>) -> Answer {
    let instance = app.instances.get(&id)?;
    ok(instance.step(&action).await?)
}

/// The query's parameters, each at most once and each in `allowed`.
fn query(raw: Option<String>, allowed: &[&str]) -> Result<HashMap<String, String>, ApiProblem> {
    let mut found = HashMap::new();
    for (name, value) in form_urlencoded::parse(raw.unwrap_or_default().as_bytes()) {
        if !allowed.contains(&name.as_ref()) {
            return Err(ApiProblem::field(
                &name,
                format!("unknown query parameter {name}"),
            ));
        }
        if found.insert(name.to_string(), value.into_owned()).is_some() {
            return Err(ApiProblem::field(
                &name,
                format!("query parameter {name} given twice"),
            ));
        }
    }
    Ok(found)
}

async fn render(State(app): Shared, Id(id): Id, RawQuery(raw): RawQuery) -> Answer {
    let text = query(raw, &["index"])?
        .remove("index")
        .unwrap_or_else(|| "0".into());
    let index = Some(&text)
        .filter(|t| !t.is_empty() && t.len() < 10 && t.bytes().all(|b| b.is_ascii_digit()))
        .and_then(|t| t.parse::<usize>().ok())
        .ok_or_else(|| ApiProblem::field("index", "index must be a non-negative integer"))?;
    let instance = app.instances.get(&id)?;
    ok(instance.render(index).await?)
}

async fn q_star(State(app): Shared, Id(id): Id, RawQuery(raw): RawQuery) -> Answer {
    let gamma = query(raw, &["gamma"])?
        .get("gamma")
        .and_then(|g| g.trim().parse::<f64>().ok())
        .filter(|g| (0.0..1.0).contains(g))
        .ok_or_else(|| ApiProblem::field("gamma", "gamma is required, a number in [0, 1)"))?;
    let instance = app.instances.get(&id)?;
    ok(instance.q_star(gamma).await?)
}
