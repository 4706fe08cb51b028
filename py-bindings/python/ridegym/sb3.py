"""A stable-baselines3 ``VecEnv`` straight over the Rust vector env (no DummyVecEnv).

SB3's conventions: ``reset()`` returns the observations only; a finished sub-env is reset in
the same ``step_wait``, its last observation in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` telling a time-limit end; ``infos[i]["episode"]`` carries
``{"r", "l", "t"}`` like SB3's Monitor, so PPO logs episode returns without a wrapper.
"""

from __future__ import annotations

import time
from typing import Any, Iterable, Sequence

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _SB3VecEnv
except ImportError as e:  # pragma: no cover - exercised only without SB3
    raise ImportError("ridegym.sb3 needs stable-baselines3: pip install stable-baselines3") from e

from . import _ridegym
from .envs import SpeedBumpsVectorEnv


class _SubEnvView:
    """What ``get_attr``/``env_method`` see of one sub-env."""

    render_mode = None

    def __init__(self, venv: SpeedBumpsVectorEnv, index: int) -> None:
        self._venv = venv
        self._index = index

    @property
    def settings(self) -> dict[str, Any]:
        return self._venv.env_settings(self._index)

    @property
    def episode_settings(self) -> dict[str, Any]:
        return self._venv.env_episode_settings(self._index)

    @property
    def observation_space(self) -> Any:
        return self._venv.single_observation_space

    @property
    def action_space(self) -> Any:
        return self._venv.single_action_space

    def update_settings(self, **settings: Any) -> None:
        self._venv.update_env_settings(self._index, **settings)


class VecEnv(_SB3VecEnv):
    """``num_envs`` SpeedBumps envs as one stable-baselines3 VecEnv. Arguments as
    :class:`ridegym.SpeedBumpsVectorEnv`. ``set_attr(name, value)`` of a settings field
    changes the sub-envs' settings from their next episode."""

    def __init__(
        self,
        num_envs: int = 1,
        *,
        per_env_settings: list[dict[str, Any] | None] | None = None,
        num_threads: int = 0,
        seed: int | None = None,
        **settings: Any,
    ) -> None:
        self.venv = SpeedBumpsVectorEnv(
            num_envs,
            per_env_settings=per_env_settings,
            num_threads=num_threads,
            seed=seed,
            copy=False,
            **settings,
        )
        self._views = [_SubEnvView(self.venv, i) for i in range(num_envs)]
        self._actions = np.zeros(num_envs, dtype=np.float32)
        self._episode_start = time.time()
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)

    def reset(self) -> np.ndarray:
        seeds = self._seeds
        seed = None
        if seeds[0] is not None:
            seed = seeds  # SB3's seed() gives [s, s+1, ...], which the native seeding matches
        options: list[dict[str, Any] | None] | None = None
        if any(self._options):
            options = [o or None for o in self._options]
        obs, _ = self.venv.reset(seed=seed, options=options)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float32)
        if a.size != self.num_envs:
            raise _ridegym.InvalidActionError(
                f"actions must hold num_envs = {self.num_envs} values, got shape {a.shape}"
            )
        np.copyto(self._actions, a.reshape(self.num_envs))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        v = self.venv
        native = v._native
        native.step(self._actions, v._obs, v._rewards, v._terminated, v._truncated)
        dones = v._terminated | v._truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            now = time.time()
            for i, summary in native.episode_infos():
                info = infos[i]
                info.update(summary)
                info["terminal_observation"] = v._obs[i].copy()
                info["TimeLimit.truncated"] = bool(v._truncated[i] and not v._terminated[i])
                info["episode"] = {
                    "r": float(summary["episode_return"]),
                    "l": int(summary["episode_length"]),
                    "t": round(now - self._episode_start, 6),
                }
            native.reset_ended(v._obs)
        return v._obs.copy(), v._rewards.copy(), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: Any) -> Iterable[int]:
        return self._get_indices(indices)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self._views[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._indices(indices):
            self.venv.update_env_settings(i, **{attr_name: value})

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        return [
            getattr(self._views[i], method_name)(*method_args, **method_kwargs)
            for i in self._indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
