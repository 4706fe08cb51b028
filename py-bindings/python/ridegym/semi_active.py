"""``ridegym/SemiActive-v0``: the damping of four continuously variable dampers as the action.

The action is one normalised damping command in [-1, 1] per corner (FL, FR, RL, RR), or per
axle with ``damper_action="axle"``, plus the acceleration command if ``speed_action=True``;
-1 asks for the vehicle file's c_min, +1 for its c_max, reached through the valve's lag; in
between the coefficient is linear in the action, or geometric with ``damper_command_map="log"``
(finer steps near c_min, where the comfort optima sit). The
observation is what a production controller measures (``observation_fields``): body vertical
velocity and acceleration above each corner, suspension travel and its rate, roll and pitch
rates, speed, the last commands, and optionally a road preview (``preview_points``). The reward
is ``-(1 / a_ref^2) x integral of a_w^2 dt`` over the step, a_w the ISO 2631-1 Wk-weighted
vertical acceleration of the body (m/s^2), a_ref = ``comfort_scale_m_per_s2`` (1 m/s^2): the
return is minus the episode's Wk mean square times its duration (s). The default road is ISO
8608 class C (200 m) at a constant 45 km/h. SpeedBumps' settings keys apply too.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any, SupportsFloat

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _ridegym
from ._settings import check_seed, random_seed, to_json
from .envs import (
    RENDER_HISTORY_S,
    RENDER_MODES,
    EnvMaker,
    NativeEnv,
    _render_fps,
    _render_setup,
    _vector_info,
    vector_seed,
    vector_step_result,
)

OBS_BOUND = 10.0
"""Every observation is scaled and clipped to [-OBS_BOUND, OBS_BOUND]."""


def default_semi_active_settings() -> dict[str, Any]:
    """The default settings of SemiActive-v0."""
    return json.loads(_ridegym.semi_active_default_settings_json())


def _resolve(settings: Mapping[str, Any]) -> tuple[str, tuple[str, ...], int]:
    settings_json, fields, action_dim = _ridegym.semi_active_resolve(to_json(dict(settings)))
    return settings_json, tuple(fields), action_dim


def _spaces(n_obs: int, n_act: int) -> tuple[spaces.Box, spaces.Box]:
    obs = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(n_obs,), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
    return obs, act


def _no_render(render_mode: str | None) -> None:
    if render_mode is not None:
        raise _ridegym.InvalidSettingError(f"render_mode {render_mode!r}: no render modes")


class SemiActiveEnv(NativeEnv):
    """One SemiActive-v0 env (see the module docs). Keyword arguments are settings;
    ``reset(options=...)`` overrides them for one episode.

    ``render_mode="rgb_array"``: `render()` returns SpeedBumps' ``(render_height,
    render_width, 3)`` uint8 frame of the same vehicle and road (side view, chassis pitch and
    heave, wheels, a strip of speed and vertical acceleration); ``metadata["render_fps"]`` is
    1 / control_period_s. Rendering never changes the trajectory."""

    metadata: dict[str, Any] = {"render_modes": RENDER_MODES, "render_fps": 100.0}

    _native: _ridegym.SemiActiveEnv

    def __init__(
        self,
        render_mode: str | None = None,
        render_width: int | None = None,
        render_height: int | None = None,
        **settings: Any,
    ) -> None:
        self._frame_shape = _render_setup(render_mode, render_width, render_height)
        self.render_mode = render_mode
        settings_json, self.observation_fields, action_dim = _resolve(settings)
        self.observation_space, self.action_space = _spaces(
            len(self.observation_fields), action_dim
        )
        self._native = _ridegym.SemiActiveEnv(settings_json, random_seed())
        if render_mode is not None:
            self._native.record_scene_history(RENDER_HISTORY_S)
        self.metadata = {
            **type(self).metadata,
            "render_fps": _render_fps(json.loads(settings_json)),
        }
        self._obs = np.zeros(self._native.obs_dim, dtype=np.float32)
        self._action = np.zeros(action_dim, dtype=np.float32)

    def update_settings(self, **settings: Any) -> None:
        """Changes the env's own settings from the next reset."""
        self._native.update_settings_json(to_json(settings))

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float32)
        if a.size != self._action.size:
            raise _ridegym.InvalidActionError(
                f"action must hold {self._action.size} values, got shape {a.shape}"
            )
        np.copyto(self._action, a.reshape(-1))
        reward, terminated, truncated = self._native.step(self._action, self._obs)
        info = self._step_info()
        if terminated or truncated:
            info.update(self._native.episode_info() or {})
        return self._obs.copy(), float(reward), bool(terminated), bool(truncated), info


make_env = EnvMaker(SemiActiveEnv)
"""``gymnasium.make``'s entry point: a :class:`SemiActiveEnv` under ridegym's checker."""


class SemiActiveVectorEnv(VectorEnv):
    """``num_envs`` SemiActive-v0 envs stepped in Rust (GIL released), gymnasium's NEXT_STEP
    autoreset; sub-env i seeded ``seed + i``. Keyword settings apply to every sub-env."""

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        num_threads: int = 0,
        seed: int | None = None,
        copy: bool = True,
        render_mode: str | None = None,
        **settings: Any,
    ) -> None:
        _no_render(render_mode)
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise _ridegym.InvalidSettingError(f"num_envs must be an int >= 1, got {num_envs!r}")
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.copy = copy
        settings_json, self.observation_fields, action_dim = _resolve(settings)
        seed = check_seed(seed)
        self._native = _ridegym.SemiActiveVecEnv(
            [settings_json] * self.num_envs,
            random_seed() if seed is None else seed,
            num_threads,
        )
        self.single_observation_space, self.single_action_space = _spaces(
            len(self.observation_fields), action_dim
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        n = self.num_envs
        self._obs = np.zeros((n, self._native.obs_dim), dtype=np.float32)
        self._rewards = np.zeros(n, dtype=np.float32)
        self._terminated = np.zeros(n, dtype=np.bool_)
        self._truncated = np.zeros(n, dtype=np.bool_)
        self._actions = np.zeros((n, action_dim), dtype=np.float32)

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seed = vector_seed(seed)
        super().reset(seed=seed)
        options_json = to_json(dict(options)) if options else None
        self._native.reset(self._obs, seed, options_json)
        return (self._obs.copy() if self.copy else self._obs), {}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = np.asarray(actions, dtype=np.float32)
        if a.size != self._actions.size:
            raise _ridegym.InvalidActionError(
                f"actions must have shape {self._actions.shape}, got {a.shape}"
            )
        np.copyto(self._actions, a.reshape(self._actions.shape))
        self._native.step(
            self._actions, self._obs, self._rewards, self._terminated, self._truncated
        )
        info: dict[str, Any] = {}
        if self._terminated.any() or self._truncated.any():
            info = _vector_info(self.num_envs, self._native.episode_infos())
        return vector_step_result(self, info)


def make_vector_env(num_envs: int = 1, **kwargs: Any) -> SemiActiveVectorEnv:
    """``gymnasium.make_vec``'s vector entry point."""
    kwargs.pop("max_episode_steps", None)
    return SemiActiveVectorEnv(num_envs, **kwargs)


class DampingBaseline:
    """A classical damping policy for SemiActive-v0, in Rust, with SB3's ``predict``.

    ``kind``: ``"passive"`` (params c_f, c_r in N s/m), ``"skyhook-on-off"`` (none),
    ``"skyhook"`` (c_sky front, rear), ``"groundhook"`` (c_gnd front, rear), ``"hybrid"``
    (gain front, rear, alpha), ``"lqr"`` (the clipped-optimal LQR with its Kalman observer:
    force_n, travel_m, tyre_deflection_m, the largest acceptable damper force, suspension
    travel and tyre deflection of its cost); ``settings``: those of the envs it drives (for
    the damper ranges and the action layout). The LQR keeps an estimate per row: pass
    ``episode_start`` (one bool per row, as SB3 does) to ``predict`` at a reset."""

    def __init__(self, kind: str, params: tuple[float, ...] = (), **settings: Any) -> None:
        settings_json, fields, self._action_dim = _resolve(settings)
        self._native = _ridegym.DampingBaseline(kind, [float(p) for p in params], settings_json)
        self._obs_dim = len(fields)

    @property
    def name(self) -> str:
        """The policy's name."""
        return str(self._native.name)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """Actions for one observation or a batch (N, obs_dim), as SB3's ``predict``; rows
        whose ``episode_start`` is true start a new episode first."""
        obs = np.ascontiguousarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if episode_start is not None:
            starts = np.atleast_1d(np.asarray(episode_start, dtype=bool))
            self._native.reset_rows([int(i) for i in np.flatnonzero(starts)])
        out = np.zeros((batch.shape[0], self._action_dim), dtype=np.float32)
        self._native.act(batch, out)
        return (out[0] if single else out), None
