"""gymnasium environments over the native Rust envs."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, SupportsFloat

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _ridegym
from ._settings import check_seed, random_seed, resolve, to_json

OBS_DIM: int = _ridegym.OBS_DIM
OBSERVATION_FIELDS: tuple[str, ...] = tuple(_ridegym.OBSERVATION_FIELDS)
OBS_DIM_V1: int = _ridegym.OBS_DIM_V1
OBSERVATION_FIELDS_V1: tuple[str, ...] = tuple(_ridegym.OBSERVATION_FIELDS_V1)
STEP_INFO_FIELDS: tuple[str, ...] = tuple(_ridegym.STEP_INFO_FIELDS)

ENV_VERSIONS = {"ridegym/SpeedBumps-v0": "v0", "ridegym/SpeedBumps-v1": "v1"}
"""The env version (settings key `env_version`) of each registered env id."""

RENDER_MODES: list[str] = ["rgb_array"]
"""The render modes: ``rgb_array``, a ``(render_height, render_width, 3)`` uint8 frame."""
RENDER_SIZE: tuple[int, int] = _ridegym.RENDER_SIZE
"""Default frame size, (height, width) px."""
RENDER_HISTORY_S: float = _ridegym.RENDER_HISTORY_S
"""Length of the frame's strip chart of speed and vertical acceleration (s)."""


def _render_setup(
    render_mode: str | None, render_width: int | None, render_height: int | None
) -> tuple[int, int]:
    """The frame shape (height, width) for the constructor's render arguments, refused naming
    the argument, its value and what it accepts."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise _ridegym.InvalidSettingError(
            f"render_mode = {render_mode!r}: must be one of {RENDER_MODES} or None"
        )
    shape = list(RENDER_SIZE)
    for k, (key, value, (lo, hi)) in enumerate(
        [
            ("render_height", render_height, _ridegym.RENDER_HEIGHT_RANGE),
            ("render_width", render_width, _ridegym.RENDER_WIDTH_RANGE),
        ]
    ):
        if value is None:
            continue
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, np.integer))
            or not lo <= value <= hi
        ):
            raise _ridegym.InvalidSettingError(
                f"{key} = {value!r}: must be an int in [{lo}, {hi}] (pixels)"
            )
        shape[k] = int(value)
    return shape[0], shape[1]


def _render_fps(settings: Mapping[str, Any]) -> float:
    """Frames per second of simulated time when rendering once per step: 1 / control period."""
    return 1.0 / float(settings["control_period_s"])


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


class _NativeSingleEnv(Protocol):
    """What `NativeEnv` needs of a native single env (`_ridegym.Env`, `_ridegym.SemiActiveEnv`)."""

    def reset(
        self,
        obs_out: npt.NDArray[np.float32],
        seed: int | None = None,
        options_json: str | None = None,
    ) -> None: ...
    def step_info(self) -> list[float]: ...
    def render(self, out: npt.NDArray[np.uint8]) -> None: ...
    def settings_json(self) -> str: ...
    def episode_settings_json(self) -> str: ...


class NativeEnv(gym.Env[np.ndarray, np.ndarray]):
    """What SpeedBumpsEnv and SemiActiveEnv share over their native env: the settings, reset,
    the per-step info and the render (a subclass's constructor sets `_native`, `_obs`,
    `_frame_shape` and `render_mode`)."""

    _native: _NativeSingleEnv
    _obs: np.ndarray
    _frame_shape: tuple[int, int]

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
        return self._obs.copy(), self._step_info()

    def _step_info(self) -> dict[str, Any]:
        return dict(zip(STEP_INFO_FIELDS, self._native.step_info(), strict=False))

    def render(self) -> np.ndarray | None:
        """The current state as a new ``(H, W, 3)`` uint8 frame (``rgb_array``), or None
        without a render mode."""
        if self.render_mode is None:
            return None
        frame = np.empty((*self._frame_shape, 3), dtype=np.uint8)
        self._native.render(frame)
        return frame


class SpeedBumpsEnv(NativeEnv):
    """A vehicle driving over a series of speed bumps; the agent commands its longitudinal
    acceleration. Keyword arguments are episode settings (see `ridegym.default_settings()`);
    `env_version="v1"` selects SpeedBumps-v1 (v0 by default here; `gym.make` of
    ``ridegym/SpeedBumps-v1`` passes it). `reset(options=...)` overrides settings for one
    episode.

    v0: observation `OBSERVATION_FIELDS`; action [-1, 1] mapped to [-a_brake_max, a_drive_max]
    m/s^2; reward -(measure of |a_z| + time_weight) * dt. v1: observation
    `OBSERVATION_FIELDS_V1` (order one); action x 2 m/s^2, symmetric; a 5 km/h speed floor;
    reward -(increment of mean bump peak / a_ref + w_time * dt). Every step's info carries the
    raw state `STEP_INFO_FIELDS`; `road()` gives the episode's bumps.

    ``render_mode="rgb_array"``: `render()` returns a ``(render_height, render_width, 3)``
    uint8 frame (default 384 x 640): a side view of the road, its bumps, the chassis and
    wheels, and a strip chart of the last `RENDER_HISTORY_S` seconds of speed and CG vertical
    acceleration. ``metadata["render_fps"]`` is 1 / control_period_s (one frame per step).
    Rendering never changes the trajectory.
    """

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 10.0}
    _native: _ridegym.Env

    def __init__(
        self,
        render_mode: str | None = None,
        render_width: int | None = None,
        render_height: int | None = None,
        **settings: Any,
    ) -> None:
        self._frame_shape = _render_setup(render_mode, render_width, render_height)
        self.render_mode = render_mode
        self._settings = resolve(settings)
        settings_json = to_json(self._settings)
        self.observation_space, self.action_space = _spaces(settings_json)
        self._native = _ridegym.Env(settings_json, random_seed())
        if render_mode is not None:
            self._native.record_scene_history(RENDER_HISTORY_S)
        self.metadata = {**type(self).metadata, "render_fps": _render_fps(self._settings)}
        self._obs = np.zeros(self._native.obs_dim, dtype=np.float32)
        self.observation_fields: tuple[str, ...] = tuple(
            _ridegym.observation_fields_of(settings_json)
        )

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        reward, terminated, truncated = self._native.step(_action_scalar(action), self._obs)
        info = self._step_info()
        if terminated or truncated:
            info.update(self._native.episode_info() or {})
        return self._obs.copy(), float(reward), bool(terminated), bool(truncated), info

    def road(self) -> dict[str, Any]:
        """The running episode's road: ``bump_starts_m`` (list, m, the front axle starts at
        x = 0), ``bump_height_m`` and ``bump_width_m`` (m)."""
        return self._native.road()


class EnvChecker(gym.wrappers.PassiveEnvChecker):
    """gymnasium's passive env checker, which also survives a refused first reset.

    The stock wrapper marks its reset as checked before calling it, so when the first reset
    raises (bad options) it keeps no reset data and its first step then fails with
    ``TypeError: cannot unpack non-iterable NoneType object``. Here a refused first reset
    leaves the checker as it was, so the next reset is checked as the first. ``gym.make``
    applies this one (the spec disables the stock one, which would wrap it again)."""

    @property
    def spec(self) -> Any:  # type: ignore[override]  # gymnasium types it as an attribute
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


class EnvMaker:
    """``gymnasium.make``'s entry point: an env of `env_class` under :class:`EnvChecker`.
    Its `metadata` (the env class's) lets ``gym.make`` apply its render wrappers, e.g. for
    ``render_mode="rgb_array_list"``."""

    def __init__(self, env_class: type[gym.Env[np.ndarray, np.ndarray]]) -> None:
        self._env_class = env_class
        self.metadata: dict[str, Any] = env_class.metadata

    def __call__(self, **kwargs: Any) -> gym.Env[np.ndarray, np.ndarray]:
        return EnvChecker(self._env_class(**kwargs))


make_env = EnvMaker(SpeedBumpsEnv)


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


def vector_seed(seed: int | Sequence[int | None] | None) -> int | None:
    """A vector env's reset seed as the native one: an int, None, or gymnasium's default list
    ``[s, s+1, ...]`` (or all None), which maps onto the native ``seed + i`` seeding."""
    if isinstance(seed, (list, tuple)):
        if seed and seed[0] is not None and list(seed) == [seed[0] + i for i in range(len(seed))]:
            return check_seed(seed[0])
        if all(s is None for s in seed):
            return None
        raise _ridegym.InvalidSettingError("a list of seeds must be [s, s+1, ..., s+N-1]")
    return check_seed(seed)


def vector_step_result(
    venv: Any, info: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
    """A vector env's step result from its buffers: copies, or the buffers themselves with
    ``copy=False`` (overwritten by the next step)."""
    out = (venv._obs, venv._rewards, venv._terminated, venv._truncated)
    if venv.copy:
        out = tuple(x.copy() for x in out)
    return (*out, info)


class SpeedBumpsVectorEnv(VectorEnv):
    """`num_envs` SpeedBumps envs stepped in Rust (rayon, GIL released), gymnasium's NEXT_STEP
    autoreset. Keyword settings apply to every sub-env; `per_env_settings[i]` (a dict or
    None) overrides them for sub-env i. `num_threads`: 0 uses rayon's global pool
    (RAYON_NUM_THREADS), else a local pool of that many threads. `copy=False` returns the
    internal buffers (overwritten by the next step) instead of copies.

    ``render_mode="rgb_array"``: `render()` returns a tuple of one frame per sub-env, as
    gymnasium's vector API (and its vector ``RecordVideo``) expects; `render_env(i)` draws
    sub-env i alone.
    """

    metadata: dict[str, Any] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": RENDER_MODES,
        "render_fps": 10.0,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        per_env_settings: Sequence[Mapping[str, Any] | None] | None = None,
        num_threads: int = 0,
        seed: int | None = None,
        copy: bool = True,
        render_mode: str | None = None,
        render_width: int | None = None,
        render_height: int | None = None,
        **settings: Any,
    ) -> None:
        self._frame_shape = _render_setup(render_mode, render_width, render_height)
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise _ridegym.InvalidSettingError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if per_env_settings is not None and len(per_env_settings) != num_envs:
            raise _ridegym.InvalidSettingError(
                f"per_env_settings must have num_envs = {num_envs} entries, "
                f"got {len(per_env_settings)}"
            )
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.copy = copy
        per_env = per_env_settings or [None] * self.num_envs
        jsons = [to_json({**settings, **(p or {})}) for p in per_env]
        seed = check_seed(seed)
        self._native = _ridegym.VecEnv(jsons, random_seed() if seed is None else seed, num_threads)
        settings0 = self._native.env_settings_json(0)
        if render_mode is not None:
            self._native.record_scene_history(RENDER_HISTORY_S)
        self.metadata = {**type(self).metadata, "render_fps": _render_fps(json.loads(settings0))}
        self.single_observation_space, self.single_action_space = _spaces(settings0)
        self.observation_fields: tuple[str, ...] = tuple(_ridegym.observation_fields_of(settings0))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self._obs = np.zeros((n, self._native.obs_dim), dtype=np.float32)
        self._step_infos = np.zeros((n, len(STEP_INFO_FIELDS)), dtype=np.float64)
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
        seed = vector_seed(seed)
        super().reset(seed=seed)
        options_json = None
        if options:
            options_json = to_json(
                list(options) if isinstance(options, (list, tuple)) else dict(options)
            )
        self._native.reset(self._obs, seed, options_json)
        return (self._obs.copy() if self.copy else self._obs), self._raw_info()

    def _raw_info(self) -> dict[str, Any]:
        """The per-step raw state of every sub-env, in gymnasium's vector info layout."""
        self._native.step_infos(self._step_infos)
        info: dict[str, Any] = {}
        ones = np.ones(self.num_envs, dtype=np.bool_)
        for j, key in enumerate(STEP_INFO_FIELDS):
            info[key] = self._step_infos[:, j].copy()
            info["_" + key] = ones.copy()
        return info

    def road(self, index: int) -> dict[str, Any]:
        """Sub-env `index`'s running road (see :meth:`SpeedBumpsEnv.road`)."""
        return self._native.road(index)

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
        info = self._raw_info()
        if self._terminated.any() or self._truncated.any():
            info.update(_vector_info(self.num_envs, self._native.episode_infos()))
        return vector_step_result(self, info)

    def render_env(self, index: int) -> np.ndarray:
        """Sub-env `index`'s current state as a new ``(H, W, 3)`` uint8 frame (also without a
        render mode: then the strip chart is empty)."""
        frame = np.empty((*self._frame_shape, 3), dtype=np.uint8)
        self._native.render(index, frame)
        return frame

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One frame per sub-env (``rgb_array``), or None without a render mode."""
        if self.render_mode is None:
            return None
        return tuple(self.render_env(i) for i in range(self.num_envs))

    def set_num_threads(self, num_threads: int) -> None:
        """Steps on a local pool of `num_threads` threads (0: rayon's global pool)."""
        self._native.set_num_threads(num_threads)


def make_vector_env(num_envs: int = 1, **kwargs: Any) -> SpeedBumpsVectorEnv:
    """`gymnasium.make_vec`'s vector entry point (the spec's kwargs carry `env_version`)."""
    kwargs.pop("max_episode_steps", None)
    return SpeedBumpsVectorEnv(num_envs, **kwargs)
