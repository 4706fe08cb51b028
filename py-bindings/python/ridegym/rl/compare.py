"""``ridegym-rl compare``: every method on the same held-out episodes, the mean peak at matched
traverse time as the headline, written to ``comparison.md``, ``comparison.json`` and plots.

Methods: the constant-speed curve (the paper's method A at a sweep of cruise speeds, per
episode; its point at the episode's own speed is "constant"), PID and LQR (the Rust baselines,
on v0: same physics and episode settings as v1), the preview controller, the oracle (from the
cache ``<out>/oracle.json`` that ``ridegym-rl oracle`` fills; ``--oracle compute`` solves the
missing problems), and each learned algorithm (>= 1 training seeds; the statistics over seeds
are the mean, a 95 % bootstrap interval and the IQM). Deterministic for a ``--seed``:
``comparison.json`` holds no wall-clock values (those go to ``timing.json``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import episodes as episodes_mod
from . import metrics
from .episodes import Episode
from .methods import (
    CURVE_SPEED_RATIOS,
    V0_ENV_ID,
    Curve,
    EpisodeResult,
    OpenLoopPolicy,
    constant_speed_curves,
    default_env_id,
    extend_curves,
    load_learned,
    rollout,
)

__all__ = ["add_arguments", "compare", "find_runs", "run"]


def find_runs(paths: Sequence[str | Path]) -> dict[str, list[Path]]:
    """Run directories (with ``model.zip``, or ``model.json`` for CMA-ES) under ``paths``,
    grouped by method (``meta.json``'s "method", else its "algo", else the name before
    ``-seed``), each group sorted."""

    def is_run(d: Path) -> bool:
        return (d / "model.zip").exists() or (d / "model.json").exists()

    found: list[Path] = []
    for p in map(Path, paths):
        if is_run(p):
            found.append(p)
        elif p.is_dir():
            found += sorted(d for d in p.iterdir() if is_run(d))
        else:
            raise SystemExit(
                f"--runs: {p} is neither a run directory (with model.zip or model.json) "
                "nor a folder of them"
            )
    groups: dict[str, list[Path]] = {}
    for d in found:
        meta = json.loads((d / "meta.json").read_text()) if (d / "meta.json").exists() else {}
        algo = str(meta.get("method") or meta.get("algo") or d.name.split("-seed")[0]).lower()
        groups.setdefault(algo, []).append(d)
    return {k: sorted(v) for k, v in sorted(groups.items())}


#: The oracle's target traverse times, as multiples of the episode's constant-speed time.
ORACLE_TIME_FACTORS = (1.0, 1.2, 1.4)


def _own_point(curve: Curve, episode: Episode) -> int:
    """Index of the curve's point at the episode's own initial speed (method A itself)."""
    from .._settings import resolve

    v = float(resolve(dict(episode.settings))["initial_speed_kmh"])
    return int(np.argmin([abs(s - v) for s in curve.speeds_kmh]))


def _matched(r: EpisodeResult, curve: Curve) -> float:
    if not r.finished:
        return math.nan
    try:
        return metrics.matched_time_reduction(
            r.mean_peak, r.traverse_time, curve.times, curve.peaks
        )
    except metrics.CurveRangeError:
        return math.nan


def _row(r: EpisodeResult, curve: Curve) -> dict[str, Any]:
    d = r.as_dict()
    d.pop("trace", None)
    d["matched_time_reduction"] = _matched(r, curve)
    return d


def _learning_curve(
    run_dir: Path,
    episodes: Sequence[Episode],
    curves: dict[str, Curve],
    env_id: str,
    max_points: int,
    num_threads: int,
) -> list[dict[str, Any]]:
    index = run_dir / "checkpoints" / "index.csv"
    if not index.exists():
        return []
    with open(index, newline="") as f:
        rows = list(csv.DictReader(f))
    if len(rows) > max_points:
        pick = np.unique(np.linspace(0, len(rows) - 1, max_points).round().astype(int))
        rows = [rows[i] for i in pick]
    out = []
    for row in rows:
        path = Path(row["path"])
        if not path.is_absolute():
            path = (
                run_dir / path if (run_dir / path).exists() else run_dir / "checkpoints" / path.name
            )
        pol = load_learned(path, expected_env_id=env_id)
        res = rollout(pol, episodes, method="learned", env_id=env_id, num_threads=num_threads)
        scores = [_matched(r, curves[r.episode]) for r in res]
        out.append(
            {
                "env_steps": int(float(row["env_steps"])),
                "wall_s": float(row["wall_s"]),
                "matched_time_reduction": float(np.mean(scores)),
                "finished": int(sum(r.finished for r in res)),
            }
        )
    return out


def _fmt(v: float, pct: bool = False, digits: int = 2) -> str:
    if v is None or not np.isfinite(v):
        return "-"
    return f"{100 * v:+.1f}%" if pct else f"{v:.{digits}f}"


def compare(
    episodes: Sequence[Episode],
    *,
    runs: dict[str, list[Path]] | None = None,
    out: Path,
    seed: int = 0,
    env_id: str | None = None,
    oracle: str = "cache",
    oracle_generations: int = 20,
    oracle_popsize: int = 10,
    learning_episodes: Sequence[Episode] | None = None,
    max_checkpoints: int = 8,
    baselines: Sequence[str] = ("pid", "lqr", "preview"),
    curve_ratios: Sequence[float] | None = None,
    oracle_at_methods: bool = True,
    oracle_sets: Sequence[str] = ("paper",),
    oracle_refine: int = 0,
    plots: bool = True,
    num_threads: int = 0,
    log: Any = print,
) -> dict[str, Any]:
    """Runs the comparison and writes ``out/comparison.{json,md}``, ``out/timing.json`` and
    the plots. Returns the JSON document."""
    from ..baselines import LQR, PID
    from . import oracle as oracle_mod
    from .preview import PreviewController

    out.mkdir(parents=True, exist_ok=True)
    env_id = env_id or default_env_id()
    runs = runs or {}
    timing: dict[str, float] = {}
    t0 = time.time()
    # Learned policies first, so a model for another env version is refused before any work.
    learned: dict[str, list[Any]] = {
        algo: [load_learned(d, expected_env_id=env_id) for d in dirs] for algo, dirs in runs.items()
    }

    names = [e.name for e in episodes]
    if len(set(names)) != len(names):
        raise ValueError(f"episode names must be unique, got {names}")
    log(f"compare: constant-speed curves of {len(episodes)} episodes")
    ratios = tuple(curve_ratios) if curve_ratios else CURVE_SPEED_RATIOS
    curves_list = constant_speed_curves(episodes, ratios=ratios, num_threads=num_threads)
    timing["curves_s"] = time.time() - t0

    results: dict[str, list[EpisodeResult]] = {}
    own = [_own_point(c, e) for c, e in zip(curves_list, episodes, strict=True)]
    results["constant"] = [c.results[k] for c, k in zip(curves_list, own, strict=True)]
    factories = {"pid": PID, "lqr": LQR, "preview": PreviewController}
    for name in baselines:
        t = time.time()
        log(f"compare: {name}")
        results[name] = rollout(
            factories[name](),
            episodes,
            method=name,
            env_id=V0_ENV_ID,
            trace=True,
            num_threads=num_threads,
        )
        timing[f"{name}_s"] = time.time() - t
    learned_results: dict[str, list[list[EpisodeResult]]] = {}
    for algo, pols in learned.items():
        t = time.time()
        log(f"compare: {algo} ({len(pols)} seeds)")
        learned_results[algo] = [
            rollout(p, episodes, method=algo, env_id=env_id, trace=True, num_threads=num_threads)
            for p in pols
        ]
        timing[f"{algo}_s"] = time.time() - t

    # Oracle: cached solutions at the episodes' default targets, or solve the missing ones.
    oracle_rows: list[Any] = []
    if oracle != "off":
        cache = out / "oracle.json"
        targets = {
            c.episode: [c.times[k] * f for f in ORACLE_TIME_FACTORS]
            for c, k in zip(curves_list, own, strict=True)
        }
        if oracle_at_methods:
            for name, ts in _method_times(episodes, results, learned_results).items():
                targets[name] = _merge_targets(targets[name], ts)
        problems = [
            (e, t)
            for e in episodes
            if str(e.tags.get("set", "custom")) in oracle_sets
            for t in targets[e.name]
        ]
        if oracle == "compute":
            # Solves the missing problems into the cache, which is then read as in "cache"
            # mode (so solutions at other targets, and refined ones, are used too). Missing:
            # no feasible cached solution at that target under any budget (a cheaper budget
            # for new targets does not redo the old ones).
            t = time.time()
            solved = _cached_targets(cache)
            from .._settings import resolve as _resolve

            problems = [
                (e, tgt)
                for e, tgt in problems
                if not any(
                    abs(tgt - t2) < 1e-6
                    and oracle_mod.same_settings(s2, _resolve(dict(e.settings)))
                    for t2, s2 in solved.get(e.name, [])
                )
            ]
            oracle_mod.solve(
                problems,
                generations=oracle_generations,
                popsize=oracle_popsize,
                seed=seed,
                cache=cache,
                num_threads=num_threads,
                log=log,
            )
            timing["oracle_s"] = time.time() - t
        if cache.exists():
            # Every cached solution for these episodes (same settings), whatever its target
            # and budget: per target the best feasible one (each is a real profile, so the
            # lowest mean peak is the tightest bound found).
            from .._settings import resolve

            stored = [
                oracle_mod.OracleResult(**v)
                for v in json.loads(cache.read_text()).values()
                if "settings" in v
            ]
            for e in episodes:
                s = resolve(dict(e.settings))
                mine = [
                    o
                    for o in stored
                    if o.episode == e.name and oracle_mod.same_settings(o.settings, s)
                ]
                for tgt in sorted({round(o.target_time, 6) for o in mine}):
                    cands = [o for o in mine if round(o.target_time, 6) == tgt]
                    oracle_rows.append(
                        max(cands, key=lambda r: (r.feasible, -r.mean_peak, r.evaluations))
                    )

    if oracle_refine > 0 and oracle_rows:
        t = time.time()
        oracle_rows = _refine_oracle(
            oracle_rows,
            episodes,
            results,
            learned_results,
            oracle_refine,
            oracle_popsize,
            seed,
            out / "oracle.json",
            num_threads,
            log,
        )
        timing["oracle_refine_s"] = time.time() - t

    # Widen each constant-speed curve to cover every method's traverse time.
    needed: dict[str, list[float]] = {e.name: [] for e in episodes}
    for rs in [*results.values(), *[r for runs_ in learned_results.values() for r in runs_]]:
        for r in rs:
            needed[r.episode].append(r.traverse_time)
    for o in oracle_rows:
        needed[o.episode].append(o.traverse_time)
    curves_list = extend_curves(curves_list, episodes, needed, num_threads=num_threads)
    curves = {c.episode: c for c in curves_list}

    # Learning curves on the paper's episodes present in the set (or the given ones).
    lc_eps = (
        list(learning_episodes)
        if learning_episodes is not None
        else [e for e in episodes if e.tags.get("set") == "paper"] or list(episodes)
    )
    learning: dict[str, list[list[dict[str, Any]]]] = {}
    if max_checkpoints > 0:
        t = time.time()
        for algo, dirs in runs.items():
            learning[algo] = [
                _learning_curve(d, lc_eps, curves, env_id, max_checkpoints, num_threads)
                for d in dirs
            ]
        timing["learning_curves_s"] = time.time() - t

    sets = {"all": names}
    for e in episodes:
        sets.setdefault(str(e.tags.get("set", "custom")), []).append(e.name)

    def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
        by_set = {}
        for sname, members in sets.items():
            rs = [r for r in rows if r["episode"] in members]
            if not rs:
                continue
            by_set[sname] = {
                "matched_time_reduction": float(np.mean([r["matched_time_reduction"] for r in rs])),
                "finished": int(sum(r["finished"] for r in rs)),
                "episodes": len(rs),
                **{
                    k: float(np.mean([r[k] for r in rs]))
                    for k in (
                        "mean_peak",
                        "traverse_time",
                        "wk_rms",
                        "vdv",
                        "mean_displacement_peak",
                    )
                },
            }
        return by_set

    doc: dict[str, Any] = {
        "env_id_learned": env_id,
        "env_id_baselines": V0_ENV_ID,
        "seed": seed,
        "episodes": [e.as_dict() for e in episodes],
        "curves": {name: c.as_dict() for name, c in curves.items()},
        "methods": {},
        "learned": {},
        "oracle": [o.as_dict() for o in oracle_rows],
        "learning_curves": learning,
    }
    for name, rs in results.items():
        rows = [_row(r, curves[r.episode]) for r in rs]
        doc["methods"][name] = {"episodes": rows, "summary": summary(rows)}
    for algo, per_seed in learned_results.items():
        rows_by_seed = [[_row(r, curves[r.episode]) for r in rs] for rs in per_seed]
        agg = {}
        for sname, members in sets.items():
            idx = [i for i, n in enumerate(names) if n in members]
            scores = np.array(
                [[rows[i]["matched_time_reduction"] for i in idx] for rows in rows_by_seed]
            )
            agg[sname] = metrics.aggregate(scores, seed=seed).as_dict()
            # Against the oracle at the same traverse time (where the oracle's curve covers it).
            gaps = []
            for rows in rows_by_seed:
                for i in idx:
                    g = _oracle_gap(rows[i], oracle_rows)
                    gaps.append(g)
            agg[sname]["above_oracle_mean"] = (
                float(np.mean(gaps)) if gaps and all(np.isfinite(gaps)) else math.nan
            )
            agg[sname]["finished"] = int(
                sum(rows[i]["finished"] for rows in rows_by_seed for i in idx)
            )
            agg[sname]["episodes_x_seeds"] = len(idx) * len(rows_by_seed)
        doc["learned"][algo] = {
            "runs": [str(d) for d in runs[algo]],
            "meta": [getattr(p, "meta", {}) for p in learned[algo]],
            "episodes": rows_by_seed,
            "aggregate": agg,
        }
    for name in doc["methods"]:
        for sname, s in doc["methods"][name]["summary"].items():
            gaps = [
                _oracle_gap(r, oracle_rows)
                for r in doc["methods"][name]["episodes"]
                if r["episode"] in sets[sname]
            ]
            s["above_oracle_mean"] = (
                float(np.mean(gaps)) if gaps and all(np.isfinite(gaps)) else math.nan
            )

    doc["oracle_summary"] = {}
    # The summary's row is the oracle at method A's own time (the constant-speed run at the
    # episode's initial speed): per episode, the solution whose target is nearest to it.
    a_time = {r.episode: r.traverse_time for r in results["constant"]}
    for sname, members in sets.items():
        first = {}
        for o in sorted(oracle_rows, key=lambda o: abs(o.target_time - a_time[o.episode])):
            if o.episode in members and o.episode not in first:
                first[o.episode] = o
        if first:
            reds = []
            for o in first.values():
                c = curves[o.episode]
                try:
                    reds.append(
                        metrics.matched_time_reduction(
                            o.mean_peak, o.traverse_time, c.times, c.peaks
                        )
                        if o.feasible
                        else math.nan
                    )
                except metrics.CurveRangeError:
                    reds.append(math.nan)
            doc["oracle_summary"][sname] = {
                "matched_time_reduction": float(np.mean(reds)),
                "feasible": int(sum(o.feasible for o in first.values())),
                "episodes": len(first),
                "mean_peak": float(np.mean([o.mean_peak for o in first.values()])),
                "traverse_time": float(np.mean([o.traverse_time for o in first.values()])),
            }
    (out / "comparison.json").write_text(
        json.dumps(doc, indent=1, sort_keys=True, default=float) + "\n"
    )
    (out / "comparison.md").write_text(_markdown(doc, sets))
    if plots:
        t = time.time()
        from . import plots as plots_mod

        traces = {name: rs for name, rs in results.items() if name != "constant"}
        # The oracle's profiles at method A's time, replayed open-loop for their traces.
        first = {}
        for o in sorted(oracle_rows, key=lambda o: abs(o.target_time - a_time[o.episode])):
            if o.feasible and o.episode not in first:
                first[o.episode] = o
        if first:
            by_name = {e.name: e for e in episodes}
            traces["oracle"] = rollout(
                OpenLoopPolicy([o.accels for o in first.values()]),
                [by_name[n] for n in first],
                method="oracle",
                settings_overrides=[o.replay_overrides() for o in first.values()],
                trace=True,
                num_threads=num_threads,
            )
        for algo, per_seed in learned_results.items():
            traces[algo] = per_seed[0]
        plots_mod.write_all(out, doc, curves, traces, oracle_rows, episodes)
        timing["plots_s"] = time.time() - t
    timing["total_s"] = time.time() - t0
    (out / "timing.json").write_text(json.dumps(timing, indent=1, sort_keys=True) + "\n")
    return doc


def _cached_targets(cache: Path) -> dict[str, list[tuple[float, dict[str, Any]]]]:
    """(target time, settings) of every feasible cached oracle solution, per episode name."""
    out: dict[str, list[tuple[float, dict[str, Any]]]] = {}
    if cache.exists():
        for v in json.loads(cache.read_text()).values():
            if v.get("feasible") and "settings" in v:
                out.setdefault(v["episode"], []).append((float(v["target_time"]), v["settings"]))
    return out


#: Oracle targets closer than this (s) to one already asked for are not solved again: twice
#: the oracle's traverse-time tolerance, about 0.2 m/s^2 on the constant-speed curve.
ORACLE_TARGET_SPACING_S = 0.1


def _method_times(
    episodes: Sequence[Episode],
    results: dict[str, list[EpisodeResult]],
    learned_results: dict[str, list[list[EpisodeResult]]],
) -> dict[str, list[float]]:
    """The traverse times at which the methods' own points on the paper's episodes need the
    oracle, so that "above oracle" is measured at the same traverse time (not extrapolated):
    each baseline's own time, and the fastest and slowest seed of each learned method (the
    oracle's curve is interpolated between solved times)."""
    paper = {e.name for e in episodes if e.tags.get("set") == "paper"}
    out: dict[str, list[float]] = {n: [] for n in paper}
    for name, rs in results.items():
        if name == "constant":
            continue
        for r in rs:
            if r.episode in paper and r.finished:
                out[r.episode].append(r.traverse_time)
    for per_seed in learned_results.values():
        for name in paper:
            ts = [
                r.traverse_time for rs in per_seed for r in rs if r.episode == name and r.finished
            ]
            if ts:
                out[name] += [min(ts), max(ts)]
    return out


def _merge_targets(base: Sequence[float], extra: Sequence[float]) -> list[float]:
    """``base`` plus each of ``extra`` farther than ``ORACLE_TARGET_SPACING_S`` from every
    target kept so far."""
    kept = list(base)
    for t in sorted(extra):
        if all(abs(t - k) > ORACLE_TARGET_SPACING_S for k in kept):
            kept.append(t)
    return kept


def _refine_oracle(
    rows: list[Any],
    episodes: Sequence[Episode],
    results: dict[str, list[EpisodeResult]],
    learned_results: dict[str, list[list[EpisodeResult]]],
    generations: int,
    popsize: int,
    seed: int,
    cache: Path,
    num_threads: int,
    log: Any,
) -> list[Any]:
    """Refines (:func:`ridegym.rl.oracle.refine`) every feasible oracle solution at whose
    traverse time some compared method drove, with those methods' realised profiles as
    candidate starts: the oracle then bounds each of them at its own time by construction."""
    from . import oracle as oracle_mod

    by_name = {e.name: e for e in episodes}
    named: list[tuple[str, EpisodeResult]] = [
        (name, r) for name, rs in results.items() if name != "constant" for r in rs
    ] + [
        (f"{algo}[{i}]", r)
        for algo, per_seed in learned_results.items()
        for i, rs in enumerate(per_seed)
        for r in rs
    ]
    picked, cands = [], []
    for o in rows:
        c = [
            (name, list(r.trace["a"]))
            for name, r in named
            if r.episode == o.episode
            and r.finished
            and r.trace
            and abs(r.traverse_time - o.target_time) <= o.tolerance
        ]
        # A refined row (read back from the cache) is already the refined bound there.
        if o.feasible and c and not o.refined_from:
            picked.append(o)
            cands.append(c)
    if not picked:
        return rows
    log(f"compare: refining {len(picked)} oracle solutions from the methods' own profiles")
    refined = oracle_mod.refine(
        picked,
        [by_name[o.episode] for o in picked],
        cands,
        generations=generations,
        popsize=popsize,
        seed=seed,
        cache=cache,
        num_threads=num_threads,
        log=log,
    )
    swap = {id(o): r for o, r in zip(picked, refined, strict=True)}
    return [swap.get(id(o), o) for o in rows]


def _oracle_gap(row: dict[str, Any], oracle_rows: Sequence[Any]) -> float:
    """How far ``row``'s mean peak lies above the oracle's curve of its episode, interpolated
    at its traverse time (fraction); NaN outside the oracle's solved range."""
    pts = sorted(
        (o.traverse_time, o.mean_peak)
        for o in oracle_rows
        if o.episode == row["episode"] and o.feasible
    )
    if len(pts) < 1 or not row["finished"]:
        return math.nan
    ts = [p[0] for p in pts]
    ps = [p[1] for p in pts]
    t = row["traverse_time"]
    if len(pts) == 1:
        if abs(t - ts[0]) > 0.05:
            return math.nan
        ref = ps[0]
    elif ts[0] <= t <= ts[-1]:
        ref = float(np.interp(t, ts, ps))
    else:
        return math.nan
    return row["mean_peak"] / ref - 1.0


def _tr(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


_HEADER = [
    "method",
    "matched-time reduction",
    "finished",
    "mean peak (m/s^2)",
    "traverse time (s)",
    "Wk RMS (m/s^2)",
    "VDV (m/s^1.75)",
    "disp. peak (m)",
    "above oracle",
]


def _pct(v: float) -> str:
    return _fmt(v, True)


def _markdown(doc: dict[str, Any], sets: dict[str, list[str]]) -> str:
    lines = ["# Comparison (ridegym-rl compare)", ""]
    lines += [
        f"Learned policies act on `{doc['env_id_learned']}`; constant speed, PID, LQR, the "
        f"preview controller and the oracle on `{doc['env_id_baselines']}` (identical physics "
        "and episode settings). Headline: the mean peak at matched traverse time, the reduction "
        "against the episode's constant-speed curve interpolated at the method's own traverse "
        "time (positive = better). Above oracle: how far the mean peak lies above the oracle's "
        "curve at the same traverse time (where it is solved).",
        "",
    ]
    for sname, members in sets.items():
        lines += [f"## Set `{sname}` ({len(members)} episodes)", ""]
        lines += [_tr(_HEADER), _tr(["---"] * len(_HEADER))]
        for name, m in doc["methods"].items():
            s = m["summary"].get(sname)
            if s:
                lines.append(
                    _tr(
                        [
                            name,
                            _pct(s["matched_time_reduction"]),
                            f"{s['finished']}/{s['episodes']}",
                            _fmt(s["mean_peak"]),
                            _fmt(s["traverse_time"]),
                            _fmt(s["wk_rms"]),
                            _fmt(s["vdv"]),
                            _fmt(s["mean_displacement_peak"], digits=4),
                            _pct(s["above_oracle_mean"]),
                        ]
                    )
                )
        orc = doc.get("oracle_summary", {}).get(sname)
        if orc:
            lines.append(
                _tr(
                    [
                        "oracle (T* = method A's time)",
                        _pct(orc["matched_time_reduction"]),
                        f"{orc['feasible']}/{orc['episodes']}",
                        _fmt(orc["mean_peak"]),
                        _fmt(orc["traverse_time"]),
                        "-",
                        "-",
                        "-",
                        "0",
                    ]
                )
            )
        for algo, learned in doc["learned"].items():
            a = learned["aggregate"].get(sname)
            if not a:
                continue
            rows = [r for rs in learned["episodes"] for r in rs if r["episode"] in members]
            means = {
                k: float(np.mean([r[k] for r in rows]))
                for k in ("mean_peak", "traverse_time", "wk_rms", "vdv", "mean_displacement_peak")
            }
            lines.append(
                _tr(
                    [
                        f"{algo} ({a['n_runs']} seeds)",
                        f"{_pct(a['mean'])} [{_pct(a['ci_low'])}, {_pct(a['ci_high'])}], "
                        f"IQM {_pct(a['iqm'])}",
                        f"{a['finished']}/{a['episodes_x_seeds']}",
                        _fmt(means["mean_peak"]),
                        _fmt(means["traverse_time"]),
                        _fmt(means["wk_rms"]),
                        _fmt(means["vdv"]),
                        _fmt(means["mean_displacement_peak"], digits=4),
                        _pct(a["above_oracle_mean"]),
                    ]
                )
            )
        lines.append("")
    lines += ["## Per episode (mean peak m/s^2 at traverse time s; matched-time reduction)", ""]
    methods = list(doc["methods"])
    lines += [_tr(["episode", *methods, "oracle"]), _tr(["---"] * (len(methods) + 2))]
    for e in doc["episodes"]:
        cells = [e["name"]]
        for name in methods:
            r = next(r for r in doc["methods"][name]["episodes"] if r["episode"] == e["name"])
            cells.append(
                f"{_fmt(r['mean_peak'])} at {_fmt(r['traverse_time'])} "
                f"({_pct(r['matched_time_reduction'])})"
            )
        curve = doc["curves"][e["name"]]
        ocells = []
        for o in doc["oracle"]:
            if o["episode"] != e["name"] or not o["feasible"]:
                continue
            try:
                red = metrics.matched_time_reduction(
                    o["mean_peak"], o["traverse_time"], curve["times"], curve["peaks"]
                )
            except metrics.CurveRangeError:
                red = math.nan
            ocells.append(f"{o['mean_peak']:.2f} at {o['traverse_time']:.2f} ({_pct(red)})")
        cells.append("; ".join(ocells) or "-")
        lines.append(_tr(cells))
    budgets = "; ".join(
        f"{o['episode']}@{o['target_time']:.2f}s: {o['evaluations']} simulations"
        for o in doc["oracle"]
    )
    lines += ["", "Oracle budgets: " + (budgets or "none cached (run `ridegym-rl oracle`)"), ""]
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``ridegym-rl compare`` options."""
    p.add_argument(
        "--runs",
        nargs="*",
        default=[],
        metavar="DIR",
        help="training run directories (with model.zip), or folders of them",
    )
    p.add_argument(
        "--episodes", default="paper,random", help="held-out sets, comma-separated: paper, random"
    )
    p.add_argument("--n-random", type=int, default=16, help="size of the random held-out set")
    p.add_argument("--out", type=Path, default=Path("comparison"))
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap intervals")
    p.add_argument(
        "--env-id",
        default=None,
        help="env id the learned policies must have been trained on (default: ridegym.rl's)",
    )
    p.add_argument(
        "--oracle",
        choices=("cache", "compute", "off"),
        default="cache",
        help="use cached oracle solutions, solve missing ones, or none",
    )
    p.add_argument(
        "--no-oracle-at-methods",
        action="store_true",
        help="solve the oracle only at multiples of method A's time, not also at each "
        "method's own traverse time on the paper's episodes",
    )
    p.add_argument(
        "--oracle-sets",
        default="paper",
        help="held-out sets whose episodes get oracle solutions, comma-separated (default "
        "paper: a solve costs minutes per episode and target)",
    )
    p.add_argument(
        "--oracle-refine",
        type=int,
        default=0,
        metavar="GENERATIONS",
        help="refine the oracle at the methods' own traverse times over open-loop "
        "profiles, starting from the methods' realised ones (0: off)",
    )
    p.add_argument("--oracle-generations", type=int, default=20)
    p.add_argument("--oracle-popsize", type=int, default=10)
    p.add_argument(
        "--max-checkpoints",
        type=int,
        default=8,
        help="checkpoints per run evaluated for the learning curves (0: none)",
    )
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--threads", type=int, default=0, help="Rust threads (0: rayon's default)")


def run(args: argparse.Namespace) -> int:
    """``ridegym-rl compare``."""
    from .methods import EnvVersionMismatch

    eps = episodes_mod.held_out(
        [s.strip() for s in args.episodes.split(",") if s.strip()], n_random=args.n_random
    )
    try:
        compare(
            eps,
            runs=find_runs(args.runs),
            out=Path(args.out),
            seed=args.seed,
            env_id=args.env_id,
            oracle=args.oracle,
            oracle_generations=args.oracle_generations,
            oracle_popsize=args.oracle_popsize,
            oracle_at_methods=not args.no_oracle_at_methods,
            oracle_refine=args.oracle_refine,
            oracle_sets=tuple(x.strip() for x in args.oracle_sets.split(",") if x.strip()),
            max_checkpoints=args.max_checkpoints,
            plots=not args.no_plots,
            num_threads=args.threads,
        )
    except EnvVersionMismatch as e:
        raise SystemExit(f"ridegym-rl compare: {e}") from None
    print(f"wrote {Path(args.out) / 'comparison.md'}, comparison.json and plots")
    return 0


if __name__ == "__main__":
    _p = argparse.ArgumentParser(prog="python -m ridegym.rl.compare")
    add_arguments(_p)
    raise SystemExit(run(_p.parse_args()))
