//! The accept loop: each connection served by hyper's HTTP/1.1, each request
//! checked by auth.rs then routed, under the
//! deadlines of deadlines.rs (hyper's own header timeout is off), at most
//! `max_connections` at once (one more is answered `too_many_connections`
//! and closed), until the shutdown signal; then open requests finish and
//! idle connections close.

use std::convert::Infallible;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use axum::response::IntoResponse as _;
use axum::Router;
use hyper::body::Incoming;
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulConnection;
use tokio::io::AsyncWriteExt as _;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tower_service::Service as _;

use super::auth::Access;
use super::deadlines::{Activity, Deadlines, Expiry, Phase, Watched};
use super::problem::ApiProblem;
use protocol::ProblemCode;

/// How long open requests may take to finish after the shutdown signal (the
/// Python server's default `--shutdown-timeout`).
const SHUTDOWN_GRACE: Duration = Duration::from_secs(10);

/// The most bytes of a request head (PROTOCOL.md): hyper's read buffer, which
/// a head must fit whole (its default, about 400 KiB, let larger ones in).
const MAX_HEAD_BYTES: usize = 64 * 1024;

/// Below the open-file limit, with room for the listener and env files: a
/// server out of descriptors cannot even accept a connection to refuse it
/// (the Python server's rule, env_server/config.py).
pub fn default_max_connections() -> usize {
    #[cfg(unix)]
    {
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit only writes the struct it is given.
        let read = unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } == 0;
        if read && limit.rlim_cur != libc::RLIM_INFINITY {
            let soft = usize::try_from(limit.rlim_cur).unwrap_or(usize::MAX);
            return soft.saturating_sub((soft / 4).max(64)).clamp(16, 4096);
        }
    }
    4096
}

pub(crate) async fn serve(
    listener: TcpListener,
    router: Router,
    access: Arc<Access>,
    deadlines: Deadlines,
    max_connections: usize,
    shutdown: impl Future<Output = ()>,
) {
    let refusal: Arc<[u8]> = too_many_connections(max_connections).into();
    let mut http = http1::Builder::new();
    http.timer(TokioTimer::new())
        .header_read_timeout(None)
        .max_buf_size(MAX_HEAD_BYTES);
    // Each connection holds a receiver: their count is the open connections,
    // and the value turns true on the shutdown signal.
    let (open, _) = watch::channel(false);
    tokio::pin!(shutdown);
    loop {
        let tcp = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((tcp, _)) => tcp,
                Err(e) => {
                    // Out of descriptors, say: wait for some to close.
                    tracing::warn!("accepting a connection: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    continue;
                }
            },
            () = &mut shutdown => break,
        };
        if open.receiver_count() >= max_connections {
            tokio::spawn(refuse(tcp, refusal.clone()));
            continue;
        }
        // Answers go out at once: a step's answer is one small write, and
        // Nagle's algorithm would hold it for the client's delayed ACK.
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::warn!("TCP_NODELAY: {e}");
        }
        let activity = Arc::new(Activity::new());
        let io = Watched {
            tcp,
            activity: activity.clone(),
        };
        let service = {
            let activity = activity.clone();
            let router = router.clone();
            let access = access.clone();
            hyper::service::service_fn(move |request: hyper::Request<Incoming>| {
                activity.busy();
                let answered = activity.clone();
                let call = access
                    .check(&request)
                    .map(|()| router.clone().call(request));
                async move {
                    let response = match call {
                        Ok(call) => call.await?,
                        Err(problem) => problem.into_response(),
                    };
                    answered.idle();
                    Ok::<_, Infallible>(response)
                }
            })
        };
        let connection = http.serve_connection(TokioIo::new(io), service);
        tokio::spawn(watch_over(
            connection,
            activity,
            deadlines,
            open.subscribe(),
        ));
    }
    drop(listener);
    open.send_replace(true);
    if tokio::time::timeout(SHUTDOWN_GRACE, open.closed())
        .await
        .is_err()
    {
        tracing::warn!(
            "connections still open {} s after the shutdown signal: dropped",
            SHUTDOWN_GRACE.as_secs()
        );
    }
}

/// Serves one connection until it ends, a deadline passes or the shutdown
/// signal: a slow head is dropped, an idle connection closed once its
/// answer in flight (if any) is sent; so is each connection on the signal,
/// but one whose head is still coming, dropped.
async fn watch_over<C>(
    connection: C,
    activity: Arc<Activity>,
    deadlines: Deadlines,
    mut closing: watch::Receiver<bool>,
) where
    C: GracefulConnection,
    C::Error: std::fmt::Display,
{
    tokio::pin!(connection);
    let mut expiry = Expiry::new(deadlines, activity.clone());
    let mut winding_down = false;
    loop {
        tokio::select! {
            done = connection.as_mut() => {
                if let Err(e) = done {
                    tracing::debug!("connection closed: {e}");
                }
                return;
            }
            phase = &mut expiry, if !winding_down => {
                if phase == Phase::Head {
                    tracing::debug!("no whole request head within {:?}: closed", deadlines.header);
                    return;
                }
                connection.as_mut().graceful_shutdown();
                winding_down = true;
            }
            _ = closing.changed(), if !winding_down => {
                // A head still coming is no request in flight: not waited
                // for. An idle connection closes at once, after the answer
                // it may still be writing.
                if activity.phase() == Phase::Head {
                    return;
                }
                connection.as_mut().graceful_shutdown();
                winding_down = true;
            }
        }
    }
}

/// `too_many_connections` as a whole HTTP answer, written before any request.
fn too_many_connections(limit: usize) -> Vec<u8> {
    let problem = ApiProblem::new(
        ProblemCode::TooManyConnections,
        format!("the server has {limit} connections open; try again later"),
    )
    .with("limit", limit);
    let body = serde_json::to_vec(&*problem.0).unwrap_or_default();
    let mut answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\n\
         content-length: {}\r\nconnection: close\r\n\r\n",
        body.len()
    )
    .into_bytes();
    answer.extend(body);
    answer
}

/// Closed at once, not lingering: under a flood, descriptors are what is short.
async fn refuse(mut tcp: TcpStream, answer: Arc<[u8]>) {
    let _ = tokio::time::timeout(Duration::from_secs(1), tcp.write_all(&answer)).await;
}
