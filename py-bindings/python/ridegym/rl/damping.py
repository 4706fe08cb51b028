"""Learned damping policies against the tuned semi-active baselines (``ridegym-rl damping``).

Every method drives ``ridegym/SemiActive-v0`` on the same held-out ISO 8608 roads (one episode
per road seed, the env seeded with it, as ``semi_active_tune`` reports its baselines); the
metric is the episode's Wk-weighted RMS of the chassis vertical acceleration (m/s^2, the
summary's ``weighted_rms_m_per_s2``), averaged over the roads. The baselines are the rows of
the tuning record that ``cargo run --release -p ridegym-control --example semi_active_tune``
writes (``baselines/control/tuning/semi_active.json``), run here through
:class:`ridegym.DampingBaseline`; a learned method is every ``<algo>-seed<N>`` run of a
directory, reported as the mean over its seeds with a 95 % bootstrap interval over seeds, each
driven with its own training values of the settings that define its actions and observations
(:data:`INTERFACE_KEYS`: the command map, per-axle actions, the preview).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import SEMI_ACTIVE_ENV_ID
from .evaluate import run_episode

__all__ = [
    "add_arguments",
    "baselines_of_record",
    "evaluate_policy",
    "interface_settings",
    "run",
]

#: The tuning record's laws and the order of their parameters (``DampingBaseline``'s).
LAW_PARAMS: dict[str, tuple[str, ...]] = {
    "passive": ("c_f", "c_r"),
    "skyhook-on-off": (),
    "skyhook": ("c_sky_f", "c_sky_r"),
    "groundhook": ("c_gnd_f", "c_gnd_r"),
    "hybrid": ("gain_f", "gain_r", "alpha"),
    "lqr": ("force_n", "travel_m", "tyre_deflection_m"),
}
#: The semi-active laws a learned policy is measured against ("best classical").
CLASSICAL = ("skyhook", "groundhook", "hybrid", "lqr")
#: The settings that say what a learned policy's actions and observations mean: a run's own
#: values of these apply to its held-out episodes (a policy trained under the log command map
#: or per axle, driven under the record's default linear map or per corner, would be judged on
#: dampers it never commanded). Roads, speed and the reward's scale stay the record's.
INTERFACE_KEYS = (
    "damper_action",
    "damper_command_map",
    "speed_action",
    "preview_points",
    "preview_spacing_m",
    "control_period_s",
)


#: The ISO road length (m) the tuning record's episodes use when the record does not say
#: (``semi_active_tune``'s ``ISO_LENGTH_M``), so that its held-out figures are reproduced.
RECORD_ROAD_LENGTH_M = 110.0


def baselines_of_record(
    record: Mapping[str, Any], road: str = "iso8608:C, 45 km/h", lag_s: float = 0.015
) -> tuple[list[tuple[str, str, tuple[float, ...]]], list[int], dict[str, Any]]:
    """The tuned rows ``(name, law, params)``, the held-out road seeds and the episode settings
    of the tuning record's result for ``road`` at the valve lag ``lag_s``."""
    for r in record["results"]:
        if r["road"] == road and abs(float(r["lag_time_constant_s"]) - lag_s) < 1e-12:
            rows = []
            for row in r["rows"]:
                spec = dict(row["spec"])
                law = str(spec.pop("law"))
                if law not in LAW_PARAMS:
                    continue  # a law this version cannot rebuild from its parameters
                params = tuple(float(spec[k]) for k in LAW_PARAMS[law])
                rows.append((str(row["controller"]), law, params))
            settings = dict(r.get("settings", {"road_length_m": RECORD_ROAD_LENGTH_M}))
            return rows, [int(s) for s in r["held_out_seeds"]], settings
    raise ValueError(f"the tuning record has no result for road {road!r} at lag {lag_s} s")


def evaluate_policy(
    make_policy: Callable[[], Any], road_seeds: Sequence[int], settings: Mapping[str, Any]
) -> float:
    """Mean Wk RMS (m/s^2) over one episode per road seed, each driven by a fresh
    ``make_policy()`` (the LQR's observer keeps state across steps, not across episodes)."""
    values = []
    for s in road_seeds:
        info = run_episode(make_policy(), SEMI_ACTIVE_ENV_ID, {**settings, "road_seed": s}, seed=s)
        values.append(float(info["weighted_rms_m_per_s2"]))
    return float(np.mean(values))


def interface_settings(meta: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`INTERFACE_KEYS` among a run's training settings (``meta.json``'s)."""
    trained = meta.get("settings") or {}
    return {k: trained[k] for k in INTERFACE_KEYS if k in trained}


def _bootstrap(
    values: Sequence[float], resamples: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """95 % percentile bootstrap interval of the mean."""
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        return float(v.mean()), float(v.mean())
    rng = np.random.default_rng(seed)
    means = rng.choice(v, size=(resamples, v.size), replace=True).mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``ridegym-rl damping`` options."""
    p.add_argument("--runs", nargs="*", default=[], help="directories of <algo>-seed<N> runs")
    p.add_argument(
        "--tuning",
        required=True,
        help="the baselines' tuning record (baselines/control/tuning/semi_active.json)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="SemiActive-v0 setting of every episode (JSON value), over the record's own"
        " (road_length_m 110 unless it says), e.g. damper_action=axle",
    )
    p.add_argument("--out", type=Path, default=None, help="also write the table as JSON here")


def run(args: argparse.Namespace) -> int:
    """Prints the table: each method's mean Wk RMS on the held-out roads and its change
    against the best tuned semi-active law (skyhook, groundhook, hybrid, LQR) and the tuned
    passive dampers."""
    import ridegym

    from .policy import load

    rows, seeds, settings = baselines_of_record(json.loads(Path(args.tuning).read_text()))
    for kv in args.set:
        key, _, value = kv.partition("=")
        try:
            settings[key] = json.loads(value)
        except json.JSONDecodeError:
            settings[key] = value
    table: list[dict[str, Any]] = []
    for name, law, params in rows:

        def make(law: str = law, params: tuple[float, ...] = params) -> Any:
            return ridegym.DampingBaseline(law, params, **settings)

        table.append({"method": name, "wk_rms": evaluate_policy(make, seeds, settings), "law": law})
    classical = [r for r in table if r.get("law") in CLASSICAL]
    best = min(classical, key=lambda r: r["wk_rms"]) if classical else None
    passive = next((r for r in table if r["method"] == "passive (tuned)"), None)
    for d in args.runs:
        groups: dict[str, list[Path]] = {}
        for found in sorted(Path(d).glob("*-seed*")):
            groups.setdefault(found.name.rsplit("-seed", 1)[0], []).append(found)
        for algo, dirs in groups.items():
            per_seed = []
            for run_dir in dirs:
                learned = load(run_dir, SEMI_ACTIVE_ENV_ID)

                def same(p: Any = learned) -> Any:
                    return p  # stateless: one instance serves every road

                own = {**settings, **interface_settings(getattr(learned, "meta", {}))}
                per_seed.append(evaluate_policy(same, seeds, own))
            lo, hi = _bootstrap(per_seed)
            table.append(
                {
                    "method": f"{algo} ({len(dirs)} seeds)",
                    "wk_rms": float(np.mean(per_seed)),
                    "interval": [lo, hi],
                    "per_seed": per_seed,
                }
            )
    print(f"Held-out ISO 8608 roads, seeds {seeds}; mean Wk RMS (m/s^2), lower is better")
    head = "| method | Wk RMS | 95 % interval | vs best classical | vs tuned passive |"
    print(head + "\n|---|---|---|---|---|")
    for r in table:
        iv = r.get("interval")
        ivs = f"[{iv[0]:.4f}, {iv[1]:.4f}]" if iv else "-"
        rel = [
            f"{100 * (1 - r['wk_rms'] / b['wk_rms']):+.1f} %" if b else "-" for b in (best, passive)
        ]
        print(f"| {r['method']} | {r['wk_rms']:.4f} | {ivs} | {rel[0]} | {rel[1]} |")
    if args.out is not None:
        best_name = best["method"] if best else None
        args.out.write_text(
            json.dumps({"road_seeds": seeds, "best_classical": best_name, "rows": table}, indent=1)
        )
    return 0
