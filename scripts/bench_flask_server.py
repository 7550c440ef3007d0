"""Baseline for scripts/bench.py: an environment server in the style of the
old openai/gym-http-api, written here from its description (not its code).

- Flask, instance-based REST routes:
    POST /v1/envs/                      {"env_id", "seed"?}  -> {"instance_id"}
    GET  /v1/envs/                      -> {"all_envs": {instance_id: env_id}}
    POST /v1/envs/<id>/reset/           -> {"observation"}
    POST /v1/envs/<id>/step/            {"action", "render"?}
                                        -> {"observation", "reward", "done", "info"}
    GET  /v1/envs/<id>/action_space/    -> {"info": {...}}
    GET  /v1/envs/<id>/observation_space/ -> {"info": {...}}
    POST /v1/envs/<id>/close/           -> {}
- observations as nested JSON lists (``ndarray.tolist()``), ``done`` is
  ``terminated or truncated`` merged, as the old gym API had it;
- served the way it was: Werkzeug's development server with one thread per
  request (what ``app.run(threaded=True)`` / ``run_simple(..., threaded=True)``
  do), no production WSGI server in front.

Run: ``python scripts/bench_flask_server.py --host 127.0.0.1 --port 0``; once
bound it prints one line ``flask-baseline listening on http://HOST:PORT``.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
import time
import uuid

import gymnasium
import numpy as np
from flask import Flask, jsonify, request
from werkzeug.serving import make_server


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _space_info(space) -> dict:
    info = {"name": type(space).__name__}
    if isinstance(space, gymnasium.spaces.Discrete):
        info["n"] = int(space.n)
    elif isinstance(space, gymnasium.spaces.Box):
        info["shape"] = list(space.shape)
        info["low"] = [v if np.isfinite(v) else None for v in space.low.ravel().tolist()]
        info["high"] = [v if np.isfinite(v) else None for v in space.high.ravel().tolist()]
    return info


class Envs:
    """The instance table: one gymnasium env per id, a lock for the table."""

    def __init__(self) -> None:
        self.envs: dict[str, gymnasium.Env] = {}
        self.lock = threading.Lock()

    def create(self, env_id: str, seed) -> str:
        env = gymnasium.make(env_id)
        if seed is not None:
            env.action_space.seed(int(seed))
        instance_id = uuid.uuid4().hex[:8]
        with self.lock:
            self.envs[instance_id] = env
        env._bench_seed = seed  # first reset uses it
        return instance_id

    def get(self, instance_id: str) -> gymnasium.Env:
        with self.lock:
            env = self.envs.get(instance_id)
        if env is None:
            raise KeyError(instance_id)
        return env

    def close(self, instance_id: str) -> None:
        with self.lock:
            env = self.envs.pop(instance_id, None)
        if env is None:
            raise KeyError(instance_id)
        env.close()


def create_app() -> Flask:
    app = Flask("flask-baseline")
    envs = Envs()

    @app.errorhandler(KeyError)
    def unknown_instance(e):
        return jsonify({"message": f"unknown instance {e}"}), 404

    @app.post("/v1/envs/")
    def env_create():
        body = request.get_json(force=True)
        instance_id = envs.create(body["env_id"], body.get("seed"))
        return jsonify({"instance_id": instance_id})

    @app.get("/v1/envs/")
    def env_list():
        with envs.lock:
            all_envs = {k: v.spec.id for k, v in envs.envs.items()}
        return jsonify({"all_envs": all_envs})

    @app.post("/v1/envs/<instance_id>/reset/")
    def env_reset(instance_id):
        env = envs.get(instance_id)
        seed = getattr(env, "_bench_seed", None)
        env._bench_seed = None
        obs, _info = env.reset(seed=seed)
        return jsonify({"observation": _jsonable(obs)})

    @app.post("/v1/envs/<instance_id>/step/")
    def env_step(instance_id):
        env = envs.get(instance_id)
        body = request.get_json(force=True)
        action = body["action"]
        if isinstance(env.action_space, gymnasium.spaces.Discrete):
            action = int(action)
        else:
            action = np.asarray(action, dtype=env.action_space.dtype)
        obs, reward, terminated, truncated, info = env.step(action)
        if body.get("render"):
            env.render()
        return jsonify(
            {
                "observation": _jsonable(obs),
                "reward": float(reward),
                "done": bool(terminated or truncated),
                "info": _jsonable(info),
            }
        )

    @app.get("/v1/envs/<instance_id>/action_space/")
    def env_action_space(instance_id):
        return jsonify({"info": _space_info(envs.get(instance_id).action_space)})

    @app.get("/v1/envs/<instance_id>/observation_space/")
    def env_observation_space(instance_id):
        return jsonify({"info": _space_info(envs.get(instance_id).observation_space)})

    @app.post("/v1/envs/<instance_id>/close/")
    def env_close(instance_id):
        envs.close(instance_id)
        return jsonify({})

    return app


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=0)
    parser.add_argument(
        "--exit-with-parent", action="store_true", help="exit when the process that started this one dies"
    )
    args = parser.parse_args(argv)
    # The request log of the dev server would cost a line of stderr per step.
    logging.getLogger("werkzeug").setLevel(logging.ERROR)
    # make_server + serve_forever is what run_simple(threaded=True) does; it
    # is spelled out here only to learn the port when asked for port 0.
    server = make_server(args.host, args.port, create_app(), threaded=True)
    if args.exit_with_parent:
        parent = os.getppid()

        def watch():
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(0)

        threading.Thread(target=watch, daemon=True).start()
    print(f"flask-baseline listening on http://{args.host}:{server.server_port}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
