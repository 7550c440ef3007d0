//! Values written with an instance's `tensor_encoding`.

use serde::ser::{SerializeMap, SerializeSeq};
use serde::{Serialize, Serializer};

use protocol::types::TensorEncoding;
use protocol::Encoded;
use protocol::Value;

pub(crate) struct EncodedValue<'a>(pub &'a Value, pub TensorEncoding);

impl Serialize for EncodedValue<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let EncodedValue(value, encoding) = *self;
        match value {
            Value::Int(i) => s.serialize_i64(*i),
            Value::Tensor(t) => Encoded(t, encoding).serialize(s),
            Value::Dict(entries) => {
                let mut map = s.serialize_map(Some(entries.len()))?;
                for (k, v) in entries {
                    map.serialize_entry(k, &EncodedValue(v, encoding))?;
                }
                map.end()
            }
            Value::Tuple(items) => {
                let mut seq = s.serialize_seq(Some(items.len()))?;
                for v in items {
                    seq.serialize_element(&EncodedValue(v, encoding))?;
                }
                seq.end()
            }
        }
    }
}
