"""The Rust baseline speed policies of ridegym, usable wherever a stable-baselines3 model's
``predict`` would be.

- :class:`ConstantSpeed`: the paper's method A ("no controller"): action 0, i.e. hold the cruise
  torque of the initial speed.
- :class:`PID`: a PID speed controller tracking a reference speed (default: the initial speed),
  SIMC-tuned on a speed plant identified by a step test on the real env.
- :class:`LQR`: the paper's optimal controller (section 2.2), rescheduled every control step on
  the slope of the bump ahead, with the threshold rule.

Each object keeps one policy state per sub-env (row of the observation batch). A state is reset
when ``episode_start[i]`` is true, when ``reset(i)`` is called, or when settings are set.
Policies use the episode settings to know the bump width, the vehicle (tyre radius, wheelbase,
suspension) and the control period: pass the env's settings with :meth:`set_settings` (or
``settings=`` at construction) when they differ from the defaults.

Example::

    env = gymnasium.make("ridegym/SpeedBumps-v0")
    policy = ridegym.baselines.LQR()
    obs, _ = env.reset(seed=0)
    policy.reset()
    done = False
    while not done:
        action, _ = policy.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._ridegym import OBS_DIM, BaselinePolicy
from ._settings import resolve

__all__ = ["LQR", "PID", "ConstantSpeed"]


def _profile(reference_speed_m_per_s: float | None) -> Any:
    return (
        "initial"
        if reference_speed_m_per_s is None
        else {"constant": float(reference_speed_m_per_s)}
    )


class _Baseline:
    """Common machinery: SB3-style ``predict`` on single or batched observations."""

    def __init__(self, kind: str, config: Mapping[str, Any] | None, settings: Any) -> None:
        self._native = BaselinePolicy(kind, json.dumps(config) if config is not None else None)
        if settings is not None:
            self.set_settings(settings)

    @property
    def name(self) -> str:
        """The policy's name (constant, pid, lqr)."""
        return self._native.name()

    def set_settings(self, settings: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> None:
        """Episode settings (a dict for every sub-env, or a list with one per sub-env), as given
        to the env; resets every policy state."""
        if isinstance(settings, Mapping):
            payload: Any = resolve(dict(settings))
        else:
            payload = [resolve(dict(s)) for s in settings]
        self._native.set_settings(json.dumps(payload))

    def reset(self, index: int | None = None) -> None:
        """Resets the state of sub-env ``index`` (all if None) for a new episode."""
        self._native.reset(index)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """Actions for ``observation`` (shape ``(OBS_DIM,)`` or ``(n, OBS_DIM)``), as
        stable-baselines3's ``predict``: returns ``(actions, None)`` with actions of shape
        ``(1,)`` or ``(n, 1)``, float32 in [-1, 1]. ``state`` and ``deterministic`` are
        accepted for compatibility (the baselines are deterministic and keep their own state)."""
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = np.ascontiguousarray(obs.reshape(1, -1) if single else obs)
        if batch.ndim != 2 or batch.shape[1] != OBS_DIM:
            raise ValueError(
                f"observation must have shape ({OBS_DIM},) or (n, {OBS_DIM}), got {obs.shape}"
            )
        starts = None
        if episode_start is not None:
            starts = np.ascontiguousarray(np.asarray(episode_start, dtype=bool).reshape(-1))
        actions = self._native.predict_batch(batch, starts)
        return (actions.reshape(1) if single else actions.reshape(-1, 1)), None


class ConstantSpeed(_Baseline):
    """The paper's method A: action 0 (hold the cruise torque of the initial speed)."""

    def __init__(self, settings: Any = None) -> None:
        super().__init__("constant", None, settings)


class PID(_Baseline):
    """PID speed controller, SIMC-tuned (``closed_loop_tau_s``, default 0.5 s) on the speed
    plant identified by a step test on the env; tracks ``reference_speed_m_per_s`` (default:
    the episode's initial speed)."""

    def __init__(
        self,
        reference_speed_m_per_s: float | None = None,
        closed_loop_tau_s: float = 0.5,
        settings: Any = None,
    ) -> None:
        config = {
            "profile": _profile(reference_speed_m_per_s),
            "closed_loop_tau_s": float(closed_loop_tau_s),
            "plant": None,
        }
        super().__init__("pid", config, settings)


class LQR(_Baseline):
    """The paper's LQR optimal speed controller. ``weights`` (dict q_v, q_z, q_vz, r) and
    ``threshold_m`` default to Bryson's rule and the ISO 2631 comfort threshold of the
    episode's vehicle (see the Rust docs of ``ridegym_baselines::lqr``)."""

    def __init__(
        self,
        reference_speed_m_per_s: float | None = None,
        weights: Mapping[str, float] | None = None,
        threshold_m: float | None = None,
        settings: Any = None,
    ) -> None:
        config = {
            "profile": _profile(reference_speed_m_per_s),
            "weights": dict(weights) if weights is not None else None,
            "threshold_m": threshold_m,
            "model": None,
        }
        super().__init__("lqr", config, settings)
