"""A client of env-servers (protocol/PROTOCOL.md): remote envs as gymnasium envs.

    from env_client import RemoteEnv
    env = RemoteEnv("CartPole-v1", url="http://127.0.0.1:8000", seed=0)

The tensor and space codecs (tensors, spaces) and the problem codes (errors)
are the server's too; `python -m env_client.conformance URL` checks a server
against the protocol.
"""

__version__ = "0.1.0"

from . import client  # noqa: E402
from .client import *  # noqa: E402, F403

# The client module's public names are the package's.
__all__ = client.__all__
