"""Tensor JSON, shared with the client distribution (env_client.tensors)."""

from env_client.tensors import *  # noqa: F401,F403
