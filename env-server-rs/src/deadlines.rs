//! A connection's two deadlines, kept apart (hyper's one header timeout runs
//! from the last answer, so it is the keep-alive timeout too): a request head
//! must be whole within `header` of its first byte (of the connection, for the
//! first), and a connection idle between requests is closed after
//! `keep_alive`. The socket and the service mark the phases (an atomic
//! store); one timer per connection looks at them.

use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::task::{ready, Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpStream;
use tokio::time::{Instant, Sleep};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Phase {
    /// Between an answer and the next request's first byte.
    Idle = 0,
    /// A request's first bytes came (or, for the first, the connection);
    /// its head is not whole yet.
    Head = 1,
    /// A request is being served (its body has a deadline of its own).
    Busy = 2,
}

/// The phase and the millisecond it began, in one word.
pub(crate) struct Activity {
    base: Instant,
    state: AtomicU64,
}

impl Activity {
    /// The first request's head is timed from the connection.
    pub fn new() -> Self {
        Activity {
            base: Instant::now(),
            state: AtomicU64::new(Phase::Head as u64),
        }
    }

    fn set(&self, phase: Phase, ms: u64) {
        self.state.store(ms << 2 | phase as u64, Ordering::Relaxed);
    }

    fn stamp(&self, phase: Phase) {
        self.set(phase, self.base.elapsed().as_millis() as u64);
    }

    fn get(&self) -> (Phase, u64) {
        let state = self.state.load(Ordering::Relaxed);
        let phase = match state & 3 {
            0 => Phase::Idle,
            1 => Phase::Head,
            _ => Phase::Busy,
        };
        (phase, state >> 2)
    }

    pub fn phase(&self) -> Phase {
        self.get().0
    }

    /// No deadline while busy: no clock read either.
    pub fn busy(&self) {
        self.set(Phase::Busy, 0);
    }

    pub fn idle(&self) {
        self.stamp(Phase::Idle);
    }

    fn bytes_arrived(&self) {
        if self.get().0 == Phase::Idle {
            self.stamp(Phase::Head);
        }
    }
}

/// Zero: no deadline.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Deadlines {
    pub header: Duration,
    pub keep_alive: Duration,
}

/// Completes with the phase (`Head` or `Idle`) that outlived its deadline.
/// Its timer is never moved by a request: it fires at least once a period
/// (the shorter deadline) and then at the current phase's deadline if that
/// is nearer, so each deadline is met on time however the phases changed.
pub(crate) struct Expiry {
    deadlines: Deadlines,
    activity: Arc<Activity>,
    /// `None`: no deadlines at all.
    period: Option<Duration>,
    sleep: Pin<Box<Sleep>>,
}

impl Expiry {
    pub fn new(deadlines: Deadlines, activity: Arc<Activity>) -> Self {
        let period = [deadlines.header, deadlines.keep_alive]
            .into_iter()
            .filter(|d| !d.is_zero())
            .min();
        let first = activity.base + period.unwrap_or_default();
        Expiry {
            deadlines,
            activity,
            period,
            sleep: Box::pin(tokio::time::sleep_until(first)),
        }
    }
}

impl Future for Expiry {
    type Output = Phase;

    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Phase> {
        let this = &mut *self;
        let Some(period) = this.period else {
            return Poll::Pending;
        };
        loop {
            ready!(this.sleep.as_mut().poll(cx));
            let (phase, since) = this.activity.get();
            let limit = match phase {
                Phase::Idle => this.deadlines.keep_alive,
                Phase::Head => this.deadlines.header,
                Phase::Busy => Duration::ZERO,
            };
            let now = Instant::now();
            let mut next = now + period;
            if !limit.is_zero() {
                let deadline = this.activity.base + Duration::from_millis(since) + limit;
                if deadline <= now {
                    return Poll::Ready(phase);
                }
                next = next.min(deadline);
            }
            this.sleep.as_mut().reset(next);
        }
    }
}

/// The socket, marking a request's first bytes.
pub(crate) struct Watched {
    pub tcp: TcpStream,
    pub activity: Arc<Activity>,
}

impl AsyncRead for Watched {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let polled = Pin::new(&mut this.tcp).poll_read(cx, buf);
        if buf.filled().len() > before {
            this.activity.bytes_arrived();
        }
        polled
    }
}

impl AsyncWrite for Watched {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().tcp).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.get_mut().tcp).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.tcp.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().tcp).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().tcp).poll_shutdown(cx)
    }
}
