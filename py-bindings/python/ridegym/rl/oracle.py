"""The oracle: for one evaluation episode and a prescribed traverse time T*, the open-loop
acceleration profile that minimises the mean peak, found by direct optimisation (CMA-ES, the
``cma`` package) on the real simulator, the candidates of every problem simulated side by side
in one Rust vector env.

Parametrisation (knots over road position): a speed plan over the front-axle position with
one crossing speed per axle impact (front and rear axle at each bump: 2 n knots), one speed
cap per stretch between impacts (2 n knots), and the planning deceleration, the braking margin
and the hold length of the preview controller (3 globals); between knots the plan brakes on
constant-deceleration curves into each impact (see :mod:`ridegym.rl.preview`, of which this is
the per-bump generalisation). A dead-beat tracker turns the plan into accelerations within
v0's [-4, +2] m/s^2: the widest authority of any method compared (v1's is [-2, +2]), so the
oracle bounds them all. The episode is deterministic, so the realised per-step
acceleration sequence IS an open-loop profile: it is what the oracle returns and stores, and
replaying it open-loop (:class:`ridegym.rl.methods.OpenLoopPolicy`) reproduces the episode
(a test pins this).

Traverse time: matched by an exact penalty, ``P + lambda * max(0, |T - T*| - tol/2)``
(default lambda = 50 m/s^2 per s, 25x the constant-speed curve's slope near 25 km/h, so missing
the time never pays; ``--time-penalty`` sets it: a smaller slope, still above the curve's,
gives CMA-ES a less steep valley to follow);
the result is the best candidate with ``|T - T*| <= tol`` (default 0.05 s).

Warm start: the best cached solution of the same problem, if any (so successive solves
refine); else the best of four plan families (the tuned preview controller, and plans that
cross the front impacts fast and slow down only for the rear-axle impact, the largest peak),
each scaled to meet T*. Budget: each simulation of the paper's road is 0.1-1 s of CPU, so a
solve (popsize x
generations simulations) takes minutes; results are cached in ``<out>/oracle.json`` keyed by
the episode's settings, T*, the budget and the seed, and ``ridegym-rl oracle`` computes them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._settings import resolve
from . import episodes as episodes_mod
from .episodes import Episode
from .methods import PLANNING_ACCEL_LIMITS, Road, SpeedPlanPolicy, constant_speed_curves, rollout
from .preview import PreviewParams, load_params

__all__ = ["OracleResult", "add_arguments", "refine", "run", "same_settings", "solve"]

#: Penalty slope on a missed traverse time (m/s^2 per s).
TIME_PENALTY = 50.0
#: Default traverse-time tolerance (s): 0.05 s is about 0.1 m/s^2 on the constant-speed curve
#: near 25 km/h (slope ~2 m/s^2 per s), well under 1 % of the mean peak.
TIME_TOLERANCE_S = 0.05
#: Version of the parametrisation and objective, part of the cache key.
ORACLE_VERSION = 3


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

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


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


class _Plan:
    """The decoded decision vector of one problem (speeds m/s, positions m)."""

    def __init__(self, road: Road, v_initial: float, z: np.ndarray) -> None:
        n = road.starts.size
        lo, hi = _box(n)
        p = lo + np.clip(z, 0.0, 1.0) * (hi - lo)
        self.front = p[:n] * v_initial
        self.rear = p[n : 2 * n] * v_initial
        self.cap_mid = p[2 * n : 3 * n] * v_initial
        self.cap_after = p[3 * n : 4 * n] * v_initial
        self.b, self.margin, self.hold = p[4 * n :]
        self.road = road
        self.v_initial = v_initial
        # Impacts in front-axle coordinates, sorted (front j, rear j, front j+1, ...).
        self.x_imp = np.concatenate([road.starts, road.rear_impacts])
        self.v_imp = np.concatenate([self.front, self.rear])

    def speed(self, x: float) -> float:
        r = self.road
        if x < r.starts[0]:
            cap = self.v_initial
        else:
            j = int(np.searchsorted(r.starts, x, side="right") - 1)
            cap = self.cap_mid[j] if x < r.rear_impacts[j] else self.cap_after[j]
        ahead = x <= self.x_imp + self.hold
        if not ahead.any():
            return float(cap)
        d = np.maximum(self.x_imp[ahead] - self.margin - x, 0.0)
        return float(min(cap, np.sqrt(self.v_imp[ahead] ** 2 + 2.0 * self.b * d).min()))


def _box(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the decision vector: speeds as fractions of the initial speed, then b
    (m/s^2), margin (m), hold (m)."""
    lo = np.concatenate([np.full(2 * n, 0.25), np.full(2 * n, 0.4), [0.3, -0.5, -0.3]])
    hi = np.concatenate(
        [np.full(2 * n, 1.6), np.full(2 * n, 2.5), [abs(PLANNING_ACCEL_LIMITS[0]), 2.0, 1.0]]
    )
    return lo, hi


def _z_of_preview(n: int, p: PreviewParams, scale: float) -> np.ndarray:
    lo, hi = _box(n)
    x = np.concatenate(
        [
            np.full(n, p.front_ratio * scale),
            np.full(n, p.rear_ratio * scale),
            np.full(2 * n, p.cap_ratio * scale),
            [p.plan_decel_m_per_s2, p.margin_m, p.hold_m],
        ]
    )
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


class _PlanPolicy(SpeedPlanPolicy):
    """Tracks one decoded plan per sub-env."""

    def __init__(self, zs: Sequence[np.ndarray]) -> None:
        self.zs = [np.asarray(z, dtype=float) for z in zs]
        self.plans: list[_Plan] = []
        super().__init__(lambda i, x: self.plans[i].speed(x))

    def on_settings(self) -> None:
        self.plans = [
            _Plan(r, s["initial_speed_kmh"] / 3.6, z)
            for r, s, z in zip(self.roads, self.settings, self.zs, strict=True)
        ]


def _evaluate(
    zs: Sequence[np.ndarray], eps: Sequence[Episode], *, trace: bool = False, num_threads: int = 0
) -> list[Any]:
    return rollout(_PlanPolicy(zs), eps, method="oracle", trace=trace, num_threads=num_threads)


def _objective(r: Any, target: float, tol: float, penalty: float = TIME_PENALTY) -> float:
    if not r.finished:
        return 1e6
    return r.mean_peak + penalty * max(0.0, abs(r.traverse_time - target) - 0.5 * tol)


#: CMA-ES's default initial step size, in the decision box scaled to [0, 1].
SIGMA0 = 0.08


#: Settings keys added after the cache format (ORACLE_VERSION 3) was fixed. At their
#: defaults they reproduce the episodes cached before them, so they are left out of the key
#: then and old solutions keep their keys (otherwise every solve is redone).
_KEYS_ADDED_SINCE_V3 = ("road", "obstacles", "road_toml", "road_seed", "road_length_m")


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
) -> str:
    s = _key_settings(resolve(dict(episode.settings)))
    fields: dict[str, Any] = {
        "v": ORACLE_VERSION,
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
    blob = json.dumps(fields, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _family(n: int, kind: str, scale: float) -> np.ndarray:
    """A warm-start plan of the given family at speed scale ``scale``: the tuned preview
    controller, or "rear-r": crossing the front impacts at the cap and slowing only for the
    rear-axle impact (the largest peak) to r times the cap, braking at 3.5 m/s^2."""
    if kind == "preview":
        return _z_of_preview(n, load_params(), scale)
    r = float(kind.split("-")[1])
    p = PreviewParams(
        front_ratio=scale,
        rear_ratio=r * scale,
        cap_ratio=scale,
        plan_decel_m_per_s2=3.5,
        margin_m=0.3,
        hold_m=0.2,
    )
    return _z_of_preview(n, p, 1.0)


#: Warm-start families (see `_family`).
FAMILIES = ("preview", "rear-0.6", "rear-0.75", "rear-0.9")


def _warm_starts(
    problems: Sequence[tuple[Episode, float]], todo: Sequence[int], tol: float, num_threads: int
) -> tuple[dict[int, np.ndarray], dict[int, Any]]:
    """For each problem, each family's speed scale that meets the target time (a sweep of
    scales, interpolated), then the best of the families at their scale: CMA-ES's start."""
    scales = {
        "preview": np.linspace(0.6, 2.0, 5),
        **{f: np.linspace(0.6, 1.6, 5) for f in FAMILIES[1:]},
    }
    nbs = {k: int(resolve(dict(problems[k][0].settings))["n_bumps"]) for k in todo}
    jobs = [(k, f, s) for k in todo for f in FAMILIES for s in scales[f]]
    res = _evaluate(
        [_family(nbs[k], f, s) for k, f, s in jobs],
        [problems[k][0] for k, _, _ in jobs],
        num_threads=num_threads,
    )
    picks = []
    for k in todo:
        target = problems[k][1]
        for f in FAMILIES:
            pts = sorted(
                (r.traverse_time, s)
                for (kk, ff, s), r in zip(jobs, res, strict=True)
                if kk == k and ff == f and r.finished
            )
            if len(pts) >= 2 and pts[0][0] <= target <= pts[-1][0]:
                picks.append(
                    (k, f, float(np.interp(target, [p[0] for p in pts], [p[1] for p in pts])))
                )
    res2 = _evaluate(
        [_family(nbs[k], f, s) for k, f, s in picks],
        [problems[k][0] for k, _, _ in picks],
        num_threads=num_threads,
    )
    start: dict[int, np.ndarray] = {}
    start_res: dict[int, Any] = {}
    for k in todo:
        target = problems[k][1]
        cands = [
            ((k2, f, s), r)
            for (k2, f, s), r in zip(picks, res2, strict=True)
            if k2 == k and r.finished
        ]
        if not cands:
            start[k] = _family(nbs[k], "preview", 1.0)
            continue
        (_, f, s), r = min(cands, key=lambda c: _objective(c[1], target, tol))
        start[k] = _family(nbs[k], f, s)
        start_res[k] = r
    return start, start_res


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
) -> list[OracleResult]:
    """Solves every (episode, target traverse time) problem, CMA-ES instances in lockstep so
    that each generation of all problems is one parallel batch. Cached in ``cache`` (a JSON
    file) when given."""
    import cma  # type: ignore[import-untyped]

    cached: dict[str, Any] = (
        json.loads(cache.read_text()) if cache is not None and cache.exists() else {}
    )
    keys = [
        cache_key(e, t, generations, popsize, seed, tolerance, sigma0, time_penalty)
        for e, t in problems
    ]
    todo = [k for k, key in enumerate(keys) if key not in cached]
    t0 = time.time()
    if todo:
        start, start_res = _warm_starts(problems, todo, tolerance, num_threads)
        # A cached solution of the same problem (any budget) is a better start: solves refine.
        for k in todo:
            e, target = problems[k]
            s = resolve(dict(e.settings))
            prior = [
                OracleResult(**v)
                for v in cached.values()
                if same_settings(v.get("settings", {}), s)
                and abs(v["target_time"] - target) < 1e-6
                and v["feasible"]
                and v["plan"]
            ]
            if prior:
                p = min(prior, key=lambda o: o.mean_peak)
                r0 = start_res.get(k)
                if r0 is None or p.mean_peak < _objective(r0, target, tolerance):
                    start[k] = np.asarray(p.plan, dtype=float)
                    start_res[k] = p
        ess = {
            k: cma.CMAEvolutionStrategy(
                start[k],
                sigma0,
                {"popsize": popsize, "bounds": [0.0, 1.0], "seed": seed + 1 + k, "verbose": -9},
            )
            for k in todo
        }
        nobest: tuple[float, np.ndarray | None, Any] = (math.inf, None, None)
        best = dict.fromkeys(todo, nobest)
        history: dict[int, list[float]] = {k: [] for k in todo}
        evals = dict.fromkeys(todo, 0)
        # Generation 0 also evaluates the warm start itself, so the result is never worse.
        for g in range(generations):
            asks = {k: ess[k].ask() for k in todo}
            if g == 0:
                for k in todo:
                    asks[k][0] = start[k].copy()
            flat = [(k, i) for k in todo for i in range(popsize)]
            res = _evaluate(
                [np.asarray(asks[k][i]) for k, i in flat],
                [problems[k][0] for k, _ in flat],
                num_threads=num_threads,
            )
            fvals: dict[int, list[float]] = {k: [0.0] * popsize for k in todo}
            for (k, i), r in zip(flat, res, strict=True):
                target = problems[k][1]
                f = _objective(r, target, tolerance, time_penalty)
                fvals[k][i] = f
                evals[k] += 1
                if (
                    r.finished
                    and abs(r.traverse_time - target) <= tolerance
                    and r.mean_peak < best[k][0]
                ):
                    best[k] = (r.mean_peak, np.asarray(asks[k][i]), r)
            for k in todo:
                ess[k].tell(asks[k], fvals[k])
                history[k].append(best[k][0])
            log(
                f"oracle: generation {g + 1}/{generations} ({time.time() - t0:.0f} s): "
                + ", ".join(
                    f"{problems[k][0].name}@{problems[k][1]:.2f}s {best[k][0]:.3f}" for k in todo
                )
            )
        # The winners' traces: the realised accelerations (the open-loop profile).
        winners = {k: z for k in todo if (z := best[k][1]) is not None}
        win = list(winners)
        traced = (
            _evaluate(
                list(winners.values()),
                [problems[k][0] for k in win],
                trace=True,
                num_threads=num_threads,
            )
            if win
            else []
        )
        by_k = dict(zip(win, traced, strict=True))
        wall = time.time() - t0
        for k in todo:
            e, target = problems[k]
            r = by_k.get(k)
            sr = start_res.get(k)
            feasible = r is not None and r.finished and abs(r.traverse_time - target) <= tolerance
            out = OracleResult(
                episode=e.name,
                target_time=target,
                tolerance=tolerance,
                settings=resolve(dict(e.settings)),
                feasible=bool(feasible),
                mean_peak=r.mean_peak if r is not None else math.nan,
                traverse_time=r.traverse_time if r is not None else math.nan,
                peaks=r.peaks if r is not None else [],
                accels=list(r.trace["a"]) if r is not None and r.trace else [],
                plan=[float(v) for v in winners[k]] if k in winners else [],
                evaluations=evals[k],
                generations=generations,
                popsize=popsize,
                seed=seed,
                wall_s=wall,
                key=keys[k],
                history=history[k],
                start_mean_peak=sr.mean_peak if sr is not None else math.nan,
                start_traverse_time=sr.traverse_time if sr is not None else math.nan,
            )
            cached[keys[k]] = out.as_dict()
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
    ``REFINE_SIGMA0``)."""
    import cma

    from .methods import OpenLoopPolicy

    sigma0 = sigma0 or REFINE_SIGMA0

    lo_a, hi_a = PLANNING_ACCEL_LIMITS
    cached: dict[str, Any] = (
        json.loads(cache.read_text()) if cache is not None and cache.exists() else {}
    )
    t0 = time.time()
    # Stage 0: the starts.
    jobs = [
        (k, name, np.asarray(prof, dtype=float))
        for k, row in enumerate(rows)
        for name, prof in [("oracle", row.accels), *candidates[k]]
        if len(prof) > 0
    ]
    res0 = rollout(
        OpenLoopPolicy([j[2] for j in jobs]),
        [episodes[j[0]] for j in jobs],
        method="oracle",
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
    dt = {k: float(resolve(dict(episodes[k].settings))["control_period_s"]) for k in todo}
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
                "start_mean_peak": float(best_start(res0, jobs, k, base_name[k])),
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


def best_start(
    res0: Sequence[Any], jobs: Sequence[tuple[int, str, Any]], k: int, name: str
) -> float:
    """Mean peak of problem ``k``'s start ``name`` in stage 0 of :func:`refine`."""
    for (kk, n, _), r in zip(jobs, res0, strict=True):
        if kk == k and n == name:
            return float(r.mean_peak)
    return math.nan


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
    p.add_argument("--generations", type=int, default=20)
    p.add_argument("--popsize", type=int, default=10)
    p.add_argument(
        "--tolerance", type=float, default=TIME_TOLERANCE_S, help="traverse-time tolerance (s)"
    )
    p.add_argument("--sigma0", type=float, default=SIGMA0, help="CMA-ES initial step (box [0, 1])")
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
    )
    if args.refine > 0:
        by_name = {e.name: e for e in eps}
        results = refine(
            results,
            [by_name[r.episode] for r in results],
            [[] for _ in results],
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
