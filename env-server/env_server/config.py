"""Server settings, the allowlist file format and plugin loading."""

from __future__ import annotations

import importlib
import ipaddress
import os
import resource
from dataclasses import dataclass, field

from . import catalog

PLUGINS_VAR = "ENV_SERVER_PLUGINS"
TOKEN_VAR = "ENV_SERVER_TOKEN"
TOKEN_FILE_VAR = "ENV_SERVER_TOKEN_FILE"
INSECURE_VAR = "ENV_SERVER_INSECURE_NO_TOKEN"
ALLOW_HOSTS_VAR = "ENV_SERVER_ALLOW_HOSTS"
# The Host header values a loopback server answers by default, each with any port.
LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "[::1]")
WILDCARD_ADDRESSES = ("", "0.0.0.0", "::")


def _token_from_env() -> str | None:
    """$ENV_SERVER_TOKEN, else the first line of the file $ENV_SERVER_TOKEN_FILE names.

    The file is how Docker and Kubernetes secrets arrive (/run/secrets/NAME).
    """
    token = os.environ.get(TOKEN_VAR)
    if token:
        return token
    path = os.environ.get(TOKEN_FILE_VAR)
    if not path:
        return None
    try:
        with open(path, encoding="utf-8") as f:
            token = f.readline().strip()
    except OSError as e:
        raise ValueError(f"{TOKEN_FILE_VAR}: cannot read {path}: {e.strerror}") from None
    if not token:
        raise ValueError(f"{TOKEN_FILE_VAR}: {path} holds no token")
    return token


def insecure_from_env() -> bool:
    """$ENV_SERVER_INSECURE_NO_TOKEN as a switch: 1, true or yes turn it on."""
    value = os.environ.get(INSECURE_VAR, "").strip().lower()
    if value in ("", "0", "false", "no"):
        return False
    if value in ("1", "true", "yes"):
        return True
    raise ValueError(f"{INSECURE_VAR}: {value!r} is not one of 1, true, yes, 0, false, no")


def parse_host(text: str) -> tuple[str, int | None]:
    """`name`, `name:port`, `[v6]` or `[v6]:port` as (lower-cased host, port or None).

    The form of a Host header (RFC 9110, 7.2); raises ValueError for anything else.
    """
    text = text.lower()
    if text.startswith("["):
        end = text.find("]")
        if end < 0:
            raise ValueError(f"unclosed [ in {text!r}")
        host, rest = text[: end + 1], text[end + 1 :]
        if rest and not rest.startswith(":"):
            raise ValueError(f"{text!r} has more after its ]")
        port = rest[1:] if rest else None
    else:
        host, colon, port = text.partition(":")
        if not colon:
            port = None
    if not host or host == "[]" or any(c in host for c in "/?#@ \t"):
        raise ValueError(f"{text!r} is no host name")
    if port is None or port == "":  # `name:` is `name` (an empty port: RFC 3986)
        return host, None
    if not (port.isascii() and port.isdigit() and int(port) <= 65535):
        raise ValueError(f"{text!r} has no port number after its colon")
    return host, int(port)


def host_entry(text: str) -> str:
    """An allowlist entry checked and normalised: `host` or `host:port`; a bare IPv6 gets []."""
    text = text.strip()
    if text.count(":") > 1 and not text.startswith("["):
        try:
            ipaddress.IPv6Address(text)
        except ValueError:
            raise ValueError(f"{text!r} is no host, host:port or IPv6 address") from None
        text = f"[{text}]"
    host, port = parse_host(text)
    return host if port is None else f"{host}:{port}"


def hosts_from_env() -> list[str]:
    """The comma-separated entries of ENV_SERVER_ALLOW_HOSTS."""
    return [host_entry(h) for h in os.environ.get(ALLOW_HOSTS_VAR, "").split(",") if h.strip()]


def _cpus() -> int:
    return os.cpu_count() or 1


def default_max_connections() -> int:
    """Below the open-file limit, with room for env files and worker pipes: a server out of
    descriptors cannot even accept a connection to refuse it."""
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY:
        return 4096
    return max(16, min(4096, soft - max(64, soft // 4)))


@dataclass
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 8000
    token: str | None = field(default_factory=_token_from_env)
    max_body_bytes: int = 8 * 1024 * 1024
    max_instances: int = 64
    max_num_envs: int = 256
    idle_timeout_s: float = 600.0
    allowlist: list[str] = field(default_factory=lambda: list(catalog.DEFAULT_ALLOWLIST))
    # Host header values answered (`host` with any port, or `host:port`); others are 421.
    allowed_hosts: list[str] = field(default_factory=lambda: list(LOOPBACK_HOSTS))
    debug: bool = False
    # The budget (budget.py): totals over all open instances.
    max_observation_bytes: int = 256 * 1024 * 1024
    max_worker_processes: int = field(default_factory=lambda: 4 * _cpus())
    max_response_bytes: int = 64 * 1024 * 1024
    q_star_max_work: int = 20_000_000  # cell-sweeps of value iteration: a few seconds
    # The clock: every env call (build, reset, step, render, Q*, close) runs off the event
    # loop, at most env_threads at once, and has call_timeout_s to return (0: no deadline).
    env_threads: int = field(default_factory=lambda: max(8, 4 * _cpus()))
    call_timeout_s: float = 60.0
    header_timeout_s: float = 10.0  # a request head must arrive within this
    body_timeout_s: float = 30.0  # and its body within this after the head
    keep_alive_timeout_s: float = 75.0  # learners pause between steps; keep their connections
    max_connections: int = field(default_factory=default_max_connections)
    shutdown_timeout_s: float = 10.0  # for calls in flight; then workers are killed


def read_allowlist_file(path: str) -> list[str]:
    """One id or fnmatch pattern a line; blank lines and `#` comments are skipped."""
    with open(path, encoding="utf-8") as f:
        lines = (line.split("#", 1)[0].strip() for line in f)
        return [line for line in lines if line]


def load_plugins() -> list[str]:
    """Import the modules named in ENV_SERVER_PLUGINS (comma-separated), e.g. to register envs."""
    names = [n.strip() for n in os.environ.get(PLUGINS_VAR, "").split(",") if n.strip()]
    for name in names:
        importlib.import_module(name)
    return names
