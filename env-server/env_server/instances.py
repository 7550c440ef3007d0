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

from . import budget, catalog, errors, spaces, tensors
from .config import ServerConfig, load_plugins
from .pool import CallTimedOut, EnvPool, Lane

log = logging.getLogger("env_server")

AUTORESET_MODE = "next_step"
# What an env raises to refuse reset options, as gymnasium's own envs do ({"low": "abc"}).
OPTION_ERRORS = (TypeError, ValueError, AssertionError)
REJECTED_OPTIONS = "env_server.rejected_options"  # the info key _OptionsGuard reports with
# What talking to a dead AsyncVectorEnv worker raises.
PIPE_ERRORS = (EOFError, BrokenPipeError, ConnectionResetError)
# Observations larger than this are encoded off the event loop, with the env call.
INLINE_OBSERVATION_BYTES = 64 * 1024


class _EncodingFailed(Exception):
    """Encoding a result failed after the env call returned: not the env's fault."""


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
        if isinstance(env, PassiveEnvChecker) and not env.checked_step and getattr(env, "_previous_data", True) is None:
            env.checked_reset = False
        env = env.env


def _guarded(make, kwargs: dict, observation) -> gymnasium.Env:
    return _OptionsGuard(make(kwargs, observation))


class Instance:
    def __init__(
        self,
        instance_id: str,
        entry: catalog.EnvEntry,
        kwargs: dict,
        env: Any,
        *,
        num_envs: int | None,
        vectorization: str,
        seed: int | None,
        encoding: str,
        max_episode_steps: int | None,
        config: ServerConfig,
        lane: Lane,
        cost: budget.Cost,
        pixels: bool,
    ) -> None:
        self.id = instance_id
        self.entry = entry
        self.kwargs = kwargs
        self.env = env
        self.num_envs = num_envs
        self.vectorization = vectorization
        self.seed = seed
        self.encoding = encoding
        self.max_episode_steps = max_episode_steps
        self.idle_timeout_s = config.idle_timeout_s
        self.debug = config.debug
        self.q_star_max_work = config.q_star_max_work
        self.lane = lane
        self.timeout_s = lane.pool.timeout_s
        self.cost = cost
        # Only the calls of a known light env with small state observations run on the
        # event loop; everything else runs on the instance's lane, with a deadline.
        self.offload = (
            not entry.inline or vectorization == "async" or pixels or cost.observation_bytes > INLINE_OBSERVATION_BYTES
        )
        self.lock = asyncio.Lock()
        self.was_reset = False
        self.ended = False
        self.broken = False
        self.stuck = False  # a call timed out in this process, and may still be running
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
            "instance_id": self.id,
            "env_id": self.entry.id,
            "kwargs": self.kwargs,
            "num_envs": self.num_envs,
            "vectorization": self.vectorization,
            "observation_space": self._space_json[0],
            "action_space": self._space_json[1],
            "max_episode_steps": self.max_episode_steps,
            "reward_range": [tensors.json_float(low), tensors.json_float(high)],
            "status": self.status,
            "episode_steps": self.episode_steps,
            "created_at": self.created_at,
            "last_used_at": self.last_used_at,
            "idle_timeout_s": self.idle_timeout_s,
            "autoreset_mode": AUTORESET_MODE,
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
                raise errors.InvalidRequest("seed must be an integer for a single env", field="seed")
            if type(seed) is list and len(seed) != self.num_envs:
                raise errors.InvalidRequest(f"seed lists {len(seed)} seeds for {self.num_envs} copies", field="seed")
            if seed is None and not self.was_reset:
                seed = self.seed
            reset = functools.partial(self._reset_call, seed, options)
            obs, info, rejected = await self._run(reset)
            if rejected is not None:
                # Not broken: a reset with good options starts afresh. But the env may have
                # begun this reset (a time limit's count is zeroed first): no stepping on.
                self.ended = True
                raise errors.InvalidOptions(
                    f"{self.entry.id} rejected the reset options {options}: {rejected}",
                    field="options",
                    instance_id=self.id,
                )
            self.was_reset, self.ended = True, False
            self.episode_steps = 0
            self._pending[:] = False
            return {"observation": obs, "info": info}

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
            obs, reward, terminated, truncated, encoded_info = await self._run(self._step_call, value)
            self.episode_steps += 1
            if self.num_envs is None:
                if terminated or truncated:
                    self.ended = True
                return {
                    "observation": obs,
                    "reward": tensors.json_float(float(reward)),
                    "terminated": bool(terminated),
                    "truncated": bool(truncated),
                    "info": encoded_info,
                }
            autoreset = self._pending.tolist()
            self._pending = np.logical_or(terminated, truncated)
            return {
                "observation": obs,
                "reward": tensors.encode(np.asarray(reward, dtype=np.float64), self.encoding),
                "terminated": terminated.tolist(),
                "truncated": truncated.tolist(),
                "autoreset": autoreset,
                "info": encoded_info,
            }

    async def render(self, index: int) -> dict[str, Any]:
        async with self.lock:
            if not self.entry.supports_pixels:
                raise errors.PixelsUnsupported(f"{self.entry.id} cannot render", env_id=self.entry.id)
            self._check_frame(index)
            frame = await self._run(self._render, index)
            return {"frame": tensors.encode(frame, self.encoding)}

    async def q_star(self, gamma: float) -> dict[str, Any]:
        async with self.lock:
            if not self.entry.has_q_star:
                raise errors.NoQStar(f"{self.entry.id} has no Q*", env_id=self.entry.id)
            self._check_usable()
            work = await self._run(self._q_star_work, gamma)
            if work > self.q_star_max_work:
                raise errors.QStarTooCostly(
                    f"Q* at gamma {gamma} would take about {work} cell-sweeps on this grid, "
                    f"more than the server's cap of {self.q_star_max_work}; a smaller gamma "
                    "or grid converges sooner",
                    instance_id=self.id,
                    work=work,
                    max_work=self.q_star_max_work,
                )
            result = await self._run(self._q_star, gamma, q_star=True)
            if result is None:
                raise errors.QStarTooCostly(
                    f"Q* at gamma {gamma} did not converge within the server's cap of "
                    f"{self.q_star_max_work} cell-sweeps",
                    instance_id=self.id,
                    work=work,
                    max_work=self.q_star_max_work,
                )
            enc = self.encoding
            return {
                "gamma": gamma,
                "actions": list(result["actions"]),
                "observations": tensors.encode(np.asarray(result["observations"], np.float32), enc),
                "q": tensors.encode(np.asarray(result["q"], np.float64), enc),
                "cells": tensors.encode(np.asarray(result["cells"], np.int64), enc),
                "terminal": np.asarray(result["terminal"], bool).tolist(),
            }

    async def close(self, kill: bool = False) -> None:
        """Close the env, within the call deadline. Workers are killed first when broken (a
        call may be stuck in them), or when asked (at shutdown, calls in flight or not: a
        stopped worker ignores SIGTERM)."""
        self.closed = True
        if self.vectorization == "async" and (kill or self.broken):
            self.broken = True  # its pipes are dead now
            self._kill_workers()
        elif self.stuck or (kill and self.lane.in_call):
            # Its thread is still inside the env (hung, or a Q* cut short by a shutdown):
            # a close would queue behind it.
            log.error("instance %s dropped unclosed: a call of its has not returned", self.id)
            self.lane.close()
            return
        try:
            await self.lane.run(self._close_env)
        except CallTimedOut:
            log.error("closing instance %s timed out; left to its thread", self.id)
        except Exception:
            log.exception("closing instance %s failed", self.id)
        finally:
            self.lane.close()

    def _close_env(self) -> None:
        if self.broken and self.vectorization == "async":
            # Its pipes may be dead: a polite close, or one that first waits for the
            # pending step, raises on them and leaves the live workers running.
            self.env._state = AsyncState.DEFAULT
            self.env.close(terminate=True)
        else:
            self.env.close()

    def _kill_workers(self) -> None:
        """SIGKILL, which a stopped or hung worker cannot ignore: the thread waiting on its
        pipe gets EOFError and is free."""
        for process in self.env.processes:
            if process.is_alive():
                process.kill()

    def _check_usable(self) -> None:
        if self.closed:
            raise errors.UnknownInstance(f"no instance {self.id}", instance_id=self.id)
        if self.broken:
            raise errors.InstanceBroken(f"instance {self.id} is broken: its env raised earlier", instance_id=self.id)

    def _check_frame(self, index: int) -> None:
        self._check_usable()
        copies = self.num_envs or 1
        if not 0 <= index < copies:
            raise errors.InvalidRequest(f"index must be in [0, {copies})", field="index")
        if not self.was_reset:
            raise errors.NotReset("reset the instance first", instance_id=self.id)

    async def _run(self, fn, *args, q_star: bool = False):
        """Call into the env; if it raises or times out, the instance is broken."""
        what = f"instance {self.id} ({self.entry.id})"
        try:
            if not self.offload and not q_star:
                return fn(*args)
            run = self.lane.run_q_star if q_star else self.lane.run
            return await run(fn, *args)
        except _EncodingFailed as e:
            raise e.__cause__ from None
        except CallTimedOut:
            self.broken = True
            log.error("%s did not answer within %g s", what, self.timeout_s)
            if self.vectorization == "async":
                self._kill_workers()
            else:
                self.stuck = True
            raise errors.EnvTimeout(
                f"{what} did not answer within {self.timeout_s:g} s; it is broken, delete it",
                instance_id=self.id,
                timeout_s=self.timeout_s,
            ) from None
        except Exception as e:
            self.broken = True
            dead = []
            if self.vectorization == "async":
                dead = await _dead_workers(self.env, 1.0 if isinstance(e, PIPE_ERRORS) else 0.0)
            if dead:
                log.error("%s lost its worker process(es) %s", what, dead)
                raise errors.WorkerDied(
                    f"{what}: worker process {', '.join(map(str, dead))} died ({type(e).__name__})",
                    instance_id=self.id,
                    worker_pids=dead,
                ) from None
            raise _env_error(what, e, self.debug, instance_id=self.id) from None

    def _reset_call(self, seed, options) -> tuple[Any, Any, str | None]:
        obs, info = self.env.reset(seed=seed, options=options)
        rejected = _rejected_options(info, self.num_envs)
        try:
            return self._encode_obs(obs), encode_info(info, self.encoding), rejected
        except Exception as e:
            raise _EncodingFailed from e

    def _step_call(self, value) -> tuple:
        obs, reward, terminated, truncated, info = self.env.step(value)
        try:
            encoded_info = encode_info(info, self.encoding) if info else {}
            return self._encode_obs(obs), reward, terminated, truncated, encoded_info
        except Exception as e:
            raise _EncodingFailed from e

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

    def _q_star(self, gamma: float) -> dict[str, Any] | None:
        return self._call_copy_0("q_star", gamma, self.q_star_max_work)

    def _q_star_work(self, gamma: float) -> int:
        return self._call_copy_0("q_star_work", gamma)

    def _call_copy_0(self, name: str, *args):
        # Copies share their kwargs, so copy 0's layout is every copy's.
        if self.vectorization == "async":
            return self.env.call(name, *args)[0]
        return self._copy(0).get_wrapper_attr(name)(*args)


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


def build(
    entry: catalog.EnvEntry,
    kwargs: dict,
    observation: catalog.ObservationConfig,
    num_envs: int | None = None,
    vectorization: str = "none",
    debug: bool = False,
) -> tuple[Any, int | None]:
    """The env (or vector env) and its time limit; an env raising while built is env_error."""
    try:
        return _build(entry, kwargs, observation, num_envs, vectorization)
    except errors.Problem:
        raise
    except Exception as e:
        raise _env_error(f"building {entry.id}", e, debug, env_id=entry.id) from None


def _build(
    entry: catalog.EnvEntry,
    kwargs: dict,
    observation: catalog.ObservationConfig,
    num_envs: int | None,
    vectorization: str,
) -> tuple[Any, int | None]:
    make = functools.partial(_guarded, entry.make, kwargs, observation)
    if num_envs is None:
        env = make()
        return env, catalog.episode_limit(env)
    if vectorization == "sync":
        env = SyncVectorEnv([make] * num_envs, autoreset_mode=AutoresetMode.NEXT_STEP)
        return env, catalog.episode_limit(env.envs[0])
    multiprocessing.set_forkserver_preload(["env_server.instances"])
    env = AsyncVectorEnv(
        [functools.partial(_make_in_worker, make)] * num_envs,
        shared_memory=True,
        context="forkserver",
        autoreset_mode=AutoresetMode.NEXT_STEP,
    )
    probe = make()  # the copies live in workers; the time limit is read off a local one
    try:
        return env, catalog.episode_limit(probe)
    finally:
        probe.close()


async def build_on(lane: Lane, env_id: str, fn, *args, on_late=None):
    """fn(*args), which builds env_id, on lane; env_timeout past the deadline."""
    try:
        return await lane.run(fn, *args, on_late=on_late)
    except CallTimedOut:
        timeout = lane.pool.timeout_s
        raise errors.EnvTimeout(
            f"building {env_id} took more than {timeout:g} s", env_id=env_id, timeout_s=timeout
        ) from None


class InstanceManager:
    def __init__(self, config: ServerConfig, envs: catalog.Catalog) -> None:
        self.config = config
        self.catalog = envs
        self.instances: dict[str, Instance] = {}
        self.pool = EnvPool(config.env_threads, config.call_timeout_s)
        self.budget = budget.Budget(
            config.max_observation_bytes, config.max_worker_processes, config.max_instances, config.max_response_bytes
        )

    async def create(
        self,
        env_id: str,
        *,
        seed: int | None,
        kwargs: dict,
        num_envs: int | None,
        vectorization: str,
        observation: catalog.ObservationConfig,
        encoding: str,
    ) -> Instance:
        entry = self.catalog.get(env_id)
        resolved = entry.validate_kwargs(kwargs)
        if num_envs is None:
            vectorization = "none"
        elif vectorization == "auto":
            heavy = entry.heavy or observation.mode != "state"
            vectorization = "async" if heavy else "sync"
        copies = num_envs or 1
        workers = copies if vectorization == "async" else 0
        held = budget.requested_cost(observation, copies, workers)
        self.budget.reserve(held)  # before building: the build is what takes the memory
        env, lane = None, self.pool.lane()
        try:
            env, steps = await build_on(
                lane,
                entry.id,
                build,
                entry,
                resolved,
                observation,
                num_envs,
                vectorization,
                self.config.debug,
                on_late=lambda built: built[0].close(),
            )
            # Now costed from the real observation space (a state part, a frame stack).
            self.budget.release(held)
            held = budget.NOTHING
            real = budget.Cost(budget.space_bytes(env.observation_space), workers)
            self.budget.reserve(real)
            held = real
            instance = Instance(
                secrets.token_hex(8),
                entry,
                resolved,
                env,
                num_envs=num_envs,
                vectorization=vectorization,
                seed=seed,
                encoding=encoding,
                max_episode_steps=steps,
                config=self.config,
                lane=lane,
                cost=real,
                pixels=observation.mode != "state",
            )
        except BaseException:
            self.budget.release(held)
            if env is not None:  # e.g. over budget, or a space with no JSON form: free workers
                await lane.run(env.close)
            lane.close()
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
        async with instance.lock:  # let a running call finish (or time out) first
            if self.instances.pop(instance_id, None) is not None:
                await self._close(instance)

    async def _close(self, instance: Instance, kill: bool = False) -> None:
        try:
            await instance.close(kill)
        finally:
            self.budget.release(instance.cost)

    async def close_all(self) -> None:
        """At shutdown: close every instance, not waiting for calls in flight, each close
        bounded by the call deadline; worker processes are killed."""
        closing = list(self.instances.values())
        self.instances.clear()
        await asyncio.gather(*(self._close(i, kill=True) for i in closing))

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
        idle = [i for i in self.instances.values() if now - i.last_used_at > timeout and not i.lock.locked()]
        for instance in idle:
            if self.instances.pop(instance.id, None) is not None:
                log.info("closing instance %s: idle for %.1f s", instance.id, timeout)
                await self._close(instance)
