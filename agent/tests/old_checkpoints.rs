//! Checkpoints written before the learner and the sampler were apart (one
//! `algo` in `config.toml`, a `format` string in the learner file) still
//! load, and act exactly as they did: `agent eval` gives the returns the
//! binary that wrote them gave (fixtures/checkpoints-949cab3/README.md).

mod common;

use std::path::Path;

use common::{agent, run_ok};
use serde_json::Value;

fn eval(checkpoint: &Path, url: &str) -> Value {
    let out = run_ok(
        agent()
            .args(["eval", "--episodes", "2", "--json", "--env-url", url])
            .arg("--checkpoint")
            .arg(checkpoint),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().expect("a JSON line")).expect("JSON")
}

#[test]
fn checkpoints_of_the_one_algo_config_load_and_act_as_before() {
    let server = protocol::local::LocalServer::builder()
        .arg("--log-level")
        .arg("warning")
        .start()
        .unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/checkpoints-949cab3");
    for (learner, algo, returns) in [
        ("dqn", "bt-dqn", [8.0, 9.0]),
        ("ddpg", "bt-ddpg", [-1468.4154430791752, -1424.406417171482]),
        ("td3", "td3", [-1161.9886676264696, -941.6793080300434]),
    ] {
        let report = eval(&fixtures.join(learner), server.url());
        assert_eq!(report["algo"], algo, "{report}");
        let got: Vec<f64> = report["returns"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_f64().unwrap())
            .collect();
        assert_eq!(got, returns, "{learner}: {report}");
    }
}
