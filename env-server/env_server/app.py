"""The ASGI application: a small hand router over the routes of protocol/PROTOCOL.md.

Plain ASGI rather than a framework keeps the per-request cost of the step route low.
"""

from __future__ import annotations

import asyncio
import hmac
import importlib.metadata
import logging
import math
import platform
from typing import Any
from urllib.parse import parse_qsl

import orjson

from . import PROTOCOL_VERSION, __version__, catalog, errors, openapi, spaces, tensors
from .config import ServerConfig, parse_host
from .instances import AUTORESET_MODE, InstanceManager, build, build_on, render_fps

log = logging.getLogger("env_server")

JSON = b"application/json"
PROBLEM = b"application/problem+json"
CREATE_FIELDS = {"env_id", "seed", "kwargs", "num_envs", "vectorization", "observation", "tensor_encoding"}
OBSERVATION_LIMITS = {"width": 1024, "height": 1024, "frame_stack": 16}
VECTORIZATIONS = ("auto", "sync", "async")
MODES = ("state", "pixels", "both")


class _Disconnected(Exception):
    """The client went away before its body arrived."""


def _versions() -> dict[str, str | None]:
    found: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("numpy", "gymnasium", "mujoco", "dm_control"):
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found[name] = None
    return found


def _unknown_fields(body: dict, allowed, prefix: str = "") -> None:
    for name in body:
        if name not in allowed:
            raise errors.InvalidRequest(f"unknown field {prefix}{name}", field=prefix + name)


def _is_int(x: Any) -> bool:
    return type(x) is int


def _int_field(body: dict, name: str, default: Any, low: int, high: float, prefix: str = ""):
    value = body.get(name, default)
    if value is None and default is None:
        return None
    if not _is_int(value) or not low <= value <= high:
        rng = f"[{low}, {high}]" if math.isfinite(high) else f">= {low}"
        raise errors.InvalidRequest(f"{prefix}{name} must be an integer {rng}", field=prefix + name)
    return value


def _choice_field(body: dict, name: str, choices: tuple, prefix: str = "") -> str:
    value = body.get(name, choices[0])
    if type(value) is not str or value not in choices:
        raise errors.InvalidRequest(f"{prefix}{name} must be one of {', '.join(choices)}", field=prefix + name)
    return value


def _bool_field(body: dict, name: str, prefix: str = "") -> bool:
    value = body.get(name, False)
    if type(value) is not bool:
        raise errors.InvalidRequest(f"{prefix}{name} must be a boolean", field=prefix + name)
    return value


def _object_field(body: dict, name: str, nullable: bool) -> dict | None:
    value = body.get(name)
    if value is None and nullable:
        return None
    if type(value) is not dict:
        raise errors.InvalidRequest(f"{name} must be an object", field=name)
    return value


def _observation(body: dict) -> catalog.ObservationConfig:
    obs = body.get("observation", {})
    if type(obs) is not dict:
        raise errors.InvalidRequest("observation must be an object", field="observation")
    prefix = "observation."
    _unknown_fields(obs, {"mode", "width", "height", "grayscale", "frame_stack", "flatten"}, prefix)
    defaults = catalog.ObservationConfig()
    sizes = {
        name: _int_field(obs, name, getattr(defaults, name), 1, top, prefix) for name, top in OBSERVATION_LIMITS.items()
    }
    return catalog.ObservationConfig(
        mode=_choice_field(obs, "mode", MODES, prefix),
        grayscale=_bool_field(obs, "grayscale", prefix),
        flatten=_bool_field(obs, "flatten", prefix),
        **sizes,
    )


def _reset_seed(body: dict) -> Any:
    seed = body.get("seed")
    if seed is None or (_is_int(seed) and seed >= 0):
        return seed
    if type(seed) is list and all(s is None or (_is_int(s) and s >= 0) for s in seed):
        return seed
    raise errors.InvalidRequest("seed must be a non-negative integer, null, or a list of those", field="seed")


def _is_json_type(value: bytes) -> bool:
    """`application/json`, with at most `charset=utf-8` (JSON is UTF-8: RFC 8259)."""
    media, *params = value.split(b";")
    if media.strip().lower() != JSON:
        return False
    for param in params:
        name, _, charset = param.strip().partition(b"=")
        if name.lower() != b"charset" or charset.strip(b'"').lower() != b"utf-8":
            return False
    return True


def _query(scope: dict, allowed: set) -> dict[str, str]:
    raw = scope.get("query_string", b"").decode("latin-1")
    pairs = parse_qsl(raw, keep_blank_values=True)
    query: dict[str, str] = {}
    for name, value in pairs:
        if name not in allowed:
            raise errors.InvalidRequest(f"unknown query parameter {name}", field=name)
        if name in query:
            raise errors.InvalidRequest(f"query parameter {name} given twice", field=name)
        query[name] = value
    return query


def _index(query: dict[str, str]) -> int:
    text = query.get("index", "0")
    if not (text.isdigit() and text.isascii() and len(text) < 10):
        raise errors.InvalidRequest("index must be a non-negative integer", field="index")
    return int(text)


def _gamma(query: dict[str, str]) -> float:
    try:
        gamma = float(query["gamma"])
    except (KeyError, ValueError):
        gamma = math.nan
    if not 0.0 <= gamma < 1.0:
        raise errors.InvalidRequest("gamma is required, a number in [0, 1)", field="gamma")
    return gamma


class App:
    def __init__(self, config: ServerConfig, envs: catalog.Catalog | None = None) -> None:
        self.config = config
        self.catalog = envs if envs is not None else catalog.Catalog(config.allowlist)
        self.manager = InstanceManager(config, self.catalog)
        self._token = config.token.encode() if config.token else None
        self._hosts = {parse_host(entry) for entry in config.allowed_hosts}
        self._hosts_seen: set[bytes] = set()  # Host values already found allowed
        self._info = {
            "protocol_version": PROTOCOL_VERSION,
            "server_version": __version__,
            "versions": _versions(),
            "limits": {
                "max_instances": config.max_instances,
                "max_num_envs": config.max_num_envs,
                "max_body_bytes": config.max_body_bytes,
                "idle_timeout_s": float(config.idle_timeout_s),
                "q_star_max_work": config.q_star_max_work,
                "max_connections": config.max_connections,
                "env_threads": config.env_threads,
                **{
                    name: float(getattr(config, name))
                    for name in (
                        "call_timeout_s",
                        "header_timeout_s",
                        "body_timeout_s",
                        "keep_alive_timeout_s",
                        "shutdown_timeout_s",
                    )
                },
            },
            "auth_required": self._token is not None,
            "autoreset_mode": AUTORESET_MODE,
        }
        self._max_response = config.max_response_bytes
        self._env_list: bytes | None = None
        self._openapi: bytes | None = None
        self._env_specs: dict[str, bytes] = {}
        self._reaper: asyncio.Task | None = None
        self._static = {
            "/v1/health": {"GET": self._health},
            "/v1/info": {"GET": self._get_info},
            "/v1/openapi.json": {"GET": self._get_openapi},
            "/v1/envs": {"GET": self._list_envs},
            "/v1/instances": {"GET": self._list_instances, "POST": self._create},
        }
        self._env_route = {"GET": self._env_spec}
        self._instance_routes = {
            None: {"GET": self._get_instance, "DELETE": self._delete},
            "reset": {"POST": self._reset},
            "step": {"POST": self._step},
            "render": {"GET": self._render},
            "q_star": {"GET": self._q_star},
        }

    async def __call__(self, scope: dict, receive, send) -> None:
        if scope["type"] == "http":
            await self._http(scope, receive, send)
        elif scope["type"] == "lifespan":
            await self._lifespan(receive, send)

    async def _lifespan(self, receive, send) -> None:
        while True:
            message = await receive()
            if message["type"] == "lifespan.startup":
                self._reaper = asyncio.create_task(self.manager.reap_forever())
                await send({"type": "lifespan.startup.complete"})
            elif message["type"] == "lifespan.shutdown":
                if self._reaper is not None:
                    self._reaper.cancel()
                await self.manager.close_all()
                await send({"type": "lifespan.shutdown.complete"})
                return

    async def _http(self, scope: dict, receive, send) -> None:
        try:
            path = scope["path"]
            self._check_host(scope["headers"])
            if self._token is not None and path != "/v1/health":
                self._authorize(scope["headers"])
            routes, arg = self._route(path)
            handler = routes.get(scope["method"])
            if handler is None:
                allowed = sorted(routes)
                raise errors.MethodNotAllowed(f"{scope['method']} is not allowed on {path}", allowed=allowed)
            status, body = await handler(arg, scope, receive)
            if len(body) > self._max_response:
                raise errors.ResponseTooLarge(
                    f"the response would be {len(body)} bytes, over the server's cap of {self._max_response}",
                    limit=self._max_response,
                )
        except errors.Problem as problem:
            await self._send_problem(send, problem)
            return
        except _Disconnected:
            return
        except asyncio.CancelledError:  # the shutdown's grace period ended mid-request
            await self._send_problem(
                send, errors.ShuttingDown("the server is shutting down; this request was cut short")
            )
            raise
        except Exception:
            log.exception("internal error on %s %s", scope.get("method"), scope.get("path"))
            await self._send_problem(send, errors.InternalError("internal server error"))
            return
        if status == 204:
            await send({"type": "http.response.start", "status": 204, "headers": []})
            await send({"type": "http.response.body", "body": b""})
            return
        await _send(send, status, body, JSON)

    def _check_host(self, headers: list) -> None:
        """The Host header must name this server: a page that got its own name resolved to
        a loopback address (DNS rebinding) sends its own name, and is refused."""
        values = [value for name, value in headers if name == b"host"]
        if len(values) != 1:  # RFC 9112, 3.2: 400
            raise errors.InvalidRequest(f"a request needs exactly one Host header, not {len(values)}")
        value = values[0]
        if value in self._hosts_seen:
            return
        text = value.decode("latin-1")
        try:
            host, port = parse_host(text)
        except ValueError:
            host, port = None, None
        if (host, None) not in self._hosts and (host, port) not in self._hosts:
            raise errors.HostNotAllowed(
                f"this server does not answer to Host {text!r} (its --allow-host list)", host=text
            )
        if len(self._hosts_seen) < 64:
            self._hosts_seen.add(value)

    def _authorize(self, headers: list) -> None:
        for name, value in headers:
            if name != b"authorization":
                continue
            # `Bearer 1*SP token` (RFC 6750), the scheme in any case (RFC 9110, 11.1);
            # the token compared in constant time.
            scheme, _, credentials = value.partition(b" ")
            if scheme.lower() == b"bearer" and hmac.compare_digest(credentials.lstrip(b" "), self._token):
                return
        raise errors.Unauthorized("a valid bearer token is required")

    def _route(self, path: str) -> tuple[dict, str | None]:
        routes = self._static.get(path)
        if routes is not None:
            return routes, None
        if path.startswith("/v1/instances/"):
            parts = path[len("/v1/instances/") :].split("/")
            if parts[0] and len(parts) <= 2:
                routes = self._instance_routes.get(parts[1] if len(parts) == 2 else None)
                if routes is not None:
                    return routes, parts[0]
        elif path.startswith("/v1/envs/") and len(path) > len("/v1/envs/"):
            return self._env_route, path[len("/v1/envs/") :]
        raise errors.NotFound(f"no route {path}")

    async def _send_problem(self, send, problem: errors.Problem) -> None:
        headers = []
        if problem.code == "unauthorized":
            headers.append((b"www-authenticate", b"Bearer"))
        elif problem.code == "method_not_allowed":
            headers.append((b"allow", ", ".join(problem.extra["allowed"]).encode()))
        try:
            body = orjson.dumps(problem.body())
        except TypeError:  # an echoed action nested deeper than orjson writes
            body = orjson.dumps({**problem.body(), "value": None})
        await _send(send, problem.status, body, PROBLEM, headers)

    async def _read_body(self, scope: dict, receive) -> bytes:
        limit = self.config.max_body_bytes
        for name, value in scope["headers"]:
            if name == b"content-length":
                if not value.isdigit():
                    raise errors.InvalidRequest("bad Content-Length header")
                if int(value) > limit:
                    raise errors.BodyTooLarge(f"the body is over {limit} bytes", limit=limit)
        message = await receive()
        body = message.get("body", b"")
        if not message.get("more_body"):
            if message["type"] == "http.disconnect":
                raise _Disconnected
            if len(body) > limit:
                raise errors.BodyTooLarge(f"the body is over {limit} bytes", limit=limit)
            return body
        chunks, size = [body], len(body)
        while message.get("more_body"):
            message = await receive()
            if message["type"] == "http.disconnect":
                raise _Disconnected
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                raise errors.BodyTooLarge(f"the body is over {limit} bytes", limit=limit)
            chunks.append(chunk)
        return b"".join(chunks)

    async def _json_body(self, scope: dict, receive, allow_empty: bool = False) -> dict:
        # A non-JSON Content-Type is refused before the body is read; a body needs one.
        # (A browser can send text/plain or form bodies to any origin without asking.)
        types = [value for name, value in scope["headers"] if name == b"content-type"]
        for value in types:
            if not _is_json_type(value):
                shown = value.decode("latin-1")
                raise errors.UnsupportedMediaType(f"the body must be application/json, not {shown!r}")
        raw = await self._read_body(scope, receive)
        if raw and not types:
            raise errors.UnsupportedMediaType("a body needs Content-Type: application/json")
        if not raw and allow_empty:
            return {}
        try:
            body = orjson.loads(raw)
        except orjson.JSONDecodeError as e:
            raise errors.InvalidRequest(f"the body is not valid JSON: {e}") from None
        if type(body) is not dict:
            raise errors.InvalidRequest("the body must be a JSON object")
        return body

    async def _health(self, _arg, _scope, _receive):
        return 200, b'{"status":"ok"}'

    async def _get_info(self, _arg, _scope, _receive):
        pool = self.manager.pool
        budget = {**self.manager.budget.to_json(), "env_threads": {"cap": pool.threads, "used": pool.running}}
        return 200, orjson.dumps({**self._info, "budget": budget})

    async def _get_openapi(self, _arg, _scope, _receive):
        if self._openapi is None:  # parsed on first use: most servers are never asked
            self._openapi = await asyncio.to_thread(openapi.document_json)
        return 200, self._openapi

    async def _list_envs(self, _arg, _scope, _receive):
        if self._env_list is None:
            summaries = [self.catalog.get(i).summary() for i in self.catalog.ids()]
            self._env_list = orjson.dumps({"envs": summaries})
        return 200, self._env_list

    async def _env_spec(self, env_id: str, _scope, _receive):
        entry = self.catalog.get(env_id)
        spec = self._env_specs.get(env_id)
        if spec is None:
            lane = self.manager.pool.lane()
            try:
                spec = orjson.dumps(await build_on(lane, env_id, _build_spec, entry, self.config.debug))
            finally:
                lane.close()
            self._env_specs[env_id] = spec
        return 200, spec

    async def _list_instances(self, _arg, _scope, _receive):
        listed = [i.to_json() for i in self.manager.instances.values()]
        return 200, orjson.dumps({"instances": listed})

    async def _create(self, _arg, scope, receive):
        body = await self._json_body(scope, receive)
        _unknown_fields(body, CREATE_FIELDS)
        env_id = body.get("env_id")
        if type(env_id) is not str:
            raise errors.InvalidRequest("env_id is required, a string", field="env_id")
        kwargs = body.get("kwargs", {})
        if type(kwargs) is not dict:
            raise errors.InvalidRequest("kwargs must be an object", field="kwargs")
        instance = await self.manager.create(
            env_id,
            seed=_int_field(body, "seed", None, 0, math.inf),
            kwargs=kwargs,
            num_envs=_int_field(body, "num_envs", None, 1, self.config.max_num_envs),
            vectorization=_choice_field(body, "vectorization", VECTORIZATIONS),
            observation=_observation(body),
            encoding=_choice_field(body, "tensor_encoding", tensors.ENCODINGS),
        )
        return 201, orjson.dumps(instance.to_json())

    async def _get_instance(self, instance_id: str, _scope, _receive):
        return 200, orjson.dumps(self.manager.get(instance_id).to_json())

    async def _delete(self, instance_id: str, _scope, _receive):
        await self.manager.delete(instance_id)
        return 204, b""

    async def _reset(self, instance_id: str, scope, receive):
        body = await self._json_body(scope, receive, allow_empty=True)
        _unknown_fields(body, ("seed", "options"))
        seed = _reset_seed(body)
        options = _object_field(body, "options", nullable=True)
        instance = self.manager.get(instance_id)
        return 200, orjson.dumps(await instance.reset(seed, options))

    async def _step(self, instance_id: str, scope, receive):
        body = await self._json_body(scope, receive)
        if len(body) != 1 or "action" not in body:
            _unknown_fields(body, ("action",))
            raise errors.InvalidRequest("action is required", field="action")
        instance = self.manager.get(instance_id)
        return 200, orjson.dumps(await instance.step(body["action"]))

    async def _render(self, instance_id: str, scope, _receive):
        index = _index(_query(scope, {"index"}))
        instance = self.manager.get(instance_id)
        return 200, orjson.dumps(await instance.render(index))

    async def _q_star(self, instance_id: str, scope, _receive):
        gamma = _gamma(_query(scope, {"gamma"}))
        instance = self.manager.get(instance_id)
        return 200, orjson.dumps(await instance.q_star(gamma))


async def _send(send, status: int, body: bytes, content_type: bytes, headers=()) -> None:
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [(b"content-type", content_type), (b"content-length", str(len(body)).encode()), *headers],
        }
    )
    await send({"type": "http.response.body", "body": body})


def _build_spec(entry: catalog.EnvEntry, debug: bool) -> dict[str, Any]:
    """EnvSpec: the summary plus what needs the env built once with default kwargs."""
    env, steps = build(entry, entry.validate_kwargs({}), catalog.ObservationConfig(), debug=debug)
    try:
        low, high = entry.reward_range
        return {
            **entry.summary(),
            "observation_space": spaces.to_json(env.observation_space),
            "action_space": spaces.to_json(env.action_space),
            "max_episode_steps": steps,
            "reward_range": [tensors.json_float(low), tensors.json_float(high)],
            "render_fps": render_fps(entry, env),
        }
    finally:
        env.close()
