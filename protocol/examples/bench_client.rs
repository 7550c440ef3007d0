//! Benchmark client for `scripts/bench.py`: drives env-server through
//! [`protocol::Client`], or the gym-http-api style Flask baseline
//! (`scripts/bench_flask_server.py`) through plain reqwest + serde_json on the
//! same tokio runtime, so both sides pay the same client costs.
//!
//! ```text
//! bench_client single --url U --steps N [--warmup W] [--seed S]
//! bench_client vector --url U --num-envs 64 --steps N
//! bench_client pixels --url U --steps N [--env CartPole-v1|Pendulum-v1] [--size 84]
//! bench_client flask  --url U --steps N
//! bench_client fleet  --url U [--url U ...] --num-envs 16 --steps N [--env E]
//! ```
//!
//! Every mode takes `--token T` (default: `$ENV_SERVER_TOKEN`), the bearer
//! token of a server that needs one. `fleet` spreads `--num-envs` copies over
//! its servers as the agent's `VecEnv` does (one vector instance each, the
//! first servers one copy more when it does not divide) and steps them all in
//! lockstep, the servers concurrently (`scripts/bench_fleet.py`).
//!
//! Each mode prints one JSON line on stdout: `steps_per_s` (requests per second
//! over the whole timed loop, resets included), `env_steps_per_s`, and the
//! round-trip latency of the step requests alone (`p50_us`, `p99_us`, ...;
//! in `fleet`, of a whole lockstep step). Actions are random and valid; an
//! episode that ends is reset.

use std::time::{Duration, Instant};

use protocol::{
    Client, CreateInstance, ObservationConfig, Reset, Space, Tensor, Value, Vectorization,
};

type Res<T> = Result<T, Box<dyn std::error::Error>>;

struct Args {
    mode: String,
    urls: Vec<String>,
    token: Option<String>,
    steps: usize,
    warmup: Option<usize>,
    num_envs: usize,
    env: String,
    size: u32,
    seed: u64,
}

fn usage() -> ! {
    eprintln!(
        "usage: bench_client (single|vector|pixels|flask|fleet) --url URL [--url URL ...] \
         --steps N [--token T] [--warmup W] [--num-envs 64] [--env CartPole-v1] [--size 84] \
         [--seed 0]  (several --url in fleet mode only)"
    );
    std::process::exit(2)
}

fn parse_args() -> Args {
    let mut it = std::env::args().skip(1);
    let mode = it.next().unwrap_or_else(|| usage());
    if !matches!(
        mode.as_str(),
        "single" | "vector" | "pixels" | "flask" | "fleet"
    ) {
        usage()
    }
    let mut a = Args {
        mode,
        urls: Vec::new(),
        token: std::env::var("ENV_SERVER_TOKEN")
            .ok()
            .filter(|t| !t.is_empty()),
        steps: 10_000,
        warmup: None,
        num_envs: 64,
        env: "CartPole-v1".into(),
        size: 84,
        seed: 0,
    };
    while let Some(flag) = it.next() {
        let value = it.next().unwrap_or_else(|| usage());
        let num = || value.parse::<u64>().unwrap_or_else(|_| usage());
        match flag.as_str() {
            "--url" => a.urls.push(value.clone()),
            "--token" => a.token = Some(value.clone()),
            "--steps" => a.steps = num() as usize,
            "--warmup" => a.warmup = Some(num() as usize),
            "--num-envs" => a.num_envs = num() as usize,
            "--env" => a.env = value.clone(),
            "--size" => a.size = num() as u32,
            "--seed" => a.seed = num(),
            _ => usage(),
        }
    }
    if a.urls.is_empty() || a.steps == 0 || (a.urls.len() > 1 && a.mode != "fleet") {
        usage()
    }
    a
}

impl Args {
    /// The server of the one-server modes.
    fn url(&self) -> &str {
        &self.urls[0]
    }

    fn client(&self, url: &str) -> Res<Client> {
        let builder = Client::builder(url);
        Ok(match &self.token {
            Some(token) => builder.token(token),
            None => builder,
        }
        .build()?)
    }
}

/// xorshift64*: random actions without a dependency.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * ((self.next() >> 40) as f32 / (1u64 << 24) as f32)
    }
}

/// Random valid actions of a discrete or bounded box space.
enum Actions {
    Discrete {
        n: u64,
        start: i64,
    },
    Box {
        shape: Vec<usize>,
        low: Vec<f32>,
        high: Vec<f32>,
    },
}

impl Actions {
    fn of(space: &Space) -> Res<Actions> {
        match space {
            Space::Discrete { n, start } => Ok(Actions::Discrete {
                n: *n as u64,
                start: *start,
            }),
            Space::Box {
                shape, low, high, ..
            } => {
                let (low, high) = (low.to_f32(), high.to_f32());
                if low.iter().chain(&high).any(|x| !x.is_finite()) {
                    return Err("the action space is unbounded".into());
                }
                Ok(Actions::Box {
                    shape: shape.clone(),
                    low,
                    high,
                })
            }
            _ => Err("the action space is neither discrete nor a box".into()),
        }
    }

    /// One action.
    fn one(&self, rng: &mut Rng) -> Res<Value> {
        Ok(match self {
            Actions::Discrete { n, start } => Value::Int(start + rng.below(*n) as i64),
            Actions::Box { shape, low, high } => {
                Value::Tensor(Tensor::from_slice(shape, &uniform(rng, low, high, 1))?)
            }
        })
    }

    /// The actions of `copies` copies, stacked for a vector step.
    fn batch(&self, rng: &mut Rng, copies: usize) -> Res<Value> {
        Ok(Value::Tensor(match self {
            Actions::Discrete { n, start } => {
                let a: Vec<i64> = (0..copies).map(|_| start + rng.below(*n) as i64).collect();
                Tensor::from_slice(&[copies], &a)?
            }
            Actions::Box { shape, low, high } => {
                let batched: Vec<usize> = std::iter::once(copies)
                    .chain(shape.iter().copied())
                    .collect();
                Tensor::from_slice(&batched, &uniform(rng, low, high, copies))?
            }
        }))
    }
}

/// `copies` draws of a box's every element, uniform in `[low, high)`.
fn uniform(rng: &mut Rng, low: &[f32], high: &[f32], copies: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(copies * low.len());
    for _ in 0..copies {
        v.extend(low.iter().zip(high).map(|(l, h)| rng.uniform(*l, *h)));
    }
    v
}

/// Step latencies (ns) of the timed loop and its wall time.
struct Timing {
    lat_ns: Vec<u64>,
    wall: Duration,
    requests: usize,
    resets: usize,
}

impl Timing {
    fn report(
        mut self,
        mode: &str,
        env_id: &str,
        env_steps_per_request: usize,
        extra: serde_json::Value,
    ) -> serde_json::Value {
        self.lat_ns.sort_unstable();
        let n = self.lat_ns.len();
        let q = |p: f64| self.lat_ns[((n as f64 * p) as usize).min(n - 1)] as f64 / 1000.0;
        let mean = self.lat_ns.iter().sum::<u64>() as f64 / n as f64 / 1000.0;
        let secs = self.wall.as_secs_f64();
        let mut out = serde_json::json!({
            "mode": mode,
            "env_id": env_id,
            "steps": n,
            "requests": n,
            "num_envs": env_steps_per_request,
            "resets": self.resets,
            "wall_s": secs,
            "steps_per_s": n as f64 / secs,
            "requests_per_s": self.requests as f64 / secs,
            "env_steps_per_s": (n * env_steps_per_request) as f64 / secs,
            "p50_us": q(0.50),
            "p90_us": q(0.90),
            "p99_us": q(0.99),
            "max_us": self.lat_ns[n - 1] as f64 / 1000.0,
            "mean_us": mean,
        });
        if let (Some(o), serde_json::Value::Object(e)) = (out.as_object_mut(), extra) {
            o.extend(e);
        }
        out
    }
}

fn warmup_of(a: &Args, default_div: usize) -> usize {
    a.warmup.unwrap_or((a.steps / default_div).max(50))
}

/// One step request: its round-trip latency and the resets it led to (untimed).
struct Stepped {
    lat_ns: u64,
    resets: usize,
}

impl Stepped {
    fn since(start: Instant, reset: bool) -> Stepped {
        Stepped {
            lat_ns: start.elapsed().as_nanos() as u64,
            resets: reset as usize,
        }
    }
}

/// `warmup` untimed steps, then `steps` timed ones.
async fn measure(
    warmup: usize,
    steps: usize,
    mut step: impl AsyncFnMut() -> Res<Stepped>,
) -> Res<Timing> {
    for _ in 0..warmup {
        step().await?;
    }
    let mut lat_ns = Vec::with_capacity(steps);
    let mut resets = 0;
    let t0 = Instant::now();
    for _ in 0..steps {
        let s = step().await?;
        lat_ns.push(s.lat_ns);
        resets += s.resets;
    }
    Ok(Timing {
        lat_ns,
        wall: t0.elapsed(),
        requests: steps + resets,
        resets,
    })
}

/// A single CartPole-v1 (or `--env`) instance, state observations.
async fn single(a: &Args) -> Res<serde_json::Value> {
    let c = a.client(a.url())?;
    let inst = c
        .create_instance(&CreateInstance::new(a.env.clone()).seed(a.seed))
        .await?;
    let id = inst.instance_id.clone();
    let actions = Actions::of(&inst.action_space)?;
    let mut rng = Rng::new(a.seed);
    let mut checksum = 0f64;
    c.reset(&id, &Reset::seeded(a.seed)).await?;
    let t = measure(warmup_of(a, 20), a.steps, async || {
        let action = actions.one(&mut rng)?;
        let start = Instant::now();
        let r = c.step(&id, &action).await?;
        let obs = r
            .observation
            .as_tensor()
            .ok_or("observation is no tensor")?
            .to_f32();
        let lat = Stepped::since(start, r.done());
        checksum += obs[0] as f64 + r.reward;
        if r.done() {
            c.reset(&id, &Reset::default()).await?;
        }
        Ok(lat)
    })
    .await?;
    c.close_instance(&id).await?;
    Ok(t.report(
        "single",
        &a.env,
        1,
        serde_json::json!({"checksum": checksum}),
    ))
}

/// One vector instance of `num_envs` copies (server-side autoreset).
async fn vector(a: &Args) -> Res<serde_json::Value> {
    let c = a.client(a.url())?;
    let inst = c
        .create_instance(
            &CreateInstance::new(a.env.clone())
                .seed(a.seed)
                .num_envs(a.num_envs),
        )
        .await?;
    let id = inst.instance_id.clone();
    let actions = Actions::of(&inst.action_space)?;
    let n = a.num_envs;
    let mut rng = Rng::new(a.seed);
    c.reset(&id, &Reset::seeded(a.seed)).await?;
    let mut checksum = 0f64;
    let mut episodes = 0usize;
    let t = measure(warmup_of(a, 20).min(200), a.steps, async || {
        let action = actions.batch(&mut rng, n)?;
        let start = Instant::now();
        let r = c.step_vector(&id, &action).await?;
        let obs = r
            .observation
            .as_tensor()
            .ok_or("observation is no tensor")?
            .to_f32();
        let lat = Stepped::since(start, false);
        if obs.len() != n * 4 && a.env == "CartPole-v1" {
            return Err(format!("observation has {} floats, want {}", obs.len(), n * 4).into());
        }
        checksum += obs[0] as f64 + r.reward.iter().sum::<f64>();
        episodes += r.autoreset.iter().filter(|&&x| x).count();
        Ok(lat)
    })
    .await?;
    c.close_instance(&id).await?;
    Ok(t.report(
        "vector",
        &a.env,
        n,
        serde_json::json!({"checksum": checksum, "episodes": episodes}),
    ))
}

/// Pixel observations `[size, size, 3]` uint8, decoded every step.
async fn pixels(a: &Args) -> Res<serde_json::Value> {
    let c = a.client(a.url())?;
    let inst = c
        .create_instance(
            &CreateInstance::new(a.env.clone())
                .seed(a.seed)
                .observation(ObservationConfig::pixels(a.size, a.size)),
        )
        .await?;
    let id = inst.instance_id.clone();
    let actions = Actions::of(&inst.action_space)?;
    let want = (a.size as usize) * (a.size as usize) * 3;
    let mut rng = Rng::new(a.seed);
    let mut checksum = 0u64;
    let mut bytes_per_frame = 0usize;
    c.reset(&id, &Reset::seeded(a.seed)).await?;
    let t = measure(warmup_of(a, 10).min(100), a.steps, async || {
        let action = actions.one(&mut rng)?;
        let start = Instant::now();
        let r = c.step(&id, &action).await?;
        let frame = r
            .observation
            .as_tensor()
            .ok_or("observation is no tensor")?
            .to_u8();
        let lat = Stepped::since(start, r.done());
        if frame.len() != want {
            return Err(format!("frame has {} bytes, want {want}", frame.len()).into());
        }
        bytes_per_frame = frame.len();
        checksum = checksum.wrapping_add(frame[frame.len() / 2] as u64);
        if r.done() {
            c.reset(&id, &Reset::default()).await?;
        }
        Ok(lat)
    })
    .await?;
    c.close_instance(&id).await?;
    let extra =
        serde_json::json!({"checksum": checksum, "frame_bytes": bytes_per_frame, "size": a.size});
    Ok(t.report("pixels", &a.env, 1, extra))
}

/// One server's vector instance in `fleet` mode.
struct Shard {
    client: Client,
    id: String,
    copies: usize,
}

/// `num_envs` copies spread over the servers, stepped in lockstep with the
/// servers concurrently (as the agent's `VecEnv`); a step's latency is the
/// slowest server's.
async fn fleet(a: &Args) -> Res<serde_json::Value> {
    let servers = a.urls.len().min(a.num_envs);
    let mut shards = Vec::new();
    let mut actions = None;
    for (s, url) in a.urls.iter().take(servers).enumerate() {
        let copies = a.num_envs / servers + usize::from(s < a.num_envs % servers);
        let client = a.client(url)?;
        let request = CreateInstance {
            num_envs: Some(copies),
            vectorization: Vectorization::Sync,
            ..CreateInstance::new(a.env.clone())
        };
        let inst = client.create_instance(&request).await?;
        actions = Some(Actions::of(&inst.action_space)?);
        shards.push(Shard {
            client,
            id: inst.instance_id,
            copies,
        });
    }
    let actions = actions.ok_or("no server")?;
    let mut offset = 0;
    for shard in &shards {
        let seed = a.seed + offset as u64;
        shard.client.reset(&shard.id, &Reset::seeded(seed)).await?;
        offset += shard.copies;
    }
    let mut rng = Rng::new(a.seed);
    let mut checksum = 0f64;
    let mut episodes = 0usize;
    let t = measure(warmup_of(a, 20).min(200), a.steps, async || {
        let mut handles = Vec::with_capacity(shards.len());
        let start = Instant::now();
        for shard in &shards {
            let action = actions.batch(&mut rng, shard.copies)?;
            let (client, id) = (shard.client.clone(), shard.id.clone());
            handles.push(tokio::spawn(async move {
                let r = client.step_vector(&id, &action).await?;
                let obs = r.observation.as_tensor().map(|t| t.to_f32());
                Ok::<_, protocol::Error>((r, obs))
            }));
        }
        for handle in handles {
            let (r, obs) = handle.await??;
            let obs = obs.ok_or("observation is no tensor")?;
            checksum += obs[0] as f64 + r.reward.iter().sum::<f64>();
            episodes += r.autoreset.iter().filter(|&&x| x).count();
        }
        Ok(Stepped::since(start, false))
    })
    .await?;
    for shard in &shards {
        shard.client.close_instance(&shard.id).await?;
    }
    let copies: Vec<usize> = shards.iter().map(|s| s.copies).collect();
    let extra = serde_json::json!({
        "checksum": checksum, "episodes": episodes, "servers": servers, "copies": copies,
    });
    Ok(t.report("fleet", &a.env, a.num_envs, extra))
}

/// The Flask baseline: gym-http-api style routes, nested-list observations.
async fn flask(a: &Args) -> Res<serde_json::Value> {
    use reqwest::header::CONTENT_TYPE;
    // Same settings as protocol::Client's pool.
    let http = reqwest::Client::builder()
        .tcp_nodelay(true)
        .no_proxy()
        .pool_idle_timeout(Duration::from_secs(4))
        .connect_timeout(Duration::from_secs(5))
        .build()?;
    let base = a.url().trim_end_matches('/').to_string();
    async fn post(
        http: &reqwest::Client,
        url: &str,
        body: &serde_json::Value,
    ) -> Res<serde_json::Value> {
        let r = http
            .post(url)
            .header(CONTENT_TYPE, "application/json")
            .body(serde_json::to_vec(body)?)
            .timeout(Duration::from_secs(60))
            .send()
            .await?;
        let status = r.status();
        let bytes = r.bytes().await?;
        if !status.is_success() {
            return Err(
                format!("{url}: HTTP {status}: {}", String::from_utf8_lossy(&bytes)).into(),
            );
        }
        Ok(serde_json::from_slice(&bytes)?)
    }
    let created = post(
        &http,
        &format!("{base}/v1/envs/"),
        &serde_json::json!({"env_id": a.env, "seed": a.seed}),
    )
    .await?;
    let id = created["instance_id"]
        .as_str()
        .ok_or("no instance_id")?
        .to_string();
    let reset_url = format!("{base}/v1/envs/{id}/reset/");
    let step_url = format!("{base}/v1/envs/{id}/step/");
    let space = http
        .get(format!("{base}/v1/envs/{id}/action_space/"))
        .send()
        .await?
        .bytes()
        .await?;
    let space: serde_json::Value = serde_json::from_slice(&space)?;
    let n_actions = space["info"]["n"]
        .as_u64()
        .ok_or("flask mode needs a discrete action space")?;
    post(&http, &reset_url, &serde_json::json!({})).await?;
    let mut rng = Rng::new(a.seed);
    let mut checksum = 0f64;
    let t = measure(warmup_of(a, 20), a.steps, async || {
        let body = serde_json::json!({"action": rng.below(n_actions), "render": false});
        let start = Instant::now();
        let r = post(&http, &step_url, &body).await?;
        let obs: Vec<f32> = r["observation"]
            .as_array()
            .ok_or("observation is no list")?
            .iter()
            .map(|x| x.as_f64().unwrap_or(f64::NAN) as f32)
            .collect();
        let done = r["done"].as_bool().ok_or("no done")?;
        let lat = Stepped::since(start, done);
        checksum += obs[0] as f64 + r["reward"].as_f64().unwrap_or(0.0);
        if done {
            post(&http, &reset_url, &serde_json::json!({})).await?;
        }
        Ok(lat)
    })
    .await?;
    let _ = post(
        &http,
        &format!("{base}/v1/envs/{id}/close/"),
        &serde_json::json!({}),
    )
    .await;
    Ok(t.report(
        "flask",
        &a.env,
        1,
        serde_json::json!({"checksum": checksum}),
    ))
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let a = parse_args();
    let result = match a.mode.as_str() {
        "single" => single(&a).await,
        "vector" => vector(&a).await,
        "pixels" => pixels(&a).await,
        "flask" => flask(&a).await,
        "fleet" => fleet(&a).await,
        _ => usage(),
    };
    match result {
        Ok(report) => println!("{report}"),
        Err(e) => {
            eprintln!("bench_client {}: {e}", a.mode);
            std::process::exit(1);
        }
    }
}
