"""The comparison's metrics: the mean peak at matched traverse time, and the aggregate
statistics of learned methods over training seeds (mean, bootstrap interval, IQM).

The headline metric (issue 9): a method's episode gives a mean peak ``P`` (the mean over
bumps of the peak |a_z| of the chassis CG, m/s^2) at a traverse time ``T`` (s). The
constant-speed curve of the same episode (the paper's method A at a sweep of cruise speeds)
gives ``P_A(T)``, linearly interpolated between its points. The method's reduction at matched
time is ``1 - P / P_A(T)``: positive is better than driving at constant speed and taking as long.
It is computed per episode, then aggregated.

Statistics follow Agarwal et al. (2021, "Deep RL at the edge of the statistical precipice",
the ``rliable`` library): the interquartile mean is the 25 %-trimmed mean of all run x episode
scores; intervals are percentile bootstraps. Pure numpy (scipy is not a dependency).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "Aggregate",
    "CurveRangeError",
    "aggregate",
    "bootstrap_ci",
    "curve_peak_at",
    "iqm",
    "matched_time_reduction",
]


class CurveRangeError(ValueError):
    """A traverse time outside the constant-speed curve's range: the curve is not extrapolated
    (its shape beyond the sweep is unknown), so the sweep must be widened instead."""


def _curve(
    curve_times: Sequence[float], curve_peaks: Sequence[float]
) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(curve_times, dtype=float).reshape(-1)
    p = np.asarray(curve_peaks, dtype=float).reshape(-1)
    if t.size != p.size or t.size < 2:
        raise ValueError(
            "the constant-speed curve needs >= 2 points with as many times as peaks, "
            f"got {t.size} times and {p.size} peaks"
        )
    keep = np.isfinite(t) & np.isfinite(p)
    t, p = t[keep], p[keep]
    if t.size < 2:
        raise ValueError("the constant-speed curve has fewer than 2 finite points")
    order = np.argsort(t, kind="stable")
    t, p = t[order], p[order]
    if np.any(np.diff(t) <= 0.0):
        raise ValueError(
            f"the constant-speed curve's traverse times must be distinct, got {t.tolist()}"
        )
    return t, p


def curve_peak_at(time: float, curve_times: Sequence[float], curve_peaks: Sequence[float]) -> float:
    """The constant-speed curve's mean peak (m/s^2) at traverse time ``time`` (s), linear
    between the curve's points (sorted by time). Raises :class:`CurveRangeError` outside the
    curve's time range."""
    t, p = _curve(curve_times, curve_peaks)
    time = float(time)
    if not np.isfinite(time) or time < t[0] or time > t[-1]:
        raise CurveRangeError(
            f"traverse time {time} s is outside the constant-speed curve's range "
            f"[{t[0]:.4g}, {t[-1]:.4g}] s"
        )
    return float(np.interp(time, t, p))


def matched_time_reduction(
    peak: float, time: float, curve_times: Sequence[float], curve_peaks: Sequence[float]
) -> float:
    """Fraction by which mean peak ``peak`` (m/s^2) lies below the constant-speed curve
    interpolated at the method's own traverse time ``time`` (s): ``1 - peak / P_A(time)``.
    0.14 means 14 % below the curve; negative is worse than constant speed at equal time."""
    reference = curve_peak_at(time, curve_times, curve_peaks)
    if not reference > 0.0:
        raise ValueError(
            f"the constant-speed curve's peak at {time} s is {reference}, not positive"
        )
    return 1.0 - float(peak) / reference


def iqm(values: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean as rliable defines it: ``scipy.stats.trim_mean(x, 0.25)`` of the
    flattened scores, i.e. the mean after dropping ``floor(0.25 n)`` scores at each end."""
    x = np.sort(np.asarray(values, dtype=float).reshape(-1))
    if x.size == 0:
        raise ValueError("iqm of no values")
    cut = int(0.25 * x.size)
    return float(x[cut : x.size - cut].mean())


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    statistic: Callable[[np.ndarray], float] = np.mean,
    *,
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over ``values`` (resampled with
    replacement along the first axis, so a 2-D array of runs x episodes resamples runs).
    Deterministic for a ``seed``. With one value the interval is that value."""
    x = np.asarray(values, dtype=float)
    if x.shape[0] == 0:
        raise ValueError("bootstrap of no values")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if x.shape[0] == 1:
        v = float(statistic(x))
        return v, v
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.shape[0], size=(n_resamples, x.shape[0]))
    stats = np.array([statistic(x[i]) for i in idx])
    alpha = 0.5 * (1.0 - confidence)
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


@dataclass(frozen=True)
class Aggregate:
    """A score over runs (training seeds) x episodes."""

    mean: float
    ci_low: float
    ci_high: float
    iqm: float
    n_runs: int
    n_episodes: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def aggregate(
    scores: Sequence[Sequence[float]] | np.ndarray, *, seed: int = 0, n_resamples: int = 10_000
) -> Aggregate:
    """Mean, 95 % bootstrap interval of the mean (runs resampled) and IQM of a runs x episodes
    array of scores (e.g. matched-time reductions). NaN scores (unfinished episodes) make
    the aggregate NaN: an unfinished episode has no traverse time to match."""
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        x = x.reshape(1, -1)
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be a non-empty runs x episodes array, got shape {x.shape}")
    runs, episodes = x.shape
    if not np.all(np.isfinite(x)):
        nan = float("nan")
        return Aggregate(nan, nan, nan, nan, runs, episodes)
    lo, hi = bootstrap_ci(x, lambda s: float(s.mean()), seed=seed, n_resamples=n_resamples)
    return Aggregate(float(x.mean()), lo, hi, iqm(x), runs, episodes)
