"""A model-based preview controller: it knows the bumps ahead and plans the crossing speed of
BOTH axle impacts.

Why this law: the peaks come from each axle's impact on the arc (README: before the body
responds), and the largest is the rear-axle impact one wheelbase (4.1 m) after the front one;
a peak grows with the speed at impact. The time-optimal way to cross every impact point at a
chosen speed, with bounded braking, is to drive as fast as allowed between them and brake
on a constant-deceleration curve that reaches the crossing speed just before each impact.

The plan is a speed envelope over the front-axle position x (m):
``V(x) = min(v_cap, min over impacts e ahead of x of g_e(x))`` with
``g_e(x) = v_e`` on ``[x_e - margin, x_e + hold]`` and ``sqrt(v_e^2 + 2 b (x_e - margin - x))``
before it, where the impacts are the front axle at each bump start (speed
``front_ratio * v_initial``) and the rear axle at it (front axle at bump start + wheelbase,
speed ``rear_ratio * v_initial``), ``b`` the planning deceleration, ``v_cap = cap_ratio *
v_initial``. A dead-beat tracker (see :class:`ridegym.rl.methods.SpeedPlanPolicy`) follows
it within v1's [-2, +2] m/s^2 (``accel_limits``: the learner's own authority, so the
comparison with a v1 learner is on equal terms; the oracle has v0's wider [-4, +2]).
Six parameters (:class:`PreviewParams`), tuned by :func:`tune` on
TRAINING episodes (random draws with training seeds < 10**6, never the held-out sets) to
maximise the mean matched-time reduction; the tuned values ship in ``preview_params.json``
with the command that made them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics
from .episodes import RANDOM_RANGES, TRAINING_SEED_LIMIT, Episode
from .methods import Road, SpeedPlanPolicy, constant_speed_curves, rollout

__all__ = [
    "PreviewController",
    "PreviewControllerV1",
    "PreviewParams",
    "envelope",
    "load_params",
    "training_episodes",
    "tune",
]

PARAMS_FILE = Path(__file__).with_name("preview_params.json")


#: The preview controller's commanded-acceleration limits (m/s^2): v1's, as tuned.
PREVIEW_ACCEL_LIMITS = (-2.0, 2.0)


@dataclass(frozen=True)
class PreviewParams:
    """The preview controller's parameters (see the module docs)."""

    front_ratio: float = 0.75
    rear_ratio: float = 0.7
    cap_ratio: float = 1.1
    plan_decel_m_per_s2: float = 1.6
    margin_m: float = 0.3
    hold_m: float = 0.2

    #: Search box of :func:`tune` (lower, upper), one pair per field.
    @staticmethod
    def bounds() -> dict[str, tuple[float, float]]:
        return {
            "front_ratio": (0.3, 1.3),
            "rear_ratio": (0.3, 1.3),
            "cap_ratio": (0.6, 1.6),
            "plan_decel_m_per_s2": (0.3, abs(PREVIEW_ACCEL_LIMITS[0])),
            "margin_m": (-0.5, 2.0),
            "hold_m": (-0.3, 1.0),
        }

    def as_vector(self) -> np.ndarray:
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=float)

    @classmethod
    def from_vector(cls, x: Sequence[float] | np.ndarray) -> PreviewParams:
        b = cls.bounds()
        names = [f.name for f in fields(cls)]
        return cls(**{n: float(np.clip(v, *b[n])) for n, v in zip(names, x, strict=True)})


def envelope(road: Road, v_initial: float, p: PreviewParams, x: float) -> float:
    """The plan's speed (m/s) at front-axle position ``x`` (m) (see the module docs)."""
    v = p.cap_ratio * v_initial
    b = p.plan_decel_m_per_s2
    for xs, ratio in ((road.starts, p.front_ratio), (road.rear_impacts, p.rear_ratio)):
        ve = ratio * v_initial
        ahead = xs[x <= xs + p.hold_m]
        if ahead.size == 0:
            continue
        d = np.maximum(ahead - p.margin_m - x, 0.0)
        v = min(v, float(np.sqrt(ve * ve + 2.0 * b * d).min()))
    return v


class PreviewController(SpeedPlanPolicy):
    """The preview controller as a policy with SB3's ``predict`` on v0 observations; call
    ``set_settings`` with the episodes' settings (the rollout does)."""

    accel_limits = PREVIEW_ACCEL_LIMITS

    def __init__(self, params: PreviewParams | None = None) -> None:
        self.params = params or load_params()
        super().__init__(self._plan)

    def on_settings(self) -> None:
        self._v_initial = [s["initial_speed_kmh"] / 3.6 for s in self.settings]

    def _plan(self, i: int, x: float) -> float:
        return envelope(self.roads[i], self._v_initial[i], self.params, x)


class PreviewControllerV1(PreviewController):
    """The same controller acting on SpeedBumps-v1 observations (speed / 20 m/s, distances as
    fractions of the preview horizon) with v1's action map (a_cmd = 2 m/s^2 x action): the
    base of the residual learner (:mod:`ridegym.rl.es`, ``base: preview``). Its commands are
    the v0 controller's, since both clip to [-2, +2] m/s^2."""

    def speed_and_distance(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from ..envs import OBSERVATION_FIELDS_V1

        f = {n: i for i, n in enumerate(OBSERVATION_FIELDS_V1)}
        horizon = np.array([r.horizon for r in self.roads])
        return (
            obs[:, f["speed"]].astype(float) * V1_SPEED_SCALE_M_PER_S,
            obs[:, f["front_next_bump_distance"]].astype(float) * horizon,
        )

    def _action_of_accel(self, a: np.ndarray) -> np.ndarray:
        lo, hi = self.accel_limits
        return (np.clip(a, lo, hi) / V1_ACCEL_SCALE_M_PER_S2).astype(np.float32)


#: v1's speed observation scale (m/s) and action scale (m/s^2 per unit action): env-core's
#: observation.rs and env-v1.md.
V1_SPEED_SCALE_M_PER_S = 20.0
V1_ACCEL_SCALE_M_PER_S2 = 2.0


def load_params(path: Path = PARAMS_FILE) -> PreviewParams:
    """The tuned parameters shipped with the package (defaults if the file is missing)."""
    if not path.exists():
        return PreviewParams()
    return PreviewParams(**json.loads(path.read_text())["params"])


def training_episodes(n: int = 8, seed: int = 7) -> list[Episode]:
    """Tuning episodes: draws from the held-out set's ranges with a TRAINING seed
    (< 10**6), so no held-out episode (seeds >= 10**9, and the paper's road) is used."""
    if seed >= TRAINING_SEED_LIMIT:
        raise ValueError(f"tuning seed {seed} must be a training seed (< {TRAINING_SEED_LIMIT})")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        s = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in RANDOM_RANGES.items()}
        out.append(Episode(f"train-{seed}-{i:02d}", s, seed * 1000 + i, {"set": "training"}))
    return out


def _matched(peak: float, t: float, curve: Any) -> float:
    try:
        return metrics.matched_time_reduction(peak, t, curve.times, curve.peaks)
    except (metrics.CurveRangeError, ValueError):
        return math.nan


def tune(
    episodes: Sequence[Episode],
    *,
    generations: int = 8,
    popsize: int = 8,
    seed: int = 0,
    x0: PreviewParams | None = None,
    num_threads: int = 0,
    log: Any = print,
) -> tuple[PreviewParams, float, list[dict[str, Any]]]:
    """CMA-ES (the ``cma`` package) over the six parameters, maximising the mean matched-time
    reduction over ``episodes``; every generation's candidates x episodes run in one vector
    env. Returns the best parameters, their score and the history."""
    import cma  # type: ignore[import-untyped]

    curves = constant_speed_curves(episodes, num_threads=num_threads)
    b = PreviewParams.bounds()
    names = list(b)
    lo = np.array([b[n][0] for n in names])
    hi = np.array([b[n][1] for n in names])
    start = (x0 or PreviewParams()).as_vector()
    # CMA-ES in the box scaled to [0, 1] per parameter.
    es = cma.CMAEvolutionStrategy(
        (start - lo) / (hi - lo),
        0.2,
        {"popsize": popsize, "bounds": [0.0, 1.0], "seed": seed + 1, "verbose": -9},
    )
    best: tuple[float, PreviewParams] = (-math.inf, PreviewParams.from_vector(start))
    history = []
    for g in range(generations):
        zs = es.ask()
        cands = [PreviewParams.from_vector(lo + np.asarray(z) * (hi - lo)) for z in zs]
        jobs = [(c, k) for c in range(len(cands)) for k in range(len(episodes))]
        pols = [cands[c] for c, _ in jobs]
        res = _rollout_params(pols, [episodes[k] for _, k in jobs], num_threads=num_threads)
        scores = np.zeros(len(cands))
        for (c, k), r in zip(jobs, res, strict=True):
            m = _matched(r.mean_peak, r.traverse_time, curves[k]) if r.finished else math.nan
            scores[c] += (m if np.isfinite(m) else -1.0) / len(episodes)
        es.tell(zs, list(-scores))
        i = int(np.argmax(scores))
        if scores[i] > best[0]:
            best = (float(scores[i]), cands[i])
        history.append(
            {
                "generation": g,
                "best": float(scores[i]),
                "mean": float(scores.mean()),
                "params": asdict(cands[i]),
            }
        )
        log(f"preview tune: generation {g}: best {scores[i]:.4f}, mean {scores.mean():.4f}")
    return best[1], best[0], history


class _PerEnvPreview(PreviewController):
    """One parameter set per sub-env (the tuner's candidates side by side)."""

    def __init__(self, params: Sequence[PreviewParams]) -> None:
        self.per_env = list(params)
        super().__init__(self.per_env[0])

    def _plan(self, i: int, x: float) -> float:
        return envelope(self.roads[i], self._v_initial[i], self.per_env[i], x)


def _rollout_params(
    params: Sequence[PreviewParams], episodes: Sequence[Episode], *, num_threads: int = 0
) -> list[Any]:
    return rollout(_PerEnvPreview(params), episodes, method="preview", num_threads=num_threads)


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m ridegym.rl.preview [--generations G] [--popsize P] [--episodes N] [--seed S]``:
    tunes the parameters on training episodes and writes ``preview_params.json``."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m ridegym.rl.preview", description=main.__doc__)
    ap.add_argument("--generations", type=int, default=8)
    ap.add_argument("--popsize", type=int, default=8)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument(
        "--seed", type=int, default=7, help="training seed of the tuning episodes (< 10**6)"
    )
    ap.add_argument("--out", type=Path, default=PARAMS_FILE)
    args = ap.parse_args(argv)
    eps = training_episodes(args.episodes, args.seed)
    best, value, history = tune(
        eps, generations=args.generations, popsize=args.popsize, seed=args.seed
    )
    args.out.write_text(
        json.dumps(
            {
                "params": asdict(best),
                "training_score_matched_time_reduction": value,
                "tuning_episodes": [e.as_dict() for e in eps],
                "command": "python -m ridegym.rl.preview "
                + " ".join(sys.argv[1:] if argv is None else argv),
                "history": history,
            },
            indent=1,
        )
        + "\n"
    )
    print(f"wrote {args.out}: {asdict(best)} (training matched-time reduction {value:.4f})")


if __name__ == "__main__":
    main()
