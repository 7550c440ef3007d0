"""gymnasium spaces <-> Space JSON, shared with the client distribution (env_client.spaces)."""

from env_client.spaces import *  # noqa: F401,F403
