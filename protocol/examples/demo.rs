//! The env-server tour: server info, one random CartPole-v1 episode and a few
//! Q* values of RobotGridWorld-v0.
//!
//!     cargo run -p protocol --example demo [-- --url http://HOST:PORT]
//!
//! Without `--url` (or `ENV_SERVER_URL`) it starts a local server and stops it
//! at the end. `ENV_SERVER_TOKEN` is sent as the bearer token.

use protocol::local::LocalServer;
use protocol::{Client, CreateInstance, Reset, Space, Value};

/// SplitMix64: enough randomness for random actions, no dependency.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        (z ^ (z >> 31)) % n
    }
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> protocol::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let url = args
        .iter()
        .position(|a| a == "--url")
        .and_then(|i| args.get(i + 1).cloned())
        .or_else(|| std::env::var("ENV_SERVER_URL").ok());
    // Kept alive until the end of main: dropping it stops the server.
    let (local, client) = match url {
        Some(url) => {
            let mut builder = Client::builder(url);
            if let Ok(token) = std::env::var("ENV_SERVER_TOKEN") {
                builder = builder.token(token);
            }
            (None, builder.build()?)
        }
        None => {
            println!("starting a local env-server ...");
            let server = LocalServer::builder()
                .arg("--log-level")
                .arg("warning")
                .start()?;
            let client = server.client()?;
            (Some(server), client)
        }
    };

    let info = client.info().await?;
    println!(
        "env-server {} (protocol {}) at {}",
        info.server_version,
        info.protocol_version,
        client.base_url()
    );
    let versions: Vec<String> = info
        .versions
        .iter()
        .map(|(k, v)| format!("{k} {}", v.as_deref().unwrap_or("-")))
        .collect();
    println!("  {}", versions.join(", "));
    let envs = client.envs().await?;
    println!(
        "  {} envs offered, e.g. {}",
        envs.len(),
        envs.iter()
            .take(4)
            .map(|e| e.id.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );

    cart_pole_episode(&client).await?;
    grid_world_q_star(&client).await?;

    if let Some(mut server) = local {
        server.stop(std::time::Duration::from_secs(5))?;
        println!("\nlocal env-server stopped");
    }
    Ok(())
}

async fn cart_pole_episode(client: &Client) -> protocol::Result<()> {
    let instance = client
        .create_instance(&CreateInstance::new("CartPole-v1").seed(1))
        .await?;
    let n = instance
        .action_space
        .n()
        .expect("CartPole has a discrete action space") as u64;
    let id = &instance.instance_id;
    client.reset(id, &Reset::seeded(1)).await?;
    let mut rng = Rng(1);
    let (mut ret, mut steps) = (0.0, 0);
    let started = std::time::Instant::now();
    let end = loop {
        let result = client.step(id, &Value::Int(rng.below(n) as i64)).await?;
        ret += result.reward;
        steps += 1;
        if result.done() {
            break if result.terminated {
                "terminated: the pole fell"
            } else {
                "truncated: time limit"
            };
        }
    };
    let per_step = started.elapsed() / steps;
    println!("\nCartPole-v1, random actions: return {ret} over {steps} steps ({end}; {per_step:?} per step)");
    client.close_instance(id).await
}

async fn grid_world_q_star(client: &Client) -> protocol::Result<()> {
    let instance = client
        .create_instance(&CreateInstance::new("RobotGridWorld-v0"))
        .await?;
    let id = &instance.instance_id;
    let gamma = 0.9;
    let q_star = client.q_star(id, gamma).await?;
    let [states, actions] = q_star.q.shape() else {
        unreachable!("q is [S, A]")
    };
    println!("\nRobotGridWorld-v0: Q* at gamma {gamma}, {states} states x {actions} actions");
    let q = q_star.q.to_f64();
    let cells = q_star.cells.to_i64();
    for s in [0, 1, states / 2, states - 2, states - 1] {
        let row = &q[s * actions..(s + 1) * actions];
        let values: Vec<String> = q_star
            .actions
            .iter()
            .zip(row)
            .map(|(a, v)| format!("{a} {v:.3}"))
            .collect();
        let goal = if q_star.terminal[s] { "  (goal)" } else { "" };
        println!(
            "  cell ({}, {}): {}{goal}",
            cells[2 * s],
            cells[2 * s + 1],
            values.join("  ")
        );
    }
    if let Space::Box { shape, .. } = &instance.observation_space {
        println!("  observations: {shape:?} float32 (row, col) scaled to [0, 1]");
    }
    client.close_instance(id).await
}
