#!/usr/bin/env python3
"""Env steps/s through `ridegym serve` over loopback vs the in-process vector env, same run.

    python benchmarks/python/bench_server.py [--server-cmd "target/release/ridegym serve"]
        [--env-id ridegym/SpeedBumps-v0] [--sizes 1 16 64] [--seconds 3]

Starts the server (the command gets `--bind tcp://127.0.0.1:PORT` appended), then for each
N steps a `ridegym.remote.RemoteVectorEnv` and, when the native module is importable,
`gymnasium.make_vec(env_id, N, vectorization_mode="vector_entry_point")`, for about
`--seconds` each; prints steps/s, their ratio, and the N = 1 round-trip latencies (median
of ping and of step, and step minus the in-process step = the server's overhead).
Goal (issue 6): ratio >= 0.9 at N = 64; step overhead < 100 us at N = 1.
"""

from __future__ import annotations

import argparse
import pathlib
import shlex
import socket
import subprocess
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "py-bindings" / "python"))

from ridegym.remote import RemoteVectorEnv  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def throughput(env, n: int, seconds: float) -> tuple[float, list[float]]:
    env.reset(seed=1)
    actions = np.zeros(env.action_space.shape, dtype=np.float32)
    times = []
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        t = time.perf_counter()
        env.step(actions)
        times.append(time.perf_counter() - t)
        steps += n
    return steps / (time.perf_counter() - t0), times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--server-cmd", default=str(ROOT / "target/release/ridegym") + " serve")
    p.add_argument("--env-id", default="ridegym/SpeedBumps-v0")
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64])
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args()

    address = f"tcp://127.0.0.1:{free_port()}"
    proc = subprocess.Popen([*shlex.split(args.server_cmd), "--bind", address])
    try:
        time.sleep(0.5)
        try:
            import gymnasium as gym

            import ridegym  # noqa: F401

            def local(n):
                return gym.make_vec(
                    args.env_id, num_envs=n, vectorization_mode="vector_entry_point"
                )

            local(1).close()
        except Exception as e:  # native module not built
            print(f"in-process env unavailable ({e}); remote figures only")
            local = None
        print(f"{'N':>4} {'in-process steps/s':>20} {'remote steps/s':>16} {'ratio':>6}")
        step_local_n1 = float("nan")
        for n in args.sizes:
            far = RemoteVectorEnv(address, n, timeout_s=60, env_id=args.env_id)
            remote_sps, _ = throughput(far, n, args.seconds)
            far.close()
            local_sps = float("nan")
            if local is not None:
                env = local(n)
                local_sps, times = throughput(env, n, args.seconds)
                if n == 1:
                    step_local_n1 = float(np.median(times)) * 1e6
                env.close()
            print(f"{n:>4} {local_sps:>20.0f} {remote_sps:>16.0f} {remote_sps / local_sps:>6.3f}")
        far = RemoteVectorEnv(address, 1, timeout_s=60, env_id=args.env_id)
        far.reset(seed=2)
        a = np.zeros(far.action_space.shape, dtype=np.float32)
        pings, steps = [], []
        for _ in range(2000):
            t = time.perf_counter()
            far.ping()
            pings.append(time.perf_counter() - t)
            t = time.perf_counter()
            far.step(a)
            steps.append(time.perf_counter() - t)
        far.close()
        ping_us = float(np.median(pings)) * 1e6
        step_us = float(np.median(steps)) * 1e6
        print(
            f"N=1 round trip (median): ping {ping_us:.1f} us, step {step_us:.1f} us, "
            f"in-process step {step_local_n1:.1f} us, overhead {step_us - step_local_n1:.1f} us"
        )
    finally:
        proc.terminate()
        proc.wait(timeout=10)


if __name__ == "__main__":
    main()
