"""The held-out episodes of the comparison: named sets of episode settings (dicts of the env's
settings keys), each with a seed that training never uses.

- ``paper``: the paper's road (five 60 mm x 400 mm arc bumps 10 m apart) at 25 and 45 km/h,
  with the initial suspension (k_f = 4901 N m/rad, c_f = 4400, c_r = 7400 N s/m; the vehicle
  file's values) and the optimised one (the paper's NLPQL result, Table 5: 4607, 4270, 5800, the
  default "optimal" suspension of ``ridegym evaluate``).
- ``random``: ``n`` episodes with the initial speed in [15, 45] km/h, bump height in
  [0.03, 0.10] m, spacing in [6, 20] m and the suspension within the paper's bounds (Table 2:
  k_f in [4400, 5300], c_f in [3400, 5400], c_r in [5800, 9000]), drawn once here with numpy
  from the set's seed. The drawn values are written into each episode's settings as fixed
  values (no ``*_range_*`` keys), so every method, and the constant-speed sweep, sees exactly
  the same road and vehicle whatever env version or seeding it runs with.

Training uses seeds below ``TRAINING_SEED_LIMIT`` (10**6); every held-out seed is at least
``HELD_OUT_SEED_BASE`` (10**9).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "COMPARISON_PHYSICS",
    "HELD_OUT_SEED_BASE",
    "INITIAL_SUSPENSION",
    "OPTIMISED_SUSPENSION",
    "SET_NAMES",
    "SUSPENSION_BOUNDS",
    "TRAINING_SEED_LIMIT",
    "Episode",
    "held_out",
    "paper_episodes",
    "random_episodes",
]

#: Training seeds are below this (the contract with `ridegym.rl.train`).
TRAINING_SEED_LIMIT = 1_000_000
#: Every held-out seed is at least this.
HELD_OUT_SEED_BASE = 10**9

#: The paper's initial suspension (k_f N m/rad, c_f N s/m, c_r N s/m): the vehicle file's values.
INITIAL_SUSPENSION = {"k_f": 4901.0, "c_f": 4400.0, "c_r": 7400.0}
#: The paper's NLPQL optimum (Table 5), `ridegym evaluate`'s default optimised suspension.
OPTIMISED_SUSPENSION = {"k_f": 4607.0, "c_f": 4270.0, "c_r": 5800.0}
#: The paper's design bounds of the suspension (Table 2).
SUSPENSION_BOUNDS = {"k_f": (4400.0, 5300.0), "c_f": (3400.0, 5400.0), "c_r": (5800.0, 9000.0)}

#: Ranges of the randomised held-out set (issue 9).
RANDOM_RANGES = {
    "initial_speed_kmh": (15.0, 45.0),
    "bump_height_m": (0.03, 0.10),
    "bump_spacing_m": (6.0, 20.0),
    **SUSPENSION_BOUNDS,
}

SET_NAMES = ("paper", "random")

#: The physics every method of the comparison runs with, whatever env version it acts on
#: (baselines on v0, learners on v1): v1's default integrator, so the two versions integrate
#: the same equations the same way and the methods' episodes differ only in their actions.
COMPARISON_PHYSICS: Mapping[str, Any] = {"integrator": "heun"}


@dataclass(frozen=True)
class Episode:
    """One held-out episode: its name, its complete episode settings (keys of the env's
    settings) and its reset seed (>= 10**9)."""

    name: str
    settings: Mapping[str, Any]
    seed: int
    tags: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Tuning episodes of the preview controller are training draws (tags["set"] == "training").
        if self.tags.get("set") != "training" and self.seed < HELD_OUT_SEED_BASE:
            raise ValueError(
                f"held-out episode {self.name!r}: seed {self.seed} < {HELD_OUT_SEED_BASE} "
                "may collide with training seeds"
            )

    def with_settings(self, **overrides: Any) -> Episode:
        """The same episode (name, seed) with some settings replaced (e.g. the cruise speed of
        the constant-speed sweep)."""
        return Episode(self.name, {**self.settings, **overrides}, self.seed, self.tags)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "settings": dict(self.settings),
            "seed": self.seed,
            "tags": dict(self.tags),
        }


def paper_episodes(seed: int = HELD_OUT_SEED_BASE) -> list[Episode]:
    """The paper's road at 25 and 45 km/h, initial and optimised suspension (4 episodes)."""
    out = []
    i = 0
    for speed in (25.0, 45.0):
        for label, susp in (("initial", INITIAL_SUSPENSION), ("optimised", OPTIMISED_SUSPENSION)):
            out.append(
                Episode(
                    f"paper-{speed:.0f}kmh-{label}",
                    {"initial_speed_kmh": speed, **susp, **COMPARISON_PHYSICS},
                    seed + i,
                    {"set": "paper", "suspension": label},
                )
            )
            i += 1
    return out


def random_episodes(n: int = 16, seed: int = HELD_OUT_SEED_BASE + 1_000) -> list[Episode]:
    """``n`` randomised held-out episodes drawn from ``RANDOM_RANGES`` with numpy's PCG64
    seeded by ``seed`` (>= 10**9); episode i gets reset seed ``seed + i``."""
    if seed < HELD_OUT_SEED_BASE:
        raise ValueError(
            f"random held-out seed {seed} < {HELD_OUT_SEED_BASE} may collide with training seeds"
        )
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        draw = {key: float(rng.uniform(lo, hi)) for key, (lo, hi) in RANDOM_RANGES.items()}
        # Rounded so that the settings read well in the report; the rounding is part of the draw.
        settings = {
            "initial_speed_kmh": round(draw["initial_speed_kmh"], 2),
            "bump_height_m": round(draw["bump_height_m"], 4),
            "bump_spacing_m": round(draw["bump_spacing_m"], 3),
            "k_f": round(draw["k_f"], 1),
            "c_f": round(draw["c_f"], 1),
            "c_r": round(draw["c_r"], 1),
            **COMPARISON_PHYSICS,
        }
        out.append(Episode(f"random-{i:02d}", settings, seed + i, {"set": "random"}))
    return out


def held_out(
    names: Iterable[str] = SET_NAMES, *, n_random: int = 16, seed: int | None = None
) -> list[Episode]:
    """The held-out episodes of the named sets, in order. ``seed`` (>= 10**9) shifts the seeds
    of every set (default: the fixed seeds above)."""
    out: list[Episode] = []
    for name in names:
        if name == "paper":
            out += paper_episodes() if seed is None else paper_episodes(seed)
        elif name == "random":
            out += (
                random_episodes(n_random)
                if seed is None
                else random_episodes(n_random, seed + 1_000)
            )
        else:
            raise ValueError(f"episodes: unknown set {name!r}; allowed: {', '.join(SET_NAMES)}")
    return out
