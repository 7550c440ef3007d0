//! The env connection: a local env-server started for the run (or the
//! `--env-url` servers), one vector instance of the K actor copies spread
//! over the servers, and a single instance for evaluation.
//!
//! One file per job, so each can be read without the others:
//! - `servers`: starting the local server or connecting to the given ones
//!   (token, protocol version), and the signals that end a run (which stop
//!   the local server);
//! - `replicas`: one server per address of a name (a scaled service);
//! - `shape`: the env's observation widths and action space ([`EnvShape`]);
//! - `vector`: the K actors ([`VecEnv`]), sharded over the servers;
//! - `single`: the evaluation env ([`SingleEnv`]);
//! - `decode`: the server's observation values as f32 and image rows;
//! - `failover`: what counts as a lost server, the backoff, and making a
//!   lost instance again on a live server.

mod decode;
mod failover;
mod replicas;
mod servers;
mod shape;
mod single;
mod vector;

pub use decode::{rows, Observations};
pub use failover::{Backoff, Failover, GaveUp, Loss, Role, ServerEvent};
pub use servers::{shutdown_signal, Remote, Servers};
pub use shape::{ActionSpace, EnvShape};
pub use single::{SingleEnv, SingleStep};
pub use vector::{VecEnv, VecStep};
