"""The Python client, now the env-server-client distribution's env_client.client; this
name stays for code written against it."""

from env_client.client import *  # noqa: F401,F403
