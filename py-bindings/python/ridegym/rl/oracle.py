"""The oracle: for one evaluation episode and a prescribed traverse time T*, the open-loop
acceleration profile that minimises the mean peak, found by direct optimisation (CMA-ES, the
``cma`` package) on the real simulator, the candidates of every problem simulated side by side
in one Rust vector env.

Resolution (``ORACLE_VERSION`` 5): every candidate is simulated with the episode's
``control_period_s`` set to :data:`CONTROL_PERIOD_S` (20 ms; the physics and its 1 ms step
unchanged), so the tracker follows the plan and the profile is held over 20 ms steps instead of
the policies' 0.1 s. A 0.1 s profile, each command held five 20 ms steps, drives the very same
physics steps (:func:`resample_profile`; a test pins it bit for bit), so the oracle's set of
profiles contains every compared policy's and it is still a lower bound for them; each row
records the period (``control_period_s``) and replays with :meth:`OracleResult.replay_overrides`.

Parametrisation (``ORACLE_VERSION`` 4 and 5, :class:`_Layout`): a speed plan over the front-axle
position, knot speeds (4 per axle impact, 2 in the run-in: 41 for the paper's five bumps)
linear in between, made feasible for the acceleration limits by the forward/backward pass of
time-optimal velocity planning (v dv/dx within ``PLAN_ACCEL_MARGIN`` x v0's [-4, +2] m/s^2,
the run-in's initial speed fixed), then scaled (one factor on the knot speeds, bisected) so
that its traverse time, integral dx / v exactly on the grid, is T*: every candidate is simulated
once, at the target time, with no penalty to learn. A dead-beat tracker turns the plan into
accelerations within v0's [-4, +2] m/s^2: the widest authority of any method compared (v1's is
[-2, +2]), so the oracle bounds them all. The tracker lands a little late (about +0.06 s on
the paper's road); that offset is re-estimated each generation and projected out, and the
remaining spread is caught by an exact penalty, ``P + lambda * max(0, |T - T*| - tol/2)``
(``--time-penalty``); the result is the best candidate with ``|T - T*| <= tol`` (default
0.05 s). The episode is deterministic, so the realised per-step acceleration sequence IS an
open-loop profile: it is what the oracle returns and stores, and replaying it open-loop
(:class:`ridegym.rl.methods.OpenLoopPolicy`) reproduces the episode (a test pins this).

Warm start: the best of the bang-bang "sacrifice" patterns (per bump, the impacts crossed
slowly or as fast as the limits allow, see :func:`_sacrifice_starts`) and the best cached
solution of the same problem under any budget or parametrisation (its plan, also exactly at its
stored projection time ``plan_time_s``, and its realised speed read at the knots), so
successive solves refine; a solve never returns worse than that cached solution's own profile
(replayed open-loop at the solve's period, it is one of its candidates). Budget: each
simulation of the paper's road is about 0.13 s of CPU (at 20 ms as at 0.1 s), so a solve
(popsize x generations simulations) takes minutes; results are cached in ``<out>/oracle.json``
keyed by the episode's settings, T*, the budget, the seed and the control period, and
``ridegym-rl oracle`` computes them. :func:`refine` then searches the open-loop accelerations
themselves, from the best of the solution and the compared methods' own profiles.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._settings import resolve
from . import episodes as episodes_mod
from .episodes import Episode
from .methods import (
    PLANNING_ACCEL_LIMITS,
    OpenLoopPolicy,
    Road,
    SpeedPlanPolicy,
    constant_speed_curves,
    rollout,
    wheelbase_of,
)

__all__ = ["OracleResult", "add_arguments", "refine", "run", "same_settings", "solve"]

#: Penalty slope on a missed traverse time (m/s^2 per s).
TIME_PENALTY = 50.0
#: Default traverse-time tolerance (s): 0.05 s is about 0.1 m/s^2 on the constant-speed curve
#: near 25 km/h (slope ~2 m/s^2 per s), well under 1 % of the mean peak.
TIME_TOLERANCE_S = 0.05
#: Version of the parametrisation and objective, part of the cache key.
ORACLE_VERSION = 5
#: The oracle's control period (s), ``ORACLE_VERSION`` 5: the episode is simulated with this
#: ``control_period_s`` (the physics, its 1 ms step and every other setting unchanged), so the
#: tracker follows the plan five times as often as a 0.1 s policy acts and the open-loop
#: profile is held over 20 ms steps. Any 0.1 s policy's profile is one of these (each value
#: held five steps: the same physics steps, bit for bit), so the oracle stays a lower bound
#: for it. 20 ms, not 10: the same search from the same start went further at 20 ms (14.34
#: against 14.60 after 60-76 generations on the paper's road at 25 km/h; likely, not
#: isolated: the 10 ms dead-beat tracker answers each bump's own deceleration at the limits).
CONTROL_PERIOD_S = 0.02


@dataclass
class OracleResult:
    """The oracle's solution of one (episode, target time) problem."""

    episode: str
    target_time: float
    tolerance: float
    settings: dict[str, Any]
    feasible: bool
    mean_peak: float
    traverse_time: float
    peaks: list[float]
    accels: list[float]
    plan: list[float]
    evaluations: int
    generations: int
    popsize: int
    seed: int
    wall_s: float
    key: str = ""
    history: list[float] = field(default_factory=list)
    start_mean_peak: float = math.nan
    start_traverse_time: float = math.nan
    #: What :func:`refine` started from ("" for a plan solution of :func:`solve`).
    refined_from: str = ""
    #: ``ORACLE_VERSION`` of the solve that made it (rows cached before the field: 3), so
    #: that ``plan`` is read as a decision vector only by the parametrisation that wrote it.
    oracle_version: int = 3
    #: Control period (s) that ``accels`` are held over (0: the episode's own, every row
    #: before ``ORACLE_VERSION`` 5); replay with :meth:`replay_overrides`.
    control_period_s: float = 0.0
    #: The time (s) the plan was projected onto (T* less the tracker's offset then): with
    #: ``plan`` and the control period it reproduces the episode, so a later solve's warm
    #: start begins exactly at this result (NaN before it was stored).
    plan_time_s: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def replay_overrides(self) -> dict[str, Any]:
        """The settings overrides (for :func:`ridegym.rl.methods.rollout`) under which
        ``accels``, replayed open-loop, reproduce this result: the oracle's control period."""
        return {"control_period_s": self.control_period_s} if self.control_period_s > 0 else {}


def control_period_of(settings: Mapping[str, Any], period: float | None) -> float:
    """The control period (s) the oracle simulates episode ``settings`` at for a requested
    ``period`` (None or 0: the episode's own): the nearest whole multiple of its
    ``physics_step_s``, so the env accepts it and the physics steps are the episode's own."""
    s = resolve(dict(settings))
    if not period:
        return float(s["control_period_s"])
    h = float(s["physics_step_s"])
    return max(1, round(float(period) / h)) * h


def resample_profile(accels: Sequence[float], from_s: float, to_s: float) -> np.ndarray:
    """An open-loop profile held over ``from_s`` steps, as the same commands held over the
    finer ``to_s`` steps (each value repeated ``from_s / to_s`` times, which must be whole):
    with the physics step unchanged it drives the same episode."""
    a = np.asarray(accels, dtype=float)
    ratio = from_s / to_s
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-6 * ratio:
        raise ValueError(
            f"resample_profile: from_s={from_s} s is not a whole multiple of to_s={to_s} s"
        )
    return np.repeat(a, n)


def same_settings(stored: dict[str, Any], resolved: dict[str, Any]) -> bool:
    """Whether a cached solution's ``stored`` settings are the episode's ``resolved`` ones.
    Stored settings are re-resolved first: a settings key added since the solution was
    cached (e.g. ``road``, ``obstacles``) takes its default, which reproduces the episode the
    solution was made for, so the solution stays valid (regression: the cache of 2026-12-18
    stopped matching when the road keys were added, and compare silently lost the oracle)."""
    if stored == resolved:
        return True
    try:
        return resolve(dict(stored)) == resolved
    except Exception:  # a key since removed or renamed: not the same episode any more
        return False


#: Spacing (m) of the grid over front-axle position on which a speed plan is made feasible
#: and timed: an eighth of the bumps' 0.4 m width.
PLAN_DX_M = 0.05
#: A knot this far (m) before each axle impact, where braking into it ends at the latest: one
#: control step at 25 km/h (0.7 m), the tracker's resolution.
APPROACH_M = 0.7
#: Fraction of v0's [-4, +2] m/s^2 that the plan may use, leaving the dead-beat tracker some
#: authority for the driveline's speed-dependent drag and the bumps' own decelerations.
PLAN_ACCEL_MARGIN = 0.95
#: Knot speeds as multiples of the initial speed (log-scaled into the box [0, 1]).
SPEED_RATIO_BOX = (0.2, 2.0)


class _Layout:
    """The speed plan of one episode: speeds at knots over the front-axle position x (m),
    linear in between on a ``PLAN_DX_M`` grid, made feasible by the forward/backward pass of
    time-optimal velocity planning (v dv/dx within the planning limits, v(0) the initial
    speed), then scaled so that its traverse time is exactly the target.

    Knots: two in the run-in (free of traverse time: the speed at the first impact is set up
    there), and at each axle impact (front and rear axle at every bump) one ``APPROACH_M``
    before it, one at it and one a bump width after it, one between consecutive impacts,
    and one where the traverse ends (the rear axle leaves the last bump): 4 per impact, so
    41 for the paper's five bumps. Beyond the traverse the plan accelerates (it costs nothing
    and shortens the simulated run-out)."""

    def __init__(self, settings: Mapping[str, Any]) -> None:
        s = resolve(dict(settings))
        r = Road.of(s, wheelbase_of(s))
        self.v_initial = float(s["initial_speed_kmh"]) / 3.6
        both = np.concatenate([r.starts, r.rear_impacts])
        order = np.argsort(both, kind="stable")
        imp = both[order]
        #: Per impact in road order: its bump's index and whether it is the rear axle's.
        self.impact_bump = order % r.starts.size
        self.impact_rear = order >= r.starts.size
        x_start = float(r.starts[0])
        self.x_end = float(r.rear_impacts[-1] + r.width)
        k = [0.3 * x_start, 0.65 * x_start]
        for j, xe in enumerate(imp):
            k += [xe - APPROACH_M, xe, xe + r.width]
            if j + 1 < imp.size:
                k.append(0.5 * (xe + r.width + imp[j + 1] - APPROACH_M))
        if self.x_end > k[-1] + 1e-9:
            k.append(self.x_end)
        self.knots = np.array(k)
        if np.any(np.diff(self.knots) <= 0.0):
            gap = float(np.diff(imp).min())
            raise ValueError(
                f"the oracle's speed plan needs consecutive axle impacts at least "
                f"bump_width_m + {APPROACH_M} m apart, and the first one beyond "
                f"{APPROACH_M / 0.35:.1f} m: bump_spacing_m={s['bump_spacing_m']}, "
                f"bump_width_m={s['bump_width_m']} and first_bump_x_m={s['first_bump_x_m']} "
                f"put them {gap:.2f} m apart (wheelbase {r.wheelbase} m)"
            )
        self.grid = np.arange(0.0, r.end + 2.0, PLAN_DX_M)
        self.i_start = round(x_start / PLAN_DX_M)
        self.i_end = round(self.x_end / PLAN_DX_M)
        lo, hi = PLANNING_ACCEL_LIMITS
        self.decel = abs(lo) * PLAN_ACCEL_MARGIN
        self.accel = hi * PLAN_ACCEL_MARGIN

    @property
    def dim(self) -> int:
        return int(self.knots.size)

    def impact_knots(self, j: int) -> list[int]:
        """Indices of the three knots around impact ``j`` (road order)."""
        return [2 + 4 * j, 3 + 4 * j, 4 + 4 * j]

    def z_of_speeds(self, v_knots: np.ndarray) -> np.ndarray:
        """The decision vector of knot speeds ``v_knots`` (m/s)."""
        lo, hi = np.log(SPEED_RATIO_BOX)
        ratio = np.maximum(np.asarray(v_knots, dtype=float), 1e-3) / self.v_initial
        return np.clip((np.log(ratio) - lo) / (hi - lo), 0.0, 1.0)

    def raw(self, zs: np.ndarray) -> np.ndarray:
        """Knot speeds of each row of ``zs`` interpolated on the grid (m/s), not yet feasible."""
        lo, hi = np.log(SPEED_RATIO_BOX)
        v = self.v_initial * np.exp(lo + np.clip(np.atleast_2d(zs), 0.0, 1.0) * (hi - lo))
        return np.stack([np.interp(self.grid, self.knots, row) for row in v])

    def feasible(self, v_raw: np.ndarray) -> np.ndarray:
        """The highest speeds (m/s) under ``v_raw`` reachable from the initial speed within the
        planning limits: backward pass (braking into every later low speed), then forward
        pass from v(0) (accelerating no harder than allowed, and braking no harder either)."""
        w = np.maximum(v_raw, 0.3) ** 2  # v^2, linear in x under constant acceleration
        up, down = 2.0 * self.accel * PLAN_DX_M, 2.0 * self.decel * PLAN_DX_M
        for i in range(w.shape[1] - 2, -1, -1):
            np.minimum(w[:, i], w[:, i + 1] + down, out=w[:, i])
        w[:, 0] = self.v_initial**2
        for i in range(w.shape[1] - 1):
            np.clip(w[:, i + 1], w[:, i] - down, w[:, i] + up, out=w[:, i + 1])
        # Beyond the traverse: accelerate (free, and it shortens the simulated run-out).
        w[:, self.i_end + 1 :] = w[:, self.i_end, None] + up * np.arange(1, w.shape[1] - self.i_end)
        return np.sqrt(w)

    def traverse_time(self, v: np.ndarray) -> np.ndarray:
        """Planned traverse time (s) of each row: v^2 linear per grid cell (constant
        acceleration) makes each cell's time exactly 2 dx / (v_a + v_b)."""
        a, b = v[:, self.i_start : self.i_end], v[:, self.i_start + 1 : self.i_end + 1]
        return np.asarray((2.0 * PLAN_DX_M / (a + b)).sum(axis=1))

    def project(self, zs: np.ndarray, target: Any) -> tuple[np.ndarray, np.ndarray]:
        """Each row's plan scaled (a common factor on its knot speeds, then the feasibility
        pass) so that its planned traverse time is ``target`` (s): bisection on the log of
        the factor, which the traverse time decreases with; ``target`` is one time or one per
        row. Returns the plans (m/s on the grid) and their planned times (s; above the
        target when the limits forbid it)."""
        v_raw = self.raw(zs)
        target = np.broadcast_to(np.asarray(target, dtype=float), (v_raw.shape[0],))
        lo = np.full(v_raw.shape[0], -2.5)
        hi = np.full(v_raw.shape[0], 2.5)
        for _ in range(24):  # 5 / 2^24: 3e-7 relative in speed
            mid = 0.5 * (lo + hi)
            slow = self.traverse_time(self.feasible(v_raw * np.exp(mid)[:, None])) > target
            lo, hi = np.where(slow, mid, lo), np.where(slow, hi, mid)
        v = self.feasible(v_raw * np.exp(hi)[:, None])
        return v, self.traverse_time(v)


class _GridPolicy(SpeedPlanPolicy):
    """Tracks one speed plan (m/s on its layout's grid) per sub-env."""

    def __init__(self, grids: Sequence[np.ndarray], speeds: Sequence[np.ndarray]) -> None:
        self.grids, self.speeds = list(grids), list(speeds)
        super().__init__(lambda i, x: float(np.interp(x, self.grids[i], self.speeds[i])))


def _evaluate(
    jobs: Sequence[tuple[_Layout, np.ndarray, float]],
    eps: Sequence[Episode],
    *,
    trace: bool = False,
    num_threads: int = 0,
    periods: Sequence[float] | None = None,
) -> tuple[list[Any], np.ndarray]:
    """Simulates each job (layout, decision vector, the time (s) its plan is projected onto)
    on its episode, all side by side, at control periods ``periods`` (s; None: the
    episodes' own); returns the results and the planned times (s)."""
    plans: list[np.ndarray] = [np.empty(0)] * len(jobs)
    planned = np.zeros(len(jobs))
    for layout in {id(j[0]): j[0] for j in jobs}.values():
        idx = [i for i, j in enumerate(jobs) if j[0] is layout]
        v, t = layout.project(np.stack([jobs[i][1] for i in idx]), [jobs[i][2] for i in idx])
        for row, i in enumerate(idx):
            plans[i], planned[i] = v[row], t[row]
    res = rollout(
        _GridPolicy([j[0].grid for j in jobs], plans),
        eps,
        method="oracle",
        settings_overrides=None if periods is None else [{"control_period_s": p} for p in periods],
        trace=trace,
        num_threads=num_threads,
    )
    return res, planned


def _sacrifice_starts(layout: _Layout) -> list[np.ndarray]:
    """Bang-bang warm starts: each axle impact crossed either slowly (its knots at half the
    initial speed, before the time projection scales them) or as fast as the limits allow
    (knots at the top of the box, cut by the feasibility pass). Per bump: front fast and
    rear slow (the rear-axle impact is the larger peak), both slow, or both fast
    ("sacrificed": the single-bump peak is concave in speed, so crossing some bumps fast and
    others slowly beats crossing all at a middle speed). Every subset of up to five bumps
    sacrificed, the others all front-fast or all both-slow (2 x 2^n starts); with more
    bumps, none, every second or every third one sacrificed."""
    n = int(layout.impact_bump.max()) + 1
    slow = float(layout.z_of_speeds(np.array([0.5 * layout.v_initial]))[0])
    if n <= 5:
        subsets = [{b for b in range(n) if m >> b & 1} for m in range(2**n)]
    else:
        subsets = [set(), set(range(0, n, 2)), set(range(0, n, 3))]
    out = []
    for front_slow in (False, True):
        for sacrificed in subsets:
            z = np.ones(layout.dim)
            for j, (b, rear) in enumerate(zip(layout.impact_bump, layout.impact_rear, strict=True)):
                if b not in sacrificed and (rear or front_slow):
                    z[layout.impact_knots(j)] = slow
            out.append(z)
    return out


def _objective(r: Any, target: float, tol: float, penalty: float = TIME_PENALTY) -> float:
    if not r.finished:
        return 1e6
    return r.mean_peak + penalty * max(0.0, abs(r.traverse_time - target) - 0.5 * tol)


#: CMA-ES's default initial step size, in the decision box scaled to [0, 1].
SIGMA0 = 0.08


#: Settings keys added after the cache format (ORACLE_VERSION 3) was fixed. At their
#: defaults they reproduce the episodes cached before them, so they are left out of the key
#: then and old solutions keep their keys (otherwise every solve is redone).
#: ``physics_schedule`` (2026-12-25): its default ``"fixed"`` is the schedule before it, bit
#: for bit.
_KEYS_ADDED_SINCE_V3 = (
    "road",
    "obstacles",
    "road_toml",
    "road_seed",
    "road_length_m",
    "physics_schedule",
)


def _key_settings(s: dict[str, Any]) -> dict[str, Any]:
    from .._settings import default_settings

    d = default_settings("v0")
    return {k: v for k, v in s.items() if not (k in _KEYS_ADDED_SINCE_V3 and v == d.get(k))}


def cache_key(
    episode: Episode,
    target: float,
    generations: int,
    popsize: int,
    seed: int,
    tol: float,
    sigma0: float = SIGMA0,
    time_penalty: float = TIME_PENALTY,
    version: int = ORACLE_VERSION,
    control_period_s: float = 0.0,
) -> str:
    """The cache key of one problem and budget; ``version``: an older parametrisation's, to
    find the solutions it stored; ``control_period_s``: the oracle's (0: the episode's own,
    left out of the key as before version 5)."""
    s = _key_settings(resolve(dict(episode.settings)))
    fields: dict[str, Any] = {
        "v": version,
        "settings": s,
        "target": round(target, 6),
        "g": generations,
        "p": popsize,
        "seed": seed,
        "tol": tol,
    }
    if sigma0 != SIGMA0:  # keys of default-step solves stay as they were
        fields["sigma0"] = sigma0
    if time_penalty != TIME_PENALTY:
        fields["time_penalty"] = time_penalty
    if control_period_s > 0:
        fields["control_period_s"] = round(control_period_s, 9)
    blob = json.dumps(fields, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def solve(
    problems: Sequence[tuple[Episode, float]],
    *,
    generations: int = 20,
    popsize: int = 10,
    seed: int = 0,
    tolerance: float = TIME_TOLERANCE_S,
    sigma0: float = SIGMA0,
    time_penalty: float = TIME_PENALTY,
    cache: Path | None = None,
    num_threads: int = 0,
    log: Any = print,
    control_period_s: float | None = CONTROL_PERIOD_S,
) -> list[OracleResult]:
    """Solves every (episode, target traverse time) problem, CMA-ES instances in lockstep so
    that each generation of all problems is one parallel batch. Cached in ``cache`` (a JSON
    file) when given.

    Every candidate is projected onto the target time before it is simulated
    (:meth:`_Layout.project`); the tracker then lands a little off the plan's time (it
    reaches each planned speed one control step late: about +0.06 s on the paper's road),
    so each problem projects onto the target minus its tracker offset, re-estimated every
    generation (the median over the generation). The penalty only catches the spread.

    ``control_period_s``: the control period (s) the candidates are simulated at (see
    :data:`CONTROL_PERIOD_S`; None: each episode's own, as before version 5)."""
    import cma  # type: ignore[import-untyped]

    log = log or (lambda *_: None)
    cached: dict[str, Any] = (
        json.loads(cache.read_text()) if cache is not None and cache.exists() else {}
    )
    periods = [
        control_period_of(e.settings, control_period_s) if control_period_s else 0.0
        for e, _ in problems
    ]
    keys = [
        cache_key(
            e,
            t,
            generations,
            popsize,
            seed,
            tolerance,
            sigma0,
            time_penalty,
            control_period_s=p,
        )
        for (e, t), p in zip(problems, periods, strict=True)
    ]
    # The period each problem is simulated at (s; the episode's own when not set).
    period = [
        p or control_period_of(e.settings, None)
        for (e, _), p in zip(problems, periods, strict=True)
    ]
    todo = [k for k, key in enumerate(keys) if key not in cached]
    t0 = time.time()
    if todo:
        layouts = {k: _Layout(problems[k][0].settings) for k in todo}
        targets = {k: problems[k][1] for k in todo}
        evals = dict.fromkeys(todo, 0)
        # Per problem: (mean peak, decision vector, result, the time it was projected onto).
        nobest: tuple[float, np.ndarray | None, Any, float] = (math.inf, None, None, math.nan)
        best = dict.fromkeys(todo, nobest)
        offset = dict.fromkeys(todo, 0.0)

        def run(
            jobs: list[tuple[int, np.ndarray]], fixed: Mapping[int, float] | None = None
        ) -> list[tuple[Any, float]]:
            """Simulates (problem, z) jobs at the problems' current offsets (job i at the
            time ``fixed[i]`` instead when given); keeps the best feasible result of each
            problem."""
            fixed = fixed or {}
            aims = [fixed.get(i, targets[k] - offset[k]) for i, (k, _) in enumerate(jobs)]
            res, planned = _evaluate(
                [(layouts[k], z, aim) for (k, z), aim in zip(jobs, aims, strict=True)],
                [problems[k][0] for k, _ in jobs],
                num_threads=num_threads,
                periods=[period[k] for k, _ in jobs],
            )
            for (k, z), r, aim in zip(jobs, res, aims, strict=True):
                evals[k] += 1
                if (
                    r.finished
                    and abs(r.traverse_time - targets[k]) <= tolerance
                    and r.mean_peak < best[k][0]
                ):
                    best[k] = (r.mean_peak, np.asarray(z, dtype=float), r, aim)
            return list(zip(res, planned, strict=True))

        def update_offsets(jobs: list[tuple[int, np.ndarray]], out: list[Any]) -> None:
            for k in todo:
                d = [
                    r.traverse_time - p
                    for (kk, _), (r, p) in zip(jobs, out, strict=True)
                    if kk == k and r.finished and abs(p - (targets[k] - offset[k])) < 1e-3
                ]
                if d:
                    offset[k] = float(np.median(d))

        # Warm starts: the bang-bang sacrifice patterns, and the best cached solution of the
        # same problem under any budget or version (so that solves refine), as knot speeds
        # read off its realised speed over position.
        starts: list[tuple[int, np.ndarray]] = [
            (k, z) for k in todo for z in _sacrifice_starts(layouts[k])
        ]
        priors = {}
        for k in todo:
            e, target = problems[k]
            s = resolve(dict(e.settings))
            prior = [
                OracleResult(**v)
                for v in cached.values()
                if same_settings(v.get("settings", {}), s)
                and abs(v["target_time"] - target) < 1e-6
                and v["feasible"]
                and v["accels"]
            ]
            if prior:
                priors[k] = min(prior, key=lambda o: o.mean_peak)
        fixed: dict[int, float] = {}
        # Per problem: the cached prior's own profile, replayed open-loop at this solve's
        # period (mean peak, accels, result) when it meets the target: the result is never
        # worse than it (an older version's profile, e.g. v4's 0.1 s one, is one of v5's).
        prior_open: dict[int, tuple[float, list[float], Any]] = {}
        if priors:
            pk = list(priors)
            replays = rollout(
                OpenLoopPolicy([priors[k].accels for k in pk]),
                [problems[k][0] for k in pk],
                method="oracle",
                settings_overrides=[priors[k].replay_overrides() for k in pk],
                trace=True,
                num_threads=num_threads,
            )
            for k, rp in zip(pk, replays, strict=True):
                p = priors[k]
                p_dt = p.control_period_s or control_period_of(problems[k][0].settings, None)
                if rp.finished and abs(rp.traverse_time - targets[k]) <= tolerance:
                    try:
                        fine = resample_profile(p.accels, p_dt, period[k])
                    except ValueError:  # finer than this solve's period: not one of its profiles
                        pass
                    else:
                        prior_open[k] = (rp.mean_peak, [float(a) for a in fine], rp)
                if p.oracle_version >= 4 and len(p.plan) == layouts[k].dim:
                    starts.append((k, np.asarray(p.plan, dtype=float)))
                    if (
                        p.oracle_version == ORACLE_VERSION
                        and math.isfinite(p.plan_time_s)
                        and abs(p.control_period_s - period[k]) < 1e-12
                    ):
                        # Exactly as it was solved: the search starts at the prior's value.
                        fixed[len(starts)] = p.plan_time_s
                        starts.append((k, np.asarray(p.plan, dtype=float)))
                if rp.trace:
                    vk = np.interp(layouts[k].knots, rp.trace["x"], rp.trace["v"])
                    starts.append((k, layouts[k].z_of_speeds(vk)))
        out0 = run(starts, fixed)
        update_offsets(starts, out0)
        # CMA-ES's start: the best start by mean peak (the starts land at about the same
        # time, their offset not yet known; those within the tolerance first), evaluated
        # again at the offset in generation 0.
        start: dict[int, np.ndarray] = {}
        start_res: dict[int, Any] = {}
        for k in todo:
            mine = [
                (r.mean_peak, z, r)
                for (kk, z), (r, _) in zip(starts, out0, strict=True)
                if kk == k and r.finished
            ]
            # Those that meet the target time first (a late start's lower peak is the time's).
            ok = [m for m in mine if abs(m[2].traverse_time - targets[k]) <= tolerance]
            if ok or mine:
                _, start[k], start_res[k] = min(ok or mine, key=lambda m: m[0])
            else:
                start[k] = np.full(layouts[k].dim, 0.5)
        ess = {
            k: cma.CMAEvolutionStrategy(
                start[k],
                sigma0,
                {"popsize": popsize, "bounds": [0.0, 1.0], "seed": seed + 1 + k, "verbose": -9},
            )
            for k in todo
        }
        history: dict[int, list[float]] = {k: [] for k in todo}
        for g in range(generations):
            asks = {k: ess[k].ask() for k in todo}
            if g == 0:
                for k in todo:
                    asks[k][0] = start[k].copy()
            flat = [(k, np.asarray(asks[k][i])) for k in todo for i in range(popsize)]
            out = run(flat)
            for k in todo:
                fv = [
                    _objective(r, targets[k], tolerance, time_penalty)
                    for (kk, _), (r, _) in zip(flat, out, strict=True)
                    if kk == k
                ]
                ess[k].tell(asks[k], fv)
                history[k].append(best[k][0])
            update_offsets(flat, out)
            log(
                f"oracle: generation {g + 1}/{generations} ({time.time() - t0:.0f} s): "
                + ", ".join(
                    f"{problems[k][0].name}@{targets[k]:.2f}s {best[k][0]:.3f}" for k in todo
                )
            )
        # The winners' traces: the realised accelerations (the open-loop profile), from the
        # winner simulated again as it was (same plan, same projection: the same episode).
        winners = {k: z for k in todo if (z := best[k][1]) is not None}
        win = list(winners)
        traced: list[Any] = []
        if win:
            traced, _ = _evaluate(
                [(layouts[k], winners[k], best[k][3]) for k in win],
                [problems[k][0] for k in win],
                trace=True,
                num_threads=num_threads,
                periods=[period[k] for k in win],
            )
        by_k: dict[int, Any] = dict(zip(win, traced, strict=True))
        wall = time.time() - t0
        for k in todo:
            e, target = problems[k]
            r = by_k.get(k)
            sr = start_res.get(k)
            accels = list(r.trace["a"]) if r is not None and r.trace else []
            plan = [float(v) for v in winners[k]] if k in winners else []
            plan_time = float(best[k][3]) if k in winners else math.nan
            if k in prior_open and (r is None or prior_open[k][0] < r.mean_peak):
                # The search found nothing better than the cached profile: keep that.
                log(
                    f"oracle: {e.name}@{target:.2f}s keeps its cached profile "
                    f"({prior_open[k][0]:.3f} against the search's "
                    f"{r.mean_peak if r is not None else math.nan:.3f})"
                )
                _, accels, r = prior_open[k]
                sr, p = r, priors[k]
                plan = list(p.plan)
                same = p.oracle_version == ORACLE_VERSION and p.control_period_s == periods[k]
                plan_time = p.plan_time_s if same else math.nan
            feasible = r is not None and r.finished and abs(r.traverse_time - target) <= tolerance
            out_row = OracleResult(
                episode=e.name,
                target_time=target,
                tolerance=tolerance,
                settings=resolve(dict(e.settings)),
                feasible=bool(feasible),
                mean_peak=r.mean_peak if r is not None else math.nan,
                traverse_time=r.traverse_time if r is not None else math.nan,
                peaks=r.peaks if r is not None else [],
                accels=accels,
                plan=plan,
                evaluations=evals[k],
                generations=generations,
                popsize=popsize,
                seed=seed,
                wall_s=wall,
                key=keys[k],
                history=history[k],
                start_mean_peak=sr.mean_peak if sr is not None else math.nan,
                start_traverse_time=sr.traverse_time if sr is not None else math.nan,
                oracle_version=ORACLE_VERSION,
                control_period_s=periods[k],
                plan_time_s=plan_time,
            )
            cached[keys[k]] = out_row.as_dict()
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            tmp = cache.with_suffix(".tmp")
            tmp.write_text(json.dumps(cached, indent=1) + "\n")
            tmp.replace(cache)
    return [OracleResult(**cached[key]) for key in keys]


#: Knot spacing (s) of :func:`refine`'s acceleration perturbation, and its initial step
#: (m/s^2): the bumps' impacts are ~0.6 s apart at 25 km/h, so 0.25 s knots can move each
#: impact's braking and release separately.
REFINE_KNOT_S = 0.25
REFINE_SIGMA0 = 0.3


def refine(
    rows: Sequence[OracleResult],
    episodes: Sequence[Episode],
    candidates: Sequence[Sequence[tuple[str, Sequence[float]]]],
    *,
    generations: int = 20,
    popsize: int = 10,
    seed: int = 0,
    time_penalty: float = TIME_PENALTY,
    sigma0: float = 0.0,
    cache: Path | None = None,
    num_threads: int = 0,
    log: Any = print,
) -> list[OracleResult]:
    """Second stage of the oracle, over open-loop acceleration profiles themselves: for each
    solved problem ``rows[k]`` (on ``episodes[k]``), start from the best feasible of its own
    profile and ``candidates[k]`` (named per-control-step accelerations, m/s^2: e.g. the
    compared methods' realised profiles at that traverse time), then CMA-ES over a
    piecewise-linear perturbation with knots every ``REFINE_KNOT_S``, within v0's
    [-4, +2] m/s^2. Every compared method's own profile is thus a candidate of the oracle at its
    traverse time, so the oracle bounds it there by construction; the search then improves
    on the best. Refined results are stored in ``cache`` beside the plan solutions (keyed by
    the problem, the budget and the candidates). ``sigma0``: the initial step (m/s^2; 0:
    ``REFINE_SIGMA0``). Each problem is searched at its row's control period
    (``rows[k].control_period_s``); the candidates, held over the episode's own period, are
    resampled onto it (:func:`resample_profile`: the same episodes)."""
    import cma

    sigma0 = sigma0 or REFINE_SIGMA0

    lo_a, hi_a = PLANNING_ACCEL_LIMITS
    cached: dict[str, Any] = (
        json.loads(cache.read_text()) if cache is not None and cache.exists() else {}
    )
    t0 = time.time()
    own = [control_period_of(e.settings, None) for e in episodes]
    dt = [row.control_period_s or own[k] for k, row in enumerate(rows)]
    over = [{"control_period_s": dt[k]} for k in range(len(rows))]
    # Stage 0: the starts.
    jobs = [
        (k, name, np.asarray(prof, dtype=float))
        for k, row in enumerate(rows)
        for name, prof in [
            ("oracle", row.accels),
            *((n, resample_profile(c, own[k], dt[k]) if len(c) else c) for n, c in candidates[k]),
        ]
        if len(prof) > 0
    ]
    res0 = rollout(
        OpenLoopPolicy([j[2] for j in jobs]),
        [episodes[j[0]] for j in jobs],
        method="oracle",
        settings_overrides=[over[j[0]] for j in jobs],
        num_threads=num_threads,
    )
    keys, base, base_name, best = [], {}, {}, {}
    for k, row in enumerate(rows):
        names = ",".join(sorted(n for n, _ in candidates[k]))
        fields: dict[str, Any] = {
            "of": row.key,
            "g": generations,
            "p": popsize,
            "seed": seed,
            "from": names,
        }
        if sigma0 != REFINE_SIGMA0:  # keys of default-step refinements stay as they were
            fields["sigma0"] = sigma0
        if time_penalty != TIME_PENALTY:
            fields["time_penalty"] = time_penalty
        blob = json.dumps(fields, sort_keys=True)
        keys.append(hashlib.sha256(blob.encode()).hexdigest()[:16])
        feas = [
            (r.mean_peak, name, prof, r)
            for (kk, name, prof), r in zip(jobs, res0, strict=True)
            if kk == k and r.finished and abs(r.traverse_time - row.target_time) <= row.tolerance
        ]
        if feas:
            mp, name, prof, r = min(feas, key=lambda f: f[0])
            base[k], base_name[k], best[k] = prof, name, (mp, prof, r)
    todo = [k for k in base if keys[k] not in cached]
    knots = {k: np.arange(0.0, base[k].size * dt[k] + REFINE_KNOT_S, REFINE_KNOT_S) for k in todo}
    steps_t = {k: np.arange(base[k].size) * dt[k] for k in todo}
    ess = {
        k: cma.CMAEvolutionStrategy(
            np.zeros(knots[k].size),
            sigma0,
            {"popsize": popsize, "seed": seed + 101 + k, "verbose": -9},
        )
        for k in todo
    }
    history: dict[int, list[float]] = {k: [] for k in todo}

    def profile(k: int, z: np.ndarray) -> np.ndarray:
        return np.clip(base[k] + np.interp(steps_t[k], knots[k], z), lo_a, hi_a)

    for g in range(generations if todo else 0):
        asks = {k: ess[k].ask() for k in todo}
        flat = [(k, i) for k in todo for i in range(popsize)]
        res = rollout(
            OpenLoopPolicy([profile(k, np.asarray(asks[k][i])) for k, i in flat]),
            [episodes[k] for k, _ in flat],
            method="oracle",
            settings_overrides=[over[k] for k, _ in flat],
            num_threads=num_threads,
        )
        fvals: dict[int, list[float]] = {k: [0.0] * popsize for k in todo}
        for (k, i), r in zip(flat, res, strict=True):
            row = rows[k]
            fvals[k][i] = _objective(r, row.target_time, row.tolerance, time_penalty)
            if (
                r.finished
                and abs(r.traverse_time - row.target_time) <= row.tolerance
                and r.mean_peak < best[k][0]
            ):
                best[k] = (r.mean_peak, profile(k, np.asarray(asks[k][i])), r)
        for k in todo:
            ess[k].tell(asks[k], fvals[k])
            history[k].append(best[k][0])
        log(
            f"oracle refine: generation {g + 1}/{generations} ({time.time() - t0:.0f} s): "
            + ", ".join(
                f"{rows[k].episode}@{rows[k].target_time:.2f}s {best[k][0]:.3f}" for k in todo
            )
        )
    out = []
    for k, row in enumerate(rows):
        if keys[k] in cached:
            out.append(OracleResult(**cached[keys[k]]))
            continue
        if k not in best:
            out.append(row)
            continue
        mp, prof, r = best[k]
        start = start_result(res0, jobs, k, base_name[k])
        refined = OracleResult(
            **{
                **row.as_dict(),
                "mean_peak": r.mean_peak,
                "traverse_time": r.traverse_time,
                "peaks": r.peaks,
                "accels": [float(a) for a in prof],
                "evaluations": row.evaluations + len(candidates[k]) + 1 + generations * popsize,
                "wall_s": row.wall_s + time.time() - t0,
                "key": keys[k],
                "history": history.get(k, []),
                "start_mean_peak": math.nan if start is None else float(start.mean_peak),
                "start_traverse_time": math.nan if start is None else float(start.traverse_time),
                "refined_from": base_name[k],
            }
        )
        cached[keys[k]] = refined.as_dict()
        out.append(refined)
    if cache is not None and todo:
        tmp = cache.with_suffix(".tmp")
        tmp.write_text(json.dumps(cached, indent=1) + "\n")
        tmp.replace(cache)
    return out


def start_result(
    res0: Sequence[Any], jobs: Sequence[tuple[int, str, Any]], k: int, name: str
) -> Any:
    """Problem ``k``'s start ``name`` as simulated in stage 0 of :func:`refine` (None if it
    was not among the starts)."""
    for (kk, n, _), r in zip(jobs, res0, strict=True):
        if kk == k and n == name:
            return r
    return None


def default_targets(
    episodes: Sequence[Episode], factors: Sequence[float] = (1.0, 1.2, 1.4), *, num_threads: int = 0
) -> dict[str, list[float]]:
    """Target traverse times of each episode: its constant-speed traverse time at its initial
    speed times ``factors`` (1.0 is the matched time of method A itself)."""
    curves = constant_speed_curves(episodes, ratios=(1.0,), num_threads=num_threads)
    return {c.episode: [c.times[0] * f for f in factors] for c in curves}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``ridegym-rl oracle`` options."""
    p.add_argument(
        "--episodes",
        default="paper",
        help="held-out sets, comma-separated: paper, random (default paper)",
    )
    p.add_argument(
        "--only",
        default=None,
        help="comma-separated episode names to solve (default all of the sets)",
    )
    p.add_argument("--n-random", type=int, default=16, help="size of the random held-out set")
    p.add_argument(
        "--factors",
        default="1.0,1.2,1.4",
        help="target times as multiples of each episode's constant-speed traverse time",
    )
    p.add_argument(
        "--generations",
        type=int,
        default=20,
        help="CMA-ES generations (after the 2 x 2^n bang-bang warm starts)",
    )
    p.add_argument("--popsize", type=int, default=10, help="CMA-ES population per generation")
    p.add_argument(
        "--tolerance", type=float, default=TIME_TOLERANCE_S, help="traverse-time tolerance (s)"
    )
    p.add_argument(
        "--sigma0",
        type=float,
        default=SIGMA0,
        help="CMA-ES initial step in the box [0, 1] of the log knot speeds (0.2-2 x "
        "the initial speed)",
    )
    p.add_argument(
        "--time-penalty",
        type=float,
        default=TIME_PENALTY,
        help="penalty slope on a missed traverse time (m/s^2 per s)",
    )
    p.add_argument(
        "--refine",
        type=int,
        default=0,
        metavar="G",
        help="then refine each solution over its open-loop acceleration profile for G "
        "generations (oracle.refine; 0: no refinement)",
    )
    p.add_argument(
        "--refine-sigma0",
        type=float,
        default=REFINE_SIGMA0,
        help=f"initial step of the refinement (m/s^2, default {REFINE_SIGMA0})",
    )
    p.add_argument(
        "--at-preview",
        action="store_true",
        help="also solve at the preview controller's own traverse time on each episode (and, "
        "with --refine, refine there from its realised profile too)",
    )
    p.add_argument(
        "--control-period",
        type=float,
        default=CONTROL_PERIOD_S,
        help=f"control period (s) the oracle simulates and holds its profile over (default "
        f"{CONTROL_PERIOD_S}; a 0.1 s policy's profile is one of its profiles; 0: the "
        "episode's own)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="Rust threads (0: rayon's default)")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("comparison"),
        help="output folder (cache: <out>/oracle.json)",
    )


def run(args: argparse.Namespace) -> int:
    """``ridegym-rl oracle``: solves the problems (or reads them from the cache) and prints
    the results."""
    eps = episodes_mod.held_out(
        [s.strip() for s in args.episodes.split(",") if s.strip()], n_random=args.n_random
    )
    if args.only:
        names = {s.strip() for s in args.only.split(",")}
        unknown = names - {e.name for e in eps}
        if unknown:
            raise SystemExit(
                f"--only: unknown episode(s) {sorted(unknown)}; known: {[e.name for e in eps]}"
            )
        eps = [e for e in eps if e.name in names]
    factors = [float(f) for f in args.factors.split(",")]
    targets = default_targets(eps, factors, num_threads=args.threads)
    preview: dict[str, Any] = {}
    if args.at_preview:
        from .preview import PreviewController

        runs = rollout(
            PreviewController(), eps, method="preview", trace=True, num_threads=args.threads
        )
        preview = {r.episode: r for r in runs if r.finished and r.trace}
        for name, r in preview.items():
            targets[name].append(r.traverse_time)
    problems = [(e, t) for e in eps for t in targets[e.name]]
    results = solve(
        problems,
        generations=args.generations,
        popsize=args.popsize,
        seed=args.seed,
        sigma0=args.sigma0,
        time_penalty=args.time_penalty,
        tolerance=args.tolerance,
        cache=Path(args.out) / "oracle.json",
        num_threads=args.threads,
        control_period_s=args.control_period or None,
    )
    if args.refine > 0:
        by_name = {e.name: e for e in eps}
        results = refine(
            results,
            [by_name[r.episode] for r in results],
            [
                [("preview", preview[r.episode].trace["a"])]
                if r.episode in preview and r.target_time == preview[r.episode].traverse_time
                else []
                for r in results
            ],
            generations=args.refine,
            popsize=args.popsize,
            seed=args.seed,
            time_penalty=args.time_penalty,
            sigma0=args.refine_sigma0,
            cache=Path(args.out) / "oracle.json",
            num_threads=args.threads,
        )
    for r in results:
        print(
            f"{r.episode} T*={r.target_time:.3f} s: mean peak {r.mean_peak:.3f} m/s^2"
            f" at {r.traverse_time:.3f} s ({'feasible' if r.feasible else 'INFEASIBLE'};"
            f" warm start {r.start_mean_peak:.3f} at {r.start_traverse_time:.3f} s;"
            f" {r.evaluations} simulations)"
        )
    return 0 if all(r.feasible for r in results) else 1


if __name__ == "__main__":
    _p = argparse.ArgumentParser(prog="python -m ridegym.rl.oracle")
    add_arguments(_p)
    raise SystemExit(run(_p.parse_args()))
