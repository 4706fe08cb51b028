"""The robust study (``ridegym.robust.run``) in-process against the same study as Ray tasks on a
local Ray of the same core count, for several chunk sizes, in one run: wall time, the ratio to
in-process, and Ray's overhead per task, estimated from the wall-time difference between the
smallest and the largest chunk divided by the difference in task count. Every Ray result is
checked equal to the in-process one (all fields but ``wall_time_s`` and ``threads``).

Usage: ``python benchmarks/python/bench_robust.py STUDY.toml [--cpus 2] [--chunks 1 16 256]``.
Needs the ray extra.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import ridegym.ray
import ridegym.robust


def _kept(r: dict[str, Any]) -> str:
    return json.dumps({k: v for k, v in r.items() if k not in ("wall_time_s", "threads")})


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("study")
    p.add_argument("--cpus", type=int, default=2)
    p.add_argument("--chunks", type=int, nargs="+", default=[1, 16, 256])
    args = p.parse_args()
    import ray

    n = ridegym.robust.check(args.study)
    t0 = time.perf_counter()
    local = ridegym.robust.run(args.study, use_ray=False, threads=args.cpus)
    t_local = time.perf_counter() - t0
    print(f"{n} simulations; in-process on {args.cpus} threads: {t_local:.2f} s")
    # connect(): a local Ray whose workers have the same priority as the in-process run.
    ridegym.ray.connect(None, num_cpus=args.cpus)
    try:
        # Warm-up: the workers start and import ridegym once.
        ridegym.robust.run(args.study, chunk=max(args.chunks), progress=False)
        rows = []
        for c in args.chunks:
            t0 = time.perf_counter()
            r = ridegym.robust.run(args.study, chunk=c, progress=False)
            wall = time.perf_counter() - t0
            assert _kept(r) == _kept(local), f"chunk {c}: differs from the in-process result"
            # Two waves, each cut into chunks of c (the first: designs + initial x (s + 1)).
            tasks = sum(math.ceil(w / c) for w in _waves(r))
            rows.append((c, tasks, wall))
            print(
                f"chunk {c:>5}: {tasks:>6} tasks, {wall:8.2f} s, {wall / t_local:5.2f}x in-process",
                flush=True,
            )
        (c0, k0, w0), (c1, k1, w1) = rows[0], rows[-1]
        if k0 != k1:
            print(f"overhead per task: {(w0 - w1) / (k0 - k1) * 1e3:.2f} ms (chunk {c0} vs {c1})")
    finally:
        ray.shutdown()


def _waves(r: dict[str, Any]) -> tuple[int, int]:
    """The two waves' sizes, from the result (the study's simulation count rule)."""
    s, n = len(r["scenarios"]), len(r["designs"])
    first = (n + 1) * (s + 1)
    return first, int(r["simulations"]) - first


if __name__ == "__main__":
    main()
