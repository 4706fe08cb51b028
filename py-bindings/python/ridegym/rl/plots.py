"""The comparison's plots (matplotlib, Agg backend, PNG): the Pareto plane, learning curves,
the speed profile over the road and the peaks per bump."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .episodes import Episode
from .methods import Curve, EpisodeResult, Road, wheelbase_of

__all__ = ["write_all"]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()  # titles of stacked panels clear the axis labels above them
    # No timestamp in the metadata, so a re-run writes the same bytes.
    fig.savefig(path, dpi=110, bbox_inches="tight", metadata={"Software": None})
    _plt().close(fig)


def pareto(
    out: Path,
    doc: Mapping[str, Any],
    curves: Mapping[str, Curve],
    oracle_rows: Sequence[Any],
    episodes: Sequence[Episode],
) -> Path:
    """Mean peak against traverse time, one panel per episode (up to 4): the constant-speed
    curve, the oracle's curve and each method's point (learned: one point per seed)."""
    plt = _plt()
    shown = [e for e in episodes if e.tags.get("set") == "paper"][:4] or list(episodes)[:4]
    fig, axes = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 3.8), squeeze=False)
    markers = "osD^v<>Pp*"
    for ax, e in zip(axes[0], shown, strict=False):
        c = curves[e.name]
        order = np.argsort(c.times)
        ax.plot(
            np.array(c.times)[order],
            np.array(c.peaks)[order],
            "-",
            color="0.4",
            label="constant speed",
        )
        orc = sorted(
            (o.traverse_time, o.mean_peak)
            for o in oracle_rows
            if o.episode == e.name and o.feasible
        )
        if orc:
            ax.plot([o[0] for o in orc], [o[1] for o in orc], "k--*", label="oracle")
        k = 0
        for name, m in doc["methods"].items():
            r = next(r for r in m["episodes"] if r["episode"] == e.name)
            if r["finished"]:
                ax.plot(r["traverse_time"], r["mean_peak"], markers[k % len(markers)], label=name)
            k += 1
        for algo, learned in doc["learned"].items():
            pts = [
                (r["traverse_time"], r["mean_peak"])
                for rows in learned["episodes"]
                for r in rows
                if r["episode"] == e.name and r["finished"]
            ]
            if pts:
                ax.plot(
                    [p[0] for p in pts],
                    [p[1] for p in pts],
                    markers[k % len(markers)],
                    alpha=0.7,
                    label=f"{algo} (seeds)",
                )
            k += 1
        ax.set_title(e.name, fontsize=9)
        ax.set_xlabel("traverse time (s)")
        ax.set_ylabel("mean peak |a_z| (m/s^2)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    path = out / "pareto.png"
    _save(fig, path)
    return path


def learning_curves(out: Path, doc: Mapping[str, Any]) -> Path | None:
    """Matched-time reduction of the checkpoints against env steps and wall time."""
    if not any(any(lc for lc in per) for per in doc["learning_curves"].values()):
        return None
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for algo, per_seed in doc["learning_curves"].items():
        for s, lc in enumerate(per_seed):
            if not lc:
                continue
            x = [p["env_steps"] for p in lc]
            w = [p["wall_s"] for p in lc]
            y = [100 * p["matched_time_reduction"] for p in lc]
            kw = {"label": algo} if s == 0 else {}
            color = f"C{list(doc['learning_curves']).index(algo)}"
            a1.plot(x, y, "-o", ms=3, color=color, alpha=0.7, **kw)
            a2.plot(w, y, "-o", ms=3, color=color, alpha=0.7)
    for name, m in doc["methods"].items():
        if name in ("preview", "pid", "lqr"):
            s = m["summary"].get("paper") or m["summary"]["all"]
            for ax in (a1, a2):
                ax.axhline(100 * s["matched_time_reduction"], ls=":", color="0.5")
                ax.text(
                    ax.get_xlim()[0],
                    100 * s["matched_time_reduction"],
                    name,
                    fontsize=7,
                    va="bottom",
                )
    a1.set_xlabel("env steps")
    a2.set_xlabel("wall time (s)")
    for ax in (a1, a2):
        ax.set_ylabel("matched-time reduction (%)")
        ax.grid(alpha=0.3)
    a1.legend(fontsize=7)
    path = out / "learning_curves.png"
    _save(fig, path)
    return path


def _bumps(ax: Any, e: Episode) -> None:
    road = Road.of(e.settings, wheelbase_of(e.settings))
    for s in road.starts:
        ax.axvspan(s, s + road.width, color="orange", alpha=0.3, lw=0)
        ax.axvline(s + road.wheelbase, color="orange", ls=":", lw=0.8)


def speed_profiles(
    out: Path, traces: Mapping[str, Sequence[EpisodeResult]], episodes: Sequence[Episode]
) -> Path:
    """Speed against front-axle position on the first two paper episodes (or the first two),
    bumps shaded, the front-axle position of each rear impact dotted."""
    plt = _plt()
    shown = [e for e in episodes if e.tags.get("set") == "paper"][:2] or list(episodes)[:2]
    fig, axes = plt.subplots(len(shown), 1, figsize=(9, 3.2 * len(shown)), squeeze=False)
    for ax, e in zip(axes[:, 0], shown, strict=False):
        _bumps(ax, e)
        for name, rs in traces.items():
            r = next((r for r in rs if r.episode == e.name), None)
            # A v1 run without per-step positions in its infos has no x to plot.
            if r is not None and r.trace and r.trace["x"] and np.ptp(r.trace["x"]) > 0.0:
                ax.plot(r.trace["x"], np.array(r.trace["v"]) * 3.6, label=name, lw=1.2)
        ax.set_title(f"{e.name}: bumps shaded, rear-axle impacts dotted", fontsize=9)
        ax.set_xlabel("front-axle position (m)")
        ax.set_ylabel("speed (km/h)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=3)
    path = out / "speed_profile.png"
    _save(fig, path)
    return path


def peaks_per_bump(
    out: Path, doc: Mapping[str, Any], oracle_rows: Sequence[Any], episodes: Sequence[Episode]
) -> Path:
    """Peak |a_z| at each bump, per method, on the first paper episode (or the first)."""
    plt = _plt()
    e = next((e for e in episodes if e.tags.get("set") == "paper"), episodes[0])
    rows: list[tuple[str, list[float]]] = []
    for name, m in doc["methods"].items():
        rows.append((name, next(r for r in m["episodes"] if r["episode"] == e.name)["peaks"]))
    for algo, learned in doc["learned"].items():
        per = [r["peaks"] for rs in learned["episodes"] for r in rs if r["episode"] == e.name]
        if per and all(len(p) == len(per[0]) for p in per):
            rows.append((f"{algo} (mean of seeds)", list(np.mean(per, axis=0))))
    orc = sorted(
        (o for o in oracle_rows if o.episode == e.name and o.feasible), key=lambda o: o.target_time
    )
    if orc:
        rows.append((f"oracle @ {orc[0].traverse_time:.2f} s", orc[0].peaks))
    fig, ax = plt.subplots(figsize=(8, 3.8))
    n = max(len(p) for _, p in rows)
    w = 0.8 / len(rows)
    for k, (name, p) in enumerate(rows):
        ax.bar(np.arange(len(p)) + k * w, p, w, label=name)
    ax.set_xticks(np.arange(n) + 0.4 - w / 2, [f"bump {i + 1}" for i in range(n)])
    ax.set_ylabel("peak |a_z| (m/s^2)")
    ax.set_title(e.name, fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3, axis="y")
    path = out / "peaks_per_bump.png"
    _save(fig, path)
    return path


def write_all(
    out: Path,
    doc: Mapping[str, Any],
    curves: Mapping[str, Curve],
    traces: Mapping[str, Sequence[EpisodeResult]],
    oracle_rows: Sequence[Any],
    episodes: Sequence[Episode],
) -> list[Path]:
    """Every plot of the comparison into ``out``."""
    paths = [
        pareto(out, doc, curves, oracle_rows, episodes),
        speed_profiles(out, traces, episodes),
        peaks_per_bump(out, doc, oracle_rows, episodes),
    ]
    lc = learning_curves(out, doc)
    return paths + ([lc] if lc else [])
