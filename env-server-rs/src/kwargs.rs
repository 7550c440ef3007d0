//! `CreateInstance.kwargs` checked against an env's declared [`KwargSpec`]s
//! and resolved (defaults filled in, ints as floats for float kinds).

use indexmap::IndexMap;
use serde_json::{Map, Value as Json};

use super::problem::ApiProblem;
use protocol::types::{KwargSpec, KwargType};
use protocol::ProblemCode;

pub type Kwargs = Map<String, Json>;

pub(crate) fn resolve(
    env_id: &str,
    declared: &IndexMap<String, KwargSpec>,
    given: &Kwargs,
) -> Result<Kwargs, ApiProblem> {
    if let Some(name) = given.keys().find(|k| !declared.contains_key(*k)) {
        let names: Vec<&str> = declared.keys().map(String::as_str).collect();
        let names = if names.is_empty() {
            "none".to_owned()
        } else {
            names.join(", ")
        };
        return Err(invalid(
            name,
            format!("{env_id} declares no kwarg {name:?} (declared: {names})"),
        ));
    }
    declared
        .iter()
        .map(|(name, spec)| {
            let value = match given.get(name) {
                Some(value) => resolve_one(name, spec, value)?,
                None => spec.default.clone(),
            };
            Ok((name.clone(), value))
        })
        .collect()
}

fn invalid(name: &str, detail: String) -> ApiProblem {
    ApiProblem::new(ProblemCode::InvalidKwargs, detail).with("field", format!("kwargs.{name}"))
}

fn resolve_one(name: &str, spec: &KwargSpec, value: &Json) -> Result<Json, ApiProblem> {
    match spec.kind {
        KwargType::Cells => {
            let cells = value.as_array().filter(|cells| {
                cells
                    .iter()
                    .all(|c| c.as_array().is_some_and(|c| c.len() == 2))
            });
            let cells = cells.ok_or_else(|| {
                invalid(
                    name,
                    format!("kwargs.{name} must be a list of [row, col] pairs"),
                )
            })?;
            let resolved = cells.iter().map(|cell| {
                let pair = cell.as_array().expect("a checked pair");
                Ok(Json::Array(
                    pair.iter()
                        .map(|x| scalar(name, spec, KwargType::Int, x))
                        .collect::<Result<_, _>>()?,
                ))
            });
            Ok(Json::Array(resolved.collect::<Result<_, ApiProblem>>()?))
        }
        KwargType::IntList | KwargType::FloatList => {
            let items = value
                .as_array()
                .ok_or_else(|| invalid(name, format!("kwargs.{name} must be a list")))?;
            let kind = if spec.kind == KwargType::IntList {
                KwargType::Int
            } else {
                KwargType::Float
            };
            Ok(Json::Array(
                items
                    .iter()
                    .map(|x| scalar(name, spec, kind, x))
                    .collect::<Result<_, _>>()?,
            ))
        }
        kind => {
            let value = scalar(name, spec, kind, value)?;
            if let Some(choices) = &spec.choices {
                if !choices.contains(&value) {
                    return Err(invalid(
                        name,
                        format!("kwargs.{name} = {value} is not one of {choices:?}"),
                    ));
                }
            }
            Ok(value)
        }
    }
}

fn scalar(name: &str, spec: &KwargSpec, kind: KwargType, value: &Json) -> Result<Json, ApiProblem> {
    let ok = match kind {
        KwargType::Bool => value.is_boolean(),
        KwargType::Str => value.is_string(),
        KwargType::Int => value.is_i64() || value.is_u64(),
        _ => value.is_number(),
    };
    let kind_name = serde_json::to_value(kind)
        .ok()
        .and_then(|k| k.as_str().map(str::to_owned))
        .unwrap_or_default();
    if !ok {
        return Err(invalid(
            name,
            format!("kwargs.{name}: {value} is not a {kind_name}"),
        ));
    }
    let Some(x) = value
        .as_f64()
        .filter(|_| matches!(kind, KwargType::Int | KwargType::Float))
    else {
        return Ok(value.clone());
    };
    if spec.minimum.is_some_and(|m| x < m) {
        return Err(invalid(
            name,
            format!(
                "kwargs.{name}: {value} is below the minimum {}",
                spec.minimum.unwrap_or_default()
            ),
        ));
    }
    if spec.maximum.is_some_and(|m| x > m) {
        return Err(invalid(
            name,
            format!(
                "kwargs.{name}: {value} is above the maximum {}",
                spec.maximum.unwrap_or_default()
            ),
        ));
    }
    Ok(match kind {
        KwargType::Float => Json::from(x),
        _ => value.clone(),
    })
}
