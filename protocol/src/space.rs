//! Gymnasium spaces as PROTOCOL.md encodes them, with the few facts a learner
//! needs (sizes, bounds) and gymnasium's batching rule for vector instances.

use indexmap::IndexMap;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::tensor::{numel, DType, Tensor};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Space {
    Discrete {
        n: i64,
        #[serde(default)]
        start: i64,
    },
    Box {
        shape: Vec<usize>,
        dtype: DType,
        /// Full shape, `-inf` where unbounded.
        low: Tensor,
        high: Tensor,
    },
    MultiDiscrete {
        nvec: Tensor,
        start: Tensor,
        dtype: DType,
    },
    MultiBinary {
        shape: Vec<usize>,
    },
    /// Keys in the gymnasium space's order.
    Dict {
        spaces: IndexMap<String, Space>,
    },
    Tuple {
        spaces: Vec<Space>,
    },
}

impl Space {
    /// `n` of a discrete space.
    pub fn n(&self) -> Option<i64> {
        match self {
            Space::Discrete { n, .. } => Some(*n),
            _ => None,
        }
    }

    /// Shape of a value: `[]` for discrete, `None` for dict and tuple.
    pub fn shape(&self) -> Option<&[usize]> {
        match self {
            Space::Discrete { .. } => Some(&[]),
            Space::Box { shape, .. } | Space::MultiBinary { shape } => Some(shape),
            Space::MultiDiscrete { nvec, .. } => Some(nvec.shape()),
            Space::Dict { .. } | Space::Tuple { .. } => None,
        }
    }

    /// Length of gymnasium's `flatten` of a value (discrete parts one-hot).
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Discrete { n, .. } => *n as usize,
            Space::Box { shape, .. } | Space::MultiBinary { shape } => numel(shape),
            Space::MultiDiscrete { nvec, .. } => nvec.to_i64().iter().sum::<i64>() as usize,
            Space::Dict { spaces } => spaces.values().map(Space::flat_dim).sum(),
            Space::Tuple { spaces } => spaces.iter().map(Space::flat_dim).sum(),
        }
    }

    /// Element-wise inclusive `(low, high)` of a box, multi-discrete or
    /// multi-binary space as `f32`, infinities kept.
    pub fn bounds_f32(&self) -> Option<(Vec<f32>, Vec<f32>)> {
        match self {
            Space::Box { low, high, .. } => Some((low.to_f32(), high.to_f32())),
            Space::MultiDiscrete { nvec, start, .. } => {
                let low = start.to_f32();
                let high = low
                    .iter()
                    .zip(nvec.to_f32())
                    .map(|(s, n)| s + n - 1.0)
                    .collect();
                Some((low, high))
            }
            Space::MultiBinary { shape } => {
                Some((vec![0.0; numel(shape)], vec![1.0; numel(shape)]))
            }
            Space::Discrete { .. } | Space::Dict { .. } | Space::Tuple { .. } => None,
        }
    }

    /// The space of `n` stacked values (`gymnasium.vector.utils.batch_space`):
    /// what the observations and actions of a vector instance belong to.
    pub fn batch(&self, n: usize) -> Result<Space> {
        Ok(match self {
            Space::Discrete { n: k, start } => Space::MultiDiscrete {
                nvec: Tensor::from_slice(&[n], &vec![*k; n])?,
                start: Tensor::from_slice(&[n], &vec![*start; n])?,
                dtype: DType::Int64,
            },
            Space::Box {
                shape,
                dtype,
                low,
                high,
            } => Space::Box {
                shape: batched_shape(n, shape),
                dtype: *dtype,
                low: low.tile(n),
                high: high.tile(n),
            },
            Space::MultiDiscrete { nvec, start, dtype } => {
                let low = start.to_i64();
                let high: Vec<i64> = low
                    .iter()
                    .zip(nvec.to_i64())
                    .map(|(s, k)| s + k - 1)
                    .collect();
                Space::Box {
                    shape: batched_shape(n, nvec.shape()),
                    dtype: *dtype,
                    low: Tensor::from_i64_as(*dtype, nvec.shape(), &low)?.tile(n),
                    high: Tensor::from_i64_as(*dtype, nvec.shape(), &high)?.tile(n),
                }
            }
            Space::MultiBinary { shape } => {
                let shape = batched_shape(n, shape);
                Space::Box {
                    low: Tensor::from_slice(&shape, &vec![0i8; numel(&shape)])?,
                    high: Tensor::from_slice(&shape, &vec![1i8; numel(&shape)])?,
                    shape,
                    dtype: DType::Int8,
                }
            }
            Space::Dict { spaces } => Space::Dict {
                spaces: spaces
                    .iter()
                    .map(|(k, s)| Ok((k.clone(), s.batch(n)?)))
                    .collect::<Result<_>>()?,
            },
            Space::Tuple { spaces } => Space::Tuple {
                spaces: spaces.iter().map(|s| s.batch(n)).collect::<Result<_>>()?,
            },
        })
    }
}

fn batched_shape(n: usize, shape: &[usize]) -> Vec<usize> {
    std::iter::once(n).chain(shape.iter().copied()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn round_trip(v: serde_json::Value) -> Space {
        let space: Space = serde_json::from_value(v.clone()).unwrap();
        // Through text: `to_value` would widen f32 elements to f64 (4.8 -> 4.800000190734863).
        let text = serde_json::to_string(&space).unwrap();
        assert_eq!(
            serde_json::from_str::<serde_json::Value>(&text).unwrap(),
            v,
            "round trip of {v}"
        );
        space
    }

    fn cart_pole_box() -> serde_json::Value {
        json!({"type": "box", "shape": [4], "dtype": "float32",
               "low": {"dtype": "float32", "shape": [4], "data": [-4.8, "-inf", -0.41887903, "-inf"]},
               "high": {"dtype": "float32", "shape": [4], "data": [4.8, "inf", 0.41887903, "inf"]}})
    }

    #[test]
    fn discrete() {
        let s = round_trip(json!({"type": "discrete", "n": 4, "start": 0}));
        assert_eq!(s.n(), Some(4));
        assert_eq!(s.flat_dim(), 4);
        assert_eq!(s.shape(), Some(&[] as &[usize]));
        assert_eq!(s.bounds_f32(), None);
        let s: Space = serde_json::from_value(json!({"type": "discrete", "n": 3})).unwrap();
        assert_eq!(s, Space::Discrete { n: 3, start: 0 });
    }

    #[test]
    fn box_bounds_keep_infinities() {
        let s = round_trip(cart_pole_box());
        assert_eq!(s.flat_dim(), 4);
        assert_eq!(s.n(), None);
        let (low, high) = s.bounds_f32().unwrap();
        assert_eq!(
            low,
            vec![-4.8, f32::NEG_INFINITY, -0.41887903, f32::NEG_INFINITY]
        );
        assert_eq!(high[1], f32::INFINITY);
    }

    #[test]
    fn multi_discrete_and_multi_binary() {
        let md = round_trip(json!({"type": "multi_discrete",
            "nvec": {"dtype": "int64", "shape": [2], "data": [3, 5]},
            "start": {"dtype": "int64", "shape": [2], "data": [0, -2]}, "dtype": "int64"}));
        assert_eq!(md.flat_dim(), 8);
        assert_eq!(md.shape(), Some(&[2usize] as &[usize]));
        assert_eq!(md.bounds_f32(), Some((vec![0.0, -2.0], vec![2.0, 2.0])));
        let mb = round_trip(json!({"type": "multi_binary", "shape": [5]}));
        assert_eq!(mb.flat_dim(), 5);
        assert_eq!(mb.bounds_f32(), Some((vec![0.0; 5], vec![1.0; 5])));
    }

    #[test]
    fn dict_keeps_json_order() {
        let s = round_trip(json!({"type": "dict", "spaces": {
            "velocity": cart_pole_box(),
            "position": {"type": "discrete", "n": 2, "start": 0},
            "arm": {"type": "multi_binary", "shape": [3]}}}));
        let Space::Dict { spaces } = &s else {
            panic!("not a dict: {s:?}")
        };
        assert_eq!(
            spaces.keys().collect::<Vec<_>>(),
            ["velocity", "position", "arm"]
        );
        assert_eq!(s.flat_dim(), 9);
        assert_eq!(s.shape(), None);
    }

    #[test]
    fn tuple_nests() {
        let s = round_trip(json!({"type": "tuple", "spaces": [
            {"type": "discrete", "n": 2, "start": 1},
            {"type": "tuple", "spaces": [cart_pole_box()]}]}));
        assert_eq!(s.flat_dim(), 6);
    }

    #[test]
    fn unknown_space_type_is_an_error() {
        assert!(serde_json::from_value::<Space>(json!({"type": "graph", "n": 2})).is_err());
    }

    #[test]
    fn batch_follows_gymnasium() {
        let d = Space::Discrete { n: 4, start: 1 }.batch(3).unwrap();
        let Space::MultiDiscrete { nvec, start, dtype } = &d else {
            panic!("{d:?}")
        };
        assert_eq!(
            (nvec.to_i64(), start.to_i64(), *dtype),
            (vec![4; 3], vec![1; 3], DType::Int64)
        );

        let b: Space = serde_json::from_value(cart_pole_box()).unwrap();
        let bb = b.batch(2).unwrap();
        assert_eq!(bb.shape(), Some(&[2usize, 4] as &[usize]));
        assert_eq!(bb.bounds_f32().unwrap().0[4], -4.8);

        let md: Space = serde_json::from_value(json!({"type": "multi_discrete",
            "nvec": {"dtype": "int32", "shape": [2], "data": [3, 5]},
            "start": {"dtype": "int32", "shape": [2], "data": [0, -2]}, "dtype": "int32"}))
        .unwrap();
        let mdb = md.batch(2).unwrap();
        let Space::Box { dtype, high, .. } = &mdb else {
            panic!("{mdb:?}")
        };
        assert_eq!((*dtype, high.to_i64()), (DType::Int32, vec![2, 2, 2, 2]));

        let mb = Space::MultiBinary { shape: vec![3] }.batch(2).unwrap();
        let Space::Box { dtype, shape, .. } = &mb else {
            panic!("{mb:?}")
        };
        assert_eq!((*dtype, shape.as_slice()), (DType::Int8, &[2usize, 3][..]));
    }
}
