"""docker/k8s/ against the Kubernetes schemas (offline), and the rules the
fleet relies on: non-root, health probes the server answers, the token from
a Secret, a headless Service."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

K8S = Path(__file__).resolve().parents[1] / "k8s"
MANIFESTS = sorted(K8S.glob("*.yaml"))
VALIDATOR = [sys.executable, "-m", "kubernetes_validate", "--strict", "--quiet"]


def _resources() -> list[dict]:
    return [doc for path in MANIFESTS for doc in yaml.safe_load_all(path.read_text()) if doc]


def _pod_specs() -> list[tuple[str, dict]]:
    return [
        (r["metadata"]["name"], r["spec"]["template"]["spec"])
        for r in _resources()
        if r["kind"] in ("Deployment", "Job")
    ]


def test_the_manifests_are_there():
    kinds = sorted(r["kind"] for r in _resources())
    assert kinds == ["Deployment", "Job", "Job", "PersistentVolumeClaim", "Service"]


@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: p.name)
def test_each_manifest_passes_the_kubernetes_schemas(path):
    done = subprocess.run([*VALIDATOR, str(path)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_validator_rejects_a_field_the_schema_lacks(tmp_path):
    """The strict check can fail: a misspelt field is an error, not ignored."""
    text = (K8S / "env-server.yaml").read_text().replace("readinessProbe:", "readinesProbe:")
    broken = tmp_path / "broken.yaml"
    broken.write_text(text)
    done = subprocess.run([*VALIDATOR, str(broken)], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and "readinesProbe" in done.stdout + done.stderr


@pytest.mark.parametrize("name, spec", _pod_specs(), ids=lambda x: x if isinstance(x, str) else "")
def test_every_pod_runs_as_a_non_root_user_with_the_token_from_a_secret(name, spec):
    assert spec["securityContext"]["runAsNonRoot"] is True
    assert spec["securityContext"]["runAsUser"] != 0
    secrets = {v["name"]: v["secret"]["secretName"] for v in spec["volumes"] if "secret" in v}
    assert secrets == {"token": "env-server-token"}, name
    for c in spec["containers"]:
        assert c["securityContext"]["allowPrivilegeEscalation"] is False
        env = {e["name"]: e.get("value") for e in c["env"]}
        mount = next(m["mountPath"] for m in c["volumeMounts"] if m["name"] == "token")
        assert env["ENV_SERVER_TOKEN_FILE"] == f"{mount}/token", name
        assert {"requests", "limits"} <= c["resources"].keys(), name


def test_the_probes_ask_for_health_with_a_host_the_server_answers():
    (spec,) = [s for n, s in _pod_specs() if n == "env-server"]
    (container,) = spec["containers"]
    for probe in ("readinessProbe", "livenessProbe"):
        get = container[probe]["httpGet"]
        assert get["path"] == "/v1/health"
        # The kubelet's default Host is the pod's IP, which the server refuses (421).
        assert {"name": "Host", "value": "localhost"} in get["httpHeaders"]


def test_the_service_is_headless_and_its_names_are_allowed_hosts():
    (service,) = [r for r in _resources() if r["kind"] == "Service"]
    assert service["spec"]["clusterIP"] == "None"
    (spec,) = [s for n, s in _pod_specs() if n == "env-server"]
    env = {e["name"]: e.get("value") for e in spec["containers"][0]["env"]}
    allowed = env["ENV_SERVER_ALLOW_HOSTS"].split(",")
    assert service["metadata"]["name"] in allowed
    for name, job in _pod_specs():
        for c in job["containers"]:
            for arg in c.get("args", []):
                if arg.startswith("--env-url="):
                    assert arg == f"--env-url=http://{service['metadata']['name']}:8000", name
