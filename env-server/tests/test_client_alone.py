"""The client distribution (env-server/client) installed alone in a fresh venv trains against a
server running in this one, and brings none of the server's simulators or renderers.

The install needs the package index or pip's cache of the locked wheels: where pip can reach
neither, the test is skipped, saying so.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ENV_SERVER = Path(__file__).resolve().parents[1]
CLIENT = ENV_SERVER / "client"
LOCK = ENV_SERVER / "requirements.lock"
CEM = Path(__file__).parent / "alone" / "cem_cartpole.py"
# What pip says when it reached no index (and had no cached wheel to fall back on).
OFFLINE = (
    "Could not fetch URL",
    "NewConnectionError",
    "Failed to establish a new connection",
    "Temporary failure in name resolution",
    "Network is unreachable",
    "ConnectTimeout",
)


def pip_install(python: Path, args: list[str], cwd: Path | None = None) -> None:
    """`pip install ARGS` into the venv of `python` with this venv's pip (pip --python, so the new
    venv needs no pip of its own); skips where no index or cached wheel is reachable."""
    result = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--disable-pip-version-check", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env={**os.environ, "PIP_RETRIES": "1"},
    )
    if result.returncode != 0:
        if any(sign in result.stderr for sign in OFFLINE):
            pytest.skip(f"no package index reachable and no cached wheels: {result.stderr[-300:]}")
        raise AssertionError(f"pip install {' '.join(args)} failed:\n{result.stderr[-3000:]}")


@pytest.fixture(scope="module")
def client_python(tmp_path_factory) -> Path:
    """A venv holding only the client distribution, installed (not editable) at the lock's pins."""
    root = tmp_path_factory.mktemp("client-venv")
    source = shutil.copytree(CLIENT, root / "src")  # the build writes beside its sources
    venv.create(root, with_pip=False)
    python = root / "bin" / "python"
    pip_install(python, ["-c", str(LOCK), str(source)])
    return python


def test_the_client_alone_trains_against_a_server(client_python, server):
    # -I: neither PYTHONPATH (this checkout's sources) nor user site-packages.
    result = subprocess.run(
        [str(client_python), "-I", str(CEM), server.url], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.splitlines()[-1])
    assert Path(report["client_file"]).is_relative_to(client_python.parents[1]), report
    assert report["importable"] == [], report  # no mujoco, dm_control, cv2, Box2D, env_server
    assert report["history"][-1] >= report["target"], report
