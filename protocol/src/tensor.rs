//! Tensors as PROTOCOL.md encodes them: `dtype`, `shape` and either `data`
//! (JSON numbers, with `"inf"`/`"-inf"`/`"nan"` strings) or `b64` (raw
//! little-endian bytes). Both forms decode into the same raw bytes, so the
//! typed conversions are one pass over memory whatever the wire form was.

use std::fmt;

use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine as _;
use half::f16;
use serde::de::{self, IgnoredAny, MapAccess, Visitor};
use serde::ser::{SerializeMap, SerializeSeq};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{Error, Result};
use crate::types::TensorEncoding;

/// The largest tensor written with `data`; larger ones go as `b64` (the server's rule).
pub const MAX_JSON_ELEMENTS: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    Bool,
    Int8,
    Int16,
    Int32,
    Int64,
    Uint8,
    Uint16,
    Uint32,
    Uint64,
    Float16,
    Float32,
    Float64,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::Bool | DType::Int8 | DType::Uint8 => 1,
            DType::Int16 | DType::Uint16 | DType::Float16 => 2,
            DType::Int32 | DType::Uint32 | DType::Float32 => 4,
            DType::Int64 | DType::Uint64 | DType::Float64 => 8,
        }
    }

    pub fn is_float(self) -> bool {
        matches!(self, DType::Float16 | DType::Float32 | DType::Float64)
    }
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.serialize(f)
    }
}

/// A dense row-major array; the elements are kept as little-endian bytes.
#[derive(Clone, PartialEq)]
pub struct Tensor {
    dtype: DType,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

/// Rust element types a tensor can be built from.
pub trait Element: Copy {
    const DTYPE: DType;
    fn write_le(self, out: &mut Vec<u8>);
}

macro_rules! element {
    ($($t:ty => $dtype:ident),*) => {$(
        impl Element for $t {
            const DTYPE: DType = DType::$dtype;
            fn write_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
element!(i8 => Int8, i16 => Int16, i32 => Int32, i64 => Int64, u8 => Uint8, u16 => Uint16,
         u32 => Uint32, u64 => Uint64, f16 => Float16, f32 => Float32, f64 => Float64);

impl Element for bool {
    const DTYPE: DType = DType::Bool;
    fn write_le(self, out: &mut Vec<u8>) {
        out.push(self as u8);
    }
}

/// Number of elements of a shape (1 for a scalar).
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

fn le<const N: usize>(bytes: &[u8]) -> impl Iterator<Item = [u8; N]> + '_ {
    bytes
        .chunks_exact(N)
        .map(|c| c.try_into().expect("chunk of N bytes"))
}

/// Every element cast with `as` (numpy's `astype` for the usual cases).
macro_rules! cast_all {
    ($tensor:expr, $t:ty) => {{
        let b = &$tensor.bytes[..];
        match $tensor.dtype {
            DType::Bool | DType::Uint8 => b.iter().map(|&x| x as $t).collect(),
            DType::Int8 => b.iter().map(|&x| x as i8 as $t).collect(),
            DType::Int16 => le::<2>(b).map(|c| i16::from_le_bytes(c) as $t).collect(),
            DType::Uint16 => le::<2>(b).map(|c| u16::from_le_bytes(c) as $t).collect(),
            DType::Float16 => le::<2>(b)
                .map(|c| f16::from_le_bytes(c).to_f32() as $t)
                .collect(),
            DType::Int32 => le::<4>(b).map(|c| i32::from_le_bytes(c) as $t).collect(),
            DType::Uint32 => le::<4>(b).map(|c| u32::from_le_bytes(c) as $t).collect(),
            DType::Float32 => le::<4>(b).map(|c| f32::from_le_bytes(c) as $t).collect(),
            DType::Int64 => le::<8>(b).map(|c| i64::from_le_bytes(c) as $t).collect(),
            DType::Uint64 => le::<8>(b).map(|c| u64::from_le_bytes(c) as $t).collect(),
            DType::Float64 => le::<8>(b).map(|c| f64::from_le_bytes(c) as $t).collect(),
        }
    }};
}

impl Tensor {
    /// A tensor from raw little-endian bytes; their length must match the shape.
    pub fn new(dtype: DType, shape: Vec<usize>, bytes: Vec<u8>) -> Result<Self> {
        let expected = numel(&shape) * dtype.size();
        if bytes.len() != expected {
            return Err(Error::decode(format!(
                "{dtype} tensor of shape {shape:?} needs {expected} bytes, got {}",
                bytes.len()
            )));
        }
        Ok(Tensor {
            dtype,
            shape,
            bytes,
        })
    }

    /// A tensor of `T`'s dtype from row-major elements.
    pub fn from_slice<T: Element>(shape: &[usize], data: &[T]) -> Result<Self> {
        if data.len() != numel(shape) {
            return Err(Error::decode(format!(
                "shape {shape:?} needs {} elements, got {}",
                numel(shape),
                data.len()
            )));
        }
        let mut bytes = Vec::with_capacity(data.len() * T::DTYPE.size());
        data.iter().for_each(|x| x.write_le(&mut bytes));
        Ok(Tensor {
            dtype: T::DTYPE,
            shape: shape.to_vec(),
            bytes,
        })
    }

    /// A 0-d tensor.
    pub fn scalar<T: Element>(value: T) -> Self {
        let mut bytes = Vec::with_capacity(T::DTYPE.size());
        value.write_le(&mut bytes);
        Tensor {
            dtype: T::DTYPE,
            shape: Vec::new(),
            bytes,
        }
    }

    pub fn dtype(&self) -> DType {
        self.dtype
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.bytes.len() / self.dtype.size()
    }

    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// The raw little-endian bytes in C order.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }

    pub fn to_f32(&self) -> Vec<f32> {
        cast_all!(self, f32)
    }

    pub fn to_f64(&self) -> Vec<f64> {
        cast_all!(self, f64)
    }

    pub fn to_i64(&self) -> Vec<i64> {
        cast_all!(self, i64)
    }

    /// Pixels: a copy of the bytes for `uint8`/`bool`, a saturating cast otherwise.
    pub fn to_u8(&self) -> Vec<u8> {
        match self.dtype {
            DType::Uint8 | DType::Bool => self.bytes.clone(),
            _ => cast_all!(self, u8),
        }
    }

    pub fn to_bool(&self) -> Vec<bool> {
        self.to_f64().into_iter().map(|x| x != 0.0).collect()
    }

    /// `n` copies stacked on a new leading axis (numpy's `tile` into `[n, *shape]`).
    pub fn tile(&self, n: usize) -> Tensor {
        let mut shape = Vec::with_capacity(self.shape.len() + 1);
        shape.push(n);
        shape.extend_from_slice(&self.shape);
        Tensor {
            dtype: self.dtype,
            shape,
            bytes: self.bytes.repeat(n),
        }
    }

    /// Tensors of one dtype and shape stacked on a new leading axis (`np.stack`).
    pub fn stack(items: &[Tensor]) -> Result<Tensor> {
        let first = items
            .first()
            .ok_or_else(|| Error::decode("stack of no tensors"))?;
        if let Some(odd) = items
            .iter()
            .find(|t| t.dtype != first.dtype || t.shape != first.shape)
        {
            return Err(Error::decode(format!(
                "stack of {} {:?} and {} {:?}",
                first.dtype, first.shape, odd.dtype, odd.shape
            )));
        }
        let mut shape = Vec::with_capacity(first.shape.len() + 1);
        shape.push(items.len());
        shape.extend_from_slice(&first.shape);
        Ok(Tensor {
            dtype: first.dtype,
            shape,
            bytes: items.iter().flat_map(|t| t.bytes.iter().copied()).collect(),
        })
    }

    /// Row `i` along the leading axis (`t[i]`); `None` for a scalar or past the end.
    pub fn row(&self, i: usize) -> Option<Tensor> {
        let (&n, rest) = self.shape.split_first()?;
        if i >= n {
            return None;
        }
        let width = numel(rest) * self.dtype.size();
        Some(Tensor {
            dtype: self.dtype,
            shape: rest.to_vec(),
            bytes: self.bytes[i * width..(i + 1) * width].to_vec(),
        })
    }

    /// A tensor of a float dtype from `f64`s (cast as numpy's `astype`).
    pub fn from_f64_as(dtype: DType, shape: &[usize], data: &[f64]) -> Result<Self> {
        let nums: Vec<Num> = data.iter().map(|&x| Num::Float(x)).collect();
        Self::from_nums(dtype, shape.to_vec(), &nums)
    }

    /// A tensor of any dtype from integers, range-checked.
    pub fn from_i64_as(dtype: DType, shape: &[usize], data: &[i64]) -> Result<Self> {
        let nums: Vec<Num> = data.iter().map(|&x| Num::Int(x)).collect();
        Self::from_nums(dtype, shape.to_vec(), &nums)
    }

    fn from_nums(dtype: DType, shape: Vec<usize>, nums: &[Num]) -> Result<Self> {
        if nums.len() != numel(&shape) {
            return Err(Error::decode(format!(
                "shape {shape:?} needs {} elements, `data` has {}",
                numel(&shape),
                nums.len()
            )));
        }
        let mut bytes = Vec::with_capacity(nums.len() * dtype.size());
        for &num in nums {
            num.write_as(dtype, &mut bytes)?;
        }
        Ok(Tensor {
            dtype,
            shape,
            bytes,
        })
    }
}

impl fmt::Debug for Tensor {
    /// Dtype, shape and the first few elements: pixel frames stay readable.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const SHOWN: usize = 8;
        let head = Tensor {
            dtype: self.dtype,
            shape: vec![self.len().min(SHOWN)],
            bytes: self.bytes[..self.len().min(SHOWN) * self.dtype.size()].to_vec(),
        };
        let more = if self.len() > SHOWN { ", .." } else { "" };
        write!(
            f,
            "Tensor({} {:?} {:?}{more})",
            self.dtype,
            self.shape,
            head.to_f64()
        )
    }
}

/// One element of a `data` list before the dtype says what it is.
#[derive(Debug, Clone, Copy)]
enum Num {
    Bool(bool),
    Int(i64),
    UInt(u64),
    Float(f64),
}

impl Num {
    fn write_as(self, dtype: DType, out: &mut Vec<u8>) -> Result<()> {
        fn int<T: TryFrom<i64> + TryFrom<u64> + Element>(
            num: Num,
            out: &mut Vec<u8>,
        ) -> Result<()> {
            let value = match num {
                Num::Int(i) => T::try_from(i).ok(),
                Num::UInt(u) => T::try_from(u).ok(),
                Num::Bool(_) | Num::Float(_) => None,
            };
            let value = value
                .ok_or_else(|| Error::decode(format!("{num:?} is not a valid {}", T::DTYPE)))?;
            value.write_le(out);
            Ok(())
        }
        let float = match self {
            Num::Int(i) => i as f64,
            Num::UInt(u) => u as f64,
            Num::Float(x) => x,
            Num::Bool(b) if dtype == DType::Bool => {
                out.push(b as u8);
                return Ok(());
            }
            Num::Bool(_) => return Err(Error::decode(format!("a boolean in a {dtype} tensor"))),
        };
        match dtype {
            DType::Bool => return Err(Error::decode(format!("{self:?} in a bool tensor"))),
            DType::Int8 => int::<i8>(self, out)?,
            DType::Int16 => int::<i16>(self, out)?,
            DType::Int32 => int::<i32>(self, out)?,
            DType::Int64 => int::<i64>(self, out)?,
            DType::Uint8 => int::<u8>(self, out)?,
            DType::Uint16 => int::<u16>(self, out)?,
            DType::Uint32 => int::<u32>(self, out)?,
            DType::Uint64 => int::<u64>(self, out)?,
            DType::Float16 => f16::from_f64(float).write_le(out),
            DType::Float32 => (float as f32).write_le(out),
            DType::Float64 => float.write_le(out),
        }
        Ok(())
    }
}

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct NumVisitor;
        impl Visitor<'_> for NumVisitor {
            type Value = Num;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number, a boolean, or \"inf\", \"-inf\", \"nan\"")
            }
            fn visit_bool<E>(self, v: bool) -> Result<Num, E> {
                Ok(Num::Bool(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Num, E> {
                Ok(Num::Int(v))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Num, E> {
                Ok(i64::try_from(v).map_or(Num::UInt(v), Num::Int))
            }
            fn visit_f64<E>(self, v: f64) -> Result<Num, E> {
                Ok(Num::Float(v))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Num, E> {
                crate::float::parse_non_finite(v)
                    .map(Num::Float)
                    .ok_or_else(|| E::invalid_value(de::Unexpected::Str(v), &self))
            }
        }
        d.deserialize_any(NumVisitor)
    }
}

/// The elements as a JSON list, non-finite floats as strings.
struct Data<'a>(&'a Tensor);

impl Serialize for Data<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let t = self.0;
        let mut seq = s.serialize_seq(Some(t.len()))?;
        match t.dtype {
            DType::Bool => {
                for &b in &t.bytes {
                    seq.serialize_element(&(b != 0))?;
                }
            }
            DType::Float16 | DType::Float32 => {
                for x in t.to_f32() {
                    // Through `f32`, so 4.8 stays `4.8` and not 4.800000190734863.
                    if x.is_finite() {
                        seq.serialize_element(&x)?;
                    } else {
                        seq.serialize_element(&crate::float::Lenient(x as f64))?;
                    }
                }
            }
            DType::Float64 => {
                for x in t.to_f64() {
                    seq.serialize_element(&crate::float::Lenient(x))?;
                }
            }
            DType::Uint64 => {
                for c in le::<8>(&t.bytes) {
                    seq.serialize_element(&u64::from_le_bytes(c))?;
                }
            }
            _ => {
                for x in t.to_i64() {
                    seq.serialize_element(&x)?;
                }
            }
        }
        seq.end()
    }
}

impl Serialize for Tensor {
    /// `data` for small tensors, `b64` for large ones, like the server.
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        Encoded(self, TensorEncoding::Auto).serialize(s)
    }
}

/// A tensor written in the given form (`CreateInstance.tensor_encoding`).
#[derive(Debug, Clone, Copy)]
pub struct Encoded<'a>(pub &'a Tensor, pub TensorEncoding);

impl Serialize for Encoded<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let Encoded(t, encoding) = *self;
        let mut map = s.serialize_map(Some(3))?;
        map.serialize_entry("dtype", &t.dtype)?;
        map.serialize_entry("shape", &t.shape)?;
        let inline = match encoding {
            TensorEncoding::Auto => t.len() <= MAX_JSON_ELEMENTS,
            TensorEncoding::Json => true,
            TensorEncoding::Base64 => false,
        };
        if inline {
            map.serialize_entry("data", &Data(t))?;
        } else {
            map.serialize_entry("b64", &BASE64.encode(&t.bytes))?;
        }
        map.end()
    }
}

/// A `b64` member, decoded as it is read (no intermediate `String`).
struct B64(Vec<u8>);

impl<'de> Deserialize<'de> for B64 {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct B64Visitor;
        impl Visitor<'_> for B64Visitor {
            type Value = B64;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a standard base64 string")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<B64, E> {
                BASE64
                    .decode(v)
                    .map(B64)
                    .map_err(|e| E::custom(format!("bad b64: {e}")))
            }
        }
        d.deserialize_str(B64Visitor)
    }
}

impl<'de> Deserialize<'de> for Tensor {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(field_identifier, rename_all = "lowercase")]
        enum Field {
            Dtype,
            Shape,
            Data,
            B64,
            #[serde(other)]
            Other,
        }

        struct TensorVisitor;
        impl<'de> Visitor<'de> for TensorVisitor {
            type Value = Tensor;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a tensor object with dtype, shape and data or b64")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Tensor, A::Error> {
                let (mut dtype, mut shape, mut data, mut b64) = (None, None, None, None);
                while let Some(field) = map.next_key()? {
                    match field {
                        Field::Dtype => dtype = Some(map.next_value::<DType>()?),
                        Field::Shape => shape = Some(map.next_value::<Vec<usize>>()?),
                        Field::Data => data = Some(map.next_value::<Vec<Num>>()?),
                        Field::B64 => b64 = Some(map.next_value::<B64>()?),
                        Field::Other => {
                            map.next_value::<IgnoredAny>()?;
                        }
                    }
                }
                let dtype = dtype.ok_or_else(|| de::Error::missing_field("dtype"))?;
                let shape = shape.ok_or_else(|| de::Error::missing_field("shape"))?;
                let tensor = match (data, b64) {
                    (Some(nums), None) => Tensor::from_nums(dtype, shape, &nums),
                    (None, Some(B64(bytes))) => Tensor::new(dtype, shape, bytes),
                    _ => {
                        return Err(de::Error::custom(
                            "a tensor needs exactly one of `data` and `b64`",
                        ))
                    }
                };
                tensor.map_err(de::Error::custom)
            }
        }
        d.deserialize_map(TensorVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn decode(v: serde_json::Value) -> Result<Tensor, serde_json::Error> {
        serde_json::from_value(v)
    }

    #[test]
    fn data_form_with_non_finite_strings() {
        let t = decode(json!({"dtype": "float32", "shape": [4], "data": [0.01, -0.2, "inf", 0.0]}))
            .unwrap();
        assert_eq!(t.dtype(), DType::Float32);
        assert_eq!(t.shape(), &[4]);
        assert_eq!(t.to_f32(), vec![0.01, -0.2, f32::INFINITY, 0.0]);
        let t =
            decode(json!({"dtype": "float64", "shape": [3], "data": ["-inf", "nan", 1]})).unwrap();
        let v = t.to_f64();
        assert_eq!(v[0], f64::NEG_INFINITY);
        assert!(v[1].is_nan());
        assert_eq!(v[2], 1.0);
    }

    #[test]
    fn b64_form_is_raw_little_endian() {
        // 1.0f32 = 00 00 80 3f, -2.0f32 = 00 00 00 c0
        let b64 = BASE64.encode([0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0xc0]);
        let t = decode(json!({"shape": [2, 1], "b64": b64, "dtype": "float32"})).unwrap();
        assert_eq!(t.shape(), &[2, 1]);
        assert_eq!(t.to_f32(), vec![1.0, -2.0]);
        let pixels =
            decode(json!({"dtype": "uint8", "shape": [1, 2, 3], "b64": "AAEC/f7/"})).unwrap();
        assert_eq!(pixels.to_u8(), vec![0, 1, 2, 253, 254, 255]);
        let bools = decode(json!({"dtype": "bool", "shape": [3], "b64": "AQAB"})).unwrap();
        assert_eq!(bools.to_bool(), vec![true, false, true]);
    }

    #[test]
    fn every_dtype_decodes_from_data() {
        let cases = [
            ("bool", json!([true, false]), vec![1.0, 0.0]),
            ("int8", json!([-128, 127]), vec![-128.0, 127.0]),
            ("int16", json!([-300, 300]), vec![-300.0, 300.0]),
            ("int32", json!([-70000, 70000]), vec![-70000.0, 70000.0]),
            (
                "int64",
                json!([-5, 1_i64 << 40]),
                vec![-5.0, (1_i64 << 40) as f64],
            ),
            ("uint8", json!([0, 255]), vec![0.0, 255.0]),
            ("uint16", json!([0, 65535]), vec![0.0, 65535.0]),
            ("uint32", json!([0, 4_000_000_000_u32]), vec![0.0, 4e9]),
            ("uint64", json!([0, u64::MAX]), vec![0.0, u64::MAX as f64]),
            (
                "float16",
                json!([0.5, "-inf"]),
                vec![0.5, f64::NEG_INFINITY],
            ),
            ("float32", json!([0.25, 3]), vec![0.25, 3.0]),
            ("float64", json!([1e300, -0.125]), vec![1e300, -0.125]),
        ];
        for (dtype, data, expected) in cases {
            let t = decode(json!({"dtype": dtype, "shape": [2], "data": data})).unwrap();
            assert_eq!(t.dtype().to_string(), dtype);
            assert_eq!(t.to_f64(), expected, "{dtype}");
            assert_eq!(t.bytes().len(), 2 * t.dtype().size());
        }
    }

    #[test]
    fn scalar_and_empty_shapes() {
        let t = decode(json!({"dtype": "int64", "shape": [], "data": [3]})).unwrap();
        assert_eq!(t.shape(), &[] as &[usize]);
        assert_eq!(t.to_i64(), vec![3]);
        let t = decode(json!({"dtype": "float32", "shape": [0, 4], "b64": ""})).unwrap();
        assert!(t.is_empty());
    }

    #[test]
    fn malformed_tensors_are_rejected() {
        let bad = [
            json!({"dtype": "float32", "shape": [3], "data": [1, 2]}),
            json!({"dtype": "float32", "shape": [1], "b64": "AAAA"}),
            json!({"dtype": "float32", "shape": [1], "data": [1], "b64": "AACAPw=="}),
            json!({"dtype": "float32", "shape": [1]}),
            json!({"dtype": "uint8", "shape": [1], "data": [256]}),
            json!({"dtype": "int32", "shape": [1], "data": [1.5]}),
            json!({"dtype": "int32", "shape": [1], "data": ["inf"]}),
            json!({"dtype": "float32", "shape": [1], "data": ["infinity"]}),
            json!({"dtype": "bool", "shape": [1], "data": [1]}),
            json!({"dtype": "complex64", "shape": [1], "data": [1]}),
            json!({"dtype": "uint8", "shape": [2], "b64": "not base64!"}),
        ];
        for v in bad {
            assert!(decode(v.clone()).is_err(), "accepted {v}");
        }
    }

    #[test]
    fn small_tensors_encode_as_data_large_as_b64() {
        let small = Tensor::from_slice(&[3], &[1.5f32, f32::NEG_INFINITY, f32::NAN]).unwrap();
        assert_eq!(
            serde_json::to_value(&small).unwrap(),
            json!({"dtype": "float32", "shape": [3], "data": [1.5, "-inf", "nan"]})
        );
        let large = Tensor::from_slice(&[33], &[7u8; 33]).unwrap();
        let v = serde_json::to_value(&large).unwrap();
        assert_eq!(v["b64"], json!(BASE64.encode([7u8; 33])));
        assert!(v.get("data").is_none());
        for t in [
            small,
            large,
            Tensor::scalar(true),
            Tensor::from_slice(&[2], &[u64::MAX, 0]).unwrap(),
        ] {
            let back = decode(serde_json::to_value(&t).unwrap()).unwrap();
            assert_eq!(back.bytes(), t.bytes());
            assert_eq!((back.dtype(), back.shape()), (t.dtype(), t.shape()));
        }
    }

    #[test]
    fn casts_follow_astype() {
        let t = Tensor::from_slice(&[3], &[-1.7f64, 300.0, 2.2]).unwrap();
        assert_eq!(t.to_i64(), vec![-1, 300, 2]);
        assert_eq!(t.to_u8(), vec![0, 255, 2]);
        assert_eq!(t.tile(2).shape(), &[2, 3]);
        assert_eq!(t.tile(2).to_f64()[3..], [-1.7, 300.0, 2.2]);
        assert!(Tensor::from_slice(&[2, 2], &[1i64, 2, 3]).is_err());
    }
}
