"""The server installed as the README says, into a fresh venv, serves: both folders named in one
pip command (the server depends on the client distribution, which is on no index).

Like test_client_alone.py, the install needs the package index or pip's cache of the locked
wheels, and is skipped, saying so, where pip can reach neither.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import urllib.request
import venv
from pathlib import Path

import pytest
from test_client_alone import pip_install

ENV_SERVER = Path(__file__).resolve().parents[1]
LOCK = ENV_SERVER / "requirements.lock"
README = ENV_SERVER.parent / "README.md"
COMMAND = "python -m pip install -c env-server/requirements.lock ./env-server/client ./env-server"


def test_the_readme_names_the_command_this_test_runs():
    assert COMMAND in README.read_text()


@pytest.fixture(scope="module")
def server_python(tmp_path_factory) -> Path:
    """A venv with the two distributions installed (not editable) from copies of their folders,
    from the repository root as the README's command runs."""
    root = tmp_path_factory.mktemp("server-venv")
    repo = root / "repo"
    # The builds write beside their sources; copytree follows the link of env_server/openapi.yaml.
    shutil.copytree(ENV_SERVER, repo / "env-server", ignore=shutil.ignore_patterns("tests", "*.egg-info", "build"))
    venv.create(root / "venv", with_pip=False)
    python = root / "venv" / "bin" / "python"
    assert COMMAND.split()[:4] == ["python", "-m", "pip", "install"]
    pip_install(python, COMMAND.split()[4:], cwd=repo)
    return python


def test_the_installed_server_serves(server_python, tmp_path):
    # -I: neither PYTHONPATH (this checkout's sources) nor user site-packages.
    proc = subprocess.Popen(
        [str(server_python), "-I", "-m", "env_server", "serve", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
    )
    try:
        url = None
        for line in proc.stdout:
            if "http://" in line:
                url = line[line.index("http://") :].split()[0]
                break
        assert url, "the server printed no URL"
        with urllib.request.urlopen(f"{url}/v1/info", timeout=30) as r:
            info = json.load(r)
        assert info["protocol_version"], info
        check = subprocess.run(
            [
                str(server_python),
                "-I",
                "-c",
                "import env_server, env_client; print(env_server.__file__, env_client.__file__)",
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        for path in check.stdout.split():
            assert Path(path).is_relative_to(server_python.parents[1]), check.stdout
    finally:
        proc.terminate()
        proc.wait(timeout=30)
