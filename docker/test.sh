#!/usr/bin/env bash
# `make test-docker`: builds both images on local base images (no registry
# is needed), then runs docker/tests/test_fleet.py against real containers.
# Skips, saying why, where no Docker engine answers.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! docker info >/dev/null 2>&1; then
    echo "test-docker: skipped: no Docker engine answers ('docker info' failed)"
    exit 0
fi
if command -v docker-compose >/dev/null; then
    export COMPOSE="docker-compose"
elif docker compose version >/dev/null 2>&1; then
    export COMPOSE="docker compose"
else
    echo "test-docker: skipped: neither docker-compose nor the Compose plugin is installed"
    exit 0
fi

started=$(date +%s)
# shellcheck disable=SC2046  # the script prints NAME=VALUE words
export $(docker/base-image.sh)
echo "test-docker: base images ready in $(( $(date +%s) - started )) s"
# Trust what the host trusts: a TLS-intercepting proxy's certificate
# (docker/extra-ca/README.md).
cp /usr/local/share/ca-certificates/*.crt docker/extra-ca/ 2>/dev/null || true

export ENV_SERVER_IMAGE=env-server:test AGENT_IMAGE=bt-agent:test
export AGENT_COMMIT
AGENT_COMMIT=$(git rev-parse --short HEAD 2>/dev/null || echo unknown)
token_dir=$(mktemp -d)
trap 'rm -rf "$token_dir"' EXIT
export ENV_TOKEN_FILE="$token_dir/env_token"
echo build > "$ENV_TOKEN_FILE"
built=$(date +%s)
$COMPOSE -f docker/compose.yaml build --parallel env-server train
echo "test-docker: images built in $(( $(date +%s) - built )) s"
for image in "$ENV_SERVER_IMAGE" "$AGENT_IMAGE"; do
    echo "test-docker: $image: $(( $(docker image inspect -f '{{.Size}}' "$image") / 1000000 )) MB"
done
"${PYTHON:-.venv/bin/python}" -m pytest -q docker/tests/test_fleet.py
echo "test-docker: done in $(( $(date +%s) - started )) s"
