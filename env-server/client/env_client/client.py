"""Gymnasium envs that run on an env-server (protocol/PROTOCOL.md), over one keep-alive connection.

    env = RemoteEnv("CartPole-v1", url="http://127.0.0.1:8000", seed=0)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    env.close()

    envs = RemoteVectorEnv("CartPole-v1", num_envs=8)   # one request steps all copies

Errors the server reports raise RemoteError; each code has its own subclass,
which is also the matching env_client.errors class (the server's own), so both
`except RemoteError` and `except errors.UnknownEnv` work.
"""

from __future__ import annotations

import math
import os
import weakref
from typing import Any
from urllib.parse import quote, urlsplit

import gymnasium
import numpy as np
import orjson
import urllib3
from gymnasium import spaces as gym_spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import errors, spaces, tensors

__all__ = [
    "PROTOCOL_VERSION",
    "IncompatibleServer",
    "RemoteEnv",
    "RemoteError",
    "RemoteVectorEnv",
    "Session",
    "error_class",
    "same_major",
]

# The protocol version this client speaks (protocol/CHANGELOG.md: what each version added).
PROTOCOL_VERSION = "1.1"
DEFAULT_URL = "http://127.0.0.1:8000"
TOKEN_VAR = "ENV_SERVER_TOKEN"
_NONFINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


# ------------------------------------------------------------------- errors


class RemoteError(errors.Problem):
    """A problem the server answered with (or a response that was no problem at all).

    `code`, `status`, `title`, `detail` and `extra` (the code's extra members) come
    from the problem body; `body()` is that body as received; `headers` the
    response headers.
    """

    def __init__(self, body: dict[str, Any], status: int, headers: dict[str, str] | None = None) -> None:
        detail = body.get("detail")
        super().__init__(detail if isinstance(detail, str) else repr(body))
        self.code = body.get("code") if isinstance(body.get("code"), str) else "unexpected_response"
        self.status = status
        if isinstance(body.get("title"), str):
            self.title = body["title"]
        self.extra = {k: v for k, v in body.items() if k not in ("type", "title", "status", "code", "detail")}
        self.headers = dict(headers or {})
        self._body = body

    def body(self) -> dict[str, Any]:
        return self._body

    def __str__(self) -> str:
        return f"{self.status} {self.code}: {self.detail}"


_CLASSES: dict[str, type[RemoteError]] = {
    cls.code: type("Remote" + cls.__name__, (RemoteError, cls), {"__module__": __name__}) for cls in errors.ALL
}


def error_class(code: str) -> type[RemoteError]:
    """The RemoteError subclass for a problem code (RemoteError itself for an unknown code)."""
    return _CLASSES.get(code, RemoteError)


def _raise_for(response: urllib3.BaseHTTPResponse) -> None:
    try:
        body = orjson.loads(response.data)
    except orjson.JSONDecodeError:
        body = None
    if not isinstance(body, dict):
        text = response.data[:500].decode("utf-8", "replace")
        body = {"detail": f"HTTP {response.status} without a problem body: {text!r}"}
    code = body.get("code")
    cls = _CLASSES.get(code, RemoteError) if isinstance(code, str) else RemoteError
    raise cls(body, response.status, dict(response.headers))


# ------------------------------------------------------------------ versions


def same_major(a: str, b: str) -> bool:
    """Whether two protocol versions share their major number, the part before the first "."
    ("1", "1.0" and "1.7" do; "1" and "2" do not). A minor version only adds to the protocol, so
    a client takes any server of its major version, older or newer (Rust: protocol::same_major)."""

    def major(version: str) -> str:
        return version.split(".")[0].strip()

    return major(a) == major(b)


class IncompatibleServer(RuntimeError):
    """The server speaks another major version of the protocol than this client."""


# ------------------------------------------------------------------ transport


class Session:
    """One server: a keep-alive connection pool, the token, JSON in and out."""

    def __init__(
        self, url: str = DEFAULT_URL, token: str | None = None, timeout: float = 30.0, maxsize: int = 1
    ) -> None:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ValueError(f"url must be http(s)://host[:port][/prefix], got {url!r}")
        self.url = url
        self.prefix = parts.path.rstrip("/")
        self.pool = urllib3.connection_from_url(
            f"{parts.scheme}://{parts.netloc}",
            maxsize=maxsize,
            block=False,
            timeout=urllib3.Timeout(connect=timeout, read=timeout),
            # only failures before the request went out are retried: a step must never run twice
            retries=urllib3.Retry(total=2, connect=2, read=0, redirect=0, status=0, other=0),
        )
        token = token if token is not None else os.environ.get(TOKEN_VAR) or None
        self.headers = {"Accept": "application/json, application/problem+json"}
        if token:
            self.headers["Authorization"] = f"Bearer {token}"

    def request(self, method: str, path: str, body: Any = None, query: dict[str, Any] | None = None) -> Any:
        """The decoded JSON of a 2xx answer (None for 204); RemoteError otherwise."""
        headers = self.headers
        data = None
        if body is not None:
            data = orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY)
            headers = {**headers, "Content-Type": "application/json"}
        url = self.prefix + path
        if query:
            url += "?" + "&".join(f"{quote(k)}={quote(str(v))}" for k, v in query.items())
        response = self.pool.urlopen(method, url, body=data, headers=headers, redirect=False, preload_content=True)
        if not 200 <= response.status < 300:
            _raise_for(response)
        if response.status == 204 or not response.data:
            return None
        return orjson.loads(response.data)

    def server_info(self) -> dict[str, Any]:
        """The server's ServerInfo (GET /v1/info); IncompatibleServer if its protocol_version has
        another major number than this client's PROTOCOL_VERSION."""
        info = self.request("GET", "/v1/info")
        theirs = info.get("protocol_version") if isinstance(info, dict) else None
        if not isinstance(theirs, str) or not same_major(theirs, PROTOCOL_VERSION):
            raise IncompatibleServer(
                f"the server at {self.url} speaks protocol version {theirs!r}, this client "
                f"{PROTOCOL_VERSION}: use a server of major version {PROTOCOL_VERSION.split('.')[0]}"
            )
        return info

    def close(self) -> None:
        self.pool.close()


def _delete_instance(session: Session, instance_id: str) -> None:
    """Best effort, for garbage collection and interpreter exit: errors are swallowed."""
    try:
        session.request("DELETE", f"/v1/instances/{quote(instance_id, safe='')}")
    except Exception:  # noqa: BLE001 - the server may be gone already
        pass
    finally:
        session.close()


# -------------------------------------------------------------------- values


def value_decoder(space: gym_spaces.Space, batched: bool = False):
    """A function turning the JSON form of a value of space into the value gymnasium would give.

    With batched, the JSON is a batch (batch_space) of values of space: every leaf is a tensor,
    and dicts keep the key order of space, as gymnasium's vector envs give them (the batched
    Dict space itself may sort its keys).
    """
    if isinstance(space, gym_spaces.Discrete) and not batched:
        return int
    if isinstance(space, (gym_spaces.Discrete, *spaces.ARRAY_SPACES)):
        return lambda obj: tensors.decode(obj, "observation")
    if isinstance(space, gym_spaces.Dict):
        parts = [(k, value_decoder(s, batched)) for k, s in space.spaces.items()]
        return lambda obj: {k: dec(obj[k]) for k, dec in parts}
    if isinstance(space, gym_spaces.Tuple):
        parts_t = [value_decoder(s, batched) for s in space.spaces]
        return lambda obj: tuple(dec(x) for dec, x in zip(parts_t, obj))
    raise TypeError(f"no JSON form for {space!r}")


def decode_info(obj: Any) -> Any:
    """Info JSON back to Python: tensors become numpy arrays, the rest stays as is."""
    if type(obj) is dict:
        if tensors.is_tensor(obj):
            return tensors.decode(obj, "info")
        return {k: decode_info(v) for k, v in obj.items()}
    if type(obj) is list:
        return [decode_info(x) for x in obj]
    return obj


def _float(x: Any) -> float:
    return _NONFINITE[x] if isinstance(x, str) else float(x)


def _encode_seed(seed: Any) -> Any:
    if seed is None:
        return None
    if isinstance(seed, (list, tuple, np.ndarray)):
        return [None if s is None else int(s) for s in seed]
    return int(seed)


class _Remote:
    """What RemoteEnv and RemoteVectorEnv share: one instance on one server."""

    def _set_env(self, env_id: str, render_mode: str | None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env_id = env_id
        self.render_mode = render_mode

    def _create(self, env_id: str, url: str, token: str | None, timeout: float, body: dict[str, Any]) -> dict:
        self.session = Session(url, token=token, timeout=timeout)
        try:
            instance = self.session.request("POST", "/v1/instances", {"env_id": env_id, **body})
        except BaseException:
            self.session.close()
            raise
        self.instance = instance
        self.instance_id: str = instance["instance_id"]
        self._path = f"/v1/instances/{quote(self.instance_id, safe='')}"
        self._finalizer = weakref.finalize(self, _delete_instance, self.session, self.instance_id)
        return instance

    def _call(self, method: str, route: str = "", body: Any = None, query: dict | None = None) -> Any:
        if not self._finalizer.alive:
            raise RuntimeError(f"instance {self.instance_id} is closed")
        return self.session.request(method, self._path + route, body, query)

    def info(self) -> dict[str, Any]:
        """The instance as the server describes it now (status, episode_steps, ...)."""
        return self._call("GET")

    def _delete(self) -> None:
        """Delete the instance; an instance the server already forgot counts as deleted."""
        if not self._finalizer.alive:
            return
        self._finalizer.detach()
        try:
            self.session.request("DELETE", self._path)
        except errors.UnknownInstance:
            pass
        finally:
            self.session.close()

    def _frame(self, index: int | None = None) -> np.ndarray:
        query = None if index is None else {"index": index}
        return tensors.decode(self._call("GET", "/render", query=query)["frame"], "frame")


def _metadata(instance: dict[str, Any]) -> dict[str, Any]:
    """gymnasium's Env.metadata: frames come as rgb_array, at the env's render_fps (which a
    server may leave out: it is optional in the protocol)."""
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"]}
    fps = instance.get("render_fps")
    if fps is not None:
        metadata["render_fps"] = fps
    return metadata


def _observation_body(
    observation: dict[str, Any] | None, kwargs: dict[str, Any] | None, seed: int | None, tensor_encoding: str
) -> dict[str, Any]:
    body: dict[str, Any] = {
        "seed": None if seed is None else int(seed),
        "kwargs": dict(kwargs or {}),
        "tensor_encoding": tensor_encoding,
    }
    if observation is not None:
        body["observation"] = dict(observation)
    return body


# ----------------------------------------------------------------------- env


class RemoteEnv(_Remote, gymnasium.Env):
    """A single env on an env-server, as a gymnasium.Env.

    Args:
        env_id: an id the server offers (`CartPole-v1`, `dm_control/reacher/easy`, ...).
        url: the server, `http(s)://host:port` (a path prefix is kept).
        token: bearer token; defaults to $ENV_SERVER_TOKEN.
        seed: CreateInstance.seed: seeds the action spaces (the server's and
            this object's) and the first reset that carries no seed.
        kwargs: the env's declared keyword arguments.
        observation: CreateInstance.observation (`mode`, `width`, `height`, ...).
        timeout: seconds to wait for connecting and for each answer.
        render_mode: None, or "rgb_array" to make render() fetch frames.
        tensor_encoding: CreateInstance.tensor_encoding.
    """

    def __init__(
        self,
        env_id: str,
        url: str = DEFAULT_URL,
        token: str | None = None,
        seed: int | None = None,
        kwargs: dict[str, Any] | None = None,
        observation: dict[str, Any] | None = None,
        timeout: float = 30.0,
        render_mode: str | None = None,
        tensor_encoding: str = "auto",
    ) -> None:
        self._set_env(env_id, render_mode)
        instance = self._create(
            env_id, url, token, timeout, _observation_body(observation, kwargs, seed, tensor_encoding)
        )
        self.metadata = _metadata(instance)
        self.observation_space = spaces.from_json(instance["observation_space"])
        self.action_space = spaces.from_json(instance["action_space"])
        if seed is not None:
            self.action_space.seed(seed)
        self.max_episode_steps: int | None = instance["max_episode_steps"]
        self.reward_range = tuple(_float(x) for x in instance["reward_range"])
        self._decode_obs = value_decoder(self.observation_space)
        self._encode_action = spaces.encoder(self.action_space)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        result = self._call("POST", "/reset", {"seed": _encode_seed(seed), "options": options})
        return self._decode_obs(result["observation"]), decode_info(result["info"])

    def step(self, action):
        result = self._call("POST", "/step", {"action": self._encode_action(action)})
        return (
            self._decode_obs(result["observation"]),
            _float(result["reward"]),
            result["terminated"],
            result["truncated"],
            decode_info(result["info"]),
        )

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self._frame()

    def q_star(self, gamma: float) -> dict[str, Any]:
        """Exact optimal action values of this instance's layout (envs with `has_q_star`)."""
        result = self._call("GET", "/q_star", query={"gamma": repr(float(gamma))})
        return {
            "gamma": result["gamma"],
            "actions": list(result["actions"]),
            "observations": tensors.decode(result["observations"], "observations"),
            "q": tensors.decode(result["q"], "q"),
            "cells": tensors.decode(result["cells"], "cells"),
            "terminal": np.asarray(result["terminal"], dtype=bool),
        }

    def close(self) -> None:
        """Delete the instance on the server; calling it again does nothing."""
        if hasattr(self, "_finalizer"):
            self._delete()

    def __repr__(self) -> str:
        instance_id = getattr(self, "instance_id", None)
        return f"<RemoteEnv {self.env_id} {instance_id} at {getattr(getattr(self, 'session', None), 'url', '?')}>"


# ---------------------------------------------------------------- vector env


class RemoteVectorEnv(_Remote, VectorEnv):
    """`num_envs` copies of an env on an env-server, stepped together in one request each.

    Autoreset is gymnasium's next-step mode (`metadata["autoreset_mode"]`): the
    step after copy i ended resets it (its action is ignored, reward 0, flags
    false). `self.autoreset` holds the last step's per-copy autoreset flags.
    `vectorization` is CreateInstance.vectorization (`auto`, `sync`, `async`);
    the other arguments are RemoteEnv's.
    """

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        url: str = DEFAULT_URL,
        token: str | None = None,
        seed: int | None = None,
        kwargs: dict[str, Any] | None = None,
        observation: dict[str, Any] | None = None,
        vectorization: str = "auto",
        timeout: float = 30.0,
        render_mode: str | None = None,
        tensor_encoding: str = "auto",
    ) -> None:
        self._set_env(env_id, render_mode)
        body = _observation_body(observation, kwargs, seed, tensor_encoding)
        body.update(num_envs=int(num_envs), vectorization=vectorization)
        instance = self._create(env_id, url, token, timeout, body)
        self.metadata = {**_metadata(instance), "autoreset_mode": AutoresetMode.NEXT_STEP}
        self.num_envs = int(instance["num_envs"])
        self.single_observation_space = spaces.from_json(instance["observation_space"])
        self.single_action_space = spaces.from_json(instance["action_space"])
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        if seed is not None:
            self.single_action_space.seed(seed)
            self.action_space.seed(seed)
        self.max_episode_steps: int | None = instance["max_episode_steps"]
        self.autoreset = np.zeros(self.num_envs, dtype=bool)
        self._decode_obs = value_decoder(self.single_observation_space, batched=True)
        self._encode_action = spaces.encoder(self.action_space)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if seed is None or isinstance(seed, (int, np.integer)):
            super().reset(seed=None if seed is None else int(seed))
        result = self._call("POST", "/reset", {"seed": _encode_seed(seed), "options": options})
        self.autoreset = np.zeros(self.num_envs, dtype=bool)
        return self._decode_obs(result["observation"]), decode_info(result["info"])

    def step(self, actions):
        result = self._call("POST", "/step", {"action": self._encode_action(actions)})
        self.autoreset = np.asarray(result["autoreset"], dtype=bool)
        return (
            self._decode_obs(result["observation"]),
            tensors.decode(result["reward"], "reward").astype(np.float64, copy=False),
            np.asarray(result["terminated"], dtype=bool),
            np.asarray(result["truncated"], dtype=bool),
            decode_info(result["info"]),
        )

    def render(self):
        """One frame per copy (N requests), as gymnasium's vector envs give them."""
        if self.render_mode != "rgb_array":
            return None
        return tuple(self._frame(i) for i in range(self.num_envs))

    def render_copy(self, index: int) -> np.ndarray:
        """The frame of copy `index` only."""
        return self._frame(index)

    def close_extras(self, **kwargs: Any) -> None:
        if hasattr(self, "_finalizer"):
            self._delete()

    def __repr__(self) -> str:
        instance_id = getattr(self, "instance_id", None)
        return f"<RemoteVectorEnv {self.env_id} x{getattr(self, 'num_envs', '?')} {instance_id}>"
