//! One server per address of a name: a compose service scaled to several
//! containers, or a Kubernetes headless Service, is one name with an address
//! per replica. Each replica holds its own instances, so the agent talks to
//! each through a client pinned to its address (the URL and the Host header
//! keep the name, which the server's Host allowlist checks) and never relies
//! on whatever balances the name.

use std::net::{IpAddr, SocketAddr};

use anyhow::{Context, Result};
use protocol::{Client, ClientBuilder, Url};

/// The clients for `url`: one per replica when its host is a name with
/// several addresses, else one. `builder` sets what every client shares
/// (the token).
pub async fn expand(url: &str, builder: impl Fn(&str) -> ClientBuilder) -> Result<Vec<Client>> {
    let parsed = Url::parse(url).with_context(|| format!("--env-url {url} is not a URL"))?;
    let one = || -> Result<Vec<Client>> {
        Ok(vec![builder(url)
            .build()
            .with_context(|| format!("client for {url}"))?])
    };
    if let Some(proxy) = protocol::proxy_for(&parsed) {
        // The proxy resolves the name, so its replicas cannot be told apart here.
        tracing::info!(url, proxy, "env-server reached through a proxy");
        return one();
    }
    let (Some(host), Some(port)) = (parsed.host_str(), parsed.port_or_known_default()) else {
        return one();
    };
    if host
        .trim_start_matches('[')
        .trim_end_matches(']')
        .parse::<IpAddr>()
        .is_ok()
    {
        return one();
    }
    let found = tokio::net::lookup_host((host, port))
        .await
        .with_context(|| format!("resolve {host} (of --env-url {url})"))?;
    let addrs = replicas(found);
    if addrs.len() < 2 {
        return one();
    }
    tracing::info!(url, addresses = ?addrs, "one env-server per address of {host}");
    pinned(url, &addrs, builder)
}

/// The distinct addresses of `found` in the family of its first one, sorted.
/// One family only: a dual-stack replica has an IPv4 and an IPv6 address, and
/// must count once (it may not even listen on both).
pub fn replicas(found: impl IntoIterator<Item = SocketAddr>) -> Vec<SocketAddr> {
    let mut found = found.into_iter().peekable();
    let Some(v4) = found.peek().map(SocketAddr::is_ipv4) else {
        return Vec::new();
    };
    let mut addrs: Vec<SocketAddr> = found.filter(|a| a.is_ipv4() == v4).collect();
    addrs.sort();
    addrs.dedup();
    addrs
}

/// One client for `url` per address, each connecting to its address only.
pub fn pinned(
    url: &str,
    addrs: &[SocketAddr],
    builder: impl Fn(&str) -> ClientBuilder,
) -> Result<Vec<Client>> {
    addrs
        .iter()
        .map(|&addr| {
            builder(url)
                .pin(addr)
                .build()
                .with_context(|| format!("client for {url} at {addr}"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::local::LocalServer;
    use protocol::CreateInstance;

    fn addr(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn replicas_are_the_distinct_addresses_of_the_first_family_sorted() {
        let found = [
            "10.0.0.9:80",
            "[fd00::2]:80",
            "10.0.0.3:80",
            "10.0.0.9:80",
            "10.0.0.5:80",
        ];
        assert_eq!(
            replicas(found.map(addr)),
            ["10.0.0.3:80", "10.0.0.5:80", "10.0.0.9:80"].map(addr)
        );
        // localhost as a dual-stack resolver lists it: one server, not two.
        assert_eq!(
            replicas(["[::1]:8000", "127.0.0.1:8000"].map(addr)),
            [addr("[::1]:8000")]
        );
        assert!(replicas([]).is_empty());
    }

    #[tokio::test]
    async fn an_ip_literal_or_a_name_with_one_address_is_one_server() {
        let builder = |u: &str| Client::builder(u);
        for url in ["http://127.0.0.1:9", "http://[::1]:9", "http://localhost:9"] {
            assert_eq!(expand(url, builder).await.unwrap().len(), 1, "{url}");
        }
    }

    /// Two servers on one port of two loopback addresses, both answering to
    /// the made-up name `envs.test`: each pinned client reaches its own.
    #[tokio::test(flavor = "current_thread")]
    async fn pinned_clients_reach_one_replica_each_under_the_name() {
        let port = std::net::TcpListener::bind("127.0.0.2:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let hosts = ["127.0.0.2", "127.0.0.3"];
        let _servers: Vec<LocalServer> = hosts
            .iter()
            .map(|host| {
                [
                    "--log-level",
                    "warning",
                    "--host",
                    host,
                    "--allow-host",
                    "envs.test",
                ]
                .iter()
                .fold(LocalServer::builder(), |b, a| b.arg(a))
                .arg("--port")
                .arg(port.to_string())
                .start()
                .unwrap()
            })
            .collect();
        let url = format!("http://envs.test:{port}");
        let addrs = hosts.map(|h| addr(&format!("{h}:{port}")));
        let clients = pinned(&url, &addrs, |u| Client::builder(u)).unwrap();
        assert_eq!(clients.len(), 2);
        let made = clients[0]
            .create_instance(&CreateInstance::new("CartPole-v1"))
            .await
            .unwrap();
        assert_eq!(clients[0].instances().await.unwrap().len(), 1);
        assert!(
            clients[1].instances().await.unwrap().is_empty(),
            "the second replica has none"
        );
        assert_eq!(clients[0].base_url(), url);
        clients[0].close_instance(&made.instance_id).await.unwrap();
        // Unpinned, the made-up name resolves nowhere.
        assert!(Client::new(url.as_str()).unwrap().health().await.is_err());
    }
}
