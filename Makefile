# Two commands for a new user (see README.md):
#   make run    set everything up, then run the main job
#   make test   set everything up, then run every test (this is what CI runs):
#               make test-fast, make test-learning, then make test-docker

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
CARGO  ?= cargo
export MUJOCO_GL ?= egl
export ENV_SERVER_PYTHON ?= $(abspath $(PY))
# The Rust server (env-server-rs), which the tests start as a real process.
export ENV_SERVER_RS ?= $(abspath $(or $(CARGO_TARGET_DIR),target)/release/env-server-rs)
BUILD_RUST_SERVER = $(CARGO) build --release -p env-server-rs
# The main job's binary, built by one cargo invocation with one feature set
# (a build of the workspace would add the server feature and build twice);
# pytest runs it too (env-server/tests/test_tensorboard.py).
AGENT  := $(abspath $(or $(CARGO_TARGET_DIR),target)/release/agent)
export AGENT_BIN ?= $(AGENT)
BUILD_AGENT = $(CARGO) build --release -p agent --bin agent

.PHONY: setup build-agent run demo lint test test-fast test-learning test-docker bench bench-agent bench-fleet bench-servers bench-run bench-sb3 experiment experiments results lock clean

# The venv (mostly downloads) and the agent's build (compiling) side by
# side: on a fresh clone the one hides most of the other.
setup:
	$(MAKE) --no-print-directory -j2 $(VENV)/.installed build-agent

build-agent:
	$(BUILD_AGENT)

# The venv is rebuilt when the pinned versions change.
$(VENV)/.installed: env-server/requirements.lock env-server/pyproject.toml env-server/client/pyproject.toml \
		docker/tests/requirements.txt
	bash scripts/system-deps.sh
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c env-server/requirements.lock -e env-server/client -e 'env-server[test,bench]' \
		-r docker/tests/requirements.txt
	touch $@

# The main job: BT DQN on CartPole-v1 with the tuned defaults (about a minute
# here); the agent starts and stops its own env-server.
run: setup
	$(AGENT) train --algo bt-dqn --env CartPole-v1 --steps 50000

demo: setup
	$(CARGO) run --release -p protocol --example demo

# Lint, as CI runs it before the tests: rustfmt, clippy with every target and
# feature (warnings are errors), ruff's checks and format (pyproject.toml).
lint: $(VENV)/.installed
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets --all-features -- -D warnings
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# The learning tier: the seeded runs that must reach a return bound
# (agent/tests/learning.rs, a test target that plain `cargo test` skips).
TEST_LEARNING = $(CARGO) test -p agent --test learning

# Every test: the fast tier first, then the learning tier, then the containers
# (which skip, saying why, without a Docker engine).
test: test-fast
	$(TEST_LEARNING)
	bash docker/test.sh

# The fast tier: every unit test, pytest, and the short end-to-end runs.
test-fast: $(VENV)/.installed
	$(BUILD_RUST_SERVER)
	$(BUILD_AGENT)
	$(PY) -m pytest -q env-server/tests docker/tests/test_manifests.py
	$(CARGO) test --workspace

test-learning: $(VENV)/.installed
	$(BUILD_RUST_SERVER)
	$(TEST_LEARNING)

# The images built on local bases, and the fleet in real containers
# (docker/test.sh; skipped, saying why, without a Docker engine).
test-docker: $(VENV)/.installed
	bash docker/test.sh

bench: setup
	$(PY) scripts/bench.py

# Learner vs PyTorch (set TORCH_PYTHON to a Python with torch) and K-actor scaling.
bench-agent: setup
	$(PY) scripts/bench_agent.py

# env-server containers: container-to-container round trip and replica scaling
# (needs docker and the image of docker/env-server.Dockerfile; never pulls).
bench-fleet: setup
	$(PY) scripts/bench_fleet.py

# The Rust server vs the Python server vs a TCP floor vs in-process gymnasium.
bench-servers: setup
	$(BUILD_RUST_SERVER)
	$(PY) scripts/bench_servers.py

# Whole runs: the time breakdown of CartPole-v1, Pendulum-v1 and the pixel
# grasp with and without overlap (scripts/bench_run.py; about an hour here).
bench-run: setup
	$(PY) scripts/bench_run.py --agent $(AGENT)

# Stable-Baselines3's DQN against ours on CartPole-v1, wall clock, in an
# optional environment of its own (torch; never part of run or test).
SB3_VENV ?= .venv-sb3
$(SB3_VENV)/.installed: scripts/sb3/requirements.txt
	$(PYTHON) -m venv $(SB3_VENV)
	$(SB3_VENV)/bin/python -m pip install -q -r scripts/sb3/requirements.txt
	touch $@

bench-sb3: setup $(SB3_VENV)/.installed
	$(PY) scripts/bench_sb3.py --agent $(AGENT) --sb3-python $(SB3_VENV)/bin/python

# One experiment of scripts/experiments/defs/, e.g. `make experiment NAME=cartpole`:
# its missing runs (complete ones are skipped), its page docs/results/NAME.md
# and the headline of docs/RESULTS.md. SB3 arms run in $(SB3_VENV) where it
# exists (`make $(SB3_VENV)/.installed`) and are skipped where it does not.
experiment: setup
	@test -n "$(NAME)" || { echo "usage: make experiment NAME=<a file stem of scripts/experiments/defs/>"; exit 2; }
	$(PY) scripts/experiments/harness.py run $(NAME) --jobs 2 --agent $(AGENT) --sb3-python $(SB3_VENV)/bin/python
	$(PY) scripts/experiments/harness.py report $(NAME)
	$(PY) scripts/experiments/harness.py headline

# Every experiment of scripts/experiments/defs/, cheapest of the paper's
# tasks first (complete runs are skipped, so it resumes), then the pages and
# RESULTS.md: days on 2 cores (each page states what its runs cost).
EXPERIMENTS = dqn-vs-sb3 cartpole grid-world robot2d pendulum lunarlander reacher grasp-dqn grasp-ddpg bipedal overlap bt-variants
experiments: setup
	for n in $(EXPERIMENTS); do \
	  $(PY) scripts/experiments/harness.py run $$n --jobs 2 --agent $(AGENT) --sb3-python $(SB3_VENV)/bin/python || exit 1; \
	done
	$(MAKE) results

# Every experiment page and RESULTS.md's headline and index, from the
# committed records alone (no run; the results-pages test checks the same).
results:
	for n in $$(ls scripts/experiments/defs | sed 's/\.toml$$//'); do \
	  test -d docs/results/runs/$$n || continue; \
	  $(PY) scripts/experiments/harness.py report $$n > /dev/null || exit 1; \
	done
	$(PY) scripts/experiments/harness.py headline > /dev/null

# Re-pin after changing dependencies in env-server/pyproject.toml.
lock:
	$(PY) -m pip freeze --exclude-editable > env-server/requirements.lock

clean:
	rm -rf $(VENV) target
