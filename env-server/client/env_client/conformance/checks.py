"""The checks, in the order they run: each a function of a Context that passes, fails
(Failed) or skips (Skipped), saying why, registered with the protocol version that requires
it (protocol/CHANGELOG.md). They speak only HTTP to the server."""

from __future__ import annotations

import base64
import http.client
import json
import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import tensors
from .values import (
    Actions,
    Failed,
    conform,
    copy_of,
    decoded,
    expect,
    gym_space,
    kinds,
    same,
    same_copy,
    same_space,
    tensor,
)
from .wire import Answer, Wire, env_path, instance_path

LEVELS = ("1.0", "1.1")  # the protocol versions the suite checks against, oldest first
SPACE_KINDS = ("discrete", "box", "multi_discrete", "multi_binary", "dict", "tuple")
DTYPES = tuple(tensors.DTYPES)  # the protocol's dtype names, in its order
SEED = 12345
EPISODE_CAP = 1000  # steps of one episode the checks play at most


class Skipped(Exception):
    """A check that does not apply to this server (or needs what it does not offer)."""


@dataclass(frozen=True)
class Check:
    name: str
    fn: Callable[[Context], str | None]
    since: str  # the protocol version that requires it, one of LEVELS
    why: str | None = None  # a security check: what it keeps out, in a phrase


CHECKS: list[Check] = []


def check(name: str, since: str = "1.0", why: str | None = None):
    assert since in LEVELS, since

    def register(fn):
        CHECKS.append(Check(name, fn, since, why))
        return fn

    return register


def level_of(version: Any) -> str | None:
    """The level a protocol_version is checked at: "1" and "1.0" at 1.0, "1.1" at 1.1, a later
    1.x at the newest level the suite knows; None for another major version or no version."""
    found = re.fullmatch(r"(\d+)(?:\.(\d+))?", version) if isinstance(version, str) else None
    if found is None or found[1] != "1":
        return None
    newest = LEVELS[-1]
    return min(f"1.{int(found[2] or 0)}", newest, key=level_key)


def level_key(level: str) -> tuple[int, ...]:
    return tuple(int(part) for part in level.split("."))


@dataclass
class Episode:
    """One episode of seeded random actions, as played by Context.episode."""

    env_id: str
    length: int
    terminated: bool
    truncated: bool
    limit: int | None


class Context:
    """The server under test, what the checks learnt of it, and what they made on it."""

    def __init__(self, wire: Wire, env_ids: list[str] | None = None, max_envs: int = 10) -> None:
        self.wire = wire
        self.env_ids = env_ids
        self.max_envs = max_envs
        self.created: list[str] = []
        self._info: dict | None = None
        self._envs: list[dict] | None = None
        self._specs: dict[str, dict] | None = None
        self._episodes: dict[str, Episode] = {}

    # ----------------------------------------------------------------- HTTP

    def request(self, method: str, path: str, body: Any = None, **kw) -> Answer:
        return self.wire.request(method, path, body, **kw)

    def ok(self, answer: Answer, status: int, what: str) -> Any:
        expect(answer.status == status, f"{what}: expected {status}, got {answer!r}")
        if status != 204:
            media = answer.headers.get("content-type", "")
            expect(media.startswith("application/json"), f"{what}: Content-Type {media!r}, expected application/json")
            expect(answer.json is not None, f"{what}: the body is not JSON: {answer.raw[:200]!r}")
        return answer.json

    def problem(self, answer: Answer, status: int, code: str, what: str) -> dict:
        """answer is the problem `code` with HTTP status `status`, with every member it must have."""
        body = answer.json
        got = body.get("code") if isinstance(body, dict) else None
        expect(
            answer.status == status and got == code,
            f"{what}: expected {status} {code}, got {answer.status} {got or answer.raw[:200]!r}",
        )
        media = answer.headers.get("content-type", "")
        expect(
            media.startswith("application/problem+json"),
            f"{what}: a problem's Content-Type is {media!r}, not application/problem+json",
        )
        for name, kind in (("type", str), ("title", str), ("status", int), ("detail", str)):
            expect(isinstance(body.get(name), kind), f"{what}: the problem has no {name} ({body})")
        expect(body["status"] == status, f"{what}: the problem's status {body['status']} is not {status}")
        return body

    def create(self, env_id: str, **fields) -> dict:
        answer = self.request("POST", "/v1/instances", {"env_id": env_id, **fields})
        instance = self.ok(answer, 201, f"create {env_id} {fields or ''}")
        self.created.append(instance["instance_id"])
        return instance

    def delete(self, instance_id: str) -> None:
        self.request("DELETE", instance_path(instance_id))
        if instance_id in self.created:
            self.created.remove(instance_id)

    def reset(self, instance_id: str, **fields) -> dict:
        answer = self.request("POST", instance_path(instance_id, "reset"), fields)
        return self.ok(answer, 200, f"reset {fields or ''}")

    def step(self, instance_id: str, action: Any) -> dict:
        answer = self.request("POST", instance_path(instance_id, "step"), {"action": action})
        return self.ok(answer, 200, f"step {str(action)[:80]}")

    def close(self) -> None:
        for instance_id in list(self.created):
            try:
                self.delete(instance_id)
            except OSError:
                pass
        self.wire.close()

    # ------------------------------------------------------- what is served

    @property
    def info(self) -> dict:
        if self._info is None:
            self._info = self.ok(self.request("GET", "/v1/info"), 200, "GET /v1/info")
        return self._info

    @property
    def envs(self) -> list[dict]:
        if self._envs is None:
            listed = self.ok(self.request("GET", "/v1/envs"), 200, "GET /v1/envs")
            expect(
                isinstance(listed, dict) and isinstance(listed.get("envs"), list),
                f"GET /v1/envs: no envs list: {str(listed)[:200]}",
            )
            self._envs = listed["envs"]
        return self._envs

    @property
    def specs(self) -> dict[str, dict]:
        """EnvSpec of the envs the checks use: --env ones, else the first --max-envs listed."""
        if self._specs is None:
            ids = self.env_ids or [e["id"] for e in self.envs[: self.max_envs]]
            self._specs = {}
            for env_id in ids:
                answer = self.request("GET", env_path(env_id))
                self._specs[env_id] = self.ok(answer, 200, f"GET /v1/envs/{env_id}")
        return self._specs

    def env_with(self, test: Callable[[dict], bool], why: str) -> str:
        for env_id, spec in self.specs.items():
            if test(spec):
                return env_id
        raise Skipped(f"no env {why} among {', '.join(self.specs)}")

    def summary(self, env_id: str) -> dict:
        for entry in self.envs:
            if entry["id"] == env_id:
                return entry
        raise Failed(f"{env_id} is not in GET /v1/envs")

    def episode(self, env_id: str) -> Episode:
        """One seeded random episode of env_id (cached): how long, how it ended."""
        if env_id not in self._episodes:
            spec = self.specs[env_id]
            instance = self.create(env_id, seed=SEED)
            actions = Actions(spec["action_space"], SEED)
            self.reset(instance["instance_id"], seed=SEED)
            # t is the episode's length after the loop.
            for t in range(1, EPISODE_CAP + 1):  # noqa: B007
                result = self.step(instance["instance_id"], actions.json(actions.sample()))
                if result["terminated"] or result["truncated"]:
                    break
            self.delete(instance["instance_id"])
            self._episodes[env_id] = Episode(
                env_id, t, result["terminated"], result["truncated"], spec["max_episode_steps"]
            )
        return self._episodes[env_id]

    def short_episodes(self, count: int = 3) -> list[Episode]:
        """Episodes of the `count` envs with the shortest time limits (none last)."""
        order = sorted(
            self.specs,
            key=lambda i: (self.specs[i]["max_episode_steps"] is None, self.specs[i]["max_episode_steps"] or 0),
        )
        return [self.episode(env_id) for env_id in order[:count]]

    def ending_env(self) -> Episode:
        """The env whose random episode ended soonest (for checks that need episodes to end)."""
        ended = [e for e in self.short_episodes() if e.terminated or e.truncated]
        if not ended:
            raise Skipped(f"no episode ended within {EPISODE_CAP} steps")
        return min(ended, key=lambda e: e.length)


# --------------------------------------------------------------- the server


@check("health")
def _health(ctx: Context):
    body = ctx.ok(ctx.request("GET", "/v1/health", token=False), 200, "GET /v1/health without a token")
    expect(body == {"status": "ok"}, f'GET /v1/health: {body}, expected {{"status": "ok"}}')


@check("info")
def _info(ctx: Context):
    info = ctx.info
    for name in ("protocol_version", "server_version", "versions", "limits", "auth_required", "autoreset_mode"):
        expect(name in info, f"ServerInfo has no {name}")
    version = info["protocol_version"]
    expect(level_of(version) is not None, f"protocol_version {version!r} is not 1 or 1.x (MAJOR or MAJOR.MINOR)")
    expect(
        isinstance(info["versions"], dict) and all(v is None or isinstance(v, str) for v in info["versions"].values()),
        f"versions must map names to strings or null: {info['versions']}",
    )
    limits = info["limits"]
    for name in ("max_instances", "max_num_envs", "max_body_bytes"):
        expect(type(limits.get(name)) is int and limits[name] >= 1, f"limits.{name}: {limits.get(name)!r}")
    expect(
        isinstance(limits.get("idle_timeout_s"), (int, float)) and limits["idle_timeout_s"] >= 0,
        f"limits.idle_timeout_s: {limits.get('idle_timeout_s')!r}",
    )
    expect(info["autoreset_mode"] == "next_step", f"autoreset_mode {info['autoreset_mode']!r}")
    expect(type(info["auth_required"]) is bool, "auth_required is not a boolean")
    expect(
        info["auth_required"] == bool(ctx.wire.token),
        "the server needs a token and none was given (--token)"
        if info["auth_required"]
        else "a token was given but the server says auth_required: false",
    )
    return f"protocol {version}, max_num_envs {limits['max_num_envs']}"


@check("openapi document", since="1.1")
def _openapi(ctx: Context):
    answer = ctx.request("GET", "/v1/openapi.json")
    if answer.status == 404:
        raise Skipped("the server does not serve /v1/openapi.json (optional)")
    doc = ctx.ok(answer, 200, "GET /v1/openapi.json")
    expect(str(doc.get("openapi", "")).startswith("3.1"), f"openapi {doc.get('openapi')!r}, not 3.1.x")
    paths = set(doc.get("paths", {}))
    for path in (
        "/v1/health",
        "/v1/info",
        "/v1/envs",
        "/v1/envs/{env_id}",
        "/v1/instances",
        "/v1/instances/{instance_id}",
        "/v1/instances/{instance_id}/reset",
        "/v1/instances/{instance_id}/step",
    ):
        expect(path in paths, f"the document has no path {path}")


@check("env list and specs")
def _env_list(ctx: Context):
    expect(ctx.envs, "GET /v1/envs lists no env")
    for entry in ctx.envs:
        for name, kind in (
            ("id", str),
            ("source", str),
            ("description", str),
            ("kwargs", dict),
            ("supports_pixels", bool),
            ("has_q_star", bool),
        ):
            expect(isinstance(entry.get(name), kind), f"EnvSummary {entry.get('id')}: {name} is no {kind.__name__}")
        expect(entry["id"] and entry["source"], f"EnvSummary {entry}: empty id or source")
    for env_id, spec in ctx.specs.items():
        expect(spec.get("id") == env_id, f"EnvSpec of {env_id} has id {spec.get('id')!r}")
        for name in ("observation_space", "action_space"):
            gym_space(spec.get(name, {}), f"{env_id} {name}")
        limit = spec.get("max_episode_steps", "missing")
        expect(limit is None or (type(limit) is int and limit >= 1), f"{env_id} max_episode_steps {limit!r}")
        low, high = (_float(x, f"{env_id} reward_range") for x in spec.get("reward_range", [None, None]))
        expect(low <= high, f"{env_id} reward_range [{low}, {high}]")
        fps = spec.get("render_fps")
        expect(fps is None or (isinstance(fps, (int, float)) and fps > 0), f"{env_id} render_fps {fps!r}")
    return f"{len(ctx.envs)} envs listed; specs of {', '.join(ctx.specs)}"


def _float(x: Any, where: str) -> float:
    if isinstance(x, str):
        expect(x in ("inf", "-inf", "nan"), f"{where}: the string {x!r} is no float")
        return float(x)
    expect(isinstance(x, (int, float)) and not isinstance(x, bool), f"{where}: {x!r} is no float")
    return float(x)


# ------------------------------------------------------------------ routing


@check("not_found")
def _not_found(ctx: Context):
    for path in ("/v1/nope", "/v2/info", "/v1/instances/x/step/more"):
        ctx.problem(ctx.request("GET", path), 404, "not_found", f"GET {path}")


@check("trailing slash not_found", since="1.1")
def _trailing_slash(ctx: Context):
    for path in ("/v1/info/", "/v1/envs/"):
        ctx.problem(ctx.request("GET", path), 404, "not_found", f"GET {path}")


@check("method_not_allowed")
def _method_not_allowed(ctx: Context):
    for method, path, allowed in (
        ("PUT", "/v1/info", {"GET"}),
        ("DELETE", "/v1/instances", {"GET", "POST"}),
        ("GET", instance_path("x", "step"), {"POST"}),
    ):
        answer = ctx.request(method, path)
        body = ctx.problem(answer, 405, "method_not_allowed", f"{method} {path}")
        expect(set(body.get("allowed", [])) == allowed, f"{method} {path}: allowed {body.get('allowed')}")
        header = {m.strip() for m in answer.headers.get("allow", "").split(",") if m.strip()}
        expect(header == allowed, f"{method} {path}: Allow header {header}, expected {allowed}")


@check("host_not_allowed", since="1.1", why="keeps out web pages that point a name of theirs at it (DNS rebinding)")
def _host(ctx: Context):
    body = ctx.problem(
        ctx.request("GET", "/v1/info", headers={"Host": "rebound.example"}),
        421,
        "host_not_allowed",
        "GET /v1/info with Host: rebound.example",
    )
    expect(body.get("host") == "rebound.example", f"host_not_allowed names host {body.get('host')!r}")


@check("token", why="keeps out whoever reaches the port without the token")
def _token(ctx: Context):
    if not ctx.wire.token:
        raise Skipped("no --token given (the server needs none)")
    token = ctx.wire.token
    for headers in (
        {},
        {"Authorization": "Bearer wrong"},
        {"Authorization": token},
        {"Authorization": f"Basic {token}"},
        {"Authorization": f"Bearer {token}x"},
    ):
        answer = ctx.request("GET", "/v1/info", headers=headers, token=False)
        ctx.problem(answer, 401, "unauthorized", f"GET /v1/info with {headers or 'no token'}")
        expect(
            answer.headers.get("www-authenticate", "").lower().startswith("bearer"),
            "a 401 needs WWW-Authenticate: Bearer",
        )


@check("token scheme in any case", since="1.1")
def _token_scheme(ctx: Context):
    if not ctx.wire.token:
        raise Skipped("no --token given (the server needs none)")
    token = ctx.wire.token
    for scheme in ("bearer", "BEARER"):
        answer = ctx.request("GET", "/v1/info", headers={"Authorization": f"{scheme} {token}"}, token=False)
        ctx.ok(answer, 200, f"GET /v1/info with the scheme {scheme!r} (case-insensitive)")


@check(
    "unsupported_media_type",
    since="1.1",
    why="a web page can POST text/plain or a form to any origin without a CORS preflight",
)
def _media(ctx: Context):
    raw = json.dumps({"env_id": ctx.envs[0]["id"]}).encode()
    for headers in (
        {"Content-Type": "text/plain"},
        {"Content-Type": None},
        {"Content-Type": "application/x-www-form-urlencoded"},
    ):
        ctx.problem(
            ctx.request("POST", "/v1/instances", raw=raw, headers=headers),
            415,
            "unsupported_media_type",
            f"POST /v1/instances with {headers}",
        )


@check("invalid_request")
def _invalid_request(ctx: Context):
    env_id = ctx.envs[0]["id"]
    json_type = {"Content-Type": "application/json"}
    for raw, why in (
        (b"{not json", "a body that is not JSON"),
        (b"[1, 2]", "a body that is no object"),
        (b"{}", "no env_id"),
        (json.dumps({"env_id": env_id, "colour": 1}).encode(), "an unknown field"),
        (json.dumps({"env_id": env_id, "seed": -1}).encode(), "a negative seed"),
        (json.dumps({"env_id": env_id, "num_envs": 0}).encode(), "num_envs 0"),
    ):
        ctx.problem(
            ctx.request("POST", "/v1/instances", raw=raw, headers=json_type),
            400,
            "invalid_request",
            f"POST /v1/instances with {why}",
        )


@check("num_envs over max_num_envs", since="1.1")
def _over_max_num_envs(ctx: Context):
    env_id, limit = ctx.envs[0]["id"], ctx.info["limits"]["max_num_envs"]
    ctx.problem(
        ctx.request("POST", "/v1/instances", {"env_id": env_id, "num_envs": limit + 1}),
        400,
        "invalid_request",
        f"num_envs {limit + 1}, over limits.max_num_envs",
    )


@check("body_too_large")
def _body_limit(ctx: Context):
    limit = ctx.info["limits"]["max_body_bytes"]
    if limit > 64 * 2**20:
        raise Skipped(f"max_body_bytes {limit} is more than this suite sends (64 MiB)")
    head = b'{"env_id": "NoSuchEnv-v0"'
    at_limit = head + b" " * (limit - len(head) - 1) + b"}"
    json_type = {"Content-Type": "application/json"}
    what = f"a body of max_body_bytes + 1 = {limit + 1} bytes"
    try:
        # The server may answer 413 from the head and close before the body is sent: Wire reads
        # that answer even when sending the rest fails.
        answer = ctx.request("POST", "/v1/instances", raw=at_limit + b" ", headers=json_type)
    except (OSError, http.client.HTTPException) as e:
        raise Failed(
            f"{what}: no answer could be read, the connection broke ({type(e).__name__}: {e}). A server "
            "may answer 413 before reading the body and then close, but the answer must reach the client: "
            "send it, shut down the sending side and read on a little before closing (RFC 9112 9.6), so "
            "that the unread body does not reset the connection first"
        ) from None
    body = ctx.problem(answer, 413, "body_too_large", what)
    expect(body.get("limit") == limit, f"body_too_large says limit {body.get('limit')}, not {limit}")
    ctx.problem(
        ctx.request("POST", "/v1/instances", raw=at_limit, headers=json_type),
        404,
        "unknown_env",
        f"a body of exactly max_body_bytes = {limit} bytes (allowed)",
    )


@check("unknown_env")
def _unknown_env(ctx: Context):
    body = ctx.problem(ctx.request("GET", env_path("NoSuchEnv-v0")), 404, "unknown_env", "GET an unknown env")
    expect(body.get("env_id") == "NoSuchEnv-v0", f"unknown_env names {body.get('env_id')!r}")
    ctx.problem(
        ctx.request("POST", "/v1/instances", {"env_id": "NoSuchEnv-v0"}), 404, "unknown_env", "create an unknown env"
    )


@check("invalid_kwargs")
def _invalid_kwargs(ctx: Context):
    env_id = ctx.envs[0]["id"]
    body = ctx.problem(
        ctx.request("POST", "/v1/instances", {"env_id": env_id, "kwargs": {"no_such_kwarg_x": 1}}),
        422,
        "invalid_kwargs",
        f"create {env_id} with an undeclared kwarg",
    )
    expect(body.get("field") == "kwargs.no_such_kwarg_x", f"invalid_kwargs field {body.get('field')!r}")


# ---------------------------------------------------------------- instances


@check("instance lifecycle")
def _lifecycle(ctx: Context):
    env_id = next(iter(ctx.specs))
    instance = ctx.create(env_id)
    iid = instance["instance_id"]
    expect(isinstance(iid, str) and iid and "/" not in iid, f"instance_id {iid!r}")
    for name, want in (
        ("env_id", env_id),
        ("num_envs", None),
        ("vectorization", "none"),
        ("status", "needs_reset"),
        ("episode_steps", 0),
        ("autoreset_mode", "next_step"),
    ):
        expect(instance.get(name) == want, f"a new Instance has {name} {instance.get(name)!r}, expected {want!r}")
    for name in (
        "kwargs",
        "observation_space",
        "action_space",
        "max_episode_steps",
        "reward_range",
        "created_at",
        "last_used_at",
        "idle_timeout_s",
    ):
        expect(name in instance, f"Instance has no {name}")
    got = ctx.ok(ctx.request("GET", instance_path(iid)), 200, "GET the instance")
    expect(got["instance_id"] == iid, "GET gives another instance")
    listed = ctx.ok(ctx.request("GET", "/v1/instances"), 200, "GET /v1/instances")
    expect(iid in [i["instance_id"] for i in listed["instances"]], "the instance is not listed")
    ctx.reset(iid, seed=1)
    expect(
        ctx.ok(ctx.request("GET", instance_path(iid)), 200, "GET")["status"] == "running",
        "status after a reset is not running",
    )
    ctx.ok(ctx.request("DELETE", instance_path(iid)), 204, "DELETE the instance")
    ctx.created.remove(iid)
    for method, route in (("GET", ""), ("DELETE", ""), ("POST", "reset"), ("POST", "step")):
        body = {} if route == "reset" else ({"action": 0} if route == "step" else None)
        ctx.problem(
            ctx.request(method, instance_path(iid, route), body),
            404,
            "unknown_instance",
            f"{method} {route or 'the instance'} after DELETE",
        )


@check("not_reset")
def _not_reset(ctx: Context):
    env_id = next(iter(ctx.specs))
    instance = ctx.create(env_id, seed=0)
    actions = Actions(instance["action_space"], 0)
    body = ctx.problem(
        ctx.request("POST", instance_path(instance["instance_id"], "step"), {"action": actions.json(actions.sample())}),
        409,
        "not_reset",
        "step before the first reset",
    )
    expect(body.get("instance_id") == instance["instance_id"], "not_reset names no instance_id")
    ctx.problem(
        ctx.request("POST", instance_path(instance["instance_id"], "reset"), {"options": 5}),
        400,
        "invalid_request",
        "reset with options that are no object",
    )
    ctx.delete(instance["instance_id"])


def _space_check(kind: str):
    def run(ctx: Context):
        env_id = ctx.env_with(
            lambda s: kind in kinds(s["observation_space"]) | kinds(s["action_space"]), f"with a {kind} space"
        )
        spec = ctx.specs[env_id]
        for encoding, form in (("json", "data"), ("base64", "b64")):
            instance = ctx.create(env_id, seed=SEED, tensor_encoding=encoding)
            for name in ("observation_space", "action_space"):
                # the same space, its bounds in whichever tensor form (tensor_encoding may reach them)
                expect(same_space(instance[name], spec[name]), f"the Instance's {name} is not the EnvSpec's")
            iid = instance["instance_id"]
            obs_space = instance["observation_space"]
            conform(obs_space, ctx.reset(iid, seed=SEED)["observation"], "reset observation", form=form)
            actions = Actions(instance["action_space"], SEED)
            for t in range(3):
                result = ctx.step(iid, actions.json(actions.sample()))
                conform(obs_space, result["observation"], f"step {t} observation", form=form)
                _float(result["reward"], "reward")
                expect(
                    type(result["terminated"]) is bool and type(result["truncated"]) is bool,
                    "terminated and truncated must be booleans",
                )
                expect(isinstance(result.get("info"), dict), "info must be an object")
                if result["terminated"] or result["truncated"]:
                    break
            ctx.delete(iid)
        return env_id

    return run


for _kind in SPACE_KINDS:
    check(f"space {_kind}")(_space_check(_kind))


@check("tensor forms and dtypes in actions")
def _action_forms(ctx: Context):
    env_id = ctx.env_with(
        lambda s: s["action_space"]["type"] == "box" and s["action_space"]["dtype"].startswith("float"),
        "with a float box action",
    )
    instance = ctx.create(env_id, seed=SEED)
    iid, space = instance["instance_id"], instance["action_space"]
    ctx.reset(iid, seed=SEED)
    actions = Actions(space, SEED)
    value = np.asarray(actions.sample())
    forms = {
        "data": {"dtype": space["dtype"], "shape": list(value.shape), "data": value.ravel().tolist()},
        "b64": {
            "dtype": value.dtype.name,
            "shape": list(value.shape),
            "b64": base64.b64encode(value.astype(value.dtype.newbyteorder("<")).tobytes()).decode(),
        },
        "float64 data": {
            "dtype": "float64",
            "shape": list(value.shape),
            "data": value.astype(np.float64).ravel().tolist(),
        },
        "plain list": value.tolist(),
    }
    for action in forms.values():
        result = ctx.step(iid, action)
        if result["terminated"] or result["truncated"]:
            ctx.reset(iid)
    wrong = {"dtype": "bool", "shape": list(value.shape), "data": [True] * value.size}
    body = ctx.problem(
        ctx.request("POST", instance_path(iid, "step"), {"action": wrong}),
        422,
        "invalid_action",
        "a bool tensor for a float box",
    )
    expect(body.get("reason") == "wrong_type", f"reason {body.get('reason')!r}, expected wrong_type")
    bad_shape = {"dtype": space["dtype"], "shape": [value.size + 1], "data": [0.0] * (value.size + 1)}
    body = ctx.problem(
        ctx.request("POST", instance_path(iid, "step"), {"action": bad_shape}),
        422,
        "invalid_action",
        "a tensor of the wrong shape",
    )
    expect(body.get("reason") == "wrong_shape", f"reason {body.get('reason')!r}, expected wrong_shape")
    for malformed, why in (
        ({"dtype": "float32", "shape": [2], "data": [1.0]}, "data of the wrong length"),
        ({"dtype": "complex64", "shape": [], "data": [1]}, "an unknown dtype"),
        ({"dtype": "float32", "shape": [1], "b64": "!!"}, "bad base64"),
    ):
        ctx.problem(
            ctx.request("POST", instance_path(iid, "step"), {"action": malformed}),
            400,
            "invalid_request",
            f"a malformed tensor: {why}",
        )
    ctx.delete(iid)
    return env_id


@check("invalid_action")
def _invalid_action(ctx: Context):
    done = []
    for kind in ("discrete", "box"):
        try:
            env_id = ctx.env_with(lambda s, kind=kind: s["action_space"]["type"] == kind, f"with a {kind} action")
        except Skipped:
            continue
        instance = ctx.create(env_id, seed=SEED)
        iid, space = instance["instance_id"], instance["action_space"]
        ctx.reset(iid, seed=SEED)
        if kind == "discrete":
            cases = [
                (space["start"] + space["n"], "out_of_bounds"),
                (space["start"] - 1, "out_of_bounds"),
                ("0", "wrong_type"),
                (True, "wrong_type"),
                (float(space["start"]), "wrong_type"),
            ]
        else:
            high = tensor(space["high"], "high")
            shape = list(high.shape)
            cases = [(np.full(high.shape, "x").tolist(), "wrong_type"), ([[0.0]] * (high.size + 1), "wrong_shape")]
            finite = np.isfinite(high)
            if finite.any():
                above = np.where(finite, high, 0).astype(np.float64)
                above[np.unravel_index(int(np.argmax(finite)), high.shape)] += 1.0
                cases.append(({"dtype": "float64", "shape": shape, "data": above.ravel().tolist()}, "out_of_bounds"))
        for action, reason in cases:
            body = ctx.problem(
                ctx.request("POST", instance_path(iid, "step"), {"action": action}),
                422,
                "invalid_action",
                f"{env_id}: action {str(action)[:60]}",
            )
            expect(
                body.get("reason") == reason,
                f"{env_id} action {str(action)[:60]}: reason {body.get('reason')!r}, expected {reason}",
            )
            expect(
                isinstance(body.get("field"), str) and body["field"].startswith("action"),
                f"invalid_action field {body.get('field')!r}",
            )
            expect(isinstance(body.get("space"), dict), "invalid_action carries no space")
        ctx.step(iid, Actions(space, 0).json(Actions(space, 0).sample()))  # still usable
        ctx.delete(iid)
        done.append(env_id)
    if not done:
        raise Skipped("no env with a discrete or box action")
    return ", ".join(done)


@check("bounds checked before the cast", since="1.1")
def _before_cast(ctx: Context):
    def has_float32_bound(s):
        a = s["action_space"]
        return a["type"] == "box" and a["dtype"] == "float32" and np.isfinite(tensor(a["high"], "high")).any()

    env_id = ctx.env_with(has_float32_bound, "with a float32 box action with a finite high")
    instance = ctx.create(env_id, seed=SEED)
    iid, space = instance["instance_id"], instance["action_space"]
    ctx.reset(iid, seed=SEED)
    high = tensor(space["high"], "high").astype(np.float64)
    low = tensor(space["low"], "low").astype(np.float64)
    i = int(np.argmax(np.isfinite(high.ravel())))
    action = np.where(np.isfinite(low), low, np.where(np.isfinite(high), high, 0.0)).ravel()
    action[i] = high.ravel()[i]
    ctx.step(iid, {"dtype": "float64", "shape": list(high.shape), "data": action.tolist()})  # the bound: fine
    nudged = action.copy()
    nudged[i] = np.nextafter(high.ravel()[i], math.inf)  # rounds to the bound in float32
    expect(np.float32(nudged[i]) == np.float32(high.ravel()[i]), "internal: the nudge did not round back")
    body = ctx.problem(
        ctx.request(
            "POST",
            instance_path(iid, "step"),
            {"action": {"dtype": "float64", "shape": list(high.shape), "data": nudged.tolist()}},
        ),
        422,
        "invalid_action",
        f"{env_id}: high + 1 ulp in float64",
    )
    expect(body.get("reason") == "out_of_bounds", f"reason {body.get('reason')!r}")
    ctx.delete(iid)
    return env_id


@check("non-finite floats")
def _non_finite(ctx: Context):
    env_id = ctx.env_with(
        lambda s: s["action_space"]["type"] == "box" and s["action_space"]["dtype"].startswith("float"),
        "with a float box action",
    )
    instance = ctx.create(env_id, seed=SEED, tensor_encoding="json")
    iid, space = instance["instance_id"], instance["action_space"]
    ctx.reset(iid, seed=SEED)
    size = int(np.prod(space["shape"]))
    for text in ("nan", "inf", "-inf"):
        body = ctx.problem(
            ctx.request(
                "POST",
                instance_path(iid, "step"),
                {"action": {"dtype": space["dtype"], "shape": space["shape"], "data": [text] * size}},
            ),
            422,
            "invalid_action",
            f"an action of {text!r}",
        )
        expect(body.get("reason") == "not_finite", f"{text!r}: reason {body.get('reason')!r}, not not_finite")
        # value is required, its form is not: the element, the action as sent, null all do
        expect("value" in body, f"{text!r}: the invalid_action problem has no value")
    body = ctx.problem(
        ctx.request(
            "POST",
            instance_path(iid, "step"),
            {"action": {"dtype": space["dtype"], "shape": space["shape"], "data": ["Infinity"] * size}},
        ),
        400,
        "invalid_request",
        "the string 'Infinity' (only inf, -inf, nan are floats)",
    )
    ctx.delete(iid)
    unbounded = [
        i
        for i, s in ctx.specs.items()
        if "inf" in json.dumps(s["observation_space"]) or "inf" in json.dumps(s["reward_range"])
    ]
    return f"{env_id}; infinite bounds read in {', '.join(unbounded) or 'no env'}"


# ------------------------------------------------------------------ episodes


def _play(ctx: Context, env_id: str, seed: int, steps: int, encoding: str = "json") -> list[tuple]:
    """(observation, reward, terminated, truncated) of a seeded episode, decoded; its instance deleted."""
    instance = ctx.create(env_id, seed=seed, tensor_encoding=encoding)
    iid = instance["instance_id"]
    actions = Actions(instance["action_space"], seed)
    trace = [(decoded(ctx.reset(iid, seed=seed)["observation"]),)]
    for _ in range(steps):
        result = ctx.step(iid, actions.json(actions.sample()))
        trace.append((decoded(result["observation"]), result["reward"], result["terminated"], result["truncated"]))
        if result["terminated"] or result["truncated"]:
            break
    ctx.delete(iid)
    return trace


@check("seeding: same seed, same episode")
def _seeding(ctx: Context):
    env_id = ctx.ending_env().env_id
    steps = min(ctx.episode(env_id).length, 200)
    a = _play(ctx, env_id, SEED, steps)
    b = _play(ctx, env_id, SEED, steps, encoding="base64")
    expect(len(a) == len(b), f"{env_id}: the same seed gave episodes of {len(a) - 1} and {len(b) - 1} steps")
    for t, (x, y) in enumerate(zip(a, b)):
        expect(all(same(p, q) for p, q in zip(x, y)), f"{env_id}: the same seed differs at step {t}")
    if not _random_start(ctx, env_id):  # a fixed start (a grid's corner): seeds cannot show in it
        return f"{env_id}, {len(a) - 1} steps; its start is fixed"
    others = [_play(ctx, env_id, SEED + k, 0)[0][0] for k in (1, 2, 3)]
    expect(
        not all(same(a[0][0], o) for o in others),
        f"{env_id}: its start is random, but seeds {SEED} to {SEED + 3} give the same first observation",
    )
    return f"{env_id}, {len(a) - 1} steps; other seeds, other starts"


def _random_start(ctx: Context, env_id: str) -> bool:
    """Whether two unseeded resets of one instance start apart."""
    iid = ctx.create(env_id)["instance_id"]
    first, second = (decoded(ctx.reset(iid)["observation"]) for _ in range(2))
    ctx.delete(iid)
    return not same(first, second)


@check("terminated, truncated, episode_ended")
def _episode_end(ctx: Context):
    seen = []
    for episode in ctx.short_episodes():
        limit = episode.limit
        if limit is not None:
            expect(
                episode.length <= limit,
                f"{episode.env_id}: an episode ran {episode.length} steps, past max_episode_steps {limit}",
            )
        if episode.length == limit and not episode.terminated:
            expect(episode.truncated, f"{episode.env_id}: step {limit} (the time limit) is not truncated")
            seen.append(f"{episode.env_id} truncated at {limit}")
        elif episode.terminated:
            seen.append(f"{episode.env_id} terminated at {episode.length}")
    if not seen:
        raise Skipped("no episode ended within the first envs' time limits")
    episode = ctx.ending_env()
    instance = ctx.create(episode.env_id, seed=SEED)
    iid = instance["instance_id"]
    actions = Actions(instance["action_space"], SEED)
    ctx.reset(iid, seed=SEED)
    for _ in range(episode.length):
        ctx.step(iid, actions.json(actions.sample()))
    expect(
        ctx.ok(ctx.request("GET", instance_path(iid)), 200, "GET")["status"] == "needs_reset",
        "status after the episode ended is not needs_reset",
    )
    ctx.problem(
        ctx.request("POST", instance_path(iid, "step"), {"action": actions.json(actions.sample())}),
        409,
        "episode_ended",
        "a step after the episode ended",
    )
    ctx.reset(iid)
    ctx.step(iid, actions.json(actions.sample()))
    ctx.delete(iid)
    return "; ".join(seen)


@check("vector autoreset (next-step)")
def _vector(ctx: Context):
    episode = ctx.ending_env()
    env_id = episode.env_id
    n = min(3, ctx.info["limits"]["max_num_envs"])
    vector = ctx.create(env_id, seed=SEED, num_envs=n, tensor_encoding="json")
    vid = vector["instance_id"]
    expect(
        vector["num_envs"] == n and vector["vectorization"] in ("sync", "async"),
        f"a vector Instance has num_envs {vector['num_envs']}, vectorization {vector['vectorization']!r}",
    )
    obs_space = vector["observation_space"]
    singles = [ctx.create(env_id, seed=SEED + i, tensor_encoding="json")["instance_id"] for i in range(n)]
    actions = Actions(vector["action_space"], SEED)
    ctx.problem(
        ctx.request("POST", instance_path(vid, "reset"), {"seed": [SEED] * (n + 1)}),
        400,
        "invalid_request",
        f"a seed list of {n + 1} for {n} copies",
    )
    first = ctx.reset(vid, seed=SEED)["observation"]
    conform(obs_space, first, "vector reset observation", batch=n, form="data")
    first = decoded(first)
    for i, sid in enumerate(singles):
        want = decoded(ctx.reset(sid, seed=SEED + i)["observation"])
        expect(
            same_copy(want, copy_of(first, i), obs_space),
            f"copy {i} of a vector seeded {SEED} is not a single env seeded {SEED} + {i}",
        )
    pending = [False] * n
    resets = [0] * n
    for t in range(min(EPISODE_CAP, 4 * episode.length + 50)):
        chosen = [actions.sample() for _ in range(n)]
        result = ctx.step(vid, actions.batch(chosen))
        conform(obs_space, result["observation"], f"vector step {t} observation", batch=n, form="data")
        obs = decoded(result["observation"])
        reward = tensor(result["reward"], "vector reward", "data")
        expect(reward.dtype == np.float64 and reward.shape == (n,), f"vector reward {reward.dtype} {reward.shape}")
        for name in ("terminated", "truncated", "autoreset"):
            flags = result.get(name)
            expect(
                isinstance(flags, list) and len(flags) == n and all(type(f) is bool for f in flags),
                f"vector {name} must be a list of {n} booleans: {flags}",
            )
        for i in range(n):
            where = f"step {t}, copy {i}"
            if pending[i]:
                expect(result["autoreset"][i], f"{where}: the copy ended last step but autoreset is false")
                expect(
                    reward[i] == 0 and not result["terminated"][i] and not result["truncated"][i],
                    f"{where}: an autoreset step has reward {reward[i]} and flags "
                    f"{result['terminated'][i]}, {result['truncated'][i]}, not 0, false, false",
                )
                want = decoded(ctx.reset(singles[i])["observation"])
                expect(
                    same_copy(want, copy_of(obs, i), obs_space),
                    f"{where}: the autoreset observation is not the next episode's first",
                )
                resets[i] += 1
            else:
                expect(not result["autoreset"][i], f"{where}: autoreset is true, but the copy had not ended")
                single = ctx.step(singles[i], actions.json(chosen[i]))
                expect(
                    same_copy(decoded(single["observation"]), copy_of(obs, i), obs_space)
                    and float(single["reward"]) == reward[i]
                    and single["terminated"] == result["terminated"][i]
                    and single["truncated"] == result["truncated"][i],
                    f"{where}: the copy's step is not the single env's with the same seed and action",
                )
            pending[i] = result["terminated"][i] or result["truncated"][i]
        if all(resets):
            break
    expect(all(resets), f"not every copy ended and autoreset within the steps played: {resets}")
    for iid in [vid, *singles]:
        ctx.delete(iid)
    return f"{env_id} x{n}, {t + 1} steps, {sum(resets)} autoresets"


# ------------------------------------------------------------------ ordering


def _constant_run(ctx: Context, env_id: str, count: int) -> tuple[Any, list[str]]:
    """One action repeated `count` times (fewer if the episode ends) on a fresh seeded instance:
    the action and each step's answer as canonical JSON."""
    instance = ctx.create(env_id, seed=SEED, tensor_encoding="json")
    actions = Actions(instance["action_space"], SEED)
    action = actions.json(actions.sample())
    ctx.reset(instance["instance_id"], seed=SEED)
    answers = []
    for _ in range(count):
        result = ctx.step(instance["instance_id"], action)
        answers.append(_canonical(result))
        if result["terminated"] or result["truncated"]:
            break
    ctx.delete(instance["instance_id"])
    return action, answers


def _canonical(result: dict) -> str:
    return json.dumps(
        [result["observation"], result["reward"], result["terminated"], result["truncated"]], sort_keys=True
    )


@check("ordering: concurrent requests to one instance")
def _concurrent_one(ctx: Context):
    env_id = max(ctx.short_episodes(), key=lambda e: e.length).env_id
    action, reference = _constant_run(ctx, env_id, 24)
    threads = 4
    instance = ctx.create(env_id, seed=SEED, tensor_encoding="json")
    iid = instance["instance_id"]
    ctx.reset(iid, seed=SEED)
    got: list[str] = []
    problems: list[str] = []
    lock = threading.Lock()

    def run(k: int) -> None:
        wire = Wire(ctx.wire.url, ctx.wire.token)
        try:
            for _ in range(k):
                answer = wire.request("POST", instance_path(iid, "step"), {"action": action})
                with lock:
                    if answer.status == 200:
                        got.append(_canonical(answer.json))
                    else:
                        problems.append(repr(answer))
        finally:
            wire.close()

    shares = [len(reference) // threads + (i < len(reference) % threads) for i in range(threads)]
    workers = [threading.Thread(target=run, args=(k,)) for k in shares]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    expect(not problems, f"concurrent steps failed: {problems[:2]}")
    expect(
        sorted(got) == sorted(reference),
        f"{len(reference)} concurrent steps ({threads} connections) are not the {len(reference)} "
        "steps of a sequential run: steps were lost, repeated or interleaved",
    )
    steps = ctx.ok(ctx.request("GET", instance_path(iid)), 200, "GET")["episode_steps"]
    expect(steps == len(reference), f"episode_steps {steps} after {len(reference)} steps")
    ctx.delete(iid)
    return f"{env_id}, {len(reference)} steps over {threads} connections"


@check("ordering: pipelined requests in arrival order")
def _pipelined(ctx: Context):
    env_id = max(ctx.short_episodes(), key=lambda e: e.length).env_id
    count = min(8, max(ctx.episode(env_id).length - 1, 1))
    a = ctx.create(env_id, seed=SEED, tensor_encoding="json")
    b = ctx.create(env_id, seed=SEED, tensor_encoding="json")
    actions = Actions(a["action_space"], SEED)
    chosen = [actions.json(actions.sample()) for _ in range(count)]
    ctx.reset(a["instance_id"], seed=SEED)
    ctx.reset(b["instance_id"], seed=SEED)
    reference = [_canonical(ctx.step(a["instance_id"], action)) for action in chosen]
    answers = ctx.wire.pipelined(
        [("POST", instance_path(b["instance_id"], "step"), {"action": action}) for action in chosen]
    )
    expect(all(r.status == 200 for r in answers), f"pipelined steps failed: {answers[:2]}")
    expect(
        [_canonical(r.json) for r in answers] == reference,
        f"{count} pipelined steps are not the sequential run of the same actions, in order",
    )
    ctx.delete(a["instance_id"])
    ctx.delete(b["instance_id"])
    return f"{env_id}, {count} steps on one connection"


@check("concurrent instances stay apart")
def _concurrent_many(ctx: Context):
    env_id = max(ctx.short_episodes(), key=lambda e: e.length).env_id
    action, reference = _constant_run(ctx, env_id, 16)
    count = min(4, ctx.info["limits"]["max_instances"] - len(ctx.created))
    ids = []
    for _ in range(count):
        ids.append(ctx.create(env_id, seed=SEED, tensor_encoding="json")["instance_id"])
        ctx.reset(ids[-1], seed=SEED)
    traces: dict[str, list[str]] = {}

    def run(iid: str) -> None:
        wire = Wire(ctx.wire.url, ctx.wire.token)
        try:
            traces[iid] = [
                _canonical(wire.request("POST", instance_path(iid, "step"), {"action": action}).json) for _ in reference
            ]
        finally:
            wire.close()

    workers = [threading.Thread(target=run, args=(iid,)) for iid in ids]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    for iid in ids:
        expect(traces.get(iid) == reference, "an instance stepped beside others is not one stepped alone")
        ctx.delete(iid)
    return f"{count} x {env_id}, {len(reference)} steps each"


# ------------------------------------------------------------ render and Q*


@check("render and pixels_unsupported")
def _render(ctx: Context):
    done = []
    pixels = [i for i in ctx.specs if ctx.summary(i)["supports_pixels"]]
    if pixels:
        instance = ctx.create(pixels[0], seed=SEED)
        iid = instance["instance_id"]
        ctx.problem(ctx.request("GET", instance_path(iid, "render")), 409, "not_reset", "render before a reset")
        ctx.reset(iid, seed=SEED)
        frame = ctx.ok(ctx.request("GET", instance_path(iid, "render")), 200, "render")["frame"]
        array = tensor(frame, "frame")
        expect(
            array.dtype == np.uint8 and array.ndim == 3 and array.shape[2] == 3,
            f"a frame is {array.dtype} {list(array.shape)}, not uint8 [H, W, 3]",
        )
        ctx.problem(
            ctx.request("GET", instance_path(iid, "render") + "?index=1"),
            400,
            "invalid_request",
            "render index 1 of a single env",
        )
        ctx.delete(iid)
        done.append(f"{pixels[0]} renders {list(array.shape)}")
    blind = [i for i in ctx.specs if not ctx.summary(i)["supports_pixels"]]
    if blind:
        body = ctx.problem(
            ctx.request("POST", "/v1/instances", {"env_id": blind[0], "observation": {"mode": "pixels"}}),
            422,
            "pixels_unsupported",
            f"pixels of {blind[0]}",
        )
        expect(body.get("env_id") == blind[0], "pixels_unsupported names no env_id")
        done.append(f"{blind[0]} pixels_unsupported")
    if not done:
        raise Skipped("no env among the specs renders and every env does")
    return "; ".join(done)


@check("q_star and no_q_star")
def _q_star(ctx: Context):
    done = []
    without = [i for i in ctx.specs if not ctx.summary(i)["has_q_star"]]
    if without:
        instance = ctx.create(without[0], seed=SEED)
        iid = instance["instance_id"]
        ctx.reset(iid, seed=SEED)
        ctx.problem(
            ctx.request("GET", instance_path(iid, "q_star") + "?gamma=0.9"), 422, "no_q_star", f"q_star of {without[0]}"
        )
        ctx.delete(iid)
        done.append(f"{without[0]} no_q_star")
    with_q = [e["id"] for e in ctx.envs if e["has_q_star"]]
    if with_q:
        instance = ctx.create(with_q[0], seed=SEED)
        iid = instance["instance_id"]
        ctx.reset(iid, seed=SEED)
        q = ctx.ok(ctx.request("GET", instance_path(iid, "q_star") + "?gamma=0.9"), 200, "q_star")
        values = tensor(q["q"], "q")
        states, count = values.shape
        expect(
            len(q["actions"]) == count
            and len(q["terminal"]) == states
            and tensor(q["cells"], "cells").shape == (states, 2)
            and tensor(q["observations"], "observations").shape[0] == states,
            "QStar's shapes do not agree",
        )
        ctx.problem(
            ctx.request("GET", instance_path(iid, "q_star") + "?gamma=1.0"),
            400,
            "invalid_request",
            "q_star with gamma 1.0",
        )
        ctx.delete(iid)
        done.append(f"{with_q[0]} Q* of {states} states")
    return "; ".join(done)


# ------------------------------------------------------------------- limits


@check("too_many_instances")
def _too_many(ctx: Context):
    limit = ctx.info["limits"]["max_instances"]
    if limit > 64:
        raise Skipped(f"max_instances {limit}: more than this suite opens (64)")
    env_id = next(iter(ctx.specs))
    listed = ctx.ok(ctx.request("GET", "/v1/instances"), 200, "GET /v1/instances")["instances"]
    made = [ctx.create(env_id)["instance_id"] for _ in range(limit - len(listed))]
    body = ctx.problem(
        ctx.request("POST", "/v1/instances", {"env_id": env_id}),
        429,
        "too_many_instances",
        f"instance {limit + 1} of max_instances {limit}",
    )
    expect(body.get("limit") == limit, f"too_many_instances says limit {body.get('limit')}")
    for iid in made:
        ctx.delete(iid)
    ctx.create(env_id)  # room again
    return f"max_instances {limit}"


@check("idle timeout")
def _idle(ctx: Context):
    timeout = ctx.info["limits"]["idle_timeout_s"]
    if timeout == 0 or timeout > 5:
        raise Skipped(f"idle_timeout_s {timeout}: too long to wait for (at most 5 s)")
    env_id = next(iter(ctx.specs))
    kept = ctx.create(env_id)["instance_id"]
    left = ctx.create(env_id)["instance_id"]
    deadline = time.monotonic() + 2 * timeout + 1  # past the timeout, and a reaper's round
    while time.monotonic() < deadline:
        ctx.ok(ctx.request("GET", instance_path(kept)), 200, "a GET keeps the instance")
        time.sleep(min(timeout / 4, 0.5))
    ctx.problem(
        ctx.request("GET", instance_path(left)), 404, "unknown_instance", f"an instance unused for over {timeout} s"
    )
    ctx.created.remove(left)
    ctx.delete(kept)
    return f"idle_timeout_s {timeout}"
