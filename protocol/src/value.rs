//! Values of a space (observations and actions), encoded as PROTOCOL.md's
//! value table says: discrete an integer, box-like a tensor, dict an object,
//! tuple an array.
//!
//! Reading without the space is unambiguous: an object is a tensor exactly when
//! its `dtype` member is a JSON string, because every member of a dict value is
//! itself a value (an integer, object or array), never a string. A dict value
//! whose keys happen to be `dtype`/`shape`/`data` therefore still reads as a
//! dict. [`Value::decode`] reads guided by the space and checks shapes and
//! dtypes as well.

use indexmap::IndexMap;
use serde::de::Error as _;
use serde::ser::{SerializeMap, SerializeSeq};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{Error, Result};
use crate::space::Space;
use crate::tensor::Tensor;

#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A discrete value.
    Int(i64),
    /// A box, multi-discrete or multi-binary value, or any batched value.
    Tensor(Tensor),
    Dict(IndexMap<String, Value>),
    Tuple(Vec<Value>),
}

impl Value {
    /// Reads `json` as a value of `space`, checking structure, shapes and dtypes.
    /// For a vector instance pass `space.batch(num_envs)`.
    pub fn decode(json: &serde_json::Value, space: &Space) -> Result<Value> {
        match space {
            Space::Discrete { .. } => json.as_i64().map(Value::Int).ok_or_else(|| {
                Error::decode(format!(
                    "expected an integer for a discrete space, got {json}"
                ))
            }),
            Space::Box { shape, dtype, .. } => {
                check_tensor(Tensor::deserialize(json)?, shape, Some(*dtype))
            }
            Space::MultiDiscrete { nvec, dtype, .. } => {
                check_tensor(Tensor::deserialize(json)?, nvec.shape(), Some(*dtype))
            }
            Space::MultiBinary { shape } => check_tensor(Tensor::deserialize(json)?, shape, None),
            Space::Dict { spaces } => {
                let object = json.as_object().ok_or_else(|| {
                    Error::decode(format!("expected an object for a dict space, got {json}"))
                })?;
                if object.len() != spaces.len() || object.keys().any(|k| !spaces.contains_key(k)) {
                    return Err(Error::decode(format!(
                        "dict value keys {:?} differ from the space's {:?}",
                        object.keys().collect::<Vec<_>>(),
                        spaces.keys().collect::<Vec<_>>()
                    )));
                }
                let entries = spaces
                    .iter()
                    .map(|(k, s)| Ok((k.clone(), Value::decode(&object[k], s)?)));
                Ok(Value::Dict(entries.collect::<Result<_>>()?))
            }
            Space::Tuple { spaces } => match json.as_array() {
                Some(items) if items.len() == spaces.len() => Ok(Value::Tuple(
                    items
                        .iter()
                        .zip(spaces)
                        .map(|(v, s)| Value::decode(v, s))
                        .collect::<Result<_>>()?,
                )),
                _ => Err(Error::decode(format!(
                    "expected an array of {} values, got {json}",
                    spaces.len()
                ))),
            },
        }
    }

    /// Reads a value without its space (see the module docs for why this is unambiguous).
    pub fn from_json(json: serde_json::Value) -> Result<Value> {
        match json {
            serde_json::Value::Number(n) => n.as_i64().map(Value::Int).ok_or_else(|| {
                Error::decode(format!("{n} is not a value: floats travel as tensors"))
            }),
            serde_json::Value::Object(object)
                if object.get("dtype").is_some_and(|d| d.is_string()) =>
            {
                Ok(Value::Tensor(Tensor::deserialize(
                    serde_json::Value::Object(object),
                )?))
            }
            serde_json::Value::Object(object) => Ok(Value::Dict(
                object
                    .into_iter()
                    .map(|(k, v)| Ok((k, Value::from_json(v)?)))
                    .collect::<Result<_>>()?,
            )),
            serde_json::Value::Array(items) => Ok(Value::Tuple(
                items
                    .into_iter()
                    .map(Value::from_json)
                    .collect::<Result<_>>()?,
            )),
            other => Err(Error::decode(format!("{other} is not a value"))),
        }
    }

    pub fn as_int(&self) -> Option<i64> {
        match self {
            Value::Int(i) => Some(*i),
            _ => None,
        }
    }

    pub fn as_tensor(&self) -> Option<&Tensor> {
        match self {
            Value::Tensor(t) => Some(t),
            _ => None,
        }
    }

    pub fn into_tensor(self) -> Option<Tensor> {
        match self {
            Value::Tensor(t) => Some(t),
            _ => None,
        }
    }

    /// A member of a dict value.
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Value::Dict(entries) => entries.get(key),
            _ => None,
        }
    }
}

fn check_tensor(
    tensor: Tensor,
    shape: &[usize],
    dtype: Option<crate::tensor::DType>,
) -> Result<Value> {
    if tensor.shape() != shape || dtype.is_some_and(|d| d != tensor.dtype()) {
        return Err(Error::decode(format!(
            "tensor {} {:?} does not fit the space's {} {shape:?}",
            tensor.dtype(),
            tensor.shape(),
            dtype.map_or("any dtype".to_owned(), |d| d.to_string()),
        )));
    }
    Ok(Value::Tensor(tensor))
}

impl From<Tensor> for Value {
    fn from(t: Tensor) -> Self {
        Value::Tensor(t)
    }
}

impl From<i64> for Value {
    fn from(i: i64) -> Self {
        Value::Int(i)
    }
}

impl Serialize for Value {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Value::Int(i) => s.serialize_i64(*i),
            Value::Tensor(t) => t.serialize(s),
            Value::Dict(entries) => {
                let mut map = s.serialize_map(Some(entries.len()))?;
                for (k, v) in entries {
                    map.serialize_entry(k, v)?;
                }
                map.end()
            }
            Value::Tuple(items) => {
                let mut seq = s.serialize_seq(Some(items.len()))?;
                for v in items {
                    seq.serialize_element(v)?;
                }
                seq.end()
            }
        }
    }
}

impl<'de> Deserialize<'de> for Value {
    /// Via [`Value::from_json`]: a tensor is only known once its `dtype` member is seen.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Value::from_json(serde_json::Value::deserialize(d)?).map_err(D::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn f32_box(shape: &[usize]) -> Space {
        let n = crate::tensor::numel(shape);
        Space::Box {
            shape: shape.to_vec(),
            dtype: crate::tensor::DType::Float32,
            low: Tensor::from_slice(shape, &vec![f32::NEG_INFINITY; n]).unwrap(),
            high: Tensor::from_slice(shape, &vec![f32::INFINITY; n]).unwrap(),
        }
    }

    #[test]
    fn self_describing_forms() {
        let v: Value = serde_json::from_value(json!({
            "pos": {"dtype": "float32", "shape": [2], "data": [1.0, 2.0]},
            "mode": 3,
            "pair": [1, {"dtype": "int64", "shape": [], "data": [7]}]}))
        .unwrap();
        assert_eq!(
            v.get("pos").unwrap().as_tensor().unwrap().to_f32(),
            vec![1.0, 2.0]
        );
        assert_eq!(v.get("mode").unwrap().as_int(), Some(3));
        let Some(Value::Tuple(pair)) = v.get("pair") else {
            panic!("{v:?}")
        };
        assert_eq!(pair[1].as_tensor().unwrap().to_i64(), vec![7]);
        let Value::Dict(d) = &v else { panic!() };
        assert_eq!(d.keys().collect::<Vec<_>>(), ["pos", "mode", "pair"]);
    }

    #[test]
    fn dict_with_tensor_like_keys_is_a_dict() {
        let json = json!({"dtype": 1, "shape": [2, 3], "data": {"dtype": "uint8", "shape": [1], "data": [9]}});
        let v: Value = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(v.get("dtype").unwrap().as_int(), Some(1));
        assert_eq!(v.get("data").unwrap().as_tensor().unwrap().to_u8(), vec![9]);
        assert_eq!(serde_json::to_value(&v).unwrap(), json);
    }

    #[test]
    fn non_values_are_rejected() {
        for bad in [
            json!(1.5),
            json!("x"),
            json!(null),
            json!({"dtype": "float32", "shape": [2]}),
        ] {
            assert!(
                serde_json::from_value::<Value>(bad.clone()).is_err(),
                "accepted {bad}"
            );
        }
    }

    #[test]
    fn decode_guided_by_space_checks_shapes() {
        let space = Space::Dict {
            spaces: [
                ("position".to_owned(), f32_box(&[2])),
                ("target".to_owned(), Space::Discrete { n: 3, start: 0 }),
            ]
            .into_iter()
            .collect(),
        };
        let good = json!({"target": 2, "position": {"dtype": "float32", "shape": [2], "data": [0.5, "nan"]}});
        let v = Value::decode(&good, &space).unwrap();
        let Value::Dict(d) = &v else { panic!() };
        assert_eq!(
            d.keys().collect::<Vec<_>>(),
            ["position", "target"],
            "space order wins"
        );
        let wrong_shape =
            json!({"target": 2, "position": {"dtype": "float32", "shape": [3], "data": [0, 0, 0]}});
        let wrong_dtype =
            json!({"target": 2, "position": {"dtype": "float64", "shape": [2], "data": [0, 0]}});
        let missing = json!({"position": {"dtype": "float32", "shape": [2], "data": [0, 0]}});
        let extra = json!({"target": 1, "more": 1, "position": {"dtype": "float32", "shape": [2], "data": [0, 0]}});
        for bad in [wrong_shape, wrong_dtype, missing, extra, json!([1, 2])] {
            assert!(Value::decode(&bad, &space).is_err(), "accepted {bad}");
        }
    }

    #[test]
    fn decode_of_a_dict_space_whose_keys_look_like_a_tensor() {
        let space = Space::Dict {
            spaces: [
                ("dtype".to_owned(), Space::Discrete { n: 2, start: 0 }),
                ("shape".to_owned(), f32_box(&[1])),
            ]
            .into_iter()
            .collect(),
        };
        let json = json!({"dtype": 1, "shape": {"dtype": "float32", "shape": [1], "data": [4.0]}});
        let v = Value::decode(&json, &space).unwrap();
        assert_eq!(v.get("dtype").unwrap().as_int(), Some(1));
    }

    #[test]
    fn decode_of_batched_values() {
        let space = Space::Tuple {
            spaces: vec![Space::Discrete { n: 2, start: 0 }, f32_box(&[3])],
        }
        .batch(4)
        .unwrap();
        let json = json!([{"dtype": "int64", "shape": [4], "data": [0, 1, 1, 0]},
                          {"dtype": "float32", "shape": [4, 3], "data": [0,0,0, 0,0,0, 0,0,0, 0,0,0]}]);
        let Value::Tuple(items) = Value::decode(&json, &space).unwrap() else {
            panic!()
        };
        assert_eq!(items[0].as_tensor().unwrap().to_i64(), vec![0, 1, 1, 0]);
        assert!(Value::decode(
            &json!(1),
            &Space::Discrete { n: 2, start: 0 }.batch(1).unwrap()
        )
        .is_err());
    }
}
