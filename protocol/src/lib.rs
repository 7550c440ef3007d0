//! The Rust side of the env-server wire protocol (`PROTOCOL.md` beside this
//! crate): typed bodies, tensors, spaces and values, an async [`Client`], and
//! [`local::LocalServer`] to run the Python server as a child process.

mod client;
mod error;
mod float;
#[cfg(unix)]
pub mod local;
mod proxy;
mod space;
mod tensor;
pub mod types;
mod value;

pub use client::{Client, ClientBuilder, Retry};
pub use error::{Error, Problem, ProblemCode, Result};
pub use float::{parse_non_finite, Lenient};
pub use half::f16;
pub use proxy::{is_loopback, proxy_for};
pub use reqwest::Url;
pub use space::Space;
pub use tensor::{numel, DType, Element, Encoded, Tensor, MAX_JSON_ELEMENTS};
pub use types::*;
pub use value::Value;
