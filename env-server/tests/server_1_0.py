"""A small server of protocol 1.0 (protocol/CHANGELOG.md), written for the conformance suite's
own tests: what a server written from the first text of PROTOCOL.md must do, and no more. It
serves CartPole-v1 and Pendulum-v1 (gymnasium), state observations only, no Q*.

    python server_1_0.py [--port 0] [--protocol-version 1.0] [--token T] [--oversized answer|reset]
                         [--max-instances N] [--max-body-bytes N] [--idle-timeout S]
    -> prints "env-server listening on http://127.0.0.1:PORT"

Where 1.0 left a choice it takes the one the suite must accept: it answers an oversized body with
413 from the head and closes without reading the body (`--oversized reset` breaks that: a TCP
reset and no answer), leaves out the optional problem members (invalid_request's `field`), gives an
invalid_action's `value` as the whole action sent, and writes an Instance's space bounds in the
form its `tensor_encoding` asks for too. It lacks what 1.1 added: no Host check, any
Content-Type is read as JSON, a trailing slash is ignored, an action is cast to the space's dtype
before its bounds are checked, the Bearer scheme is matched case-sensitively, no /v1/openapi.json.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import secrets
import socket
import struct
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote, urlsplit

import gymnasium as gym
import numpy as np

ENVS = {"CartPole-v1": "The cart-pole balancing task.", "Pendulum-v1": "The inverted pendulum swing-up."}
DTYPES = {"bool", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64"}
DTYPES |= {"float16", "float32", "float64"}
NONFINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}
CREATE_FIELDS = {"env_id", "seed", "kwargs", "num_envs", "vectorization", "observation", "tensor_encoding"}


class Problem(Exception):
    def __init__(self, status: int, code: str, detail: str, **extra) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail, self.extra = status, code, detail, extra


def bad_request(detail: str) -> Problem:
    return Problem(400, "invalid_request", detail)


# ------------------------------------------------------------------ tensors and spaces


def tensor_json(array: np.ndarray, form: str) -> dict:
    """form: "data", "b64", or "auto" (data for at most 32 elements, as 1.0 says)."""
    array = np.asarray(array)
    if form == "b64" or (form == "auto" and array.size > 32):
        raw = array.astype(array.dtype.newbyteorder("<")).tobytes()
        return {"dtype": array.dtype.name, "shape": list(array.shape), "b64": base64.b64encode(raw).decode()}
    data = [x if not isinstance(x, float) or math.isfinite(x) else str(x) for x in array.ravel().tolist()]
    return {"dtype": array.dtype.name, "shape": list(array.shape), "data": data}


def read_tensor(obj: dict) -> np.ndarray:
    """A tensor object sent in a request; malformed is invalid_request."""
    if obj.get("dtype") not in DTYPES or set(obj) not in ({"dtype", "shape", "data"}, {"dtype", "shape", "b64"}):
        raise bad_request(f"not a tensor: {str(obj)[:100]}")
    shape = obj["shape"]
    if not isinstance(shape, list) or not all(type(n) is int and n >= 0 for n in shape):
        raise bad_request(f"bad tensor shape {shape!r}")
    dtype, size = np.dtype(obj["dtype"]), math.prod(shape)
    if "b64" in obj:
        try:
            raw = base64.b64decode(obj["b64"], validate=True)
        except (ValueError, TypeError):
            raise bad_request("bad base64") from None
        if len(raw) != size * dtype.itemsize:
            raise bad_request("b64 of the wrong length")
        return np.frombuffer(raw, dtype.newbyteorder("<")).astype(dtype).reshape(shape)
    data = obj["data"]
    if not isinstance(data, list) or len(data) != size:
        raise bad_request("data does not match the shape")
    for x in data:
        is_float_text = dtype.kind == "f" and x in NONFINITE
        is_number = isinstance(x, (int, float)) and (isinstance(x, bool) == (dtype.kind == "b"))
        if not (is_float_text or is_number):
            raise bad_request(f"{x!r} is no element of a {dtype} tensor")
    return np.array([NONFINITE.get(x, x) if isinstance(x, str) else x for x in data], dtype).reshape(shape)


def space_json(space: gym.Space, form: str = "data") -> dict:
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "discrete", "n": int(space.n), "start": int(space.start)}
    return {
        "type": "box",
        "shape": list(space.shape),
        "dtype": space.dtype.name,
        "low": tensor_json(space.low, form),
        "high": tensor_json(space.high, form),
    }


def read_action(space: gym.Space, value, batch: int | None):
    """An action of space (a batch of `batch` of them), checked the 1.0 way: cast, then bounded."""
    action = {"field": "action", "value": value, "space": space_json(space)}
    if isinstance(space, gym.spaces.Discrete) and batch is None:
        if type(value) is not int:
            raise Problem(422, "invalid_action", "a discrete action is a JSON integer", reason="wrong_type", **action)
        if not space.start <= value < space.start + space.n:
            raise Problem(422, "invalid_action", f"{value} is out of bounds", reason="out_of_bounds", **action)
        return value
    shape = ([batch] if batch else []) + list(space.shape)
    if isinstance(value, dict):
        array = read_tensor(value)
    else:
        array = np.asarray(value, dtype=object)
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in array.ravel()):
            raise Problem(422, "invalid_action", "the action holds no numbers", reason="wrong_type", **action)
        array = array.astype(np.float64 if any(isinstance(x, float) for x in array.ravel()) else np.int64)
    floats = isinstance(space, gym.spaces.Box)
    if array.dtype.kind not in ("iuf" if floats else "iu"):
        raise Problem(422, "invalid_action", f"a {array.dtype} action", reason="wrong_type", **action)
    if list(array.shape) != shape:
        raise Problem(422, "invalid_action", f"shape {list(array.shape)}, not {shape}", reason="wrong_shape", **action)
    if array.dtype.kind == "f" and not np.isfinite(array).all():
        raise Problem(422, "invalid_action", "the action is not finite", reason="not_finite", **action)
    if floats:
        cast, low, high = array.astype(space.dtype), space.low, space.high
    else:
        cast, low, high = array.astype(np.int64), space.start, space.start + space.n - 1
    if not ((cast >= low) & (cast <= high)).all():
        raise Problem(422, "invalid_action", "the action is out of bounds", reason="out_of_bounds", **action)
    return cast


# ------------------------------------------------------------------ instances


class Instance:
    def __init__(self, env_id: str, seed: int | None, num_envs: int | None, encoding: str) -> None:
        self.id = secrets.token_hex(8)
        self.env_id, self.num_envs, self.seed = env_id, num_envs, seed
        self.form = {"json": "data", "base64": "b64", "auto": "auto"}[encoding]
        if num_envs is None:
            self.env = gym.make(env_id)
            self.single_observation_space, self.single_action_space = self.env.observation_space, self.env.action_space
        else:
            self.env = gym.make_vec(env_id, num_envs, vectorization_mode="sync")
            self.single_observation_space = self.env.single_observation_space
            self.single_action_space = self.env.single_action_space
        self.env.action_space.seed(seed)
        self.status, self.steps, self.was_reset = "needs_reset", 0, False
        self.created_at = self.last_used_at = time.time()
        self.lock = threading.Lock()  # one request at a time, per instance

    def obs(self, value) -> dict:
        return tensor_json(value, self.form)

    def call(self, method, *args):
        """An env call; an env that raises breaks the instance."""
        if self.status == "broken":
            raise Problem(409, "instance_broken", "the env raised before", instance_id=self.id)
        try:
            return method(*args)
        except Exception as e:  # noqa: BLE001 - whatever the env raised
            self.status = "broken"
            raise Problem(500, "env_error", f"the env raised {e!r}", instance_id=self.id) from None

    def reset(self, seed, options) -> dict:
        if seed is None and not self.was_reset:
            seed = self.seed  # the creation seed, for the first reset
        obs, info = self.call(lambda: self.env.reset(seed=seed, options=options))
        self.status, self.steps, self.was_reset = "running", 0, True
        self.ended = np.zeros(self.num_envs or 1, bool)  # the copies that ended at the last step
        return {"observation": self.obs(obs), "info": plain(info)}

    def step(self, value) -> dict:
        if not self.was_reset:
            raise Problem(409, "not_reset", "step before the first reset", instance_id=self.id)
        if self.status == "needs_reset":
            raise Problem(409, "episode_ended", "the episode ended: reset", instance_id=self.id)
        action = read_action(self.single_action_space, value, self.num_envs)
        obs, reward, terminated, truncated, info = self.call(self.env.step, action)
        self.steps += 1
        if self.num_envs is None:
            if terminated or truncated:
                self.status = "needs_reset"
            return {
                "observation": self.obs(obs),
                "reward": float(reward),
                "terminated": bool(terminated),
                "truncated": bool(truncated),
                "info": plain(info),
            }
        autoreset, self.ended = self.ended, np.logical_or(terminated, truncated)
        return {
            "observation": self.obs(obs),
            "reward": tensor_json(np.asarray(reward, np.float64), self.form),
            "terminated": [bool(x) for x in terminated],
            "truncated": [bool(x) for x in truncated],
            "autoreset": [bool(x) for x in autoreset],
            "info": plain(info),
        }

    def json(self, idle_timeout: float) -> dict:
        return {
            "instance_id": self.id,
            "env_id": self.env_id,
            "kwargs": {},
            "num_envs": self.num_envs,
            "vectorization": "none" if self.num_envs is None else "sync",
            "observation_space": space_json(self.single_observation_space, self.form),  # every tensor
            "action_space": space_json(self.single_action_space, self.form),
            "max_episode_steps": gym.spec(self.env_id).max_episode_steps,
            "reward_range": ["-inf", "inf"],
            "status": self.status,
            "episode_steps": self.steps,
            "created_at": self.created_at,
            "last_used_at": self.last_used_at,
            "idle_timeout_s": idle_timeout,
            "autoreset_mode": "next_step",
        }


def plain(obj):
    """An info dict as JSON: arrays as tensors, numpy scalars as numbers."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return tensor_json(obj, "auto")
    if isinstance(obj, np.generic):
        return obj.item()
    return obj if obj is None or isinstance(obj, (bool, int, float, str, list)) else repr(obj)


def env_spec(env_id: str) -> dict:
    env = gym.make(env_id)
    spec = {
        **env_summary(env_id),
        "observation_space": space_json(env.observation_space),
        "action_space": space_json(env.action_space),
        "max_episode_steps": gym.spec(env_id).max_episode_steps,
        "reward_range": ["-inf", "inf"],
    }
    env.close()
    return spec


def env_summary(env_id: str) -> dict:
    return {
        "id": env_id,
        "source": "gymnasium",
        "description": ENVS[env_id],
        "kwargs": {},
        "supports_pixels": False,
        "has_q_star": False,
    }


# ------------------------------------------------------------------ HTTP

ROUTES = [  # (path pattern, methods); {} is one path segment
    ("/v1/health", {"GET"}),
    ("/v1/info", {"GET"}),
    ("/v1/envs", {"GET"}),
    ("/v1/envs/{}", {"GET"}),
    ("/v1/instances", {"GET", "POST"}),
    ("/v1/instances/{}", {"GET", "DELETE"}),
    ("/v1/instances/{}/reset", {"POST"}),
    ("/v1/instances/{}/step", {"POST"}),
    ("/v1/instances/{}/render", {"GET"}),
    ("/v1/instances/{}/q_star", {"GET"}),
]


def match(path: str) -> tuple[str, set[str], list[str]] | None:
    """The route of a path: its pattern, its methods and the ids in the path."""
    parts = path.split("/")
    for pattern, methods in ROUTES:
        shape = pattern.split("/")
        if len(shape) == len(parts) and all(s in ("{}", p) for s, p in zip(shape, parts)):
            return pattern, methods, [unquote(p) for s, p in zip(shape, parts) if s == "{}"]
    return None


class Server(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__(("127.0.0.1", args.port), Handler)
        self.args = args
        self.instances: dict[str, Instance] = {}
        self.lock = threading.Lock()
        threading.Thread(target=self.reap, daemon=True).start()

    def info(self) -> dict:
        return {
            "protocol_version": self.args.protocol_version,
            "server_version": "0.0.1",
            "versions": {"python": sys.version.split()[0], "gymnasium": gym.__version__},
            "limits": {
                "max_instances": self.args.max_instances,
                "max_num_envs": 4,
                "max_body_bytes": self.args.max_body_bytes,
                "idle_timeout_s": self.args.idle_timeout,
            },
            "auth_required": self.args.token is not None,
            "autoreset_mode": "next_step",
        }

    def reap(self) -> None:
        while True:
            time.sleep(0.2)
            with self.lock:
                for instance in list(self.instances.values()):
                    if time.time() - instance.last_used_at > self.args.idle_timeout:
                        del self.instances[instance.id]

    def instance(self, instance_id: str) -> Instance:
        with self.lock:
            instance = self.instances.get(instance_id)
            if instance is None:
                raise Problem(404, "unknown_instance", "no such instance", instance_id=instance_id)
            instance.last_used_at = time.time()
            return instance

    def create(self, fields: dict) -> Instance:
        unknown = set(fields) - CREATE_FIELDS
        if unknown or not isinstance(fields.get("env_id"), str):
            raise bad_request(f"unknown fields {sorted(unknown)}" if unknown else "env_id must be a string")
        seed, num_envs = fields.get("seed"), fields.get("num_envs")
        if seed is not None and not (type(seed) is int and seed >= 0):
            raise bad_request("seed must be a non-negative integer")
        if num_envs is not None and not (type(num_envs) is int and 1 <= num_envs <= 4):
            raise bad_request("num_envs must be an integer from 1 to max_num_envs")
        if fields.get("tensor_encoding", "auto") not in ("auto", "json", "base64"):
            raise bad_request("tensor_encoding must be auto, json or base64")
        if fields.get("vectorization", "auto") not in ("auto", "sync", "async"):
            raise bad_request("vectorization must be auto, sync or async")
        observation, kwargs = fields.get("observation") or {}, fields.get("kwargs") or {}
        if not isinstance(observation, dict) or not isinstance(kwargs, dict):
            raise bad_request("observation and kwargs are objects")
        if fields["env_id"] not in ENVS:
            raise Problem(404, "unknown_env", f"no env {fields['env_id']}", env_id=fields["env_id"])
        for name in kwargs:
            raise Problem(422, "invalid_kwargs", f"{name} is not a kwarg of the env", field=f"kwargs.{name}")
        if observation.get("mode", "state") != "state":
            raise Problem(422, "pixels_unsupported", "no env here renders", env_id=fields["env_id"])
        with self.lock:
            if len(self.instances) >= self.args.max_instances:
                raise Problem(429, "too_many_instances", "too many instances", limit=self.args.max_instances)
            instance = Instance(fields["env_id"], seed, num_envs, fields.get("tensor_encoding", "auto"))
            self.instances[instance.id] = instance
        return instance


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"  # keep-alive and pipelining
    server: Server

    def answer(self, status: int, body=None, media: str = "application/json", **headers) -> None:
        raw = b"" if body is None else json.dumps(body).encode()
        self.send_response(status)
        if body is not None:
            self.send_header("Content-Type", media)
        self.send_header("Content-Length", str(len(raw)))
        for name, value in headers.items():
            self.send_header(name.replace("_", "-"), value)
        self.end_headers()
        self.wfile.write(raw)

    def problem(self, p: Problem, **headers) -> None:
        body = {"type": f"urn:env-server:problem:{p.code}", "title": p.code.replace("_", " ").capitalize()}
        body |= {"status": p.status, "code": p.code, "detail": p.detail, **p.extra}
        self.answer(p.status, body, "application/problem+json", **headers)

    def handle_one(self) -> None:
        try:
            length = int(self.headers.get("Content-Length") or 0)
        except ValueError:
            raise bad_request("bad Content-Length") from None
        if length > self.server.args.max_body_bytes:  # answered from the head: the body is never read
            self.close_connection = True
            if self.server.args.oversized == "reset":
                self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                return
            limit = self.server.args.max_body_bytes
            return self.problem(
                Problem(413, "body_too_large", "the body is too large", limit=limit), Connection="close"
            )
        raw = self.rfile.read(length)
        url = urlsplit(self.path)
        path = url.path.rstrip("/") or "/"  # 1.0 said nothing of trailing slashes
        route = match(path)
        if route is None:
            return self.problem(Problem(404, "not_found", f"no route {path}"))
        pattern, methods, ids = route
        if self.command not in methods:
            allowed = sorted(methods)
            self.problem(Problem(405, "method_not_allowed", "not here", allowed=allowed), Allow=", ".join(allowed))
            return
        token = self.server.args.token
        if token and pattern != "/v1/health" and self.headers.get("Authorization") != f"Bearer {token}":
            return self.problem(Problem(401, "unauthorized", "a token is needed"), WWW_Authenticate="Bearer")
        body = None
        if raw:
            try:
                body = json.loads(raw)
            except ValueError:
                raise bad_request("the body is not JSON") from None
            if not isinstance(body, dict):
                raise bad_request("the body is not an object")
        query = {k: v[-1] for k, v in parse_qs(url.query).items()}
        status, result = self.route(pattern, ids, body or {}, query)
        self.answer(status, result)

    def route(self, pattern: str, ids: list[str], body: dict, query: dict):
        server = self.server
        if pattern == "/v1/health":
            return 200, {"status": "ok"}
        if pattern == "/v1/info":
            return 200, server.info()
        if pattern == "/v1/envs":
            return 200, {"envs": [env_summary(env_id) for env_id in ENVS]}
        if pattern == "/v1/envs/{}":
            if ids[0] not in ENVS:
                raise Problem(404, "unknown_env", f"no env {ids[0]}", env_id=ids[0])
            return 200, env_spec(ids[0])
        if pattern == "/v1/instances" and self.command == "POST":
            return 201, server.create(body).json(server.args.idle_timeout)
        if pattern == "/v1/instances":
            with server.lock:
                listed = list(server.instances.values())
            return 200, {"instances": [i.json(server.args.idle_timeout) for i in listed]}
        instance = server.instance(ids[0])
        with instance.lock:
            try:
                return self.on_instance(instance, pattern, body)
            finally:
                instance.last_used_at = time.time()

    def on_instance(self, instance: Instance, pattern: str, body: dict):
        server = self.server
        if pattern == "/v1/instances/{}" and self.command == "GET":
            return 200, instance.json(server.args.idle_timeout)
        if pattern == "/v1/instances/{}":
            with server.lock:
                server.instances.pop(instance.id, None)
            instance.env.close()
            return 204, None
        if pattern.endswith("/reset"):
            if set(body) - {"seed", "options"} or not isinstance(body.get("options") or {}, dict):
                raise bad_request("a reset has a seed and options (an object)")
            seed = body.get("seed")
            if isinstance(seed, list) and (instance.num_envs is None or len(seed) != instance.num_envs):
                raise bad_request("a seed list has one seed per copy of a vector instance")
            return 200, instance.reset(seed, body.get("options"))
        if pattern.endswith("/step"):
            if set(body) != {"action"}:
                raise bad_request("a step has an action, and only that")
            return 200, instance.step(body["action"])
        if pattern.endswith("/render"):
            raise Problem(422, "pixels_unsupported", "no env here renders", env_id=instance.env_id)
        raise Problem(422, "no_q_star", "no env here has Q*", env_id=instance.env_id)

    def dispatch(self) -> None:
        try:
            self.handle_one()
        except Problem as p:
            self.problem(p)

    do_GET = do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = dispatch

    def log_message(self, *args) -> None:
        pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--port", type=int, default=0)
    parser.add_argument("--protocol-version", default="1.0")
    parser.add_argument("--token")
    parser.add_argument("--oversized", choices=("answer", "reset"), default="answer")
    parser.add_argument("--max-instances", type=int, default=16)
    parser.add_argument("--max-body-bytes", type=int, default=65536)
    parser.add_argument("--idle-timeout", type=float, default=2.0)
    server = Server(parser.parse_args())
    print(f"env-server listening on http://127.0.0.1:{server.server_address[1]}", flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
