"""Server settings, the allowlist file format and plugin loading."""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field

from . import catalog

PLUGINS_VAR = "ENV_SERVER_PLUGINS"
TOKEN_VAR = "ENV_SERVER_TOKEN"


def _token_from_env() -> str | None:
    return os.environ.get(TOKEN_VAR) or None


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
    debug: bool = False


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
