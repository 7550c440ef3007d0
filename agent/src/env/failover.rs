//! Surviving a lost env-server: which failures mean an instance is gone
//! while the run can go on, the backoff between tries, and making the
//! instance again on a live server.
//!
//! Everything that happens is an [`ServerEvent`]: logged when it happens,
//! and kept until the training loop takes it for `metrics.jsonl`.

use std::fmt;
use std::ops::Range;
use std::time::Duration;

use anyhow::Result;
use protocol::{Client, ProblemCode};
use serde_json::json;
use tokio::time::Instant;

/// The first wait after a failed try; each next one doubles, up to [`MAX_DELAY`].
const FIRST_DELAY: Duration = Duration::from_millis(250);
const MAX_DELAY: Duration = Duration::from_secs(8);

/// How an instance was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Loss {
    /// No answer: connection refused or reset, a timeout, a gateway's 502-504.
    Unreachable,
    /// The server answers, but the instance is gone: 404 `unknown_instance`
    /// (the server restarted, or reaped it), 500 `worker_died` or 504
    /// `env_timeout` (a hung env; the server broke the instance).
    InstanceGone,
}

impl Loss {
    /// The loss `err` reports, if it is one: `None` for every other failure
    /// (a 4xx of a bad request, an env that raised), which ends the run.
    pub fn of(err: &anyhow::Error) -> Option<Loss> {
        use protocol::Error as E;
        match protocol_error(err)? {
            E::Transport(_) | E::Timeout(_) => Some(Loss::Unreachable),
            E::Http {
                status: 502..=504, ..
            } => Some(Loss::Unreachable),
            E::Problem {
                code:
                    ProblemCode::UnknownInstance | ProblemCode::WorkerDied | ProblemCode::EnvTimeout,
                ..
            } => Some(Loss::InstanceGone),
            _ => None,
        }
    }

    fn as_str(self) -> &'static str {
        match self {
            Loss::Unreachable => "unreachable",
            Loss::InstanceGone => "instance_gone",
        }
    }
}

/// The protocol error in `err`'s chain, if any.
fn protocol_error(err: &anyhow::Error) -> Option<&protocol::Error> {
    err.chain()
        .find_map(|c| c.downcast_ref::<protocol::Error>())
}

/// What a lost instance was for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// The actors of one shard of the vector env.
    Actors(Range<usize>),
    Evaluation,
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Role::Actors(r) if r.len() == 1 => write!(f, "actor {}", r.start),
            Role::Actors(r) => write!(f, "actors {}..{}", r.start, r.end),
            Role::Evaluation => f.write_str("the evaluation env"),
        }
    }
}

impl Role {
    fn json(&self) -> serde_json::Value {
        match self {
            Role::Actors(r) => json!({"role": "actors", "actors": r.clone().collect::<Vec<_>>()}),
            Role::Evaluation => json!({"role": "evaluation"}),
        }
    }
}

/// One thing that happened to a server or to an instance on it.
#[derive(Debug, Clone, PartialEq)]
pub enum ServerEvent {
    /// `role`'s instance on `server` failed with `error`.
    Lost {
        server: String,
        role: Role,
        loss: Loss,
        error: String,
    },
    /// A server that did not answer does again, `after_s` after it stopped.
    Recovered { server: String, after_s: f64 },
    /// `role`'s instance was made again on `to` (`from` is where it was lost).
    Recreated {
        role: Role,
        from: String,
        to: String,
        instance_id: String,
    },
    /// No server took a lost instance in time: the run stops.
    GaveUp(GaveUp),
}

impl ServerEvent {
    /// The `metrics.jsonl` record, but for `step`, which the loop adds.
    pub fn record(&self) -> serde_json::Value {
        let mut r = match self {
            ServerEvent::Lost {
                server,
                role,
                loss,
                error,
            } => {
                let mut r = role.json();
                r["event"] = json!("lost");
                r["server"] = json!(server);
                r["loss"] = json!(loss.as_str());
                r["error"] = json!(error);
                r
            }
            ServerEvent::Recovered { server, after_s } => {
                json!({"event": "recovered", "server": server, "after_s": after_s})
            }
            ServerEvent::Recreated {
                role,
                from,
                to,
                instance_id,
            } => {
                let mut r = role.json();
                r["event"] = json!("recreated");
                r["server"] = json!(to);
                r["from"] = json!(from);
                r["moved"] = json!(from != to);
                r["instance_id"] = json!(instance_id);
                r
            }
            ServerEvent::GaveUp(GaveUp {
                server,
                role,
                after_s,
                error,
            }) => {
                let mut r = role.json();
                r["event"] = json!("gave_up");
                r["server"] = json!(server);
                r["after_s"] = json!(after_s);
                r["error"] = json!(error);
                r
            }
        };
        r["kind"] = json!("server");
        r
    }

    fn log(&self) {
        match self {
            ServerEvent::Lost {
                server,
                role,
                error,
                ..
            } => tracing::warn!(server, "lost {role}: {error}"),
            ServerEvent::Recovered { server, after_s } => {
                tracing::info!(server, after_s, "env-server answers again")
            }
            ServerEvent::Recreated { role, from, to, .. } => {
                tracing::info!(server = to, from, "{role} recreated")
            }
            ServerEvent::GaveUp(GaveUp {
                server,
                role,
                after_s,
                error,
            }) => tracing::error!(server, after_s, "gave up on {role}: {error}"),
        }
    }
}

/// The run stops: no server took a lost instance within `server_retry_s`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "gave up on env-server {server}: {role} lost there found no live server in {after_s:.0} s \
     (server_retry_s); last error: {error}"
)]
pub struct GaveUp {
    pub server: String,
    pub role: Role,
    pub after_s: f64,
    pub error: String,
}

/// The waits between tries: [`FIRST_DELAY`], doubling, at most
/// [`MAX_DELAY`], and none past `limit` after the first failure.
#[derive(Debug)]
pub struct Backoff {
    started: Instant,
    deadline: Instant,
    delay: Duration,
}

impl Backoff {
    pub fn new(limit: Duration) -> Backoff {
        let started = Instant::now();
        Backoff {
            started,
            deadline: started + limit,
            delay: FIRST_DELAY,
        }
    }

    /// Sleeps before the next try; false, at once, when the limit has
    /// passed (the caller gives up). The last wait ends at the limit, so a
    /// last try comes then.
    pub async fn wait(&mut self) -> bool {
        let now = Instant::now();
        if now >= self.deadline {
            return false;
        }
        tokio::time::sleep(self.delay.min(self.deadline - now)).await;
        self.delay = (self.delay * 2).min(MAX_DELAY);
        true
    }

    pub fn elapsed(&self) -> Duration {
        self.started.elapsed()
    }
}

/// The servers a set of instances lives on, which of them do not answer,
/// and the events so far.
#[derive(Debug, Clone)]
pub struct Failover {
    servers: Vec<Client>,
    limit: Duration,
    /// Since when each server has not answered (`None`: it answers, as far
    /// as this knows).
    down: Vec<Option<Instant>>,
    events: Vec<ServerEvent>,
}

impl Failover {
    /// Gives up on a lost instance after `limit` without a server to take it.
    pub fn new(servers: &[Client], limit: Duration) -> Failover {
        Failover {
            servers: servers.to_vec(),
            limit,
            down: vec![None; servers.len()],
            events: Vec::new(),
        }
    }

    pub fn servers(&self) -> &[Client] {
        &self.servers
    }

    /// The events since the last call, oldest first.
    pub fn take_events(&mut self) -> Vec<ServerEvent> {
        std::mem::take(&mut self.events)
    }

    fn push(&mut self, event: ServerEvent) {
        event.log();
        self.events.push(event);
    }

    /// Records that `role`'s instance on server `from` failed with `err`.
    pub fn lost(&mut self, from: usize, role: &Role, loss: Loss, err: &anyhow::Error) {
        if loss == Loss::Unreachable && self.down[from].is_none() {
            self.down[from] = Some(Instant::now());
        }
        self.push(ServerEvent::Lost {
            server: self.servers[from].name().to_owned(),
            role: role.clone(),
            loss,
            error: format!("{err:#}"),
        });
    }

    /// Makes `role`'s instance again with `create`, on a live server: the
    /// same one first when it still answers, else the others first (those
    /// known down last, `from` last of all). Rounds over the servers back
    /// off until `limit` after the loss, then it is [`GaveUp`]. A server
    /// that fails as lost, or is full (`too_many_instances`), passes to the
    /// next; any other failure is returned. The second value of the answer
    /// is the server's index, and `id` names the instance for the event.
    pub async fn replace<T>(
        &mut self,
        from: usize,
        loss: Loss,
        role: &Role,
        id: impl Fn(&T) -> String,
        mut create: impl AsyncFnMut(&Client) -> Result<T>,
    ) -> Result<(T, usize)> {
        let mut backoff = Backoff::new(self.limit);
        loop {
            let mut last = None;
            for j in self.order(from, loss) {
                match create(&self.servers[j]).await {
                    Ok(made) => {
                        if let Some(since) = self.down[j].take() {
                            self.push(ServerEvent::Recovered {
                                server: self.servers[j].name().to_owned(),
                                after_s: since.elapsed().as_secs_f64(),
                            });
                        }
                        self.push(ServerEvent::Recreated {
                            role: role.clone(),
                            from: self.servers[from].name().to_owned(),
                            to: self.servers[j].name().to_owned(),
                            instance_id: id(&made),
                        });
                        return Ok((made, j));
                    }
                    Err(e) => {
                        let full = matches!(
                            protocol_error(&e).and_then(protocol::Error::code),
                            Some(ProblemCode::TooManyInstances | ProblemCode::BudgetFull)
                        );
                        match Loss::of(&e) {
                            Some(Loss::Unreachable) => {
                                self.down[j].get_or_insert_with(Instant::now);
                            }
                            Some(Loss::InstanceGone) => {}
                            None if full => {}
                            None => return Err(e),
                        }
                        last = Some(e);
                    }
                }
            }
            if !backoff.wait().await {
                let gave_up = GaveUp {
                    server: self.servers[from].name().to_owned(),
                    role: role.clone(),
                    after_s: backoff.elapsed().as_secs_f64(),
                    error: last.map_or_else(String::new, |e| format!("{e:#}")),
                };
                self.push(ServerEvent::GaveUp(gave_up.clone()));
                return Err(gave_up.into());
            }
        }
    }

    /// Runs `work` on `env`; while that fails because `env` was lost, makes
    /// `env` again with `make` ([`Failover::replace`]) and runs `work` again
    /// from its start (a rerun of a seeded evaluation gives the same returns).
    /// `env` is on the server whose base URL `server_of` gives.
    pub async fn rerun<E, T>(
        &mut self,
        env: &mut E,
        role: &Role,
        server_of: impl Fn(&E) -> &str,
        make: impl AsyncFn(&Client) -> Result<E>,
        work: impl AsyncFn(&E) -> Result<T>,
    ) -> Result<T> {
        loop {
            let err = match work(env).await {
                Ok(done) => return Ok(done),
                Err(e) => e,
            };
            let Some(loss) = Loss::of(&err) else {
                return Err(err);
            };
            let from = self
                .servers
                .iter()
                .position(|c| c.name() == server_of(env))
                .expect("the env is on one of the run's servers");
            self.lost(from, role, loss, &err);
            let (made, _) = self
                .replace(from, loss, role, |e| server_of(e).to_owned(), &make)
                .await?;
            *env = made;
        }
    }

    /// The servers to try, in order, for an instance lost on `from`.
    fn order(&self, from: usize, loss: Loss) -> Vec<usize> {
        let n = self.servers.len();
        let first = match loss {
            Loss::InstanceGone => from,
            Loss::Unreachable => from + 1,
        };
        let mut order: Vec<usize> = (0..n).map(|k| (first + k) % n).collect();
        order.sort_by_key(|&j| self.down[j].is_some());
        order
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem(status: u16, code: &str) -> anyhow::Error {
        let body = json!({"type": format!("urn:env-server:problem:{code}"), "title": "t",
            "status": status, "code": code, "detail": "d"});
        anyhow::Error::new(protocol::Error::Problem {
            status,
            code: ProblemCode::from(code.to_owned()),
            detail: "d".into(),
            body: Box::new(body),
        })
        .context("step the actors' envs")
    }

    #[test]
    fn which_failures_are_losses() {
        assert_eq!(
            Loss::of(&problem(404, "unknown_instance")),
            Some(Loss::InstanceGone)
        );
        assert_eq!(
            Loss::of(&problem(500, "worker_died")),
            Some(Loss::InstanceGone)
        );
        for (status, code) in [
            (422, "invalid_action"),
            (400, "invalid_request"),
            (409, "instance_broken"),
            (500, "env_error"),
            (500, "internal_error"),
            (401, "unauthorized"),
        ] {
            assert_eq!(Loss::of(&problem(status, code)), None, "{code}");
        }
        let gateway = |status| {
            anyhow::Error::new(protocol::Error::Http {
                status,
                body: "<html>".into(),
            })
        };
        assert_eq!(Loss::of(&gateway(502)), Some(Loss::Unreachable));
        assert_eq!(Loss::of(&gateway(504)), Some(Loss::Unreachable));
        assert_eq!(Loss::of(&gateway(500)), None);
        assert_eq!(Loss::of(&anyhow::anyhow!("no protocol error")), None);
    }

    #[tokio::test(start_paused = true)]
    async fn backoff_doubles_to_its_cap_and_ends_at_the_limit() {
        let mut b = Backoff::new(Duration::from_secs(20));
        let start = Instant::now();
        let mut waits = Vec::new();
        let mut at = start;
        while b.wait().await {
            waits.push(at.elapsed().as_millis());
            at = Instant::now();
        }
        assert_eq!(waits, [250, 500, 1000, 2000, 4000, 8000, 4250]);
        assert_eq!(start.elapsed(), Duration::from_secs(20));
        assert!(!b.wait().await, "still given up");
        assert_eq!(start.elapsed(), Duration::from_secs(20), "without waiting");
    }

    /// A gateway's 503: the server behind it is not there.
    fn unreachable() -> anyhow::Error {
        anyhow::Error::new(protocol::Error::Http {
            status: 503,
            body: "no healthy upstream".into(),
        })
    }

    /// Clients of two servers; the tests' `create` closures never call them.
    fn two_servers() -> Vec<Client> {
        ["http://10.0.0.1:8000", "http://10.0.0.2:8000"]
            .into_iter()
            .map(|u| Client::new(u).unwrap())
            .collect()
    }

    #[tokio::test(start_paused = true)]
    async fn replace_tries_the_others_first_and_gives_up_after_the_limit() {
        let servers = two_servers();
        let mut f = Failover::new(&servers, Duration::from_secs(3));
        let role = Role::Actors(2..4);
        f.lost(0, &role, Loss::Unreachable, &unreachable());
        let mut tried = Vec::new();
        let started = Instant::now();
        let err = f
            .replace(
                0,
                Loss::Unreachable,
                &role,
                |_| String::new(),
                async |c| -> Result<()> {
                    tried.push(c.base_url().to_owned());
                    Err(unreachable())
                },
            )
            .await
            .unwrap_err();
        assert_eq!(started.elapsed(), Duration::from_secs(3));
        // Rounds at 0, 0.25, 0.75, 1.75 and 3 s, the other server first in each.
        let round = [servers[1].base_url(), servers[0].base_url()];
        assert_eq!(tried, round.repeat(5));
        let gave_up = err.downcast_ref::<GaveUp>().expect("a GaveUp");
        assert_eq!(gave_up.server, servers[0].base_url());
        assert!(err.to_string().contains(servers[0].base_url()), "{err}");
        let events = f.take_events();
        assert_eq!(events.len(), 2, "{events:?}");
        assert!(matches!(&events[0], ServerEvent::Lost { .. }));
        assert!(matches!(&events[1], ServerEvent::GaveUp(g) if g.after_s == 3.0));
        assert_eq!(events[1].record()["actors"], json!([2, 3]));
        assert_eq!(events[1].record()["kind"], "server");
    }

    #[tokio::test(start_paused = true)]
    async fn a_server_that_answers_again_is_recovered() {
        let servers = two_servers();
        let mut f = Failover::new(&servers, Duration::from_secs(60));
        let role = Role::Evaluation;
        f.lost(0, &role, Loss::Unreachable, &unreachable());
        f.lost(1, &role, Loss::Unreachable, &unreachable());
        let mut tries = 0;
        let started = Instant::now();
        let (made, on) = f
            .replace(
                1,
                Loss::Unreachable,
                &role,
                |id: &String| id.clone(),
                async |c| {
                    tries += 1;
                    // Server 1 comes back for the fourth try (the second round).
                    if tries >= 4 && c.base_url() == servers[1].base_url() {
                        return Ok("new".to_string());
                    }
                    Err(unreachable())
                },
            )
            .await
            .unwrap();
        assert_eq!((made.as_str(), on, tries), ("new", 1, 4));
        assert_eq!(started.elapsed(), Duration::from_millis(250));
        let events = f.take_events();
        assert!(
            matches!(&events[2], ServerEvent::Recovered { server, after_s }
                if server == servers[1].base_url() && *after_s == 0.25),
            "{events:?}"
        );
        let ServerEvent::Recreated { from, to, .. } = &events[3] else {
            panic!("{events:?}")
        };
        assert_eq!(
            (from.as_str(), to.as_str()),
            (servers[1].base_url(), servers[1].base_url())
        );
        assert_eq!(events[3].record()["moved"], false);
    }

    #[tokio::test(start_paused = true)]
    async fn a_lost_instance_on_a_live_server_goes_back_there_first() {
        let servers = two_servers();
        let mut f = Failover::new(&servers, Duration::from_secs(60));
        let mut tried = Vec::new();
        f.replace(
            1,
            Loss::InstanceGone,
            &Role::Evaluation,
            |_| String::new(),
            async |c| {
                tried.push(c.base_url().to_owned());
                Ok(())
            },
        )
        .await
        .unwrap();
        assert_eq!(tried, [servers[1].base_url()]);
    }

    #[tokio::test(start_paused = true)]
    async fn other_failures_are_not_retried() {
        let servers = two_servers();
        let mut f = Failover::new(&servers, Duration::from_secs(60));
        let mut tries = 0;
        let err = f
            .replace(
                0,
                Loss::InstanceGone,
                &Role::Evaluation,
                |_| String::new(),
                async |_| -> Result<()> {
                    tries += 1;
                    Err(problem(422, "invalid_kwargs"))
                },
            )
            .await
            .unwrap_err();
        assert_eq!(tries, 1);
        assert!(err.downcast_ref::<GaveUp>().is_none(), "{err:#}");
    }

    #[tokio::test(start_paused = true)]
    async fn rerun_runs_the_work_again_on_a_new_env() {
        let servers = two_servers();
        let mut f = Failover::new(&servers, Duration::from_secs(60));
        // An "env" is the base URL of its server; the first one's is lost.
        let mut env = servers[0].base_url().to_owned();
        let runs = std::cell::Cell::new(0);
        let done = f
            .rerun(
                &mut env,
                &Role::Evaluation,
                |e| e.as_str(),
                async |c| Ok(c.base_url().to_owned()),
                async |e| {
                    runs.set(runs.get() + 1);
                    if e == servers[0].base_url() {
                        return Err(unreachable());
                    }
                    Ok(e.clone())
                },
            )
            .await
            .unwrap();
        assert_eq!((done.as_str(), runs.get()), (servers[1].base_url(), 2));
        assert_eq!(env, servers[1].base_url());
        let events = f.take_events();
        assert!(matches!(
            &events[0],
            ServerEvent::Lost {
                loss: Loss::Unreachable,
                ..
            }
        ));
        assert!(matches!(&events[1], ServerEvent::Recreated { .. }));
    }
}
