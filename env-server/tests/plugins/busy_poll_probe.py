"""Test-only plugin: records every busy-poll spin of the server that loads it.

Loaded through ENV_SERVER_PLUGINS, before `serve` builds its protocol class. Each spin
appends one line to the file named by BUSY_POLL_PROBE_LOG when it ends: "ready" when a
socket became readable, "window" when the window ran out first. BUSY_POLL_PROBE_WINDOW_S,
when set, replaces the spin window (the CLI caps it at 0.1 s), so a spin that ignored a
ready socket would last that long instead of ending at once.
"""

import os

from env_server import busy_poll

_LOG = os.environ["BUSY_POLL_PROBE_LOG"]
_WINDOW_S = os.environ.get("BUSY_POLL_PROBE_WINDOW_S")

_init, _poll = busy_poll._State.__init__, busy_poll._State._poll


def _probed_init(self, window_s: float, listen_fd: int) -> None:
    _init(self, float(_WINDOW_S) if _WINDOW_S else window_s, listen_fd)


def _probed_poll(self, connections) -> bool:
    ready = _poll(self, connections)
    with open(_LOG, "a") as f:
        f.write("ready\n" if ready else "window\n")
    return ready


busy_poll._State.__init__ = _probed_init
busy_poll._State._poll = _probed_poll
