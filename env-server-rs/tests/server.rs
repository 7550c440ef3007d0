//! The Rust server as a real process (env-server-rs, started like the Python
//! one): bad input of every kind gets its documented problem and changes
//! nothing, the limits, the token and the Host allowlist hold, and requests
//! to one instance are served one at a time.

use std::io::{Read as _, Write as _};
use std::net::TcpStream;

use protocol::local::{LocalServer, LocalServerBuilder};
use protocol::{Client, CreateInstance, Error, ProblemCode, Reset, Value};
use serde_json::{json, Value as Json};

fn builder() -> LocalServerBuilder {
    LocalServer::builder()
        .program(env!("CARGO_BIN_EXE_env-server-rs"))
        .arg("--log-level")
        .arg("error")
}

fn start(builder: LocalServerBuilder) -> (LocalServer, Client) {
    let server = builder.start().expect("start env-server-rs");
    let client = server.client().expect("a client");
    (server, client)
}

fn code(result: Result<impl std::fmt::Debug, Error>) -> ProblemCode {
    match result {
        Err(e) => e
            .code()
            .unwrap_or_else(|| panic!("no problem: {e:?}"))
            .clone(),
        Ok(v) => panic!("expected a problem, got {v:?}"),
    }
}

/// A request with a raw body; the status and the problem (or body) as JSON.
async fn send(
    server: &LocalServer,
    method: &str,
    path: &str,
    content_type: Option<&str>,
    body: &[u8],
) -> (u16, Json) {
    let http = reqwest::Client::new();
    let method = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
    let mut request = http
        .request(method, format!("{}{path}", server.url()))
        .body(body.to_vec());
    if let Some(t) = content_type {
        request = request.header("content-type", t);
    }
    let response = request.send().await.unwrap();
    let status = response.status().as_u16();
    let bytes = response.bytes().await.unwrap();
    (status, serde_json::from_slice(&bytes).unwrap_or(Json::Null))
}

async fn post(server: &LocalServer, path: &str, body: &str) -> (u16, Json) {
    send(
        server,
        "POST",
        path,
        Some("application/json"),
        body.as_bytes(),
    )
    .await
}

/// One HTTP/1.1 request on a fresh connection with exactly the given head.
fn raw(server: &LocalServer, head: &str) -> (u16, String) {
    let addr = server.url().trim_start_matches("http://");
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .write_all(format!("{head}Connection: close\r\n\r\n").as_bytes())
        .unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    let status = response
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    (status, response)
}

async fn steps_of(client: &Client, id: &str) -> u64 {
    client.instance(id).await.unwrap().episode_steps
}

#[tokio::test]
async fn malformed_bodies_and_unknown_fields_change_nothing() {
    let (server, client) = start(builder());
    let id = client
        .create_instance(&CreateInstance::new("CartPole-v1").seed(1))
        .await
        .unwrap()
        .instance_id;
    client.reset(&id, &Reset::default()).await.unwrap();
    let step = format!("/v1/instances/{id}/step");
    for (body, field) in [
        ("{not json", None),
        ("[1, 2]", None),
        (r#"{"action": 1, "extra": 2}"#, Some("extra")),
        ("{}", Some("action")),
    ] {
        let (status, problem) = post(&server, &step, body).await;
        assert_eq!(
            (status, problem["code"].as_str()),
            (400, Some("invalid_request")),
            "{body}"
        );
        assert_eq!(problem["field"].as_str(), field, "{body}");
    }
    let (status, problem) = post(
        &server,
        "/v1/instances",
        r#"{"env_id": "CartPole-v1", "bogus": 1}"#,
    )
    .await;
    assert_eq!((status, problem["field"].as_str()), (400, Some("bogus")));
    let (_, problem) = post(
        &server,
        "/v1/instances",
        r#"{"env_id": "CartPole-v1", "observation": {"zoom": 2}}"#,
    )
    .await;
    assert_eq!(problem["field"], "observation.zoom");
    // null is "none" only where the field's default is none (seed, num_envs).
    let (status, problem) = post(
        &server,
        "/v1/instances",
        r#"{"env_id": "CartPole-v1", "observation": {"frame_stack": null}}"#,
    )
    .await;
    assert_eq!(
        (status, problem["field"].as_str()),
        (400, Some("observation.frame_stack"))
    );
    let (_, problem) = post(
        &server,
        "/v1/instances",
        r#"{"env_id": "CartPole-v1", "num_envs": 0}"#,
    )
    .await;
    assert_eq!(problem["field"], "num_envs");
    let (_, problem) = post(
        &server,
        &format!("/v1/instances/{id}/reset"),
        r#"{"seed": -1}"#,
    )
    .await;
    assert_eq!(problem["field"], "seed");
    // Not JSON at all: 415 before the body is read.
    let (status, problem) = send(
        &server,
        "POST",
        &step,
        Some("text/plain"),
        br#"{"action": 1}"#,
    )
    .await;
    assert_eq!(
        (status, problem["code"].as_str()),
        (415, Some("unsupported_media_type"))
    );
    let (status, _) = send(&server, "POST", &step, None, br#"{"action": 1}"#).await;
    assert_eq!(status, 415);
    let (status, _) = send(
        &server,
        "POST",
        &step,
        Some("application/json; charset=UTF-8"),
        br#"{"action": 1}"#,
    )
    .await;
    assert_eq!(status, 200, "a charset of utf-8 is fine");
    assert_eq!(
        steps_of(&client, &id).await,
        1,
        "only the good step counted"
    );
    assert_eq!(
        client.instances().await.unwrap().len(),
        1,
        "no bad create made an instance"
    );
}

#[tokio::test]
async fn wrong_actions_are_invalid_action_with_the_reason() {
    let (server, client) = start(builder());
    let cart = client
        .create_instance(&CreateInstance::new("CartPole-v1"))
        .await
        .unwrap()
        .instance_id;
    client.reset(&cart, &Reset::seeded(0)).await.unwrap();
    let pendulum = client
        .create_instance(&CreateInstance::new("Pendulum-v1"))
        .await
        .unwrap()
        .instance_id;
    client.reset(&pendulum, &Reset::seeded(0)).await.unwrap();
    let f64_tensor = json!({"dtype": "float64", "shape": [1], "data": [0.5]});
    for (id, action, reason, field) in [
        (&cart, json!(2), "out_of_bounds", "action"),
        (&cart, json!(1.5), "wrong_type", "action"),
        (&cart, json!(true), "wrong_type", "action"),
        (&cart, json!([1]), "wrong_type", "action"),
        (&pendulum, json!([3.0]), "out_of_bounds", "action[0]"),
        (&pendulum, json!(["nan"]), "not_finite", "action[0]"),
        (&pendulum, json!([[1.0]]), "wrong_shape", "action"),
        (&pendulum, json!([true]), "wrong_type", "action[0]"),
        (
            &pendulum,
            json!({"dtype": "bool", "shape": [1], "data": [true]}),
            "wrong_type",
            "action",
        ),
    ] {
        let (status, problem) = post(
            &server,
            &format!("/v1/instances/{id}/step"),
            &json!({"action": action}).to_string(),
        )
        .await;
        assert_eq!(
            (status, problem["code"].as_str()),
            (422, Some("invalid_action")),
            "{action}"
        );
        assert_eq!(
            (problem["reason"].as_str(), problem["field"].as_str()),
            (Some(reason), Some(field)),
            "{action}"
        );
        assert!(problem["space"].is_object());
    }
    let (status, problem) = post(
        &server,
        &format!("/v1/instances/{pendulum}/step"),
        &json!({"action": {"dtype": "float32", "shape": [1], "b64": "!!"}}).to_string(),
    )
    .await;
    assert_eq!(
        (status, problem["code"].as_str()),
        (400, Some("invalid_request")),
        "bad base64"
    );
    assert_eq!(
        (
            steps_of(&client, &cart).await,
            steps_of(&client, &pendulum).await
        ),
        (0, 0)
    );
    // Another width of the kind, and integers for floats, are fine.
    for action in [
        f64_tensor,
        json!([1]),
        json!({"dtype": "int8", "shape": [1], "data": [-2]}),
    ] {
        let (status, _) = post(
            &server,
            &format!("/v1/instances/{pendulum}/step"),
            &json!({"action": action}).to_string(),
        )
        .await;
        assert_eq!(status, 200, "{action}");
    }
}

#[tokio::test]
async fn unknown_ids_routes_and_methods() {
    let (server, client) = start(builder());
    assert_eq!(
        code(client.instance("0123456789abcdef").await),
        ProblemCode::UnknownInstance
    );
    assert_eq!(
        code(client.step("nope", &Value::Int(0)).await),
        ProblemCode::UnknownInstance
    );
    assert_eq!(
        code(client.close_instance("nope").await),
        ProblemCode::UnknownInstance
    );
    assert_eq!(code(client.env("Nope-v0").await), ProblemCode::UnknownEnv);
    assert_eq!(
        code(
            client
                .create_instance(&CreateInstance::new("Nope-v0"))
                .await
        ),
        ProblemCode::UnknownEnv
    );
    let (status, problem) = send(&server, "GET", "/v1/nope", None, b"").await;
    assert_eq!((status, problem["code"].as_str()), (404, Some("not_found")));
    let (status, _) = send(&server, "GET", "/v1/envs/", None, b"").await;
    assert_eq!(status, 404, "a trailing slash is another path");
    let (status, head) = raw(
        &server,
        "PUT /v1/instances HTTP/1.1\r\nHost: localhost\r\nContent-Length: 0\r\n",
    );
    assert_eq!(status, 405);
    assert!(
        head.to_ascii_lowercase().contains("allow: get, post"),
        "{head}"
    );
    let (status, problem) = send(&server, "DELETE", "/v1/info", None, b"").await;
    assert_eq!((status, problem["allowed"].clone()), (405, json!(["GET"])));
    let (status, problem) = send(&server, "GET", "/v1/instances/x/q_star?gamma=2", None, b"").await;
    assert_eq!((status, problem["field"].as_str()), (400, Some("gamma")));
    let (status, problem) = send(
        &server,
        "GET",
        "/v1/instances/x/render?index=0&zoom=1",
        None,
        b"",
    )
    .await;
    assert_eq!((status, problem["field"].as_str()), (400, Some("zoom")));
}

#[tokio::test]
async fn episode_rules_options_and_kwargs() {
    let (_server, client) = start(builder());
    let id = client
        .create_instance(&CreateInstance::new("CartPole-v1").seed(3))
        .await
        .unwrap()
        .instance_id;
    assert_eq!(
        code(client.step(&id, &Value::Int(0)).await),
        ProblemCode::NotReset
    );
    let bad = Reset {
        seed: None,
        options: Some(json!({"low": "abc"})),
    };
    assert_eq!(
        code(client.reset(&id, &bad).await),
        ProblemCode::InvalidOptions
    );
    assert_eq!(
        code(client.step(&id, &Value::Int(0)).await),
        ProblemCode::NotReset,
        "not broken, still not reset"
    );
    // The creation seed was not used up by the refused reset.
    let first = client
        .reset(&id, &Reset::default())
        .await
        .unwrap()
        .observation;
    assert_eq!(
        client
            .reset(&id, &Reset::seeded(3))
            .await
            .unwrap()
            .observation,
        first
    );
    let mut done = false;
    for _ in 0..500 {
        done = client.step(&id, &Value::Int(1)).await.unwrap().done();
        if done {
            break;
        }
    }
    assert!(done);
    assert_eq!(
        code(client.step(&id, &Value::Int(1)).await),
        ProblemCode::EpisodeEnded
    );
    assert_eq!(code(client.q_star(&id, 0.9).await), ProblemCode::NoQStar);
    assert_eq!(
        code(client.render(&id, 0).await),
        ProblemCode::PixelsUnsupported
    );
    let grid = CreateInstance::new("RobotGridWorld-v0").kwarg("rows", 99);
    assert_eq!(
        code(client.create_instance(&grid).await),
        ProblemCode::InvalidKwargs
    );
    let grid = CreateInstance::new("RobotGridWorld-v0").kwarg("goal", json!([0, 3]));
    assert_eq!(
        code(client.create_instance(&grid).await),
        ProblemCode::InvalidKwargs,
        "the goal is a wall"
    );
    let grid = client
        .create_instance(&CreateInstance::new("RobotGridWorld-v0").kwarg("max_episode_steps", 3))
        .await
        .unwrap();
    assert_eq!(grid.max_episode_steps, Some(3));
    client
        .reset(&grid.instance_id, &Reset::default())
        .await
        .unwrap();
    let frame = client.render(&grid.instance_id, 0).await.unwrap();
    assert_eq!(frame.shape(), &[160, 160, 3]);
    let mut seen = Vec::new();
    for _ in 0..3 {
        seen.push(
            client
                .step(&grid.instance_id, &Value::Int(0))
                .await
                .unwrap()
                .truncated,
        );
    }
    assert_eq!(seen, [false, false, true], "the time limit truncates");
    let q = client.q_star(&grid.instance_id, 0.9).await.unwrap();
    assert_eq!(q.q.shape()[1], 4);
}

#[tokio::test]
async fn vector_instances_autoreset_on_the_next_step() {
    let (_server, client) = start(builder());
    let request = CreateInstance::new("CartPole-v1").num_envs(3);
    let id = client.create_instance(&request).await.unwrap().instance_id;
    let first = client
        .reset(&id, &Reset::seeded(7))
        .await
        .unwrap()
        .observation;
    // Copy i is seeded with 7 + i, as gymnasium does.
    let single = client
        .create_instance(&CreateInstance::new("CartPole-v1"))
        .await
        .unwrap()
        .instance_id;
    let copy1 = client
        .reset(&single, &Reset::seeded(8))
        .await
        .unwrap()
        .observation;
    let rows = first.as_tensor().unwrap().row(1).unwrap();
    assert_eq!(Value::Tensor(rows), copy1);
    let actions = Value::Tensor(protocol::Tensor::from_slice(&[3], &[1i64, 1, 1]).unwrap());
    let mut ended: Option<Vec<bool>> = None;
    for _ in 0..200 {
        let step = client.step_vector(&id, &actions).await.unwrap();
        if let Some(before) = &ended {
            assert_eq!(&step.autoreset, before, "the copies that ended reset now");
            for (i, reset) in step.autoreset.iter().enumerate() {
                if *reset {
                    assert_eq!(
                        (step.reward[i], step.terminated[i], step.truncated[i]),
                        (0.0, false, false)
                    );
                }
            }
            return;
        }
        let done: Vec<bool> = step
            .terminated
            .iter()
            .zip(&step.truncated)
            .map(|(t, u)| t | u)
            .collect();
        if done.iter().any(|d| *d) {
            assert!(step.autoreset.iter().all(|a| !a));
            ended = Some(done);
        }
    }
    panic!("no copy ended pushing right");
}

#[tokio::test]
async fn body_and_instance_limits() {
    let (server, client) = start(
        builder()
            .arg("--max-body-bytes")
            .arg("1000")
            .arg("--max-instances")
            .arg("2")
            .arg("--max-num-envs")
            .arg("4"),
    );
    let info = client.info().await.unwrap();
    assert_eq!(
        (
            info.limits.max_body_bytes,
            info.limits.max_instances,
            info.limits.max_num_envs
        ),
        (1000, 2, 4)
    );
    let big = format!(
        r#"{{"env_id": "CartPole-v1", "kwargs": {{"x": "{}"}}}}"#,
        "a".repeat(2000)
    );
    let (status, problem) = post(&server, "/v1/instances", &big).await;
    assert_eq!(
        (status, problem["code"].as_str(), problem["limit"].as_u64()),
        (413, Some("body_too_large"), Some(1000))
    );
    assert_eq!(
        code(
            client
                .create_instance(&CreateInstance::new("CartPole-v1").num_envs(5))
                .await
        ),
        ProblemCode::InvalidRequest
    );
    let a = client
        .create_instance(&CreateInstance::new("CartPole-v1"))
        .await
        .unwrap()
        .instance_id;
    client
        .create_instance(&CreateInstance::new("CartPole-v1").num_envs(4))
        .await
        .unwrap();
    let third = client
        .create_instance(&CreateInstance::new("CartPole-v1"))
        .await;
    let Err(err) = third else {
        panic!("a third instance")
    };
    assert_eq!(
        (err.code(), err.problem_str("code")),
        (
            Some(&ProblemCode::TooManyInstances),
            Some("too_many_instances")
        )
    );
    client.close_instance(&a).await.unwrap();
    client
        .create_instance(&CreateInstance::new("CartPole-v1"))
        .await
        .unwrap();
}

#[tokio::test]
async fn the_token_and_the_host_are_checked_first() {
    let (server, client) = start(
        builder()
            .token("s3cret")
            .arg("--allow-host")
            .arg("envs.example:9000"),
    );
    assert!(client.info().await.unwrap().auth_required);
    let anonymous = Client::new(server.url()).unwrap();
    assert_eq!(code(anonymous.info().await), ProblemCode::Unauthorized);
    assert_eq!(
        code(anonymous.instance("nope").await),
        ProblemCode::Unauthorized,
        "before the lookup"
    );
    anonymous.health().await.expect("health needs no token");
    let wrong = Client::builder(server.url())
        .token("s3cret!")
        .build()
        .unwrap();
    assert_eq!(code(wrong.envs().await), ProblemCode::Unauthorized);
    let (status, head) = raw(&server, "GET /v1/info HTTP/1.1\r\nHost: localhost\r\n");
    assert!(
        status == 401
            && head
                .to_ascii_lowercase()
                .contains("www-authenticate: bearer"),
        "{head}"
    );
    let (status, _) = raw(
        &server,
        "GET /v1/info HTTP/1.1\r\nHost: localhost\r\nAuthorization: bearer s3cret\r\n",
    );
    assert_eq!(status, 200, "the scheme in any case");
    let (status, head) = raw(&server, "GET /v1/health HTTP/1.1\r\nHost: evil.example\r\n");
    assert!(status == 421 && head.contains("host_not_allowed"), "{head}");
    let (status, _) = raw(
        &server,
        "GET /v1/health HTTP/1.1\r\nHost: envs.example:9000\r\n",
    );
    assert_eq!(status, 200, "an --allow-host entry");
    let (status, _) = raw(
        &server,
        "GET /v1/health HTTP/1.1\r\nHost: envs.example:9001\r\n",
    );
    assert_eq!(status, 421, "that port only");
    let (status, _) = raw(&server, "GET /v1/health HTTP/1.1\r\nHost: LOCALHOST:1\r\n");
    assert_eq!(status, 200, "names compare case-insensitively");
}

#[tokio::test]
async fn concurrent_steps_on_one_instance_are_served_one_at_a_time() {
    let (server, client) = start(builder());
    // A corridor: every step right moves one cell, so each step's cell tells
    // how many steps the instance served before it.
    let corridor = CreateInstance::new("RobotGridWorld-v0")
        .kwarg("rows", 1)
        .kwarg("cols", 50)
        .kwarg("walls", json!([]))
        .kwarg("start", json!([0, 0]))
        .kwarg("goal", json!([0, 49]));
    let id = client.create_instance(&corridor).await.unwrap().instance_id;
    client.reset(&id, &Reset::default()).await.unwrap();
    let tasks: Vec<_> = (0..40)
        .map(|_| {
            let client = server.client().unwrap();
            let id = id.clone();
            tokio::spawn(async move {
                client.step(&id, &Value::Int(3)).await.unwrap().info["cell"][1]
                    .as_i64()
                    .unwrap()
            })
        })
        .collect();
    let mut cells = Vec::new();
    for t in tasks {
        cells.push(t.await.unwrap());
    }
    cells.sort();
    assert_eq!(
        cells,
        (1..=40).collect::<Vec<_>>(),
        "each step saw all earlier ones, none was lost"
    );
    assert_eq!(steps_of(&client, &id).await, 40);
}

#[tokio::test]
async fn idle_instances_are_reaped() {
    let (_server, client) = start(builder().arg("--idle-timeout").arg("0.2"));
    let id = client
        .create_instance(&CreateInstance::new("MountainCar-v0"))
        .await
        .unwrap()
        .instance_id;
    let mut gone = false;
    for _ in 0..100 {
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        if client.instances().await.unwrap().is_empty() {
            gone = true;
            break;
        }
    }
    assert!(gone, "the idle instance was closed");
    assert_eq!(
        code(client.instance(&id).await),
        ProblemCode::UnknownInstance
    );
}

#[tokio::test]
async fn the_spec_is_served_from_openapi_yaml() {
    let (server, _client) = start(builder());
    let (status, document) = send(&server, "GET", "/v1/openapi.json", None, b"").await;
    assert_eq!(status, 200);
    let yaml: Json = serde_norway::from_str(include_str!("../../protocol/openapi.yaml")).unwrap();
    assert_eq!(document, yaml);
    assert!(document["components"]["schemas"]["StepResult"].is_object());
}

#[tokio::test]
async fn pixels_need_an_env_that_renders_and_stacks_stop_at_16() {
    let (server, _client) = start(builder());
    let (status, problem) = post(
        &server,
        "/v1/instances",
        r#"{"env_id": "CartPole-v1", "observation": {"mode": "both", "frame_stack": 2}}"#,
    )
    .await;
    assert_eq!(
        (status, problem["code"].as_str(), problem["env_id"].as_str()),
        (422, Some("pixels_unsupported"), Some("CartPole-v1"))
    );
    for mode in ["state", "pixels"] {
        let body = json!({
            "env_id": "RobotGridWorld-v0",
            "observation": {"mode": mode, "frame_stack": 17},
        });
        let (status, problem) = post(&server, "/v1/instances", &body.to_string()).await;
        assert_eq!(
            (status, problem["code"].as_str(), problem["field"].as_str()),
            (
                400,
                Some("invalid_request"),
                Some("observation.frame_stack")
            ),
            "{mode}"
        );
    }
    let body = json!({
        "env_id": "RobotGridWorld-v0",
        "observation": {"mode": "pixels", "width": 8, "height": 6, "grayscale": true, "frame_stack": 16},
    });
    let (status, instance) = post(&server, "/v1/instances", &body.to_string()).await;
    assert_eq!(status, 201, "{instance}");
    assert_eq!(instance["observation_space"]["shape"], json!([16, 6, 8]));
}

/// The budget bounds what all instances' observations hold together: a
/// create that never fits is 413, one that fits once others go is 429, and
/// a deleted instance gives its share back.
#[tokio::test]
async fn the_budget_bounds_all_observations_together() {
    const FRAME: u64 = 84 * 84 * 3;
    let (server, client) = start(
        builder()
            .arg("--max-observation-bytes")
            .arg((2 * FRAME + 100).to_string()),
    );
    let used = || async {
        let (_, info) = send(&server, "GET", "/v1/info", None, b"").await;
        info["budget"]["observation_bytes"]["used"]
            .as_u64()
            .unwrap()
    };
    let huge = json!({
        "env_id": "RobotGridWorld-v0", "num_envs": 256,
        "observation": {"mode": "pixels", "width": 1024, "height": 1024, "frame_stack": 16},
    });
    let (status, problem) = post(&server, "/v1/instances", &huge.to_string()).await;
    assert_eq!(
        (status, problem["code"].as_str()),
        (413, Some("over_budget"))
    );
    assert_eq!(
        problem["budget"]["observation_bytes"]["requested"],
        json!(256u64 * 1024 * 1024 * 3 * 16)
    );
    let pixels = r#"{"env_id": "RobotGridWorld-v0", "observation": {"mode": "pixels"}}"#;
    let (_, first) = post(&server, "/v1/instances", pixels).await;
    let (status, _) = post(&server, "/v1/instances", pixels).await;
    assert_eq!((status, used().await), (201, 2 * FRAME));
    let (status, problem) = post(&server, "/v1/instances", pixels).await;
    assert_eq!(
        (status, problem["code"].as_str()),
        (429, Some("budget_full"))
    );
    assert_eq!(
        problem["budget"]["observation_bytes"],
        json!({"cap": 2 * FRAME + 100, "used": 2 * FRAME, "requested": FRAME})
    );
    // A state observation takes its floats: CartPole's four float32s.
    client
        .create_instance(&CreateInstance::new("CartPole-v1"))
        .await
        .unwrap();
    assert_eq!(used().await, 2 * FRAME + 16);
    client
        .close_instance(first["instance_id"].as_str().unwrap())
        .await
        .unwrap();
    assert_eq!(used().await, FRAME + 16);
    let (status, _) = post(&server, "/v1/instances", pixels).await;
    assert_eq!(status, 201);
    assert_eq!(client.instances().await.unwrap().len(), 3);
}

/// A request head or body that does not arrive in time ends its request
/// (a slow head: the connection closed; a slow body: 408), and the server
/// serves others meanwhile.
#[tokio::test]
async fn slow_heads_and_bodies_are_cut_off() {
    let (server, client) = start(
        builder()
            .arg("--header-timeout")
            .arg("1")
            .arg("--body-timeout")
            .arg("1"),
    );
    let (_, info) = send(&server, "GET", "/v1/info", None, b"").await;
    assert_eq!(
        (
            &info["limits"]["header_timeout_s"],
            &info["limits"]["body_timeout_s"]
        ),
        (&json!(1.0), &json!(1.0))
    );
    let addr = server.url().trim_start_matches("http://").to_owned();
    let connect = || {
        let stream = TcpStream::connect(&addr).unwrap();
        // Only bounds the test if the server never acts.
        stream
            .set_read_timeout(Some(std::time::Duration::from_secs(60)))
            .unwrap();
        stream
    };
    let mut head = connect();
    head.write_all(b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        .unwrap();
    let mut body = connect();
    body.write_all(
        b"POST /v1/instances HTTP/1.1\r\nHost: 127.0.0.1\r\n\
          Content-Type: application/json\r\nContent-Length: 100\r\n\r\n{\"env_id\"",
    )
    .unwrap();
    client.health().await.unwrap();
    let mut answer = String::new();
    head.read_to_string(&mut answer).unwrap();
    assert_eq!(answer, "", "a slow head is closed without an answer");
    let mut answer = vec![0u8; 4096];
    let n = body.read(&mut answer).unwrap();
    let answer = String::from_utf8_lossy(&answer[..n]);
    assert!(
        answer.starts_with("HTTP/1.1 408") && answer.contains(r#""code":"request_timeout""#),
        "{answer}"
    );
    // A fresh connection: the client's pooled one idled past the 1 s deadline.
    let (status, listed) = send(&server, "GET", "/v1/instances", None, b"").await;
    assert_eq!(
        (status, listed["instances"].as_array().map(Vec::len)),
        (200, Some(0))
    );
}
