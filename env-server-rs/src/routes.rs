//! The `/v1` routes of PROTOCOL.md and their request checks, which follow the
//! Python server's (env-server/env_server/app.py) field by field.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::body::Body;
use axum::extract::rejection::PathRejection;
use axum::extract::{Path, RawQuery, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode, Uri};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, MethodRouter};
use axum::Router;
use serde_json::{Map, Value as Json};

use super::body::{json_object, no_unknown_fields};
use super::budget::Budget;
use super::instance::{to_json, SeedArg};
use super::instances::{Create, Instances};
use super::observation::{Config, Mode};
use super::problem::ApiProblem;
use super::registry::Registry;
use protocol::types::{EnvSpec, Limits, TensorEncoding, Vectorization};
use protocol::ProblemCode;

const CREATE_FIELDS: [&str; 7] = [
    "env_id",
    "seed",
    "kwargs",
    "num_envs",
    "vectorization",
    "observation",
    "tensor_encoding",
];
const OBSERVATION_FIELDS: [&str; 6] = [
    "mode",
    "width",
    "height",
    "grayscale",
    "frame_stack",
    "flatten",
];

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
    /// A request's JSON object body within this server's size and time limits.
    async fn json_body(
        &self,
        headers: &HeaderMap,
        body: Body,
        allow_empty: bool,
    ) -> Result<Map<String, Json>, ApiProblem> {
        let limit = self.limits.max_body_bytes;
        json_object(headers, body, limit, self.body_timeout, allow_empty).await
    }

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

fn path(p: Result<Path<String>, PathRejection>) -> Result<String, ApiProblem> {
    p.map(|Path(s)| s)
        .map_err(|e| ApiProblem::invalid_request(format!("bad path: {e}")))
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

async fn env_spec(State(app): Shared, env_id: Result<Path<String>, PathRejection>) -> Answer {
    let env_id = path(env_id)?;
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

/// An integer in range, `None` when absent; `null` is refused (the field has a
/// default of its own: use [`nullable_int_field`] where `null` means "none").
fn int_field(
    body: &Map<String, Json>,
    name: &str,
    low: u64,
    high: Option<u64>,
    prefix: &str,
) -> Result<Option<u64>, ApiProblem> {
    match body.get(name) {
        None => Ok(None),
        Some(v) => match v
            .as_u64()
            .filter(|x| v.is_u64() && *x >= low && high.is_none_or(|h| *x <= h))
        {
            Some(x) => Ok(Some(x)),
            None => {
                let range = high.map_or(format!(">= {low}"), |h| format!("[{low}, {h}]"));
                Err(ApiProblem::field(
                    &format!("{prefix}{name}"),
                    format!("{prefix}{name} must be an integer {range}"),
                ))
            }
        },
    }
}

/// As [`int_field`], with `null` the same as absent (`seed`, `num_envs`).
fn nullable_int_field(
    body: &Map<String, Json>,
    name: &str,
    low: u64,
    high: Option<u64>,
    prefix: &str,
) -> Result<Option<u64>, ApiProblem> {
    match body.get(name) {
        Some(Json::Null) => Ok(None),
        _ => int_field(body, name, low, high, prefix),
    }
}

fn choice_field<'a>(
    body: &'a Map<String, Json>,
    name: &str,
    choices: &[&'a str],
    prefix: &str,
) -> Result<&'a str, ApiProblem> {
    match body.get(name) {
        None => Ok(choices[0]),
        Some(Json::String(s)) if choices.contains(&s.as_str()) => Ok(s),
        Some(_) => Err(ApiProblem::field(
            &format!("{prefix}{name}"),
            format!("{prefix}{name} must be one of {}", choices.join(", ")),
        )),
    }
}

fn bool_field(body: &Map<String, Json>, name: &str, prefix: &str) -> Result<bool, ApiProblem> {
    match body.get(name) {
        None => Ok(false),
        Some(Json::Bool(b)) => Ok(*b),
        Some(_) => Err(ApiProblem::field(
            &format!("{prefix}{name}"),
            format!("{prefix}{name} must be a boolean"),
        )),
    }
}

/// `CreateInstance.observation`, with the Python server's defaults.
fn observation(body: &Map<String, Json>) -> Result<Config, ApiProblem> {
    let empty = Map::new();
    let obs = match body.get("observation") {
        None => &empty,
        Some(Json::Object(o)) => o,
        Some(_) => {
            return Err(ApiProblem::field(
                "observation",
                "observation must be an object",
            ))
        }
    };
    let prefix = "observation.";
    no_unknown_fields(obs, &OBSERVATION_FIELDS, prefix)?;
    let width = int_field(obs, "width", 1, Some(1024), prefix)?.unwrap_or(84);
    let height = int_field(obs, "height", 1, Some(1024), prefix)?.unwrap_or(84);
    let frame_stack = int_field(obs, "frame_stack", 1, Some(16), prefix)?.unwrap_or(1);
    let mode = match choice_field(obs, "mode", &["state", "pixels", "both"], prefix)? {
        "pixels" => Mode::Pixels,
        "both" => Mode::Both,
        _ => Mode::State,
    };
    let grayscale = bool_field(obs, "grayscale", prefix)?;
    bool_field(obs, "flatten", prefix)?;
    Ok(Config {
        mode,
        height: height as usize,
        width: width as usize,
        grayscale,
        frame_stack: frame_stack as usize,
    })
}

async fn create(State(app): Shared, headers: HeaderMap, body: Body) -> Answer {
    let body = app.json_body(&headers, body, false).await?;
    no_unknown_fields(&body, &CREATE_FIELDS, "")?;
    let Some(Json::String(env_id)) = body.get("env_id") else {
        return Err(ApiProblem::field("env_id", "env_id is required, a string"));
    };
    let kwargs = match body.get("kwargs") {
        None => Map::new(),
        Some(Json::Object(k)) => k.clone(),
        Some(_) => return Err(ApiProblem::field("kwargs", "kwargs must be an object")),
    };
    let seed = nullable_int_field(&body, "seed", 0, None, "")?;
    let num_envs = nullable_int_field(
        &body,
        "num_envs",
        1,
        Some(app.limits.max_num_envs as u64),
        "",
    )?
    .map(|n| n as usize);
    let vectorization = match choice_field(&body, "vectorization", &["auto", "sync", "async"], "")?
    {
        "sync" => Vectorization::Sync,
        "async" => Vectorization::Async,
        _ => Vectorization::Auto,
    };
    let observation = observation(&body)?;
    let encoding = match choice_field(&body, "tensor_encoding", &["auto", "json", "base64"], "")? {
        "json" => TensorEncoding::Json,
        "base64" => TensorEncoding::Base64,
        _ => TensorEncoding::Auto,
    };
    let entry = app
        .registry
        .get(env_id)
        .ok_or_else(|| unknown_env(env_id))?;
    let kwargs = super::kwargs::resolve(env_id, &entry.summary.kwargs, &kwargs)?;
    if observation.mode != Mode::State && !entry.summary.supports_pixels {
        let detail = format!("{env_id} cannot render rgb_array frames");
        return Err(
            ApiProblem::new(ProblemCode::PixelsUnsupported, detail).with("env_id", env_id.clone())
        );
    }
    let request = Create {
        seed,
        kwargs,
        num_envs,
        vectorization,
        encoding,
        observation,
    };
    let instance = app.instances.create(entry, request).await?;
    Ok(json(StatusCode::CREATED, to_json(&instance.to_body())?))
}

async fn get_instance(State(app): Shared, id: Result<Path<String>, PathRejection>) -> Answer {
    ok(to_json(&app.instances.get(&path(id)?)?.to_body())?)
}

async fn delete(State(app): Shared, id: Result<Path<String>, PathRejection>) -> Answer {
    app.instances.delete(&path(id)?).await?;
    Ok(StatusCode::NO_CONTENT.into_response())
}

fn reset_seed(body: &Map<String, Json>) -> Result<Option<SeedArg>, ApiProblem> {
    let bad = || {
        ApiProblem::field(
            "seed",
            "seed must be a non-negative integer, null, or a list of those",
        )
    };
    match body.get("seed") {
        None | Some(Json::Null) => Ok(None),
        Some(v) if v.is_u64() => Ok(v.as_u64().map(SeedArg::One)),
        Some(Json::Array(items)) => items
            .iter()
            .map(|s| match s {
                Json::Null => Ok(None),
                s if s.is_u64() => Ok(s.as_u64()),
                _ => Err(bad()),
            })
            .collect::<Result<_, _>>()
            .map(|seeds| Some(SeedArg::PerCopy(seeds))),
        Some(_) => Err(bad()),
    }
}

async fn reset(
    State(app): Shared,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
    body: Body,
) -> Answer {
    let id = path(id)?;
    let body = app.json_body(&headers, body, true).await?;
    no_unknown_fields(&body, &["seed", "options"], "")?;
    let seed = reset_seed(&body)?;
    let options = match body.get("options") {
        None | Some(Json::Null) => None,
        Some(o @ Json::Object(_)) => Some(o.clone()),
        Some(_) => return Err(ApiProblem::field("options", "options must be an object")),
    };
    let instance = app.instances.get(&id)?;
    ok(instance.reset(seed, options).await?)
}

async fn step(
    State(app): Shared,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
    body: Body,
) -> Answer {
    let id = path(id)?;
    let body = app.json_body(&headers, body, false).await?;
    let Some(action) = body.get("action").filter(|_| body.len() == 1) else {
        no_unknown_fields(&body, &["action"], "")?;
        return Err(ApiProblem::field("action", "action is required"));
    };
    let instance = app.instances.get(&id)?;
    ok(instance.step(action).await?)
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

async fn render(
    State(app): Shared,
    id: Result<Path<String>, PathRejection>,
    RawQuery(raw): RawQuery,
) -> Answer {
    let id = path(id)?;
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

async fn q_star(
    State(app): Shared,
    id: Result<Path<String>, PathRejection>,
    RawQuery(raw): RawQuery,
) -> Answer {
    let id = path(id)?;
    let gamma = query(raw, &["gamma"])?
        .get("gamma")
        .and_then(|g| g.trim().parse::<f64>().ok())
        .filter(|g| (0.0..1.0).contains(g))
        .ok_or_else(|| ApiProblem::field("gamma", "gamma is required, a number in [0, 1)"))?;
    let instance = app.instances.get(&id)?;
    ok(instance.q_star(gamma).await?)
}
