//! The server process itself: bearer tokens, crashes, timeouts, and shutdown.

use std::time::Duration;

use e2e::{code, create, process_running, quiet, start, start_with};
use protocol::{Client, CreateInstance, Error, ProblemCode, Reset, Retry, Value};

#[tokio::test]
async fn bearer_token_is_required_except_for_health() {
    let server = start_with(quiet().token("s3cret"));
    let anonymous = Client::new(server.local.url()).unwrap();
    assert_eq!(anonymous.health().await.unwrap().status, "ok");
    let err = anonymous.info().await.unwrap_err();
    assert_eq!(code(&err), &ProblemCode::Unauthorized);
    assert!(matches!(err, Error::Problem { status: 401, .. }));
    let wrong = Client::builder(server.local.url())
        .token("guess")
        .build()
        .unwrap();
    assert_eq!(
        code(&wrong.envs().await.unwrap_err()),
        &ProblemCode::Unauthorized
    );

    assert!(server.client.info().await.unwrap().auth_required);
    let id = create(&server.client, CreateInstance::new("CartPole-v1")).await;
    server.client.reset(&id, &Reset::default()).await.unwrap();
}

#[tokio::test]
async fn a_dead_server_is_a_transport_error_not_a_hang() {
    let mut server = start();
    let retry = Retry {
        retries: 2,
        initial_backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(20),
    };
    let client = server.local.client_builder().retry(retry).build().unwrap();
    let id = create(&client, CreateInstance::new("CartPole-v1")).await;
    client.reset(&id, &Reset::seeded(0)).await.unwrap();
    client.step(&id, &Value::Int(0)).await.unwrap();

    server.local.kill().unwrap();
    let result =
        tokio::time::timeout(Duration::from_secs(10), client.step(&id, &Value::Int(0))).await;
    let err = result
        .expect("the client gives up instead of hanging")
        .unwrap_err();
    assert!(matches!(err, Error::Transport(_)), "{err:?}");
}

#[tokio::test]
async fn slow_requests_time_out() {
    let server = start();
    let impatient = server.client.with_timeout(Duration::from_millis(1));
    let err = impatient
        .create_instance(&CreateInstance::new("dm_control/reacher/easy"))
        .await
        .unwrap_err();
    assert!(matches!(err, Error::Timeout(_)), "{err:?}");
    assert_eq!(
        server.client.health().await.unwrap().status,
        "ok",
        "the pool still works"
    );
}

#[test]
fn dropping_the_server_stops_it_even_on_panic() {
    let pid = std::thread::spawn(|| {
        let server = quiet().start().unwrap();
        let pid = server.pid();
        assert!(process_running(pid));
        pid
    })
    .join()
    .unwrap();
    assert!(!process_running(pid), "dropped at the end of its scope");

    let (tx, rx) = std::sync::mpsc::channel();
    let panicked = std::thread::spawn(move || {
        let server = quiet().start().unwrap();
        tx.send(server.pid()).unwrap();
        panic!("a failing test");
    })
    .join();
    assert!(panicked.is_err());
    assert!(
        !process_running(rx.recv().unwrap()),
        "stopped while unwinding"
    );
}

#[test]
fn a_server_that_cannot_start_is_a_launch_error() {
    // Removed when dropped, also when an assertion fails first.
    let dir = tempfile::Builder::new()
        .prefix("e2e-bad-flag-")
        .tempdir()
        .unwrap();
    let log = dir.path().join("server.log");
    let err = quiet()
        .arg("--no-such-flag")
        .log_file(&log)
        .start()
        .unwrap_err();
    assert!(
        matches!(&err, Error::Launch(message) if message.contains("exited")),
        "{err:?}"
    );
    let logged = std::fs::read_to_string(&log).unwrap();
    assert!(
        logged.contains("--no-such-flag"),
        "stderr went to the log: {logged}"
    );

    let err = quiet().python("/nonexistent/python").start().unwrap_err();
    assert!(
        matches!(&err, Error::Launch(message) if message.contains("cannot run")),
        "{err:?}"
    );
}

/// Run by `a_server_exits_with_its_parent` in a child process: starts a
/// server, says its pid, and aborts, so no destructor runs.
#[test]
#[ignore = "a helper process of a_server_exits_with_its_parent"]
fn orphan_a_server() {
    let server = quiet().start().unwrap();
    println!("server pid {}", server.pid());
    std::process::abort();
}

#[test]
fn a_server_exits_with_its_parent() {
    let output = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "orphan_a_server",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let pid: u32 = stdout
        .lines()
        .find_map(|line| line.split("server pid ").nth(1))
        .unwrap_or_else(|| panic!("no pid from the helper: {stdout}"))
        .parse()
        .unwrap();
    assert!(!output.status.success(), "the helper aborted");
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    while process_running(pid) {
        if std::time::Instant::now() > deadline {
            let _ = std::process::Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status();
            panic!("server {pid} outlived its parent");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
