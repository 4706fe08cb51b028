#!/usr/bin/env python3
"""Episodes/s of `ridegym.ray.sweep` against the local `ridegym.simulate_batch` at the same
core count, and the overhead per Ray task, in one run.

    python benchmarks/python/bench_sweep.py [--items 64] [--cpus 2] [--chunks 1 4 16]
        [--address HOST:PORT]

Without `--address` it starts a local Ray with `--cpus` CPUs (one node: the task overhead
without the network); with one, it uses that cluster. The items are the paper's road at
15-45 km/h under the constant policy (~0.2 s of one quiet core each). For each chunk size:
wall time of the sweep, its ratio to `simulate_batch(threads=cpus)` (speed-up < 1 means the
sweep is slower), and the overhead per task, (sweep - local) / tasks. The results are checked
equal to the local ones bit for bit.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "py-bindings" / "python"))

import ray  # noqa: E402

import ridegym  # noqa: E402
from ridegym import ray as rg_ray  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--items", type=int, default=64)
    p.add_argument("--cpus", type=int, default=2)
    p.add_argument("--chunks", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--address", default=None)
    a = p.parse_args()
    items = [{"initial_speed_kmh": 15.0 + 30.0 * k / max(a.items - 1, 1)} for k in range(a.items)]
    rg_ray.connect(a.address, num_cpus=a.cpus)
    # Warm up the workers (their first task imports ridegym).
    rg_ray.sweep(items[: a.cpus], chunk=1, progress=False)
    t0 = time.perf_counter()
    local = ridegym.simulate_batch(items, threads=a.cpus)
    t_local = time.perf_counter() - t0
    print(
        f"items {a.items}, cpus {a.cpus}: simulate_batch {t_local:.2f} s "
        f"({a.items / t_local:.1f} episodes/s)"
    )
    print("| chunk | tasks | sweep s | episodes/s | speed-up vs local | overhead per task ms |")
    print("|---|---|---|---|---|---|")
    for chunk in a.chunks:
        t0 = time.perf_counter()
        out = rg_ray.sweep(items, chunk=chunk, progress=False)
        t = time.perf_counter() - t0
        assert out.scalars.tobytes() == local.scalars.tobytes(), "sweep != local"
        tasks = -(-a.items // chunk)
        print(
            f"| {chunk} | {tasks} | {t:.2f} | {a.items / t:.1f} | {t_local / t:.2f} | "
            f"{1e3 * (t - t_local) / tasks:.1f} |"
        )
    ray.shutdown()


if __name__ == "__main__":
    main()
