//! gymnasium's batching of vector values and infos: `batch_space`'s layout
//! for observations and actions, and `key` plus its `_key` mask for infos.

use indexmap::IndexMap;
use serde_json::Value as Json;

use protocol::types::Info;
use protocol::Space;
use protocol::Tensor;
use protocol::Value;

/// One value per copy stacked into a value of `space.batch(n)`.
pub(crate) fn batch(values: Vec<Value>, space: &Space) -> Result<Value, String> {
    match space {
        Space::Discrete { .. } => {
            let ints: Option<Vec<i64>> = values.iter().map(Value::as_int).collect();
            let ints = ints.ok_or("a discrete observation that is not an integer")?;
            Ok(Value::Tensor(tensor(Tensor::from_slice(
                &[ints.len()],
                &ints,
            ))?))
        }
        Space::Box { .. } | Space::MultiDiscrete { .. } | Space::MultiBinary { .. } => {
            let tensors: Option<Vec<Tensor>> = values.into_iter().map(Value::into_tensor).collect();
            let tensors = tensors.ok_or("an array observation that is not a tensor")?;
            Ok(Value::Tensor(tensor(Tensor::stack(&tensors))?))
        }
        Space::Dict { spaces } => {
            let mut columns: IndexMap<&String, Vec<Value>> = spaces
                .keys()
                .map(|k| (k, Vec::with_capacity(values.len())))
                .collect();
            for value in values {
                let Value::Dict(mut entries) = value else {
                    return Err("a dict observation that is not an object".into());
                };
                for (key, column) in columns.iter_mut() {
                    column.push(entries.swap_remove(*key).ok_or(format!("no key {key}"))?);
                }
            }
            let batched = columns
                .into_iter()
                .zip(spaces.values())
                .map(|((k, column), s)| Ok((k.clone(), batch(column, s)?)));
            Ok(Value::Dict(batched.collect::<Result<_, String>>()?))
        }
        Space::Tuple { spaces } => {
            let mut columns: Vec<Vec<Value>> = spaces.iter().map(|_| Vec::new()).collect();
            for value in values {
                let Value::Tuple(items) = value else {
                    return Err("a tuple observation that is not an array".into());
                };
                if items.len() != spaces.len() {
                    return Err("a tuple observation of the wrong length".into());
                }
                columns.iter_mut().zip(items).for_each(|(c, v)| c.push(v));
            }
            let batched = columns.into_iter().zip(spaces).map(|(c, s)| batch(c, s));
            Ok(Value::Tuple(batched.collect::<Result<_, String>>()?))
        }
    }
}

fn tensor(t: protocol::Result<Tensor>) -> Result<Tensor, String> {
    t.map_err(|e| e.to_string())
}

/// A value of `space.batch(n)` split into the `n` values of `space`.
pub(crate) fn unbatch(value: Value, space: &Space, n: usize) -> Vec<Value> {
    match (value, space) {
        (Value::Tensor(t), Space::Discrete { .. }) => {
            t.to_i64().into_iter().map(Value::Int).collect()
        }
        (Value::Tensor(t), _) => (0..n)
            .map(|i| Value::Tensor(t.row(i).expect("a checked batched tensor")))
            .collect(),
        (Value::Dict(entries), Space::Dict { spaces }) => {
            let mut copies: Vec<IndexMap<String, Value>> =
                (0..n).map(|_| IndexMap::new()).collect();
            for ((k, v), s) in entries.into_iter().zip(spaces.values()) {
                for (copy, part) in copies.iter_mut().zip(unbatch(v, s, n)) {
                    copy.insert(k.clone(), part);
                }
            }
            copies.into_iter().map(Value::Dict).collect()
        }
        (Value::Tuple(items), Space::Tuple { spaces }) => {
            let mut copies: Vec<Vec<Value>> = (0..n).map(|_| Vec::new()).collect();
            for (v, s) in items.into_iter().zip(spaces) {
                for (copy, part) in copies.iter_mut().zip(unbatch(v, s, n)) {
                    copy.push(part);
                }
            }
            copies.into_iter().map(Value::Tuple).collect()
        }
        (other, _) => vec![other; n],
    }
}

/// The copies' infos in gymnasium's vector layout: each key holds one entry
/// per copy (numbers and booleans as a tensor, anything else a list with
/// `null` where a copy had none) and `_key` marks the copies that had it.
pub(crate) fn batch_infos(infos: &[Info]) -> Info {
    let n = infos.len();
    let mut keys: Vec<&String> = Vec::new();
    for info in infos {
        for key in info.keys() {
            if !keys.contains(&key) {
                keys.push(key);
            }
        }
    }
    let mut out = Info::new();
    for key in keys {
        let column: Vec<Option<&Json>> = infos.iter().map(|i| i.get(key)).collect();
        let mask: Vec<bool> = column.iter().map(Option::is_some).collect();
        let first = column.iter().flatten().next().expect("a key some copy has");
        let entry = if first.is_object() && !is_tensor(first) {
            let nested: Vec<Info> = column
                .iter()
                .map(|v| v.and_then(Json::as_object).cloned().unwrap_or_default())
                .collect();
            Json::Object(batch_infos(&nested))
        } else {
            numbers(&column, n).unwrap_or_else(|| {
                Json::Array(
                    column
                        .iter()
                        .map(|v| v.cloned().unwrap_or(Json::Null))
                        .collect(),
                )
            })
        };
        out.insert(key.clone(), entry);
        out.insert(
            format!("_{key}"),
            tensor_json(Tensor::from_slice(&[n], &mask)),
        );
    }
    out
}

fn is_tensor(json: &Json) -> bool {
    json.get("dtype").is_some_and(Json::is_string)
}

/// A column of all-bool, all-int or all-number entries as a tensor, 0 where missing.
fn numbers(column: &[Option<&Json>], n: usize) -> Option<Json> {
    let present = || column.iter().flatten();
    if present().all(|v| v.is_boolean()) {
        let v: Vec<bool> = column
            .iter()
            .map(|v| v.is_some_and(|v| v == &Json::Bool(true)))
            .collect();
        return Some(tensor_json(Tensor::from_slice(&[n], &v)));
    }
    if present().all(|v| v.is_i64()) {
        let v: Vec<i64> = column
            .iter()
            .map(|v| v.and_then(Json::as_i64).unwrap_or(0))
            .collect();
        return Some(tensor_json(Tensor::from_slice(&[n], &v)));
    }
    if present().all(|v| v.is_number()) {
        let v: Vec<f64> = column
            .iter()
            .map(|v| v.and_then(Json::as_f64).unwrap_or(0.0))
            .collect();
        return Some(tensor_json(Tensor::from_slice(&[n], &v)));
    }
    None
}

fn tensor_json(t: protocol::Result<Tensor>) -> Json {
    serde_json::to_value(t.expect("a tensor of n elements")).expect("a tensor as JSON")
}
