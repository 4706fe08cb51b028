"""Sweeps of :func:`ridegym.simulate_batch` on a Ray cluster (the ``ray`` extra).

:func:`sweep` cuts the items into chunks, runs each chunk as a Ray task (which calls
:func:`ridegym.simulate_batch` on its node) and returns one :class:`ridegym.BatchResult` in
input order, equal bit for bit to the local ``simulate_batch`` of the same items: each item
carries its own seed (``seed + k`` for item ``k`` of the whole sweep, as locally), and an
episode does not depend on the thread count or on which node runs it.

- Every item is checked before any task is sent: a bad one raises
  :class:`ridegym.InvalidSettingError` naming ``settings[k]``, its key and value.
- A task whose node or worker dies is retried (``max_retries``) on the nodes left; results are
  keyed by their chunk's first index, so a retried chunk is neither lost nor counted twice.
  Failures inside the simulation are in their item's slot (``BatchResult.errors``); a chunk
  that still fails after its retries puts a :class:`ridegym.RideGymError` in each of its slots
  and the rest of the sweep is kept.
- ``address=None`` uses the running Ray (``ray.init`` already called) or starts a local one
  (:func:`connect`: its workers at niceness 0, not Ray's 15);
  an address that does not answer raises :class:`ridegym.RideGymError` within
  ``connect_timeout_s``, instead of waiting on Ray's own retries.

:func:`register` registers the ridegym env ids with Ray Tune's env registry (``ray.tune.
register_env``), for RLlib and Tune: the settings go through ``env_config``, are checked when
registered (and by :func:`check_env_config` before an algorithm is built), and an env runner
gets the Rust vector env itself under ``gym_env_vectorize_mode=VECTOR_ENTRY_POINT``.

Every node needs ridegym installed in the Python that runs its Ray workers.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import ray

from . import _ridegym
from ._settings import check_seed, resolve
from .batch import BatchResult, batch_seeds, policy_config_json, settings_json_list
from .envs import ENV_VERSIONS, SpeedBumpsVectorEnv, make_env

__all__ = [
    "ENV_CONFIG_KEYS",
    "ChunkDone",
    "EnvCreator",
    "EnvRunnerVectorEnv",
    "check_chunking",
    "check_env_config",
    "connect",
    "register",
    "run_chunks",
    "sweep",
]


@dataclass(frozen=True)
class ChunkDone:
    """One chunk's arrival, handed to ``sweep``'s ``on_chunk``."""

    start: int
    """Index of its first item."""
    count: int
    """Its number of items."""
    node_id: str
    """The Ray node that ran it (hex), or "" for a chunk that failed."""
    done: int
    """Items done so far, this chunk included."""
    total: int


def _run_chunk(
    settings_json: list[str],
    policies: list[str],
    seeds: list[int],
    threads: int,
    config_json: str | None,
) -> tuple[BatchResult, str]:
    """The task: one chunk through the native batch behind ``simulate_batch`` (its JSON as
    checked by the driver), and the node it ran on."""
    arrays = _ridegym.simulate_batch_arrays(settings_json, policies, seeds, threads, config_json)
    return BatchResult.from_arrays(arrays), ray.get_runtime_context().get_node_id()


def _failed_chunk(start: int, seeds: list[int], policies: list[str], why: str) -> BatchResult:
    """A chunk's slots when its task failed after its retries: NaN rows and the error."""
    n = len(seeds)
    return BatchResult(
        scalars=np.full((n, len(_ridegym.SCALAR_FIELDS)), np.nan),
        bump_accel_peaks_m_per_s2=np.full((n, 0), np.nan),
        bump_displacement_peaks_m=np.full((n, 0), np.nan),
        n_bumps=np.zeros(n, dtype=np.int64),
        seed=np.array(seeds, dtype=np.uint64),
        completed=np.zeros(n, dtype=bool),
        policy=policies if len(policies) == n else policies * n,
        errors=[
            _ridegym.RideGymError(f"item {start + i}: its Ray task failed: {why}") for i in range(n)
        ],
    )


def _check_reachable(address: str, timeout_s: float) -> None:
    """Refuses, within ``timeout_s``, an address nothing listens on (``host:port``, or
    ``ray://host:port``; ``auto`` and ``local`` are left to Ray)."""
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise _ridegym.RideGymError(
            f"invalid value for `address`: {address!r} (allowed: host:port, ray://host:port,"
            " auto, or None)"
        )
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as e:
        raise _ridegym.RideGymError(
            f"cannot reach a Ray cluster at {address!r} within {timeout_s} s: {e}"
        ) from None


def _progress(total: int, title: str | None, unit: str) -> Any:
    """A tqdm bar titled ``title`` if tqdm is installed and a title is given, else None."""
    if title is None:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit=unit, desc=title)


def check_chunking(chunk: int, threads_per_task: int, max_retries: int) -> None:
    """Refuses a chunk size or thread count below 1, or retries below 0, naming the argument."""
    for name, value, low in (
        ("chunk", chunk, 1),
        ("threads_per_task", threads_per_task, 1),
        ("max_retries", max_retries, 0),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise _ridegym.InvalidSettingError(
                f"invalid value for `{name}`: {value!r} (allowed: an int >= {low})"
            )


def sweep(
    settings_list: Sequence[Mapping[str, Any]],
    policy: str | Sequence[str] = "constant",
    *,
    address: str | None = None,
    chunk: int = 16,
    seed: int | Sequence[int] = 0,
    threads_per_task: int = 1,
    max_retries: int = 3,
    policy_config: Mapping[str, Any] | None = None,
    progress: bool = True,
    on_chunk: Callable[[ChunkDone], None] | None = None,
    connect_timeout_s: float = 5.0,
) -> BatchResult:
    """Runs one episode per settings dict as Ray tasks of ``chunk`` items each (each task
    asks for ``threads_per_task`` CPUs and runs its chunk on that many threads) and returns
    the results in input order; ``policy``, ``seed`` and ``policy_config`` as in
    :func:`ridegym.simulate_batch`. ``progress`` shows a tqdm bar (if tqdm is installed);
    ``on_chunk`` is called as each chunk arrives. See the module docs for errors and retries.
    """
    check_chunking(chunk, threads_per_task, max_retries)
    policies = [policy] if isinstance(policy, str) else list(policy)
    jsons = settings_json_list(settings_list)
    n = len(jsons)
    seeds = batch_seeds(n, seed)
    config_json = policy_config_json(policy_config)
    # Every item is checked here, before a task is sent.
    _ridegym.check_batch_json(jsons, policies, seeds, config_json)
    starts = list(range(0, n, chunk))

    def args(start: int) -> tuple[Any, ...]:
        end = min(start + chunk, n)
        item_policies = policies if len(policies) == 1 else policies[start:end]
        return (jsons[start:end], item_policies, seeds[start:end], threads_per_task, config_json)

    def failed(start: int, why: str) -> BatchResult:
        end = min(start + chunk, n)
        item_policies = policies if len(policies) == 1 else policies[start:end]
        return _failed_chunk(start, seeds[start:end], item_policies, why)

    parts = run_chunks(
        _run_chunk,
        [(start, min(start + chunk, n) - start, args(start)) for start in starts],
        failed=failed,
        address=address,
        threads_per_task=threads_per_task,
        max_retries=max_retries,
        progress="ridegym sweep" if progress else None,
        unit="episode",
        on_chunk=on_chunk,
        connect_timeout_s=connect_timeout_s,
    )
    return BatchResult.concatenate(parts)


#: Niceness of the Ray workers of a Ray that ridegym starts itself (Ray's default is 15).
LOCAL_WORKER_NICENESS = "0"


def connect(
    address: str | None,
    connect_timeout_s: float = 5.0,
    *,
    num_cpus: int | None = None,
) -> bool:
    """The one way ridegym reaches Ray; returns whether it started Ray itself.

    - Ray initialised already (``ray.init`` called by the user): used as it is.
    - ``address`` given: ``ray.init(address)``, after checking within ``connect_timeout_s`` that
      something listens there (a wrong address is a :class:`ridegym.RideGymError`, not a hang).
    - Else a local Ray on ``num_cpus`` CPUs (None: all), without the dashboard, whose workers run
      at niceness ``LOCAL_WORKER_NICENESS`` unless ``RAY_worker_niceness`` is set: Ray's default
      of 15 makes a local sweep or RLlib run lose its cores to any other process on a shared
      machine (measured 2026-12-19: RLlib sampling 0.21 of the raw env at niceness 15, 1.02 at
      0), and the user asked for this work. A cluster's own nodes keep their ``ray start``
      settings.
    """
    if ray.is_initialized():
        return False
    if address is not None:
        _check_reachable(address, connect_timeout_s)
        ray.init(address=address, log_to_driver=False)
        return True
    os.environ.setdefault("RAY_worker_niceness", LOCAL_WORKER_NICENESS)
    ray.init(num_cpus=num_cpus, log_to_driver=False, include_dashboard=False)
    return True


def run_chunks(
    fn: Callable[..., tuple[Any, str]],
    chunks: Sequence[tuple[int, int, tuple[Any, ...]]],
    *,
    failed: Callable[[int, str], Any],
    address: str | None = None,
    threads_per_task: int = 1,
    max_retries: int = 3,
    progress: str | None = None,
    unit: str = "item",
    on_chunk: Callable[[ChunkDone], None] | None = None,
    connect_timeout_s: float = 5.0,
) -> list[Any]:
    """The machinery of :func:`sweep` (and of ``ridegym.robust.run``): runs ``fn(*args)`` as one
    Ray task per ``(start, count, args)`` chunk (``threads_per_task`` CPUs each, spread over
    the nodes, retried ``max_retries`` times when its worker or node dies) and returns the
    first values of ``fn``'s ``(value, node id)`` in the chunks' order. A chunk that fails for
    good gets ``failed(start, why)``; a chunk that arrives twice or not at all raises.
    ``progress``: the tqdm bar's title (None: no bar)."""
    connect(address, connect_timeout_s)
    task = ray.remote(fn).options(
        num_cpus=threads_per_task,
        max_retries=max_retries,
        # Only a dead worker or node is retried: the task itself does not raise (its
        # simulation failures are results).
        retry_exceptions=False,
        scheduling_strategy="SPREAD",
    )
    pending: dict[Any, tuple[int, int]] = {}
    for start, count, args in chunks:
        pending[task.remote(*args)] = (start, count)
    total = sum(count for _, count, _ in chunks)
    results: dict[int, Any] = {}
    bar = _progress(total, progress, unit)
    done = 0
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                start, count = pending.pop(ref)
                try:
                    part, node = ray.get(ref)
                except ray.exceptions.RayError as e:
                    part, node = failed(start, str(e)), ""
                if start in results:
                    raise _ridegym.RideGymError(f"chunk at item {start} arrived twice")
                results[start] = part
                done += count
                if bar is not None:
                    bar.update(count)
                if on_chunk is not None:
                    on_chunk(ChunkDone(start, count, node, done, total))
    finally:
        if bar is not None:
            bar.close()
    expected = [start for start, _, _ in chunks]
    if sorted(results) != sorted(expected):
        raise _ridegym.RideGymError(f"sweep lost chunks: got {sorted(results)}")
    return [results[start] for start in expected]


# ----------------------------------------------------------------------------- Tune / RLlib

ENV_CONFIG_KEYS = ("num_envs", "num_threads")
"""The keys of an ``env_config`` that are not env settings: ``num_envs`` (put there by RLlib's
vector entry point: the sub-envs of one env runner) and ``num_threads`` (the threads stepping
them, default 1: an env runner is given one CPU)."""


class EnvRunnerVectorEnv(SpeedBumpsVectorEnv):
    """The Rust vector env of one RLlib env runner.

    RLlib resets runner ``w`` with seed ``s + w`` (``s`` the algorithm's seed), and a ridegym
    vector env seeded ``r`` seeds its sub-env ``i`` with ``r + i``: runner 2's sub-env 0 would
    then repeat runner 1's sub-env 1, road for road. Here a reset seeded ``r`` seeds sub-env
    ``i`` with ``r * num_envs + i``, so the runners of one algorithm draw disjoint blocks."""

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: Mapping[str, Any] | list[Mapping[str, Any] | None] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None and not isinstance(seed, (list, tuple)):
            checked = check_seed(seed)
            assert checked is not None
            seed = checked * self.num_envs
        return super().reset(seed=seed, options=options)


def _int_key(env_config: Mapping[str, Any], key: str, default: int, low: int) -> int:
    value = env_config.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise _ridegym.InvalidSettingError(
            f"invalid value for `{key}`: {value!r} (allowed: an int >= {low})"
        )
    return int(value)


def check_env_config(env_id: str, env_config: Mapping[str, Any]) -> dict[str, Any]:
    """The complete settings of ``env_id``'s envs made from ``env_config`` (its
    :data:`ENV_CONFIG_KEYS` taken out); raises :class:`ridegym.InvalidSettingError` naming the
    key, its value and the allowed range, or for an unknown env id."""
    if env_id not in ENV_VERSIONS:
        raise _ridegym.InvalidSettingError(
            f"unknown env id {env_id!r} (allowed: {', '.join(ENV_VERSIONS)})"
        )
    _int_key(env_config, "num_envs", 1, 1)
    _int_key(env_config, "num_threads", 1, 0)
    settings = {k: v for k, v in env_config.items() if k not in ENV_CONFIG_KEYS}
    return resolve({**settings, "env_version": ENV_VERSIONS[env_id]})


class EnvCreator:
    """``ray.tune.register_env``'s creator of one env id: ``env_config`` (the registered
    settings, then ``env_config``'s own) to a :class:`SpeedBumpsEnv` under ridegym's checker,
    or, with ``num_envs`` in it (RLlib's vector entry point), an :class:`EnvRunnerVectorEnv`.
    Picklable, so that Ray ships it to every node."""

    def __init__(self, env_id: str, settings: Mapping[str, Any] | None = None) -> None:
        self.env_id = env_id
        self.settings = dict(settings or {})
        check_env_config(env_id, self.settings)

    def __call__(self, env_config: Mapping[str, Any]) -> Any:
        config = {**self.settings, **dict(env_config)}
        check_env_config(self.env_id, config)
        num_envs = config.pop("num_envs", None)
        num_threads = config.pop("num_threads", 1)
        config["env_version"] = ENV_VERSIONS[self.env_id]
        if num_envs is None:
            return make_env(**config)
        return EnvRunnerVectorEnv(int(num_envs), num_threads=int(num_threads), **config)


def register(
    env_ids: str | Sequence[str] = tuple(ENV_VERSIONS),
    settings: Mapping[str, Any] | None = None,
    *,
    prefix: str = "",
) -> list[str]:
    """Registers each env id with ``ray.tune.register_env`` as ``prefix + env_id`` and returns
    the names. ``settings`` apply to every env made under those names (an algorithm's
    ``env_config`` overrides them key by key); they are checked here, and a bad one raises
    :class:`ridegym.InvalidSettingError` naming the key before anything is registered. Use
    the name as ``AlgorithmConfig.environment(env=...)``, with
    ``env_runners(gym_env_vectorize_mode="vector_entry_point")`` for the Rust vector env."""
    from ray.tune.registry import register_env

    ids = [env_ids] if isinstance(env_ids, str) else list(env_ids)
    creators = [EnvCreator(env_id, settings) for env_id in ids]
    names = []
    for creator in creators:
        register_env(prefix + creator.env_id, creator)
        names.append(prefix + creator.env_id)
    return names
