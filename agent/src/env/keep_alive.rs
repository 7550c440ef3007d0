//! When an instance the server reaps when idle needs a touch.

use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The last use of some instances, against the server's idle timeout.
pub(super) struct Idle {
    /// The server closes an instance unused this long (none: never).
    timeout: Option<Duration>,
    last_used: Mutex<Instant>,
}

impl Idle {
    /// The shortest of the instances' `idle_timeout_s` (0: none).
    pub(super) fn new(timeouts_s: impl IntoIterator<Item = f64>) -> Idle {
        let shortest = timeouts_s.into_iter().filter(|&t| t > 0.0).reduce(f64::min);
        Idle {
            timeout: shortest.map(Duration::from_secs_f64),
            last_used: Mutex::new(Instant::now()),
        }
    }

    pub(super) fn used(&self) {
        *self.last_used.lock().unwrap() = Instant::now();
    }

    /// Half the timeout has passed unused: touch it now, so that two uses
    /// far apart (the evaluation env of a slow run) still find it.
    pub(super) fn due(&self) -> bool {
        self.timeout
            .is_some_and(|t| self.last_used.lock().unwrap().elapsed() >= t / 2)
    }
}
