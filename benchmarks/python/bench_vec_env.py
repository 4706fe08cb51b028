"""Env steps per second of ridegym's vector envs, all in one run (issue 3's performance section).

Measures, at N = 1, 16, 64 (median of --repeats):
- the pure-Rust VecEnv loop (``_ridegym.bench_rust_loop``) on 1 and 2 threads;
- Python ``gymnasium.make_vec`` (the native vector env) on 1 and 2 threads, and its ratio to
  the Rust loop on the same thread count;
- gymnasium's ``SyncVectorEnv`` and ``AsyncVectorEnv`` (2 workers, shared memory) over N single
  ridegym envs;
and the same at a cheap setting (physics step 5 ms, control period 20 ms), where the binding
overhead shows. Usage: ``python benchmarks/python/bench_vec_env.py [--steps 200] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import gymnasium as gym
import numpy as np

import ridegym
from ridegym import _ridegym

CHEAP = {"physics_step_s": 0.005, "control_period_s": 0.02}


def median_rate(fn, repeats: int) -> float:
    return statistics.median(fn() for _ in range(repeats))


def rust_rate(n, steps, threads, settings, repeats):
    js = json.dumps(settings)
    return median_rate(lambda: _ridegym.bench_rust_loop(n, steps, threads, js, 0.3, 0), repeats)


def python_vec_rate(n, steps, threads, settings, repeats):
    v = gym.make_vec(ridegym.ENV_ID, num_envs=n, num_threads=threads, **settings)
    actions = np.full((n, 1), 0.3, np.float32)

    def once():
        v.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(steps):
            v.step(actions)
        return n * steps / (time.perf_counter() - t0)

    rate = median_rate(once, repeats)
    v.close()
    return rate


def gym_vec_rate(kind, n, steps, settings, repeats):
    fns = [lambda: ridegym.SpeedBumpsEnv(**settings) for _ in range(n)]
    if kind == "sync":
        v = gym.vector.SyncVectorEnv(fns, autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP)
    else:
        # AsyncVectorEnv runs one process per env; "2 workers" on 2 cores = N processes sharing
        # them, which is what gymnasium offers (it has no worker-pool option).
        v = gym.vector.AsyncVectorEnv(
            fns, shared_memory=True, autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP
        )
    actions = np.full((n, 1), 0.3, np.float32)

    def once():
        v.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(steps):
            v.step(actions)
        return n * steps / (time.perf_counter() - t0)

    rate = median_rate(once, repeats)
    v.close()
    return rate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=200, help="vector steps per repeat")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64])
    p.add_argument("--no-async", action="store_true", help="skip AsyncVectorEnv")
    args = p.parse_args()
    for label, settings in [
        ("default (dt 1 ms, control 100 ms)", {}),
        ("cheap (dt 5 ms, control 20 ms)", CHEAP),
    ]:
        print(f"\n== {label}: env steps per second, median of {args.repeats} ==")
        print(
            f"{'N':>4} {'rust 1T':>10} {'rust 2T':>10} {'scale':>6} {'py 1T':>10} {'py/rs 1T':>8} "
            f"{'py 2T':>10} {'py/rs 2T':>8} {'sync':>10} {'async':>10} {'py2T/sync':>9} "
            f"{'py2T/async':>10}"
        )
        for n in args.sizes:
            r1 = rust_rate(n, args.steps, 1, settings, args.repeats)
            r2 = rust_rate(n, args.steps, 2, settings, args.repeats)
            p1 = python_vec_rate(n, args.steps, 1, settings, args.repeats)
            p2 = python_vec_rate(n, args.steps, 2, settings, args.repeats)
            sync_steps = max(10, args.steps // 4)
            s = gym_vec_rate("sync", n, sync_steps, settings, args.repeats)
            a = (
                float("nan")
                if args.no_async
                else gym_vec_rate("async", n, sync_steps, settings, max(1, args.repeats // 2))
            )
            print(
                f"{n:>4} {r1:>10.0f} {r2:>10.0f} {r2 / r1:>6.2f} {p1:>10.0f} {p1 / r1:>8.3f} "
                f"{p2:>10.0f} {p2 / r2:>8.3f} {s:>10.0f} {a:>10.0f} {p2 / s:>9.2f} {p2 / a:>10.2f}"
            )


if __name__ == "__main__":
    main()
