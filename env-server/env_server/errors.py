"""Problems the server reports: the codes are the client distribution's (env_client.errors)."""

from env_client.errors import *  # noqa: F401,F403
from env_client.errors import ALL, Problem  # noqa: F401
