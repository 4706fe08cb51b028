"""A stable-baselines3 ``VecEnv`` straight over the Rust vector env (no DummyVecEnv).

SB3's conventions: ``reset()`` returns the observations only; a finished sub-env is reset in
the same ``step_wait``, its last observation in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` telling a time-limit end; ``infos[i]["episode"]`` carries
``{"r", "l", "t"}`` like SB3's Monitor, so PPO logs episode returns without a wrapper.

The same VecEnv runs over a ``ridegym serve`` server: ``VecEnv.from_remote(address, num_envs,
**settings)`` or ``VecEnv(vector_env=RemoteVectorEnv(...))``; finished sub-envs are then reset
in the same step by the protocol's ``reset_ended`` request.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _SB3VecEnv
except ImportError as e:  # pragma: no cover - exercised only without SB3
    raise ImportError("ridegym.sb3 needs stable-baselines3: pip install stable-baselines3") from e

from . import _ridegym
from .envs import ENV_VERSIONS, STEP_INFO_FIELDS, SpeedBumpsVectorEnv

if TYPE_CHECKING:  # pragma: no cover
    from .remote import RemoteVectorEnv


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


class _RemoteSubEnvView:
    """What ``get_attr``/``env_method`` see of one remote sub-env: its spaces (the server
    does not expose per-env settings)."""

    render_mode = None

    def __init__(self, venv: RemoteVectorEnv) -> None:
        self.observation_space = venv.single_observation_space
        self.action_space = venv.single_action_space


def _remote_episode_infos(num_envs: int, infos: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """gymnasium vector infos (arrays over the sub-envs with ``_key`` masks) as one dict per
    sub-env, Python scalars for scalar values; NaN padding of per-bump rows dropped."""
    out: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, values in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get("_" + key)
        for i in range(num_envs):
            if mask is not None and not mask[i]:
                continue
            v = values[i]
            if isinstance(v, np.ndarray):
                out[i][key] = v[~np.isnan(v)] if v.dtype.kind == "f" else v
            else:
                out[i][key] = v.item()
    return out


def _finish_episodes(v: Any, infos: list[dict[str, Any]], episode_start: float) -> None:
    """SB3's end of episode for the in-process vector env `v` after a step with a done: each
    finished sub-env's info gets its summary, ``terminal_observation``,
    ``TimeLimit.truncated`` and Monitor's ``episode``; then those sub-envs are reset now."""
    native: Any = v._native  # its summaries' values are typed object
    now = time.time()
    for i, summary in native.episode_infos():
        info = infos[i]
        info.update(summary)
        info["terminal_observation"] = v._obs[i].copy()
        info["TimeLimit.truncated"] = bool(v._truncated[i] and not v._terminated[i])
        info["episode"] = {
            "r": float(summary["episode_return"]),
            "l": int(summary["episode_length"]),
            "t": round(now - episode_start, 6),
        }
    native.reset_ended(v._obs)


class VecEnv(_SB3VecEnv):
    """``num_envs`` SpeedBumps envs as one stable-baselines3 VecEnv. Arguments as
    :class:`ridegym.SpeedBumpsVectorEnv`; ``env_id`` picks the version (SpeedBumps-v1 by
    default, ``ridegym/SpeedBumps-v0`` for the first one). Every step's infos carry the raw
    state ``STEP_INFO_FIELDS`` of each sub-env. ``set_attr(name, value)`` of a settings field
    changes the sub-envs' settings from their next episode.

    ``vector_env``: a :class:`ridegym.remote.RemoteVectorEnv` to run over instead of the
    in-process env (give no other arguments but ``seed``, which seeds the first reset); see
    :meth:`from_remote`. Remote sub-envs support ``get_attr`` of their spaces only, and
    ``set_attr`` of a settings field (the server's ``set_settings``, protocol 1.2)."""

    def __init__(
        self,
        num_envs: int | None = None,
        *,
        per_env_settings: list[dict[str, Any] | None] | None = None,
        num_threads: int = 0,
        seed: int | None = None,
        vector_env: RemoteVectorEnv | None = None,
        env_id: str = "ridegym/SpeedBumps-v1",
        **settings: Any,
    ) -> None:
        self._remote = vector_env
        if vector_env is not None:
            if per_env_settings is not None or settings or num_threads:
                raise ValueError(
                    "with vector_env, give settings to the RemoteVectorEnv, not to VecEnv"
                )
            if num_envs is not None and num_envs != vector_env.num_envs:
                raise ValueError(
                    f"num_envs = {num_envs} but vector_env has {vector_env.num_envs} sub-envs"
                )
            num_envs = vector_env.num_envs
            self.venv: Any = vector_env
            self._views: list[Any] = [_RemoteSubEnvView(vector_env)] * num_envs
        else:
            num_envs = 1 if num_envs is None else num_envs
            if env_id not in ENV_VERSIONS:
                raise _ridegym.InvalidSettingError(
                    f"env_id {env_id!r}: one of {', '.join(ENV_VERSIONS)}"
                )
            settings.setdefault("env_version", ENV_VERSIONS[env_id])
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
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        if vector_env is not None and seed is not None:
            self.seed(seed)  # the in-process env takes it at construction; here, first reset
        # Episode return and length, counted here for the remote env (its infos may lack them).
        self._returns = np.zeros(num_envs, dtype=np.float64)
        self._lengths = np.zeros(num_envs, dtype=np.int64)

    @classmethod
    def from_remote(
        cls,
        address: str,
        num_envs: int,
        *,
        timeout_s: float = 30.0,
        seed: int | None = None,
        **kwargs: Any,
    ) -> VecEnv:
        """A VecEnv over ``num_envs`` sub-envs of a ``ridegym serve`` server at ``address``;
        ``timeout_s``, ``env_id``, ``per_env_settings`` and the settings keywords as
        :class:`ridegym.remote.RemoteVectorEnv`."""
        from .remote import RemoteVectorEnv

        return cls(vector_env=RemoteVectorEnv(address, num_envs, timeout_s, **kwargs), seed=seed)

    def reset(self) -> np.ndarray:
        seeds = self._seeds
        seed: list[int | None] | None = None
        if seeds[0] is not None:
            seed = seeds  # SB3's seed() gives [s, s+1, ...], which the native seeding matches
        options: list[dict[str, Any] | None] | None = None
        if any(self._options):
            options = [o or None for o in self._options]
        if self._remote is not None:
            obs, _ = self._remote.reset(
                seed=self._remote_seed(seed), options=self._remote_options(options)
            )
            self._returns[:] = 0.0
            self._lengths[:] = 0
        else:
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

    @staticmethod
    def _remote_seed(seeds: list[int | None] | None) -> int | None:
        # The server seeds sub-env i with seed + i, as the native env does.
        if seeds is None:
            return None
        first = seeds[0]
        if first is None or list(seeds) != [first + i for i in range(len(seeds))]:
            raise _ridegym.InvalidSettingError("a list of seeds must be [s, s+1, ..., s+N-1]")
        return int(first)

    @staticmethod
    def _remote_options(options: list[dict[str, Any] | None] | None) -> list[dict[str, Any]] | None:
        # An empty map keeps that sub-env's settings.
        return None if options is None else [dict(o or {}) for o in options]

    def _remote_step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        r = self._remote
        assert r is not None
        actions = self._actions.reshape(self.num_envs, 1)
        obs, rewards, terminated, truncated, vinfos = r.step(actions)
        dones = terminated | truncated
        self._returns += rewards
        self._lengths += 1
        # Every step carries the per-step infos (protocol 1.3), as in process.
        infos = _remote_episode_infos(self.num_envs, vinfos)
        if not dones.any():
            return obs, rewards, dones, infos
        now = time.time()
        for i in np.flatnonzero(dones):
            info = infos[i]
            ret = info.get("episode_return", float(self._returns[i]))
            length = info.get("episode_length", int(self._lengths[i]))
            info["terminal_observation"] = obs[i].copy()
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            info["episode"] = {
                "r": float(ret),
                "l": int(length),
                "t": round(now - self._episode_start, 6),
            }
            self._returns[i] = 0.0
            self._lengths[i] = 0
        obs, _ = r.reset_ended()
        return obs, rewards, dones, infos

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._remote is not None:
            return self._remote_step_wait()
        v = self.venv
        native = v._native
        native.step(self._actions, v._obs, v._rewards, v._terminated, v._truncated)
        dones = v._terminated | v._truncated
        native.step_infos(v._step_infos)
        infos: list[dict[str, Any]] = [
            dict(zip(STEP_INFO_FIELDS, row, strict=False)) for row in v._step_infos.tolist()
        ]
        if dones.any():
            _finish_episodes(v, infos, self._episode_start)
        return v._obs.copy(), v._rewards.copy(), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices: Any) -> Iterable[int]:
        return self._get_indices(indices)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self._views[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._indices(indices):
            if self._remote is not None:
                self._remote.set_settings(i, **{attr_name: value})
            else:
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


class SemiActiveVecEnv(_SB3VecEnv):
    """``num_envs`` SemiActive-v0 envs as one stable-baselines3 VecEnv, over
    :class:`ridegym.SemiActiveVectorEnv` (in process). SB3's conventions as :class:`VecEnv`:
    a finished sub-env is reset in the same ``step_wait``, with ``terminal_observation``,
    ``TimeLimit.truncated`` and ``episode`` in its infos."""

    def __init__(
        self, num_envs: int = 1, *, num_threads: int = 0, seed: int | None = None, **settings: Any
    ) -> None:
        from .semi_active import SemiActiveVectorEnv

        self.venv = SemiActiveVectorEnv(
            num_envs, num_threads=num_threads, seed=seed, copy=False, **settings
        )
        self._actions = np.zeros(self.venv._actions.shape, dtype=np.float32)
        self._episode_start = time.time()
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )

    def reset(self) -> np.ndarray:
        seeds = self._seeds
        obs, _ = self.venv.reset(seed=seeds if seeds[0] is not None else None)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float32)
        if a.size != self._actions.size:
            raise _ridegym.InvalidActionError(
                f"actions must have shape {self._actions.shape}, got {a.shape}"
            )
        np.copyto(self._actions, a.reshape(self._actions.shape))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        v = self.venv
        native: Any = v._native  # its summaries' values are typed object
        native.step(self._actions, v._obs, v._rewards, v._terminated, v._truncated)
        dones = v._terminated | v._truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            _finish_episodes(v, infos, self._episode_start)
        return v._obs.copy(), v._rewards.copy(), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        spaces = {
            "observation_space": self.venv.single_observation_space,
            "action_space": self.venv.single_action_space,
            "render_mode": None,
        }
        if attr_name not in spaces:
            raise AttributeError(f"SemiActiveVecEnv sub-envs have no attribute {attr_name!r}")
        return [spaces[attr_name] for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError("SemiActiveVecEnv: give settings at construction")

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        raise AttributeError(f"SemiActiveVecEnv sub-envs have no method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
