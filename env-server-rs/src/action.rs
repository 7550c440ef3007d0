//! Actions read from JSON and checked against the action space, with the
//! Python server's rules and `invalid_action` reasons (PROTOCOL.md, Values).

use serde::Deserialize as _;
use serde_json::Value as Json;

use super::problem::ApiProblem;
use protocol::ProblemCode;
use protocol::Space;
use protocol::Value;
use protocol::{numel, DType, Tensor};

const TENSOR_MEMBERS: [&str; 4] = ["dtype", "shape", "data", "b64"];

/// `json` as a value of `space` (the batched space for a vector instance).
pub(crate) fn decode(json: &Json, space: &Space, field: &str) -> Result<Value, ApiProblem> {
    match space {
        Space::Discrete { n, start } => {
            let Some(i) = json.as_i64().filter(|_| json.is_i64() || json.is_u64()) else {
                return Err(invalid(
                    space,
                    field,
                    json,
                    "wrong_type",
                    "must be an integer",
                ));
            };
            let (low, high) = (*start, start + n - 1);
            if !(low..=high).contains(&i) {
                let detail = format!("= {i} is outside [{low}, {high}]");
                return Err(invalid(space, field, json, "out_of_bounds", &detail));
            }
            Ok(Value::Int(i))
        }
        Space::Box { .. } | Space::MultiDiscrete { .. } | Space::MultiBinary { .. } => {
            decode_array(json, space, field)
        }
        Space::Dict { spaces } => {
            let object = match json {
                Json::Object(o) if !o.contains_key("dtype") => o,
                _ => {
                    let keys: Vec<&String> = spaces.keys().collect();
                    let detail = format!("must be an object with keys {keys:?}");
                    return Err(invalid(space, field, json, "wrong_type", &detail));
                }
            };
            let extra = object.keys().find(|k| !spaces.contains_key(*k));
            let missing = spaces.keys().find(|k| !object.contains_key(*k));
            if let Some(name) = extra.or(missing) {
                let (value, detail) = match object.get(name) {
                    Some(v) => (v.clone(), "is not a key of the dict space"),
                    None => (Json::Null, "is missing"),
                };
                return Err(invalid(
                    space,
                    &format!("{field}.{name}"),
                    &value,
                    "wrong_shape",
                    detail,
                ));
            }
            let entries = spaces
                .iter()
                .map(|(k, s)| Ok((k.clone(), decode(&object[k], s, &format!("{field}.{k}"))?)));
            Ok(Value::Dict(entries.collect::<Result<_, ApiProblem>>()?))
        }
        Space::Tuple { spaces } => {
            let Json::Array(items) = json else {
                let detail = format!("must be an array of {} values", spaces.len());
                return Err(invalid(space, field, json, "wrong_type", &detail));
            };
            if items.len() != spaces.len() {
                let detail = format!("has {} values, expected {}", items.len(), spaces.len());
                return Err(invalid(space, field, json, "wrong_shape", &detail));
            }
            let values = items
                .iter()
                .zip(spaces)
                .enumerate()
                .map(|(i, (v, s))| decode(v, s, &format!("{field}[{i}]")));
            Ok(Value::Tuple(values.collect::<Result<_, ApiProblem>>()?))
        }
    }
}

fn invalid(space: &Space, field: &str, value: &Json, reason: &str, detail: &str) -> ApiProblem {
    ApiProblem::new(ProblemCode::InvalidAction, format!("{field} {detail}"))
        .with("field", field)
        .with("value", value.clone())
        .with("reason", reason)
        .with("space", serde_json::to_value(space).unwrap_or(Json::Null))
}

/// Which kinds of element may stand for a space's dtype; widths are cast.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Float,
    Int,
    Bool,
}

fn kind(dtype: DType) -> Kind {
    match dtype {
        DType::Bool => Kind::Bool,
        d if d.is_float() => Kind::Float,
        _ => Kind::Int,
    }
}

fn accepts(space: Kind, got: Kind) -> bool {
    match space {
        Kind::Float => got != Kind::Bool,
        Kind::Int => got == Kind::Int,
        Kind::Bool => got == Kind::Bool,
    }
}

fn decode_array(json: &Json, space: &Space, field: &str) -> Result<Value, ApiProblem> {
    let (shape, dtype, low, high): (&[usize], DType, Vec<f64>, Vec<f64>) = match space {
        Space::Box {
            shape,
            dtype,
            low,
            high,
        } => (shape, *dtype, low.to_f64(), high.to_f64()),
        Space::MultiDiscrete { nvec, start, dtype } => {
            let low = start.to_f64();
            let high = low
                .iter()
                .zip(nvec.to_f64())
                .map(|(s, n)| s + n - 1.0)
                .collect();
            (nvec.shape(), *dtype, low, high)
        }
        Space::MultiBinary { shape } => (
            shape,
            DType::Int8,
            vec![0.0; numel(shape)],
            vec![1.0; numel(shape)],
        ),
        _ => unreachable!("decode_array of an array space"),
    };
    let want = kind(dtype);
    // The elements as f64, checked before the cast to the space's dtype.
    let elements: Vec<f64> = if json.as_object().is_some_and(|o| o.contains_key("dtype")) {
        let tensor = read_tensor(json, field)?;
        if !accepts(want, kind(tensor.dtype())) {
            let detail = format!("is a {} tensor, expected {dtype}", tensor.dtype());
            return Err(invalid(space, field, json, "wrong_type", &detail));
        }
        if tensor.shape() != shape {
            let detail = format!("has shape {:?}, expected {shape:?}", tensor.shape());
            return Err(invalid(space, field, json, "wrong_shape", &detail));
        }
        tensor.to_f64()
    } else {
        plain(json, space, field, shape, want)?
    };
    if want == Kind::Float {
        if let Some(i) = elements.iter().position(|x| !x.is_finite()) {
            let value = protocol::Lenient(elements[i]);
            let value = serde_json::to_value(value).unwrap_or(Json::Null);
            return Err(invalid(
                space,
                &indexed(field, i, shape),
                &value,
                "not_finite",
                "is not finite",
            ));
        }
    }
    let outside = elements
        .iter()
        .zip(low.iter().zip(&high))
        .position(|(x, (lo, hi))| x < lo || x > hi);
    if let Some(i) = outside {
        let x = elements[i];
        let (side, name, bound) = if x < low[i] {
            ("below", "low", low[i])
        } else {
            ("above", "high", high[i])
        };
        let value = number(x, want);
        let detail = format!("= {x} is {side} the {name} {bound}");
        return Err(invalid(
            space,
            &indexed(field, i, shape),
            &value,
            "out_of_bounds",
            &detail,
        ));
    }
    let tensor = match want {
        Kind::Float => Tensor::from_f64_as(dtype, shape, &elements),
        Kind::Bool => Tensor::from_slice(
            shape,
            &elements.iter().map(|&x| x != 0.0).collect::<Vec<_>>(),
        ),
        Kind::Int => Tensor::from_i64_as(
            dtype,
            shape,
            &elements.iter().map(|&x| x as i64).collect::<Vec<_>>(),
        ),
    };
    tensor
        .map(Value::Tensor)
        .map_err(|e| invalid(space, field, json, "out_of_bounds", &e.to_string()))
}

fn number(x: f64, kind: Kind) -> Json {
    match kind {
        Kind::Float => serde_json::Number::from_f64(x).map_or(Json::Null, Json::Number),
        Kind::Int | Kind::Bool => Json::from(x as i64),
    }
}

/// A tensor object; a malformed one is `invalid_request` at its field.
fn read_tensor(json: &Json, field: &str) -> Result<Tensor, ApiProblem> {
    let object = json.as_object().expect("a tensor object");
    if let Some(name) = object
        .keys()
        .find(|k| !TENSOR_MEMBERS.contains(&k.as_str()))
    {
        return Err(ApiProblem::field(
            &format!("{field}.{name}"),
            format!("unknown tensor member {name:?}"),
        ));
    }
    Tensor::deserialize(json)
        .map_err(|e| ApiProblem::field(field, format!("{field} is not a valid tensor: {e}")))
}

/// A JSON number or nested list of the space's shape, element by element.
fn plain(
    json: &Json,
    space: &Space,
    field: &str,
    shape: &[usize],
    want: Kind,
) -> Result<Vec<f64>, ApiProblem> {
    match nested_shape(json, 0) {
        Some(got) if got == shape => {}
        got => {
            let detail = match got {
                None => "is ragged".to_owned(),
                Some(got) => format!("has shape {got:?}, expected {shape:?}"),
            };
            return Err(invalid(space, field, json, "wrong_shape", &detail));
        }
    }
    let mut flat = Vec::with_capacity(numel(shape));
    flatten(json, &mut flat);
    flat.iter()
        .enumerate()
        .map(|(i, x)| {
            scalar(x, want).ok_or_else(|| {
                let name = match want {
                    Kind::Float => "a number",
                    Kind::Int => "an integer",
                    Kind::Bool => "a boolean",
                };
                invalid(
                    space,
                    &indexed(field, i, shape),
                    x,
                    "wrong_type",
                    &format!("must be {name}"),
                )
            })
        })
        .collect()
}

/// Deep enough for any space; deeper lists are ragged rather than a stack overflow.
const MAX_DEPTH: usize = 64;

fn nested_shape(json: &Json, depth: usize) -> Option<Vec<usize>> {
    let Json::Array(items) = json else {
        return Some(Vec::new());
    };
    if depth >= MAX_DEPTH {
        return None;
    }
    let mut inner: Option<Vec<usize>> = None;
    for item in items {
        let s = nested_shape(item, depth + 1)?;
        match &inner {
            Some(first) if *first != s => return None,
            Some(_) => {}
            None => inner = Some(s),
        }
    }
    let mut shape = vec![items.len()];
    shape.extend(inner.unwrap_or_default());
    Some(shape)
}

fn flatten<'a>(json: &'a Json, out: &mut Vec<&'a Json>) {
    match json {
        Json::Array(items) => items.iter().for_each(|x| flatten(x, out)),
        other => out.push(other),
    }
}

fn scalar(x: &Json, want: Kind) -> Option<f64> {
    match (want, x) {
        (Kind::Bool, Json::Bool(b)) => Some(*b as u8 as f64),
        (Kind::Int, Json::Number(n)) if n.is_i64() || n.is_u64() => n.as_f64(),
        (Kind::Float, Json::Number(n)) => n.as_f64(),
        (Kind::Float, Json::String(s)) => protocol::parse_non_finite(s),
        _ => None,
    }
}

/// `action[i][j]` of flat index `i` in `shape` (nothing for a scalar).
fn indexed(field: &str, flat: usize, shape: &[usize]) -> String {
    let mut index = Vec::with_capacity(shape.len());
    let mut rest = flat;
    for &d in shape.iter().rev() {
        index.push(rest % d.max(1));
        rest /= d.max(1);
    }
    let parts: String = index.iter().rev().map(|i| format!("[{i}]")).collect();
    format!("{field}{parts}")
}
