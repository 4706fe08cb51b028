"""Episodes under a built-in policy, one (:func:`simulate`) or many (:func:`simulate_batch`).

Both run the Rust function ``ridegym simulate`` runs (``ridegym_control::batch``), so a result
equals the CLI's ``--json`` output bit for bit, and a method letter's equals the row of
``ridegym evaluate``. Policies by name: ``constant``, ``pid``, ``lqr`` (the drivers of
:mod:`ridegym.baselines`), and the paper's methods ``A``-``D`` (a driver on its suspension: A
and B the initial 4901 N m/rad, 4400, 7400 N s/m; C and D the paper's NLPQL optimum 4607,
4270, 5800; settings that set ``k_f``, ``c_f`` or ``c_r`` are refused under a method).
Settings are those of ``gym.make`` (SpeedBumps-v0 only: the built-in policies read v0
observations).

Errors of a batch: every item's settings are checked before anything runs, and the first bad
one raises :class:`ridegym.InvalidSettingError` naming ``settings[k]``, the key and the value.
What can only fail while an item runs (the RK4 step-stability check at its env's build, a
simulation that went non-finite) is kept in that item's slot, ``BatchResult.errors[k]``, and
the other items' results are all there.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np
import numpy.typing as npt

from . import _ridegym
from ._settings import check_seed, to_json

SCALAR_FIELDS: tuple[str, ...] = tuple(_ridegym.SCALAR_FIELDS)
"""The scalar fields of a summary, in the column order of ``BatchResult.scalars``."""


class EpisodeSummary(TypedDict):
    """One episode's summary (``ridegym simulate --json``); units in the names."""

    policy: str
    """``constant``, ``pid``, ``lqr`` or the method's letter."""
    seed: int
    bump_accel_peaks_m_per_s2: list[float]
    """Peak abs(a_z) of the CG in each bump's window."""
    mean_bump_accel_peak_m_per_s2: float
    """Their mean: the paper's comparison metric."""
    bump_displacement_peaks_m: list[float]
    mean_bump_displacement_peak_m: float
    traverse_time_s: float | None
    """Front axle at the first bump to rear axle off the last; None if not reached."""
    episode_time_s: float
    final_speed_m_per_s: float
    min_speed_m_per_s: float
    weighted_rms_m_per_s2: float
    """ISO 2631-1 Wk-weighted RMS of the CG's a_z."""
    vdv_m_per_s1_75: float
    """ISO 2631-1 vibration dose value of the CG's a_z."""
    crest_factor: float
    seat_weighted_rms_m_per_s2: float
    seat_vdv_m_per_s1_75: float
    seat_crest_factor: float
    max_constraint_residual: float
    min_tyre_load_n: float
    initial_speed_kmh: float
    """The episode's (drawn if a range was given)."""
    bump_height_m: float
    bump_spacing_m: float
    completed: bool
    """Past the last bump without a simulation error."""
    error: str | None
    """The simulation's error if the episode ended on one."""


def policy_config_json(config: Mapping[str, Any] | None) -> str | None:
    """The PID's or LQR's settings as JSON (None: defaults)."""
    return None if config is None else json.dumps(dict(config), allow_nan=False)


def simulate(
    settings: Mapping[str, Any] | None = None,
    policy: str = "constant",
    *,
    seed: int = 0,
    policy_config: Mapping[str, Any] | None = None,
) -> EpisodeSummary:
    """One episode of ``settings`` (``gym.make``'s keys; defaults: the paper's road at 25 km/h)
    driven by ``policy``, the env seeded with ``seed``. ``policy_config``: the PID's or LQR's
    settings (``ridegym.baselines``' fields). Bad settings raise ``InvalidSettingError``."""
    s = check_seed(seed)
    config = policy_config_json(policy_config)
    text = _ridegym.simulate_json(to_json(dict(settings or {})), policy, s or 0, config)
    summary: EpisodeSummary = json.loads(text)
    return summary


@dataclass(frozen=True)
class BatchResult:
    """A batch's summaries, row ``k`` for item ``k``: numeric fields as numpy arrays."""

    scalars: npt.NDArray[np.float64]
    """N x len(SCALAR_FIELDS); ``traverse_time_s`` NaN where not reached, a row NaN where the
    item failed before its episode."""
    bump_accel_peaks_m_per_s2: npt.NDArray[np.float64]
    """N x the largest ``n_bumps``, NaN-padded."""
    bump_displacement_peaks_m: npt.NDArray[np.float64]
    n_bumps: npt.NDArray[np.int64]
    """Peaks per row (0 where the item failed before its episode)."""
    seed: npt.NDArray[np.uint64]
    completed: npt.NDArray[np.bool_]
    policy: list[str]
    errors: list[_ridegym.RideGymError | None]
    """None, or the item's exception (its message starts with ``item k:``)."""

    def __len__(self) -> int:
        return len(self.policy)

    def column(self, field: str) -> npt.NDArray[np.float64]:
        """The column of scalar ``field`` (one of ``SCALAR_FIELDS``)."""
        if field not in SCALAR_FIELDS:
            raise KeyError(f"{field!r} is not one of {SCALAR_FIELDS}")
        return self.scalars[:, SCALAR_FIELDS.index(field)]

    @property
    def ok(self) -> npt.NDArray[np.bool_]:
        """Items without an error."""
        return np.array([e is None for e in self.errors], dtype=bool)

    def raise_errors(self) -> None:
        """Raises the first item's error, if any."""
        for e in self.errors:
            if e is not None:
                raise e

    def summary(self, k: int) -> EpisodeSummary:
        """Item ``k`` as :func:`simulate` returns it (equal to it, bit for bit)."""
        if self.errors[k] is not None and self.n_bumps[k] == 0:
            raise self.errors[k]  # type: ignore[misc]
        row = {f: float(v) for f, v in zip(SCALAR_FIELDS, self.scalars[k], strict=True)}
        m = int(self.n_bumps[k])
        traverse = row.pop("traverse_time_s")
        err = self.errors[k]
        message = None if err is None else str(err).split(": ", 1)[-1]
        out: dict[str, Any] = {
            "policy": self.policy[k],
            "seed": int(self.seed[k]),
            "bump_accel_peaks_m_per_s2": self.bump_accel_peaks_m_per_s2[k, :m].tolist(),
            "bump_displacement_peaks_m": self.bump_displacement_peaks_m[k, :m].tolist(),
            "traverse_time_s": None if np.isnan(traverse) else traverse,
            "completed": bool(self.completed[k]),
            "error": message,
            **row,
        }
        summary: EpisodeSummary = out  # type: ignore[assignment]
        return summary

    @staticmethod
    def concatenate(parts: Sequence[BatchResult]) -> BatchResult:
        """The batches in order as one (peak arrays widened with NaN to the widest)."""
        if not parts:
            return BatchResult.from_arrays(_ridegym.simulate_batch_arrays([], ["constant"], [], 1))
        width = max(p.bump_accel_peaks_m_per_s2.shape[1] for p in parts)

        def widen(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
            pad = np.full((a.shape[0], width - a.shape[1]), np.nan)
            return np.hstack([a, pad])

        return BatchResult(
            scalars=np.vstack([p.scalars for p in parts]),
            bump_accel_peaks_m_per_s2=np.vstack(
                [widen(p.bump_accel_peaks_m_per_s2) for p in parts]
            ),
            bump_displacement_peaks_m=np.vstack(
                [widen(p.bump_displacement_peaks_m) for p in parts]
            ),
            n_bumps=np.concatenate([p.n_bumps for p in parts]),
            seed=np.concatenate([p.seed for p in parts]),
            completed=np.concatenate([p.completed for p in parts]),
            policy=[x for p in parts for x in p.policy],
            errors=[x for p in parts for x in p.errors],
        )

    @staticmethod
    def from_arrays(d: Mapping[str, Any]) -> BatchResult:
        """From the native batch's dict of arrays (``_ridegym.simulate_batch_arrays``)."""
        return BatchResult(
            scalars=d["scalars"],
            bump_accel_peaks_m_per_s2=d["bump_accel_peaks_m_per_s2"],
            bump_displacement_peaks_m=d["bump_displacement_peaks_m"],
            n_bumps=d["n_bumps"],
            seed=d["seed"],
            completed=d["completed"],
            policy=d["policy"],
            errors=d["errors"],
        )


def batch_seeds(n: int, seed: int | Sequence[int]) -> list[int]:
    """Item seeds: ``seed + k`` for an int (as ``VecEnv``'s sub-envs), else the list itself."""
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        base = check_seed(seed)
        assert base is not None
        return [(base + k) % 2**64 for k in range(n)]
    seeds = [check_seed(s) for s in seed]  # type: ignore[union-attr]
    if len(seeds) != n or any(s is None for s in seeds):
        raise _ridegym.InvalidSettingError(
            f"invalid value for `seed`: {len(seeds)} seeds"
            f" (allowed: an int, or one int per item: {n})"
        )
    return [s for s in seeds if s is not None]


def settings_json_list(settings_list: Sequence[Mapping[str, Any]]) -> list[str]:
    """Each item's settings as JSON; a value JSON cannot carry is refused naming its item."""
    out = []
    for k, s in enumerate(settings_list):
        try:
            out.append(to_json(dict(s)))
        except _ridegym.InvalidSettingError as e:
            raise _ridegym.InvalidSettingError(f"settings[{k}]: {e}") from None
    return out


def simulate_batch(
    settings_list: Sequence[Mapping[str, Any]],
    policy: str | Sequence[str] = "constant",
    *,
    threads: int = 0,
    seed: int | Sequence[int] = 0,
    policy_config: Mapping[str, Any] | None = None,
) -> BatchResult:
    """One episode per settings dict, on a local pool of ``threads`` threads (0: one per core)
    with the GIL released. ``policy``: one name for all, or one per item; ``seed``: item ``k``
    gets ``seed + k``, or give one seed per item. The results do not depend on ``threads``.
    Every item is checked before anything runs (see the module docs for the error semantics).
    """
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
        raise _ridegym.InvalidSettingError(
            f"invalid value for `threads`: {threads!r} (allowed: an int >= 0; 0: one per core)"
        )
    policies = [policy] if isinstance(policy, str) else list(policy)
    jsons = settings_json_list(settings_list)
    seeds = batch_seeds(len(jsons), seed)
    d = _ridegym.simulate_batch_arrays(
        jsons, policies, seeds, int(threads), policy_config_json(policy_config)
    )
    return BatchResult.from_arrays(d)
