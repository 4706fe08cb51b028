"""The methods of the comparison as policies with stable-baselines3's ``predict``, and the one
rollout engine that runs any of them on a list of held-out episodes, all episodes at once in
one Rust vector env (``gymnasium.make_vec``: sub-envs stepped in Rust, GIL released).

Env versions: PID, LQR, the constant-speed runs, the preview controller and the oracle act on
``ridegym/SpeedBumps-v0`` observations (PID and LQR are the Rust baselines as they are; the
preview controller and the oracle read v0's raw fields by name). The physics and the episode
settings are identical in v0 and v1, so their mean peaks and traverse times are directly
comparable with a learned v1 policy's. The oracle commands accelerations within
``PLANNING_ACCEL_LIMITS`` = v0's [-4, +2] m/s^2, the authority of PID and LQR too: it
contains v1's [-2, +2], so the oracle is a lower bound for every method compared. The
preview controller plans with v1's [-2, +2] (see :mod:`ridegym.rl.preview`).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol, cast

import gymnasium as gym
import numpy as np

from .._settings import resolve
from ..envs import OBSERVATION_FIELDS, SpeedBumpsVectorEnv
from .episodes import Episode
from .policy import EnvVersionMismatch

__all__ = [
    "PLANNING_ACCEL_LIMITS",
    "V0_ENV_ID",
    "EnvVersionMismatch",
    "EpisodeResult",
    "OpenLoopPolicy",
    "Policy",
    "Road",
    "SpeedPlanPolicy",
    "default_env_id",
    "load_learned",
    "rollout",
]

V0_ENV_ID = "ridegym/SpeedBumps-v0"
#: Commanded-acceleration limits (m/s^2) of the planners (the oracle; the preview controller
#: overrides them with v1's): v0's.
PLANNING_ACCEL_LIMITS = (-4.0, 2.0)

_V0 = {name: i for i, name in enumerate(OBSERVATION_FIELDS)}

# Settings of a sub-env whose held-out episode has ended: the vector env autoresets it, and it
# should cost nothing until the slowest episode ends (one physics step per control step).
_IDLE_SETTINGS = {
    "n_bumps": 1,
    "first_bump_x_m": 3.0,
    "run_out_m": 0.0,
    "physics_step_s": 0.01,
    "control_period_s": 0.01,
    "time_limit_s": 1.0,
    # RK4: its region admits the 10 ms idle step, Heun's does not (refused at reset).
    "integrator": "rk4",
}


def default_env_id() -> str:
    """The default env id of learned policies: ``ridegym.rl.DEFAULT_ENV_ID`` when
    ``ridegym.rl`` defines it, else v1 if registered, else v0."""
    configured = getattr(importlib.import_module("ridegym.rl"), "DEFAULT_ENV_ID", None)
    if configured is not None:
        return str(configured)
    import ridegym  # noqa: F401  (registers the ids)

    return "ridegym/SpeedBumps-v1" if "ridegym/SpeedBumps-v1" in gym.registry else V0_ENV_ID


class Policy(Protocol):
    """What the rollout needs: SB3's ``predict`` on a batch of observations."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


@dataclass
class EpisodeResult:
    """One method on one held-out episode: the episode-end summary of the env and, if asked,
    the per-control-step trace (time s, front-axle position m, speed m/s, commanded
    acceleration m/s^2)."""

    episode: str
    method: str
    finished: bool
    mean_peak: float
    traverse_time: float
    peaks: list[float]
    mean_displacement_peak: float
    wk_rms: float
    vdv: float
    episode_time: float
    final_speed: float
    env_id: str
    settings: dict[str, Any] = field(default_factory=dict)
    trace: dict[str, list[float]] | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Road:
    """The bump geometry of one episode's settings (front-axle coordinates, m)."""

    starts: np.ndarray
    width: float
    height: float
    wheelbase: float
    horizon: float
    end: float

    @classmethod
    def of(cls, settings: Mapping[str, Any], wheelbase: float) -> Road:
        s = resolve(dict(settings))
        n = int(s["n_bumps"])
        starts = s["first_bump_x_m"] + s["bump_spacing_m"] * np.arange(n, dtype=float)
        end = float(starts[-1] + s["bump_width_m"] + s["run_out_m"] + wheelbase)
        return cls(
            starts,
            float(s["bump_width_m"]),
            float(s["bump_height_m"]),
            wheelbase,
            float(s["preview_horizon_m"]),
            end,
        )

    @property
    def rear_impacts(self) -> np.ndarray:
        """Front-axle positions at which the rear axle reaches each bump's start (m)."""
        return self.starts + self.wheelbase


#: Wheelbase of the paper's vehicle (m): env-core/data/paper-vehicle.toml (front axle 2.333 m
#: ahead of the CG, wheelbase 4.1 m). v0 does not observe the rear axle.
PAPER_WHEELBASE_M = 4.1


def wheelbase_of(settings: Mapping[str, Any]) -> float:
    """Front-to-rear axle distance (m) of the episode's vehicle (the paper's; other vehicles
    are refused, since the planners would plan the rear impacts at the wrong place)."""
    if settings.get("vehicle_toml") or settings.get("vehicle"):
        raise ValueError(
            "the preview controller and the oracle know only the paper vehicle's wheelbase "
            "(4.1 m); "
            "episodes with 'vehicle_toml' or 'vehicle' overrides are not supported"
        )
    return PAPER_WHEELBASE_M


class PositionEstimator:
    """The front-axle position (m) of each sub-env from v0 observations: speed integrated
    over the control step (trapezoid), re-anchored exactly on the observed distance to the
    next bump's start whenever a bump is in view, and held on the bump (distance 0) between
    its start and its end."""

    def __init__(self, roads: Sequence[Road], dt: Sequence[float]) -> None:
        self.roads = list(roads)
        self.dt = np.asarray(dt, dtype=float)
        n = len(self.roads)
        self.x = np.zeros(n)
        self.v_prev = np.full(n, np.nan)

    def reset(self, index: int | None = None) -> None:
        idx = range(len(self.roads)) if index is None else [index]
        for i in idx:
            self.x[i] = 0.0
            self.v_prev[i] = np.nan

    def update(self, obs: np.ndarray) -> np.ndarray:
        return self.update_from(
            obs[:, _V0["speed_m_per_s"]].astype(float),
            obs[:, _V0["next_bump_distance_m"]].astype(float),
        )

    def update_from(self, v: np.ndarray, d: np.ndarray) -> np.ndarray:
        """One control step: speeds ``v`` (m/s) and distances ``d`` (m) from the front axle
        to the next bump's start (the horizon when none is in view), one per sub-env."""
        for i, road in enumerate(self.roads):
            if np.isfinite(self.v_prev[i]):
                self.x[i] += 0.5 * (self.v_prev[i] + v[i]) * self.dt[i]
            self.v_prev[i] = v[i]
            if d[i] < road.horizon - 1e-4:
                if d[i] > 0.0:
                    cand = road.starts - d[i]
                    self.x[i] = float(cand[np.argmin(np.abs(cand - self.x[i]))])
                else:
                    # On a bump: between the start and the end of the nearest one.
                    j = int(np.argmin(np.abs(road.starts + 0.5 * road.width - self.x[i])))
                    self.x[i] = float(
                        np.clip(self.x[i], road.starts[j], road.starts[j] + road.width)
                    )
        return self.x.copy()


class _V0Planner:
    """Shared machinery of the Python planning policies on v0: per-sub-env settings, road,
    position estimate, and the map from a commanded acceleration (m/s^2) to v0's action."""

    accel_limits = PLANNING_ACCEL_LIMITS

    def __init__(self) -> None:
        self.settings: list[dict[str, Any]] = []
        self.roads: list[Road] = []
        self.pos: PositionEstimator | None = None

    def set_settings(self, settings: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> None:
        items = [settings] if isinstance(settings, Mapping) else list(settings)
        self.settings = [resolve(dict(s)) for s in items]
        self.roads = [Road.of(s, wheelbase_of(s)) for s in self.settings]
        self.pos = PositionEstimator(self.roads, [s["control_period_s"] for s in self.settings])
        self.on_settings()

    def on_settings(self) -> None:
        """Hook for subclasses (per-sub-env plans)."""

    def reset(self, index: int | None = None) -> None:
        if self.pos is not None:
            self.pos.reset(index)

    def _action_of_accel(self, a: np.ndarray) -> np.ndarray:
        lo, hi = self.accel_limits
        a = np.clip(a, lo, hi)
        brake = np.array([s["a_brake_max_m_per_s2"] for s in self.settings])
        drive = np.array([s["a_drive_max_m_per_s2"] for s in self.settings])
        return np.clip(np.where(a >= 0.0, a / drive, a / brake), -1.0, 1.0).astype(np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if self.pos is None or batch.shape[0] != len(self.roads):
            raise ValueError(
                f"{type(self).__name__}: call set_settings with one settings dict per sub-env first"
            )
        if episode_start is not None:
            for i in np.nonzero(np.asarray(episode_start).reshape(-1))[0]:
                self.reset(int(i))
        act = self.actions(batch)
        return (act.reshape(1) if single else act.reshape(-1, 1)), None

    def speed_and_distance(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Speed (m/s) and front-axle distance to the next bump (m) from a v0 batch."""
        return (
            obs[:, _V0["speed_m_per_s"]].astype(float),
            obs[:, _V0["next_bump_distance_m"]].astype(float),
        )

    def actions(self, obs: np.ndarray) -> np.ndarray:
        """The actions (n,) of a batch of observations: one control step of every sub-env."""
        v, d = self.speed_and_distance(obs)
        x = self.pos.update_from(v, d)  # type: ignore[union-attr]
        return self._action_of_accel(self.accel(x, v))

    def accel(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class SpeedPlanPolicy(_V0Planner):
    """Tracks a speed plan over road position: ``plan(i, x) -> v_des`` (m/s) for sub-env i at
    front-axle position x (m). Dead-beat law: the acceleration that reaches the plan's speed
    at the position one control step ahead, clipped to the planning limits."""

    def __init__(self, plan: Callable[[int, float], float]) -> None:
        super().__init__()
        self.plan = plan

    def accel(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        dt = self.pos.dt  # type: ignore[union-attr]
        target = np.array([self.plan(i, x[i] + v[i] * dt[i]) for i in range(len(x))])
        return (target - v) / dt


class OpenLoopPolicy:
    """Replays fixed per-control-step commanded accelerations (m/s^2), one sequence per
    sub-env, ignoring observations: the oracle's profile as an open-loop policy on v0."""

    def __init__(self, accels: Sequence[Sequence[float] | np.ndarray]) -> None:
        self.accels = [np.asarray(a, dtype=float) for a in accels]
        self.k = np.zeros(len(self.accels), dtype=int)
        self.settings: list[dict[str, Any]] = []

    def set_settings(self, settings: Sequence[Mapping[str, Any]]) -> None:
        self.settings = [resolve(dict(s)) for s in settings]

    def reset(self, index: int | None = None) -> None:
        if index is None:
            self.k[:] = 0
        else:
            self.k[index] = 0

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        n = len(self.accels)
        out = np.zeros((n, 1), dtype=np.float32)
        for i in range(n):
            seq = self.accels[i]
            a = seq[self.k[i]] if self.k[i] < seq.size else 0.0
            self.k[i] += 1
            s = self.settings[i]
            out[i, 0] = np.clip(
                a / s["a_drive_max_m_per_s2"] if a >= 0 else a / s["a_brake_max_m_per_s2"],
                -1.0,
                1.0,
            )
        return out, None


def _info_value(info: Mapping[str, Any], key: str, i: int, default: Any = None) -> Any:
    if key not in info or ("_" + key in info and not info["_" + key][i]):
        return default
    v = info[key][i]
    return v.item() if isinstance(v, np.generic) else v


def rollout(
    policy: Policy,
    episodes: Sequence[Episode],
    *,
    method: str,
    env_id: str = V0_ENV_ID,
    settings_overrides: Sequence[Mapping[str, Any]] | None = None,
    trace: bool = False,
    num_threads: int = 0,
) -> list[EpisodeResult]:
    """Runs ``policy`` deterministically on every episode at once (one sub-env each) and
    returns their episode-end summaries. ``settings_overrides[i]`` replaces some of episode
    i's settings (the constant-speed sweep's cruise speed). Policies with ``set_settings`` /
    ``reset`` (the baselines, the planners) get each sub-env's settings first."""
    n = len(episodes)
    if n == 0:
        return []
    per_env = [dict(e.settings) for e in episodes]
    if settings_overrides is not None:
        per_env = [{**s, **dict(o)} for s, o in zip(per_env, settings_overrides, strict=True)]
    venv = gym.make_vec(
        env_id,
        num_envs=n,
        vectorization_mode="vector_entry_point",
        per_env_settings=per_env,
        num_threads=num_threads,
    )
    try:
        native = cast(SpeedBumpsVectorEnv, venv.unwrapped)
        resolved = [native.env_settings(i) for i in range(n)]
        if hasattr(policy, "set_settings"):
            policy.set_settings(resolved)
        if hasattr(policy, "reset"):
            policy.reset()
        # The episodes' settings are fixed values (no randomisation ranges): the seed only
        # fixes the env's RNG state, recorded for the record.
        obs, _ = venv.reset(seed=int(episodes[0].seed))
        for i in range(n):
            # Applied at the autoreset after the episode ends (see _IDLE_SETTINGS).
            native.update_env_settings(i, **_IDLE_SETTINGS)
        results: list[EpisodeResult | None] = [None] * n
        starts = np.ones(n, dtype=bool)
        traces: list[dict[str, list[float]]] | None = (
            [{"t": [], "x": [], "v": [], "a": []} for _ in range(n)] if trace else None
        )
        v0_obs = obs.shape[1] == len(OBSERVATION_FIELDS)
        est = PositionEstimator(
            [Road.of(s, wheelbase_of(s)) for s in resolved],
            [s["control_period_s"] for s in resolved],
        )
        # Position and speed at each decision: v1 infos carry them; on v0 they are estimated
        # from the observation (see PositionEstimator).
        x_now = np.zeros(n)
        v_now = np.array([s["initial_speed_kmh"] / 3.6 for s in resolved])
        step = 0
        while any(r is None for r in results):
            if v0_obs:
                x_now = est.update(obs)
                v_now = obs[:, _V0["speed_m_per_s"]].astype(float)
            actions, _ = policy.predict(obs, None, starts, deterministic=True)
            actions = np.asarray(actions, dtype=np.float32).reshape(n, -1)
            if traces is not None:
                for i in range(n):
                    if results[i] is None:
                        s = resolved[i]
                        a = float(np.clip(actions[i, 0], -1.0, 1.0))
                        traces[i]["t"].append(step * s["control_period_s"])
                        traces[i]["x"].append(float(x_now[i]))
                        traces[i]["v"].append(float(v_now[i]))
                        traces[i]["a"].append(
                            a * (s["a_drive_max_m_per_s2"] if a >= 0 else s["a_brake_max_m_per_s2"])
                        )
            obs, _r, term, trunc, info = venv.step(actions)
            if not v0_obs and "front_axle_x_m" in info:
                x_now = np.asarray(info["front_axle_x_m"], dtype=float)
                v_now = np.asarray(info["speed_m_per_s"], dtype=float)
            starts = np.zeros(n, dtype=bool)
            step += 1
            for i in map(int, np.nonzero(term | trunc)[0]):
                if results[i] is not None:
                    continue
                tt = _info_value(info, "traverse_time_s", i)
                finished = (
                    bool(term[i])
                    and tt is not None
                    and np.isfinite(tt)
                    and not _info_value(info, "error", i, False)
                )
                results[i] = EpisodeResult(
                    episode=episodes[i].name,
                    method=method,
                    finished=finished,
                    mean_peak=float(_info_value(info, "mean_bump_accel_peak_m_per_s2", i)),
                    traverse_time=float(tt) if finished else math.nan,
                    peaks=[
                        float(p)
                        for p in np.asarray(
                            _info_value(info, "bump_accel_peaks_m_per_s2", i, []), dtype=float
                        )
                    ],
                    mean_displacement_peak=float(
                        _info_value(info, "mean_bump_displacement_peak_m", i)
                    ),
                    wk_rms=float(_info_value(info, "weighted_rms_m_per_s2", i)),
                    vdv=float(_info_value(info, "vdv_m_per_s1_75", i)),
                    episode_time=float(_info_value(info, "episode_time_s", i)),
                    final_speed=float(_info_value(info, "final_speed_m_per_s", i)),
                    env_id=env_id,
                    settings=dict(
                        episodes[i].settings,
                        **(dict(settings_overrides[i]) if settings_overrides else {}),
                    ),
                    trace=traces[i] if traces is not None else None,
                )
        return [r for r in results if r is not None]
    finally:
        venv.close()


# --- learned policies -----------------------------------------------------------------------


def load_learned(path: str | Path, *, expected_env_id: str | None = None) -> Any:
    """A learned policy from a run directory, an SB3 zip or an MLP document
    (:func:`ridegym.rl.policy.load`). Refuses (``EnvVersionMismatch``) a model trained for
    another env id than ``expected_env_id``, naming the way out."""
    from .policy import load

    pol = load(path, env_id=None)
    if expected_env_id is not None and pol.env_id != expected_env_id:
        raise EnvVersionMismatch(
            f"{path}: this model was trained for {pol.env_id!r}, but the comparison runs "
            f"learned policies on {expected_env_id!r}; "
            f"retrain it on {expected_env_id!r} (ridegym-rl train) or pass --env-id {pol.env_id}"
        )
    return pol


# --- the constant-speed curve ----------------------------------------------------------------

#: Cruise speeds of the constant-speed sweep, as fractions of each episode's initial speed.
CURVE_SPEED_RATIOS = (0.55, 0.65, 0.75, 0.85, 0.95, 1.0, 1.1, 1.25)


@dataclass
class Curve:
    """The constant-speed curve of one episode: the paper's method A (action 0: hold the
    cruise torque) at a sweep of cruise speeds, i.e. initial speeds (km/h)."""

    episode: str
    speeds_kmh: list[float]
    times: list[float]
    peaks: list[float]
    results: list[EpisodeResult] = field(default_factory=list, repr=False)

    def covers(self, t: float) -> bool:
        ok = [x for x in self.times if np.isfinite(x)]
        return bool(ok) and min(ok) <= t <= max(ok)

    def as_dict(self) -> dict[str, Any]:
        return {
            "episode": self.episode,
            "speeds_kmh": self.speeds_kmh,
            "times": self.times,
            "peaks": self.peaks,
        }


def constant_speed_curves(
    episodes: Sequence[Episode],
    *,
    ratios: Sequence[float] = CURVE_SPEED_RATIOS,
    extra_speeds_kmh: Mapping[str, Sequence[float]] | None = None,
    num_threads: int = 0,
) -> list[Curve]:
    """Each episode's constant-speed curve; all runs in one vector env. Speeds clipped to the
    env's allowed [1, 80] km/h."""
    from ..baselines import ConstantSpeed

    jobs: list[tuple[int, float]] = []
    for k, e in enumerate(episodes):
        v0 = float(resolve(dict(e.settings))["initial_speed_kmh"])
        speeds = {round(min(80.0, max(1.0, r * v0)), 3) for r in ratios}
        speeds |= {
            round(min(80.0, max(1.0, float(v))), 3)
            for v in (extra_speeds_kmh or {}).get(e.name, ())
        }
        jobs += [(k, v) for v in sorted(speeds)]
    runs = rollout(
        ConstantSpeed(),
        [episodes[k] for k, _ in jobs],
        method="constant",
        settings_overrides=[{"initial_speed_kmh": v} for _, v in jobs],
        num_threads=num_threads,
    )
    curves = [Curve(e.name, [], [], []) for e in episodes]
    for (k, v), r in zip(jobs, runs, strict=True):
        c = curves[k]
        c.speeds_kmh.append(v)
        c.times.append(r.traverse_time)
        c.peaks.append(r.mean_peak)
        c.results.append(r)
    return curves


def extend_curves(
    curves: list[Curve],
    episodes: Sequence[Episode],
    needed: Mapping[str, Sequence[float]],
    *,
    num_threads: int = 0,
) -> list[Curve]:
    """Widens the curves whose sweep does not cover every traverse time in ``needed[episode]``
    (traverse time is about inversely proportional to speed), up to twice."""
    by_name = {c.episode: c for c in curves}
    for _ in range(2):
        extra: dict[str, list[float]] = {}
        for name, times in needed.items():
            c = by_name[name]
            fin = [(t, v) for t, v in zip(c.times, c.speeds_kmh, strict=True) if np.isfinite(t)]
            if not fin:
                continue
            t_lo, v_hi = min(fin)
            t_hi, v_lo = max(fin)
            for t in times:
                if np.isfinite(t) and t > t_hi:
                    extra.setdefault(name, []).append(v_lo * t_hi / t * 0.93)
                elif np.isfinite(t) and t < t_lo:
                    extra.setdefault(name, []).append(v_hi * t_lo / t * 1.07)
        if not extra:
            break
        eps_extra = [e for e in episodes if e.name in extra]
        # Only the extra speeds: ratios=() so the sweep is not run again.
        new = constant_speed_curves(
            eps_extra, ratios=(), extra_speeds_kmh=extra, num_threads=num_threads
        )
        for c in new:
            old = by_name[c.episode]
            merged = sorted(
                zip(
                    old.speeds_kmh + c.speeds_kmh,
                    old.times + c.times,
                    old.peaks + c.peaks,
                    old.results + c.results,
                    strict=True,
                ),
                key=lambda z: z[0],
            )
            old.speeds_kmh = [m[0] for m in merged]
            old.times = [m[1] for m in merged]
            old.peaks = [m[2] for m in merged]
            old.results = [m[3] for m in merged]
    return curves
