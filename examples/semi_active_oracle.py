#!/usr/bin/env python3
"""How much can any damping schedule gain on one road? An open-loop "oracle" for
SemiActive-v0: CMA-ES (the ``cma`` package) over per-axle damping actions held for
``--knot-s`` seconds, knowing the whole road, started from the best constant (passive) damping
of a 5 x 5 grid, and reported against that best constant.

    python examples/semi_active_oracle.py [--road-length 40] [--road-seed 100] [--knot-s 0.1]
        [--generations 100] [--tyre paper|realistic] [--c-min FRONT REAR]

A causal policy (classical or learned) cannot beat the best open-loop schedule for the same
road and metric, so the gain found here bounds what a damping controller could add beyond
passive on that road (loosely: the search is finite, and the schedule's resolution is
``--knot-s``). Actions go through ``damper_command_map="log"``; the candidates run side by
side in one Rust vector env on the same road (``road_seed``). Needs the ``rl`` extra (cma).
"""

from __future__ import annotations

import argparse
import json
import time

import cma
import numpy as np

from ridegym import _ridegym

CONTROL_PERIOD_S = 0.01  # SemiActive-v0's default


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--road-length", type=float, default=40.0, help="m of ISO 8608 C at 45 km/h")
    p.add_argument("--road-seed", type=int, default=100)
    p.add_argument("--knot-s", type=float, default=0.1, help="s each scheduled action is held")
    p.add_argument("--generations", type=int, default=100)
    p.add_argument("--tyre", choices=["paper", "realistic"], default="paper")
    p.add_argument(
        "--c-min",
        type=float,
        nargs=2,
        default=None,
        metavar=("FRONT", "REAR"),
        help="override the dampers' c_min (N s/m)",
    )
    a = p.parse_args()
    settings: dict = {
        "road_length_m": a.road_length,
        "road_seed": a.road_seed,
        "damper_command_map": "log",
        "damper_action": "axle",
    }
    vehicle: dict[str, float] = {}
    if a.tyre == "realistic":  # env-core/data/paper-vehicle-realistic-tyre.toml's tyre
        vehicle |= {"tyre.radial_stiffness_n_per_m": 2.5e5, "tyre.radial_damping_n_s_per_m": 400.0}
    if a.c_min:
        vehicle |= {
            "front.semi_active_damper.c_min_n_s_per_m": a.c_min[0],
            "rear.semi_active_damper.c_min_n_s_per_m": a.c_min[1],
        }
    if vehicle:
        settings["vehicle"] = vehicle
    pop = 25
    venv = _ridegym.SemiActiveVecEnv([json.dumps(settings)] * pop, 0, 1)
    per_knot = max(1, round(a.knot_s / CONTROL_PERIOD_S))

    def wk_rms(schedules: np.ndarray) -> np.ndarray:
        """Wk RMS (m/s^2) of each (knots, 2) schedule, all on the same road."""
        n = len(schedules)
        obs = np.zeros((pop, venv.obs_dim), np.float32)
        venv.reset(obs, 0, None)
        rew, te, tr = np.zeros(pop, np.float32), np.zeros(pop, bool), np.zeros(pop, bool)
        out = np.full(pop, np.nan)
        act = np.zeros((pop, 2), np.float32)
        k = 0
        while np.isnan(out[:n]).any():
            act[:n] = schedules[:, min(k // per_knot, schedules.shape[1] - 1), :]
            venv.step(act, obs, rew, te, tr)
            for i, info in venv.episode_infos():
                if np.isnan(out[i]):
                    out[i] = info["weighted_rms_m_per_s2"]
            k += 1
        return out[:n]

    knots = int(np.ceil((a.road_length / 12.5 + 1.0) / a.knot_s))
    t0 = time.time()
    grid = np.array([(f, r) for f in np.linspace(-1, 1 / 3, 5) for r in np.linspace(-1, 1 / 3, 5)])
    const = wk_rms(np.repeat(grid[:, None, :], knots, axis=1))
    best_i = int(np.argmin(const))
    ref = float(const[best_i])
    print(
        f"{a.tyre} tyre, c_min {a.c_min or 'the vehicle file'}, {a.road_length} m of ISO C "
        f"(seed {a.road_seed}) at 45 km/h: best constant {ref:.4f} m/s^2 at actions "
        f"{grid[best_i]} (c_min everywhere {const[0]:.4f}); {knots} knots x 2 axles"
    )
    es = cma.CMAEvolutionStrategy(
        np.tile(np.clip(grid[best_i], -0.98, 1.0), knots),
        0.3,
        {"popsize": pop, "bounds": [-1, 1], "seed": 1, "verbose": -9},
    )
    best = ref
    for g in range(a.generations):
        xs = es.ask()
        f = wk_rms(np.array(xs).reshape(len(xs), knots, 2))
        es.tell(xs, f.tolist())
        best = min(best, float(f.min()))
        if g % 20 == 0 or g == a.generations - 1:
            print(
                f"generation {g}: best {best:.4f} m/s^2, {100 * (1 - best / ref):+.1f} % "
                f"below the best constant ({(g + 1) * pop + 25} simulations, "
                f"{time.time() - t0:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
