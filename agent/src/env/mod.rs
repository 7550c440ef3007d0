//! The env connection: a local env-server started for the run (or the
//! `--env-url` servers), and vector instances spread over the servers: the
//! K actor copies, and the evaluation's copies.
//!
//! One file per job, so each can be read without the others:
//! - `servers`: starting the local server or connecting to the given ones
//!   (token, protocol version), and the signals that end a run (which stop
//!   the local server);
//! - `replicas`: one server per address of a name (a scaled service);
//! - `shape`: the env's observation widths and action space ([`EnvShape`]);
//! - `vector`: K copies ([`VecEnv`]), sharded over the servers;
//! - `keep_alive`: when an instance the server reaps when idle needs a touch;
//! - `decode`: the server's observation values as f32 and image rows;
//! - `failover`: what counts as a lost server, the backoff, and making a
//!   lost instance again on a live server.

mod decode;
mod failover;
mod keep_alive;
mod replicas;
mod servers;
mod shape;
mod vector;

pub use decode::{rows, Observations};
pub use failover::{Backoff, Failover, GaveUp, Loss, Role, ServerEvent};
pub use servers::{shutdown_signal, Remote, Servers};
pub use shape::{ActionSpace, EnvShape};
pub use vector::{VecEnv, VecStep};
