"""gymnasium environments over the native Rust envs."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _ridegym
from ._settings import check_seed, random_seed, resolve, to_json

OBS_DIM: int = _ridegym.OBS_DIM
OBSERVATION_FIELDS: tuple[str, ...] = tuple(_ridegym.OBSERVATION_FIELDS)


def _spaces(settings_json: str) -> tuple[spaces.Box, spaces.Box]:
    low, high = _ridegym.observation_bounds_of(settings_json)
    obs = spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    return obs, act


def _action_scalar(action: Any) -> float:
    a = np.asarray(action, dtype=np.float32)
    if a.size != 1:
        raise _ridegym.InvalidActionError(f"action must hold one value, got shape {a.shape}")
    return float(a.reshape(-1)[0])


class SpeedBumpsEnv(gym.Env[np.ndarray, np.ndarray]):
    """A vehicle driving over a series of speed bumps; the agent commands its longitudinal
    acceleration. Keyword arguments are episode settings (see `ridegym.default_settings()`);
    `reset(options=...)` overrides them for one episode.

    Observation: `OBSERVATION_FIELDS` (float32). Action: one float32 in [-1, 1] mapped to
    [-a_brake_max, a_drive_max] m/s^2. Reward: -(measure of |a_z| + time_weight) * dt.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, render_mode: str | None = None, **settings: Any) -> None:
        if render_mode is not None:
            raise _ridegym.InvalidSettingError(f"render_mode {render_mode!r}: no render modes")
        self.render_mode = render_mode
        self._settings = resolve(settings)
        settings_json = to_json(self._settings)
        self.observation_space, self.action_space = _spaces(settings_json)
        self._native = _ridegym.Env(settings_json, random_seed())
        self._obs = np.zeros(OBS_DIM, dtype=np.float32)

    @property
    def settings(self) -> dict[str, Any]:
        """The env's own settings (used by episodes reset without options)."""
        return json.loads(self._native.settings_json())

    @property
    def episode_settings(self) -> dict[str, Any]:
        """The settings of the running episode."""
        return json.loads(self._native.episode_settings_json())

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seed = check_seed(seed)
        super().reset(seed=seed)
        options_json = to_json(dict(options)) if options else None
        self._native.reset(self._obs, seed, options_json)
        return self._obs.copy(), {}

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        reward, terminated, truncated = self._native.step(_action_scalar(action), self._obs)
        info: dict[str, Any] = {}
        if terminated or truncated:
            info = self._native.episode_info() or {}
        return self._obs.copy(), float(reward), bool(terminated), bool(truncated), info


class EnvChecker(gym.wrappers.PassiveEnvChecker):
    """gymnasium's passive env checker, which also survives a refused first reset.

    The stock wrapper marks its reset as checked before calling it, so when the first reset
    raises (bad options) it keeps no reset data and its first step then fails with
    ``TypeError: cannot unpack non-iterable NoneType object``. Here a refused first reset
    leaves the checker as it was, so the next reset is checked as the first. ``gym.make``
    applies this one (the spec disables the stock one, which would wrap it again)."""

    @property
    def spec(self) -> Any:
        """The registered spec as is (the stock checker's turns `disable_env_checker` off,
        which would make ``gym.make(env.spec)`` stack the stock checker on this one)."""
        return self.env.spec

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        first = not self.checked_reset
        try:
            return super().reset(seed=seed, options=options)
        except BaseException:
            if first:
                self.checked_reset = False
            raise


def make_env(**kwargs: Any) -> gym.Env[np.ndarray, np.ndarray]:
    """``gymnasium.make``'s entry point: a :class:`SpeedBumpsEnv` under :class:`EnvChecker`."""
    return EnvChecker(SpeedBumpsEnv(**kwargs))


def _vector_info(num_envs: int, items: list[tuple[int, dict[str, Any]]]) -> dict[str, Any]:
    """gymnasium's vector info layout: each key an array over sub-envs plus a `_key` mask.
    Per-bump arrays go in object arrays, since sub-envs may have different bump counts."""
    info: dict[str, Any] = {}
    for i, d in items:
        for key, value in d.items():
            if key not in info:
                if isinstance(value, (np.ndarray, str)):
                    info[key] = np.full(num_envs, None, dtype=object)
                else:
                    info[key] = np.zeros(num_envs, dtype=type(value))
                info["_" + key] = np.zeros(num_envs, dtype=np.bool_)
            info[key][i] = value
            info["_" + key][i] = True
    return info


class SpeedBumpsVectorEnv(VectorEnv):
    """`num_envs` SpeedBumps envs stepped in Rust (rayon, GIL released), gymnasium's NEXT_STEP
    autoreset. Keyword settings apply to every sub-env; `per_env_settings[i]` (a dict or
    None) overrides them for sub-env i. `num_threads`: 0 uses rayon's global pool
    (RAYON_NUM_THREADS), else a local pool of that many threads. `copy=False` returns the
    internal buffers (overwritten by the next step) instead of copies.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        per_env_settings: Sequence[Mapping[str, Any] | None] | None = None,
        num_threads: int = 0,
        seed: int | None = None,
        copy: bool = True,
        render_mode: str | None = None,
        **settings: Any,
    ) -> None:
        if render_mode is not None:
            raise _ridegym.InvalidSettingError(f"render_mode {render_mode!r}: no render modes")
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise _ridegym.InvalidSettingError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if per_env_settings is not None and len(per_env_settings) != num_envs:
            raise _ridegym.InvalidSettingError(
                f"per_env_settings must have num_envs = {num_envs} entries, "
                f"got {len(per_env_settings)}"
            )
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.copy = copy
        per_env = per_env_settings or [None] * self.num_envs
        jsons = [to_json({**settings, **(p or {})}) for p in per_env]
        seed = check_seed(seed)
        self._native = _ridegym.VecEnv(jsons, random_seed() if seed is None else seed, num_threads)
        self.single_observation_space, self.single_action_space = _spaces(
            self._native.env_settings_json(0)
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self._obs = np.zeros((n, OBS_DIM), dtype=np.float32)
        self._rewards = np.zeros(n, dtype=np.float32)
        self._terminated = np.zeros(n, dtype=np.bool_)
        self._truncated = np.zeros(n, dtype=np.bool_)
        self._actions = np.zeros(n, dtype=np.float32)

    def env_settings(self, index: int) -> dict[str, Any]:
        """Sub-env `index`'s own settings."""
        return json.loads(self._native.env_settings_json(index))

    def env_episode_settings(self, index: int) -> dict[str, Any]:
        """Sub-env `index`'s running-episode settings."""
        return json.loads(self._native.env_episode_settings_json(index))

    def update_env_settings(self, index: int, **settings: Any) -> None:
        """Changes sub-env `index`'s own settings from its next reset (or autoreset)."""
        self._native.update_env_settings_json(index, to_json(settings))

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: Mapping[str, Any] | list[Mapping[str, Any] | None] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets all sub-envs; sub-env i is seeded `seed + i`. `options`: a dict for all, or
        a list with one dict (or None) per sub-env."""
        if isinstance(seed, (list, tuple)):
            # Only gymnasium's default list, [s, s+1, ...], maps onto the native seeding.
            if (
                seed
                and seed[0] is not None
                and list(seed) == [seed[0] + i for i in range(len(seed))]
            ):
                seed = seed[0]
            elif all(s is None for s in seed):
                seed = None
            else:
                raise _ridegym.InvalidSettingError("a list of seeds must be [s, s+1, ..., s+N-1]")
        seed = check_seed(seed)
        super().reset(seed=seed)
        options_json = None
        if options:
            options_json = to_json(
                list(options) if isinstance(options, (list, tuple)) else dict(options)
            )
        self._native.reset(self._obs, seed, options_json)
        return (self._obs.copy() if self.copy else self._obs), {}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = np.asarray(actions, dtype=np.float32)
        if a.size != self.num_envs:
            raise _ridegym.InvalidActionError(
                f"actions must hold num_envs = {self.num_envs} values, got shape {a.shape}"
            )
        np.copyto(self._actions, a.reshape(self.num_envs))
        self._native.step(
            self._actions, self._obs, self._rewards, self._terminated, self._truncated
        )
        info: dict[str, Any] = {}
        if self._terminated.any() or self._truncated.any():
            info = _vector_info(self.num_envs, self._native.episode_infos())
        if self.copy:
            return (
                self._obs.copy(),
                self._rewards.copy(),
                self._terminated.copy(),
                self._truncated.copy(),
                info,
            )
        return self._obs, self._rewards, self._terminated, self._truncated, info

    def set_num_threads(self, num_threads: int) -> None:
        """Steps on a local pool of `num_threads` threads (0: rayon's global pool)."""
        self._native.set_num_threads(num_threads)


def make_vector_env(num_envs: int = 1, **kwargs: Any) -> SpeedBumpsVectorEnv:
    """`gymnasium.make_vec`'s vector entry point."""
    kwargs.pop("max_episode_steps", None)
    return SpeedBumpsVectorEnv(num_envs, **kwargs)
