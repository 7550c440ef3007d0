//! The request bodies read into the protocol's types, member by member in
//! the Python server's order (env-server/env_server/app.py), so that the
//! first fault found is the one it would name.

use serde_json::{Map, Value as Json};

use super::extract::FromBody;
use super::fields::Fields;
use super::problem::ApiProblem;
use protocol::types::{
    CreateInstance, Limits, ObservationConfig, ObservationMode, Reset, Seed, TensorEncoding,
    Vectorization,
};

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

impl FromBody for CreateInstance {
    fn from_body(body: Map<String, Json>, limits: &Limits) -> Result<Self, ApiProblem> {
        let mut body = Fields::new(body, &CREATE_FIELDS, "")?;
        let Some(Json::String(env_id)) = body.take("env_id") else {
            return Err(body.refuse("env_id", "is required, a string"));
        };
        let kwargs = body.object("kwargs")?;
        let seed = body.nullable_int("seed", 0, None)?;
        let max_num_envs = limits.max_num_envs as u64;
        let num_envs = body.nullable_int("num_envs", 1, Some(max_num_envs))?;
        let vectorization = body.choice(
            "vectorization",
            &[
                ("auto", Vectorization::Auto),
                ("sync", Vectorization::Sync),
                ("async", Vectorization::Async),
            ],
        )?;
        let observation = observation(body.object("observation")?)?;
        let tensor_encoding = body.choice(
            "tensor_encoding",
            &[
                ("auto", TensorEncoding::Auto),
                ("json", TensorEncoding::Json),
                ("base64", TensorEncoding::Base64),
            ],
        )?;
        Ok(CreateInstance {
            env_id,
            seed,
            kwargs,
            num_envs: num_envs.map(|n| n as usize),
            vectorization,
            observation,
            tensor_encoding,
        })
    }
}

/// `CreateInstance.observation`, with the Python server's defaults.
fn observation(members: Map<String, Json>) -> Result<ObservationConfig, ApiProblem> {
    let mut obs = Fields::new(members, &OBSERVATION_FIELDS, "observation.")?;
    let defaults = ObservationConfig::default();
    // Within u32: the bounds are checked.
    let mut size = |name, high| -> Result<Option<u32>, ApiProblem> {
        Ok(obs.int(name, 1, Some(high))?.map(|x| x as u32))
    };
    let width = size("width", 1024)?.unwrap_or(defaults.width);
    let height = size("height", 1024)?.unwrap_or(defaults.height);
    let frame_stack = size("frame_stack", 16)?.unwrap_or(defaults.frame_stack);
    let mode = obs.choice(
        "mode",
        &[
            ("state", ObservationMode::State),
            ("pixels", ObservationMode::Pixels),
            ("both", ObservationMode::Both),
        ],
    )?;
    Ok(ObservationConfig {
        mode,
        width,
        height,
        grayscale: obs.bool("grayscale")?,
        frame_stack,
        flatten: obs.bool("flatten")?,
    })
}

impl FromBody for Reset {
    const EMPTY_IS_OBJECT: bool = true;

    fn from_body(body: Map<String, Json>, _: &Limits) -> Result<Self, ApiProblem> {
        let mut body = Fields::new(body, &["seed", "options"], "")?;
        let seed = match body.take("seed") {
            None | Some(Json::Null) => None,
            Some(seed) => Some(reset_seed(seed).ok_or_else(|| {
                body.refuse(
                    "seed",
                    "must be a non-negative integer, null, or a list of those",
                )
            })?),
        };
        let options = match body.take("options") {
            None | Some(Json::Null) => None,
            Some(o @ Json::Object(_)) => Some(o),
            Some(_) => return Err(body.refuse("options", "must be an object")),
        };
        Ok(Reset { seed, options })
    }
}

fn reset_seed(seed: Json) -> Option<Seed> {
    match seed {
        Json::Array(items) => items
            .iter()
            .map(|s| match s {
                Json::Null => Some(None),
                s => s.as_u64().map(Some),
            })
            .collect::<Option<_>>()
            .map(Seed::PerCopy),
        seed => seed.as_u64().map(Seed::One),
    }
}

/// `StepRequest`: its action as sent, read against the action space later.
pub(crate) struct Action(pub Json);

impl FromBody for Action {
    fn from_body(body: Map<String, Json>, _: &Limits) -> Result<Self, ApiProblem> {
        let mut body = Fields::new(body, &["action"], "")?;
        body.take("action")
            .map(Action)
            .ok_or_else(|| body.refuse("action", "is required"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn read<T: FromBody>(body: Json) -> Result<T, (String, String)> {
        let limits = Limits {
            max_instances: 4,
            max_num_envs: 8,
            max_body_bytes: 1 << 20,
            idle_timeout_s: 0.0,
        };
        let Json::Object(body) = body else {
            panic!("not an object")
        };
        T::from_body(body, &limits).map_err(|p| {
            let field = p.0.extra["field"].as_str().unwrap_or_default().to_owned();
            (field, p.0.detail)
        })
    }

    fn refused<T: FromBody>(body: Json) -> (String, String) {
        read::<T>(body).err().expect("refused")
    }

    #[test]
    fn a_create_reads_into_the_protocol_type_with_the_defaults() {
        let create: CreateInstance = read(json!({"env_id": "CartPole-v1", "seed": null,
            "num_envs": 8, "kwargs": {"a": 1}, "observation": {"mode": "both", "width": 32}}))
        .unwrap();
        let expected = CreateInstance::new("CartPole-v1")
            .num_envs(8)
            .kwarg("a", 1)
            .observation(ObservationConfig {
                mode: ObservationMode::Both,
                width: 32,
                ..Default::default()
            });
        assert_eq!(create, expected);
    }

    #[test]
    fn each_refusal_names_the_field_by_its_path() {
        let cases = [
            (
                json!({"env_id": 1}),
                "env_id",
                "env_id is required, a string",
            ),
            (
                json!({"env_id": "X", "nope": 1}),
                "nope",
                "unknown field nope",
            ),
            (
                json!({"env_id": "X", "num_envs": 9}),
                "num_envs",
                "num_envs must be an integer [1, 8]",
            ),
            (
                json!({"env_id": "X", "seed": -1}),
                "seed",
                "seed must be an integer >= 0",
            ),
            (
                json!({"env_id": "X", "kwargs": []}),
                "kwargs",
                "kwargs must be an object",
            ),
            (
                json!({"env_id": "X", "vectorization": "none"}),
                "vectorization",
                "vectorization must be one of auto, sync, async",
            ),
            (
                json!({"env_id": "X", "observation": {"zoom": 2}}),
                "observation.zoom",
                "unknown field observation.zoom",
            ),
            (
                json!({"env_id": "X", "observation": {"width": 1025}}),
                "observation.width",
                "observation.width must be an integer [1, 1024]",
            ),
            (
                json!({"env_id": "X", "observation": {"grayscale": 1}}),
                "observation.grayscale",
                "observation.grayscale must be a boolean",
            ),
        ];
        for (body, field, detail) in cases {
            let shown = body.to_string();
            let expected = (field.to_owned(), detail.to_owned());
            assert_eq!(refused::<CreateInstance>(body), expected, "{shown}");
        }
    }

    #[test]
    fn reset_seeds_and_step_actions() {
        let reset: Reset = read(json!({"seed": [1, null]})).unwrap();
        assert_eq!(reset.seed, Some(Seed::PerCopy(vec![Some(1), None])));
        let (field, detail) = refused::<Reset>(json!({"seed": [1, -2]}));
        assert_eq!(field, "seed");
        assert!(
            detail.starts_with("seed must be a non-negative integer"),
            "{detail}"
        );
        assert_eq!(
            refused::<Reset>(json!({"options": 1})).1,
            "options must be an object"
        );
        assert_eq!(refused::<Action>(json!({})).1, "action is required");
        assert_eq!(
            refused::<Action>(json!({"action": 1, "x": 2})).1,
            "unknown field x"
        );
    }
}
