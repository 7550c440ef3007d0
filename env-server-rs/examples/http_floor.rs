//! The HTTP floor under env-server-rs (scripts/bench_servers.py): the same
//! axum, hyper and tokio answering the bench client's CartPole-v1 requests
//! with fixed bodies of the sizes env-server-rs sends (captured from it), with
//! no env, no validation and no middleware. What env-server-rs costs above
//! this is its own work.
//!
//! http_floor [--runtime multi-thread|current-thread] [--port 0]

use std::convert::Infallible;

use axum::body::Bytes;
use axum::http::{header, StatusCode};
use axum::response::IntoResponse;
use axum::routing::{delete, get, post};
use axum::Router;
use hyper::body::Incoming;
use hyper_util::rt::TokioIo;
use tower_service::Service as _;

const INFO: &str = r#"{"protocol_version":"1.1","server_version":"0.1.0","versions":{"env-server-rs":"0.1.0"},"limits":{"max_instances":64,"max_num_envs":256,"max_body_bytes":8388608,"idle_timeout_s":600.0,"max_connections":4096,"header_timeout_s":10.0,"body_timeout_s":30.0,"keep_alive_timeout_s":75.0},"auth_required":false,"autoreset_mode":"next_step","budget":{"observation_bytes":{"cap":268435456,"used":0},"instances":{"cap":64,"used":0},"response_bytes":{"cap":67108864}}}"#;
const CREATE: &str = r#"{"instance_id":"ebd8a8167b103a75","env_id":"CartPole-v1","kwargs":{"sutton_barto_reward":false},"num_envs":null,"vectorization":"none","observation_space":{"type":"box","shape":[4],"dtype":"float32","low":{"dtype":"float32","shape":[4],"data":[-4.8,"-inf",-0.41887903,"-inf"]},"high":{"dtype":"float32","shape":[4],"data":[4.8,"inf",0.41887903,"inf"]}},"action_space":{"type":"discrete","n":2,"start":0},"max_episode_steps":500,"reward_range":["-inf","inf"],"status":"needs_reset","episode_steps":0,"created_at":1798085309.226154,"last_used_at":1798085309.226154,"idle_timeout_s":600.0,"autoreset_mode":"next_step","render_fps":null}"#;
const RESET: &str = r#"{"observation":{"dtype":"float32","shape":[4],"data":[0.013696169,-0.02302133,-0.045902647,-0.048347235]},"info":{}}"#;
// Never terminated: the client never resets mid-run.
const STEP: &str = r#"{"observation":{"dtype":"float32","shape":[4],"data":[0.013235742,0.17272775,-0.04686959,-0.3551522]},"reward":1.0,"terminated":false,"truncated":false,"info":{}}"#;

fn json(status: StatusCode, body: &'static str) -> impl IntoResponse {
    (status, [(header::CONTENT_TYPE, "application/json")], body)
}

fn router() -> Router {
    // Each handler reads the body, as a server must to keep the connection.
    Router::new()
        .route("/v1/info", get(|| async { json(StatusCode::OK, INFO) }))
        .route(
            "/v1/instances",
            post(|_: Bytes| async { json(StatusCode::CREATED, CREATE) }),
        )
        .route(
            "/v1/instances/{id}/reset",
            post(|_: Bytes| async { json(StatusCode::OK, RESET) }),
        )
        .route(
            "/v1/instances/{id}/step",
            post(|_: Bytes| async { json(StatusCode::OK, STEP) }),
        )
        .route(
            "/v1/instances/{id}",
            delete(|| async { StatusCode::NO_CONTENT }),
        )
}

async fn serve(port: u16) -> std::io::Result<()> {
    let listener = tokio::net::TcpListener::bind(("127.0.0.1", port)).await?;
    let addr = listener.local_addr()?;
    println!("env-server listening on http://127.0.0.1:{}", addr.port());
    let router = router();
    loop {
        let (tcp, _) = listener.accept().await?;
        tcp.set_nodelay(true)?;
        let router = router.clone();
        let service = hyper::service::service_fn(move |request: hyper::Request<Incoming>| {
            let call = router.clone().call(request);
            async move { Ok::<_, Infallible>(call.await.unwrap_or_else(|e| match e {})) }
        });
        tokio::spawn(async move {
            let connection = hyper::server::conn::http1::Builder::new()
                .serve_connection(TokioIo::new(tcp), service);
            let _ = connection.await;
        });
    }
}

fn main() -> std::io::Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut current_thread, mut port) = (false, 0);
    while let Some(arg) = args.next() {
        let mut value = || args.next().unwrap_or_default();
        match arg.as_str() {
            "--runtime" => current_thread = value() == "current-thread",
            "--port" => port = value().parse().unwrap_or(0),
            _ => {
                eprintln!("usage: http_floor [--runtime multi-thread|current-thread] [--port 0]");
                std::process::exit(2);
            }
        }
    }
    let mut runtime = if current_thread {
        tokio::runtime::Builder::new_current_thread()
    } else {
        tokio::runtime::Builder::new_multi_thread()
    };
    runtime.enable_all().build()?.block_on(serve(port))
}
