//! Which requests go through a proxy: the standard environment variables
//! (`HTTP_PROXY`, `HTTPS_PROXY`, `ALL_PROXY`, `NO_PROXY` and their lower-case
//! forms, read as curl reads them), except that a loopback server is always
//! reached directly: a proxy elsewhere cannot reach this machine's loopback.

use std::net::IpAddr;

use hyper_util::client::proxy::matcher::Matcher;
use reqwest::Url;

/// The proxy the standard environment variables name for `url` (its
/// address, without credentials), or `None` when `url` is reached directly.
pub fn proxy_for(url: &Url) -> Option<String> {
    proxy_in(&Matcher::from_env(), url)
}

/// [`proxy_for`] with the rules of `matcher` instead of the environment's.
pub(crate) fn proxy_in(matcher: &Matcher, url: &Url) -> Option<String> {
    if is_loopback(url) {
        return None;
    }
    let uri: http::Uri = url.as_str().parse().ok()?;
    matcher.intercept(&uri).map(|i| i.uri().to_string())
}

/// 127.0.0.0/8, ::1, `localhost` and names under `.localhost` (RFC 6761).
pub fn is_loopback(url: &Url) -> bool {
    let Some(host) = url.host_str() else {
        return false;
    };
    match host
        .trim_start_matches('[')
        .trim_end_matches(']')
        .parse::<IpAddr>()
    {
        Ok(ip) => ip.is_loopback(),
        Err(_) => {
            let name = host.trim_end_matches('.').to_ascii_lowercase();
            name == "localhost" || name.ends_with(".localhost")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn url(s: &str) -> Url {
        Url::parse(s).unwrap()
    }

    #[test]
    fn loopback_servers_are_reached_directly_whatever_the_rules() {
        let all = Matcher::builder().all("http://proxy.example:3128").build();
        for direct in [
            "http://127.0.0.1:8000",
            "http://127.3.2.1:8000",
            "http://[::1]:8000",
            "http://localhost:8000",
            "http://LOCALHOST.:8000",
            "http://envs.localhost:8000",
        ] {
            assert_eq!(proxy_in(&all, &url(direct)), None, "{direct}");
        }
        for proxied in [
            "http://10.0.0.5:8000",
            "http://env-server:8000",
            "https://envs.example",
        ] {
            assert_eq!(
                proxy_in(&all, &url(proxied)).as_deref(),
                Some("http://proxy.example:3128/"),
                "{proxied}"
            );
        }
    }

    #[test]
    fn no_proxy_and_the_scheme_pick_the_rest() {
        let rules = Matcher::builder()
            .http("http://web-proxy:3128")
            .no("env-server, 10.1.0.0/16")
            .build();
        for direct in [
            "http://env-server:8000",
            "http://a.env-server:8000",
            "http://10.1.2.3:8000",
            // HTTPS_PROXY is not set, nor ALL_PROXY.
            "https://envs.example",
        ] {
            assert_eq!(proxy_in(&rules, &url(direct)), None, "{direct}");
        }
        assert_eq!(
            proxy_in(&rules, &url("http://10.2.0.1:8000")).as_deref(),
            Some("http://web-proxy:3128/")
        );
        assert_eq!(
            proxy_in(&Matcher::builder().build(), &url("http://envs.example")),
            None
        );
    }
}
