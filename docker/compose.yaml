# The env-server as a scalable service, an agent training against every
# replica, and a containerized evaluation of what it trained.
#
#   openssl rand -hex 32 > docker/env_token          # once; the servers' token
#   docker-compose -f docker/compose.yaml build
#   docker-compose -f docker/compose.yaml up --scale env-server=3 --exit-code-from train train
#   docker-compose -f docker/compose.yaml run --rm eval
#
# (`docker compose` with the Compose plugin takes the same arguments.) The run
# directories live in the named volume `runs`; no port is published to the
# host: add `-f docker/compose.ports.yaml` for that. docs/DEPLOY.md has more.
x-agent: &agent
  build:
    context: ..
    dockerfile: docker/agent.Dockerfile
    args:
      RUST_IMAGE: ${RUST_IMAGE:-rust:1-bookworm}
      RUNTIME_IMAGE: ${RUNTIME_IMAGE:-debian:bookworm-slim}
      AGENT_COMMIT: ${AGENT_COMMIT:-unknown}
  image: ${AGENT_IMAGE:-bt-agent:latest}
  environment:
    ENV_SERVER_TOKEN_FILE: /run/secrets/env_token
    RUST_LOG: ${RUST_LOG:-info}
  secrets: [env_token]
  volumes:
    - runs:/runs
  depends_on:
    env-server:
      condition: service_healthy

services:
  env-server:
    build:
      context: ..
      dockerfile: docker/env-server.Dockerfile
      args:
        PYTHON_IMAGE: ${PYTHON_IMAGE:-python:3.11-slim-bookworm}
    image: ${ENV_SERVER_IMAGE:-env-server:latest}
    environment:
      # The token arrives as a secret file; the agent reaches the replicas
      # by the service's name, so that is a Host the servers answer.
      ENV_SERVER_TOKEN_FILE: /run/secrets/env_token
      ENV_SERVER_ALLOW_HOSTS: env-server
    secrets: [env_token]
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "python3", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/v1/health', timeout=2).status != 200)"]
      interval: 5s
      timeout: 3s
      start_period: 60s
      retries: 3

  # The agent finds every replica behind the service's name (one server per
  # address) and spreads its actors over them. The command is a string:
  # compose splits it into arguments after substituting, so TRAIN_FLAGS can
  # hold several ("--set train_freq=64 --set eval_episodes=50").
  train:
    <<: *agent
    command: >-
      train --algo=${ALGO:-bt-dqn} --env=${ENV_ID:-CartPole-v1} --steps=${STEPS:-50000}
      --actors=${ACTORS:-4} --seed=${SEED:-0} --run-dir=/runs/${RUN:-cartpole-bt-dqn}
      --env-url=http://env-server:8000 ${TRAIN_FLAGS:-}

  # Evaluates the run's best checkpoint over many episodes spread over every
  # replica, and leaves the report in the run directory; with
  # EVAL_FLAGS="--min-return X" a mean below X fails it.
  eval:
    <<: *agent
    profiles: [eval]
    command: >-
      eval --checkpoint=/runs/${RUN:-cartpole-bt-dqn} --episodes=${EPISODES:-100}
      --report=/runs/${RUN:-cartpole-bt-dqn}/eval --env-url=http://env-server:8000 ${EVAL_FLAGS:-}

secrets:
  env_token:
    file: ${ENV_TOKEN_FILE:-./env_token}

volumes:
  runs:
