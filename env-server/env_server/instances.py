"""Live env instances: building, stepping, status rules, and the idle reaper."""

from __future__ import annotations

import asyncio
import functools
import logging
import multiprocessing
import secrets
import time
import traceback
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv
from gymnasium.vector.async_vector_env import AsyncState
from gymnasium.wrappers import PassiveEnvChecker

from . import catalog, errors, spaces, tensors
from .config import ServerConfig, load_plugins

log = logging.getLogger("env_server")

AUTORESET_MODE = "next_step"
# What an env raises to refuse reset options, as gymnasium's own envs do ({"low": "abc"}).
OPTION_ERRORS = (TypeError, ValueError, AssertionError)
REJECTED_OPTIONS = "env_server.rejected_options"  # the info key _OptionsGuard reports with
# What talking to a dead AsyncVectorEnv worker raises.
PIPE_ERRORS = (EOFError, BrokenPipeError, ConnectionResetError)


class _OptionsGuard(gymnasium.Wrapper):
    """Outermost wrapper of every env: a reset that refuses its options returns instead
    of raising, with the refusal in its info (and a sampled observation that nobody
    sees). Raising would end an AsyncVectorEnv worker for good, breaking the instance
    for a client's mistake; Instance.reset turns the info entry into invalid_options."""

    def reset(self, *, seed=None, options=None):
        try:
            return self.env.reset(seed=seed, options=options)
        except OPTION_ERRORS as e:
            if not options:
                raise
            _rearm_reset_check(self.env)
            return self.observation_space.sample(), {REJECTED_OPTIONS: f"{type(e).__name__}: {e}"}


def _rearm_reset_check(env: gymnasium.Env) -> None:
    """gymnasium's PassiveEnvChecker (gymnasium.make's) marks its one reset check done before
    that reset runs; when it raised, the first step later fails on the reset data it never
    got (TypeError, gymnasium 1.4). Before any step, the next reset is checked again."""
    while isinstance(env, gymnasium.Wrapper):
        if (isinstance(env, PassiveEnvChecker) and not env.checked_step
                and getattr(env, "_previous_data", True) is None):
            env.checked_reset = False
        env = env.env


def _guarded(make, kwargs: dict, observation) -> gymnasium.Env:
    return _OptionsGuard(make(kwargs, observation))


class Instance:
    def __init__(self, instance_id: str, entry: catalog.EnvEntry, kwargs: dict, env: Any, *,
                 num_envs: int | None, vectorization: str, seed: int | None, encoding: str,
                 max_episode_steps: int | None, idle_timeout_s: float, debug: bool) -> None:
        self.id = instance_id
        self.entry = entry
        self.kwargs = kwargs
        self.env = env
        self.num_envs = num_envs
        self.vectorization = vectorization
        self.seed = seed
        self.encoding = encoding
        self.max_episode_steps = max_episode_steps
        self.idle_timeout_s = idle_timeout_s
        self.debug = debug
        # Heavy envs and worker pipes would block the event loop; light envs step inline.
        self.offload = entry.heavy or vectorization == "async"
        self.lock = asyncio.Lock()
        self.was_reset = False
        self.ended = False
        self.broken = False
        self.closed = False
        self.episode_steps = 0
        self.created_at = self.last_used_at = time.time()
        vector = num_envs is not None
        single_obs = env.single_observation_space if vector else env.observation_space
        single_act = env.single_action_space if vector else env.action_space
        self._space_json = (spaces.to_json(single_obs), spaces.to_json(single_act))
        self.render_fps = render_fps(entry, env)
        self._encode_obs = spaces.encoder(env.observation_space, encoding)
        self._decode_action = spaces.decoder(env.action_space)
        self._pending = np.zeros(num_envs or 0, dtype=bool)  # copies that autoreset next step
        if seed is not None:
            env.action_space.seed(seed)

    def to_json(self) -> dict[str, Any]:
        low, high = self.entry.reward_range
        return {
            "instance_id": self.id, "env_id": self.entry.id, "kwargs": self.kwargs,
            "num_envs": self.num_envs, "vectorization": self.vectorization,
            "observation_space": self._space_json[0], "action_space": self._space_json[1],
            "max_episode_steps": self.max_episode_steps,
            "reward_range": [tensors.json_float(low), tensors.json_float(high)],
            "status": self.status, "episode_steps": self.episode_steps,
            "created_at": self.created_at, "last_used_at": self.last_used_at,
            "idle_timeout_s": self.idle_timeout_s, "autoreset_mode": AUTORESET_MODE,
            "render_fps": self.render_fps,
        }

    @property
    def status(self) -> str:
        """needs_reset, running or broken (PROTOCOL.md, Instance)."""
        if self.broken:
            return "broken"
        return "running" if self.was_reset and not self.ended else "needs_reset"

    async def reset(self, seed: Any, options: dict | None) -> dict[str, Any]:
        async with self.lock:
            self._check_usable()
            if self.num_envs is None and type(seed) is list:
                raise errors.InvalidRequest(
                    "seed must be an integer for a single env", field="seed"
                )
            if type(seed) is list and len(seed) != self.num_envs:
                raise errors.InvalidRequest(
                    f"seed lists {len(seed)} seeds for {self.num_envs} copies", field="seed"
                )
            if seed is None and not self.was_reset:
                seed = self.seed
            reset = functools.partial(self.env.reset, seed=seed, options=options)
            obs, info = await self._run(reset)
            rejected = _rejected_options(info, self.num_envs)
            if rejected is not None:
                # Not broken: a reset with good options starts afresh. But the env may have
                # begun this reset (a time limit's count is zeroed first): no stepping on.
                self.ended = True
                raise errors.InvalidOptions(
                    f"{self.entry.id} rejected the reset options {options}: {rejected}",
                    field="options", instance_id=self.id,
                )
            self.was_reset, self.ended = True, False
            self.episode_steps = 0
            self._pending[:] = False
            return {"observation": self._encode_obs(obs), "info": encode_info(info, self.encoding)}

    async def step(self, action: Any) -> dict[str, Any]:
        async with self.lock:
            self._check_usable()
            if not self.was_reset:
                raise errors.NotReset("reset the instance before stepping", instance_id=self.id)
            if self.ended:
                raise errors.EpisodeEnded(
                    "the episode ended (or a reset was refused); reset before stepping again",
                    instance_id=self.id,
                )
            value = self._decode_action(action, "action")
            obs, reward, terminated, truncated, info = await self._run(self.env.step, value)
            self.episode_steps += 1
            encoded_info = encode_info(info, self.encoding) if info else {}
            if self.num_envs is None:
                if terminated or truncated:
                    self.ended = True
                return {
                    "observation": self._encode_obs(obs),
                    "reward": tensors.json_float(float(reward)),
                    "terminated": bool(terminated), "truncated": bool(truncated),
                    "info": encoded_info,
                }
            autoreset = self._pending.tolist()
            self._pending = np.logical_or(terminated, truncated)
            return {
                "observation": self._encode_obs(obs),
                "reward": tensors.encode(np.asarray(reward, dtype=np.float64), self.encoding),
                "terminated": terminated.tolist(), "truncated": truncated.tolist(),
                "autoreset": autoreset, "info": encoded_info,
            }

    async def render(self, index: int) -> dict[str, Any]:
        async with self.lock:
            if not self.entry.supports_pixels:
                raise errors.PixelsUnsupported(
                    f"{self.entry.id} cannot render", env_id=self.entry.id
                )
            self._check_frame(index)
            frame = await self._run(self._render, index)
            return {"frame": tensors.encode(frame, self.encoding)}

    async def q_star(self, gamma: float) -> dict[str, Any]:
        async with self.lock:
            if not self.entry.has_q_star:
                raise errors.NoQStar(f"{self.entry.id} has no Q*", env_id=self.entry.id)
            self._check_usable()
            result = await self._run(self._q_star, gamma)
            enc = self.encoding
            return {
                "gamma": gamma, "actions": list(result["actions"]),
                "observations": tensors.encode(np.asarray(result["observations"], np.float32), enc),
                "q": tensors.encode(np.asarray(result["q"], np.float64), enc),
                "cells": tensors.encode(np.asarray(result["cells"], np.int64), enc),
                "terminal": np.asarray(result["terminal"], bool).tolist(),
            }

    def close(self) -> None:
        self.closed = True
        try:
            if self.broken and self.vectorization == "async":
                # Its pipes may be dead: a polite close, or one that first waits for the
                # pending step, raises on them and leaves the live workers running.
                self.env._state = AsyncState.DEFAULT
                self.env.close(terminate=True)
            else:
                self.env.close()
        except Exception:
            log.exception("closing instance %s failed", self.id)

    def _check_usable(self) -> None:
        if self.closed:
            raise errors.UnknownInstance(f"no instance {self.id}", instance_id=self.id)
        if self.broken:
            raise errors.InstanceBroken(
                f"instance {self.id} is broken: its env raised earlier", instance_id=self.id
            )

    def _check_frame(self, index: int) -> None:
        self._check_usable()
        copies = self.num_envs or 1
        if not 0 <= index < copies:
            raise errors.InvalidRequest(f"index must be in [0, {copies})", field="index")
        if not self.was_reset:
            raise errors.NotReset("reset the instance first", instance_id=self.id)

    async def _run(self, fn, *args):
        """Call into the env; if it raises, the instance is broken (env_error)."""
        try:
            if self.offload:
                return await asyncio.to_thread(fn, *args)
            return fn(*args)
        except Exception as e:
            self.broken = True
            what = f"instance {self.id} ({self.entry.id})"
            dead = []
            if self.vectorization == "async":
                dead = await _dead_workers(self.env, 1.0 if isinstance(e, PIPE_ERRORS) else 0.0)
            if dead:
                log.error("%s lost its worker process(es) %s", what, dead)
                raise errors.WorkerDied(
                    f"{what}: worker process {', '.join(map(str, dead))} died ({type(e).__name__})",
                    instance_id=self.id, worker_pids=dead,
                ) from None
            raise _env_error(what, e, self.debug, instance_id=self.id) from None

    def _copy(self, index: int) -> gymnasium.Env:
        return self.env if self.num_envs is None else self.env.envs[index]

    def _render(self, index: int) -> np.ndarray:
        if self.vectorization == "async":
            frame = self.env.call("render")[index]
        else:
            frame = self._copy(index).render()
        if frame is None:
            raise RuntimeError("render() returned no frame")
        return np.ascontiguousarray(frame, dtype=np.uint8)

    def _q_star(self, gamma: float) -> dict[str, Any]:
        # Copies share their kwargs, so copy 0's layout is every copy's.
        if self.vectorization == "async":
            return self.env.call("q_star", gamma)[0]
        return self._copy(0).get_wrapper_attr("q_star")(gamma)


def render_fps(entry: catalog.EnvEntry, env: Any) -> float | None:
    """The env's metadata["render_fps"] (a vector env has its copies'); None if it cannot render."""
    fps = env.metadata.get("render_fps") if entry.supports_pixels else None
    return fps if fps is None or type(fps) in (int, float) else float(fps)


async def _dead_workers(env: AsyncVectorEnv, grace_s: float) -> list[int]:
    """Pids of the workers that have exited. A pipe error comes as a worker dies, a moment
    before its exit can be seen: after one, wait up to grace_s for it."""
    deadline = time.monotonic() + grace_s
    while True:
        dead = [p.pid for p in env.processes if not p.is_alive()]
        if dead or time.monotonic() >= deadline:
            return dead
        await asyncio.sleep(0.02)


def _env_error(what: str, e: Exception, debug: bool, **ids: str) -> errors.EnvError:
    """Logs the exception being handled; the problem carries its traceback in debug mode."""
    trace = traceback.format_exc()
    log.error("%s raised:\n%s", what, trace)
    extra = {"traceback": trace} if debug else {}
    return errors.EnvError(f"{what} raised {type(e).__name__}: {e}", **ids, **extra)


def _rejected_options(info: dict, num_envs: int | None) -> str | None:
    """The refusal _OptionsGuard put in a reset's info (taken out of it), else None."""
    refusal = info.pop(REJECTED_OPTIONS, None)
    if num_envs is None or refusal is None:
        return refusal
    mask = info.pop("_" + REJECTED_OPTIONS)
    copy = int(np.flatnonzero(mask)[0])
    return f"copy {copy}: {refusal[copy]}"


def encode_info(info: Any, encoding: str) -> Any:
    """Info values as JSON: arrays become tensors, unknown objects their repr."""
    t = type(info)
    if t is bool or t is str or info is None:
        return info
    if t is int:
        return info if -(2**63) <= info < 2**64 else repr(info)
    if t is float:
        return tensors.json_float(info)
    if isinstance(info, dict):
        return {str(k): encode_info(v, encoding) for k, v in info.items()}
    if isinstance(info, (list, tuple)):
        return [encode_info(v, encoding) for v in info]
    if isinstance(info, np.ndarray):
        if info.dtype.name in tensors.DTYPES:
            return tensors.encode(info, encoding)
        return [encode_info(v, encoding) for v in info.tolist()]
    if isinstance(info, np.generic):
        return encode_info(info.item(), encoding)
    return repr(info)


def _make_in_worker(make: functools.partial) -> gymnasium.Env:
    # Worker processes start bare: plugins may register the gymnasium ids make needs.
    load_plugins()
    return make()


def build(entry: catalog.EnvEntry, kwargs: dict, observation: catalog.ObservationConfig,
          num_envs: int | None = None, vectorization: str = "none",
          debug: bool = False) -> tuple[Any, int | None]:
    """The env (or vector env) and its time limit; an env raising while built is env_error."""
    try:
        return _build(entry, kwargs, observation, num_envs, vectorization)
    except errors.Problem:
        raise
    except Exception as e:
        raise _env_error(f"building {entry.id}", e, debug, env_id=entry.id) from None


def _build(entry: catalog.EnvEntry, kwargs: dict, observation: catalog.ObservationConfig,
           num_envs: int | None, vectorization: str) -> tuple[Any, int | None]:
    make = functools.partial(_guarded, entry.make, kwargs, observation)
    if num_envs is None:
        env = make()
        return env, catalog.episode_limit(env)
    if vectorization == "sync":
        env = SyncVectorEnv([make] * num_envs, autoreset_mode=AutoresetMode.NEXT_STEP)
        return env, catalog.episode_limit(env.envs[0])
    multiprocessing.set_forkserver_preload(["env_server.instances"])
    env = AsyncVectorEnv(
        [functools.partial(_make_in_worker, make)] * num_envs, shared_memory=True,
        context="forkserver", autoreset_mode=AutoresetMode.NEXT_STEP,
    )
    probe = make()  # the copies live in workers; the time limit is read off a local one
    try:
        return env, catalog.episode_limit(probe)
    finally:
        probe.close()


class InstanceManager:
    def __init__(self, config: ServerConfig, envs: catalog.Catalog) -> None:
        self.config = config
        self.catalog = envs
        self.instances: dict[str, Instance] = {}
        self._creating = 0  # slots held by instances still being built

    async def create(self, env_id: str, *, seed: int | None, kwargs: dict, num_envs: int | None,
                     vectorization: str, observation: catalog.ObservationConfig,
                     encoding: str) -> Instance:
        entry = self.catalog.get(env_id)
        resolved = entry.validate_kwargs(kwargs)
        limit = self.config.max_instances
        if len(self.instances) + self._creating >= limit:
            raise errors.TooManyInstances(f"{limit} instances are open", limit=limit)
        if num_envs is None:
            vectorization = "none"
        elif vectorization == "auto":
            heavy = entry.heavy or observation.mode != "state"
            vectorization = "async" if heavy else "sync"
        self._creating += 1
        try:
            env, steps = await asyncio.to_thread(
                build, entry, resolved, observation, num_envs, vectorization, self.config.debug
            )
        finally:
            self._creating -= 1
        try:
            instance = Instance(
                secrets.token_hex(8), entry, resolved, env, num_envs=num_envs,
                vectorization=vectorization, seed=seed, encoding=encoding,
                max_episode_steps=steps, idle_timeout_s=self.config.idle_timeout_s,
                debug=self.config.debug,
            )
        except BaseException:
            await asyncio.to_thread(env.close)  # e.g. a space with no JSON form; free workers
            raise
        self.instances[instance.id] = instance
        return instance

    def get(self, instance_id: str) -> Instance:
        instance = self.instances.get(instance_id)
        if instance is None:
            raise errors.UnknownInstance(f"no instance {instance_id}", instance_id=instance_id)
        instance.last_used_at = time.time()
        return instance

    async def delete(self, instance_id: str) -> None:
        instance = self.get(instance_id)
        async with instance.lock:  # let a running call finish first
            if self.instances.pop(instance_id, None) is not None:
                await asyncio.to_thread(instance.close)

    async def close_all(self) -> None:
        while self.instances:
            _, instance = self.instances.popitem()
            await asyncio.to_thread(instance.close)

    async def reap_forever(self) -> None:
        """Close instances unused for idle_timeout_s; busy ones are left alone."""
        timeout = self.config.idle_timeout_s
        if timeout <= 0:  # 0: never
            return
        period = min(max(timeout / 4, 0.05), 5.0)
        while True:
            await asyncio.sleep(period)
            try:
                await self._reap(timeout)
            except Exception:
                log.exception("reaping idle instances failed")

    async def _reap(self, timeout: float) -> None:
        now = time.time()
        idle = [i for i in self.instances.values()
                if now - i.last_used_at > timeout and not i.lock.locked()]
        for instance in idle:
            if self.instances.pop(instance.id, None) is not None:
                log.info("closing instance %s: idle for %.1f s", instance.id, timeout)
                await asyncio.to_thread(instance.close)
