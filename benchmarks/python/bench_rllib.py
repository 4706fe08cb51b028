"""Env steps per second of RLlib sampling against the SB3 path and the raw Rust vector env, in
one run, at the same core count (issue 10's RLlib goal: RLlib >= 80 % of the raw VecEnv).

- ``raw``: ``gymnasium.make_vec`` of the Rust vector env, ``2 K`` sub-envs stepped on 2
  threads with a constant action (no policy): the ceiling.
- ``sb3``: ``ridegym.sb3.VecEnv`` (``2 K`` sub-envs, 2 physics threads) under SB3's PPO
  ``collect_rollouts`` (policy inference, rollout buffer, no update).
- ``rllib``: RLlib's PPO (new API stack) with 2 env runners of ``K`` sub-envs each (one CPU
  each, one physics thread each, the Rust vector env through ``VECTOR_ENTRY_POINT``), timed
  around ``EnvRunner.sample`` on both runners at once (policy inference, connectors and
  episode bookkeeping in each runner; no update). ``in-runner`` sums the runners' own rates
  (time inside ``sample``), which leaves out Ray's remote-call overhead.
- ``local``: one env runner of ``K`` sub-envs in this process (no Ray actor), against ``raw
  1T K`` (the raw env of ``K`` sub-envs on one thread): RLlib's own per-step cost.

Each is timed over ``--steps`` env steps per repeat, median of ``--repeats``, after a warm-up
repeat. Usage: ``python benchmarks/python/bench_rllib.py [--envs-per-runner 64 16]
[--steps 4096] [--repeats 5] [--cheap]``. Needs the ray and rl extras.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import gymnasium as gym
import numpy as np

import ridegym

CHEAP = {"physics_step_s": 0.005, "control_period_s": 0.02}
RUNNERS = 2


def median_rate(once: Any, repeats: int) -> float:
    once()  # warm-up
    return statistics.median(once() for _ in range(repeats))


def raw_rate(
    n: int, steps: int, settings: dict[str, Any], repeats: int, threads: int = RUNNERS
) -> float:
    venv = gym.make_vec(ridegym.ENV_ID_V1, num_envs=n, num_threads=threads, **settings)
    actions = np.full((n, 1), 0.3, np.float32)
    venv.reset(seed=0)

    def once() -> float:
        t0 = time.perf_counter()
        for _ in range(max(1, steps // n)):
            venv.step(actions)
        return (steps // n) * n / (time.perf_counter() - t0)

    rate = median_rate(once, repeats)
    venv.close()
    return rate


def sb3_rate(n: int, steps: int, settings: dict[str, Any], repeats: int) -> float:
    import torch
    from stable_baselines3 import PPO

    from ridegym.sb3 import VecEnv

    torch.set_num_threads(1)
    venv = VecEnv(n, env_id=ridegym.ENV_ID_V1, seed=0, num_threads=RUNNERS, **settings)
    n_steps = max(2, steps // n)
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=n_steps,
        batch_size=n_steps * n,
        policy_kwargs={"net_arch": [64, 64]},
        device="cpu",
        seed=0,
    )
    _, callback = model._setup_learn(n_steps * n * (repeats + 2), callback=None)
    callback.on_training_start(locals(), globals())

    def once() -> float:
        t0 = time.perf_counter()
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=n_steps)
        return n_steps * n / (time.perf_counter() - t0)

    rate = median_rate(once, repeats)
    venv.close()
    return rate


def _sample(runner: Any, num_timesteps: int) -> tuple[int, float]:
    """Env steps sampled and the seconds the runner spent in ``sample``."""
    t0 = time.perf_counter()
    episodes = runner.sample(num_timesteps=num_timesteps, explore=True)
    return sum(len(e) for e in episodes), time.perf_counter() - t0


def _config(k: int, settings: dict[str, Any], num_env_runners: int) -> Any:
    """RLlib's PPOConfig of the benchmark: ``num_env_runners`` runners of ``k`` Rust sub-envs
    (0: the local runner has the env), one CPU and one physics thread each."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from ridegym import ray as rg_ray
    from ridegym.rl.rllib_train import callbacks_class

    (name,) = rg_ray.register(ridegym.ENV_ID_V1)
    return (
        PPOConfig()
        .environment(env=name, env_config={**settings, "num_threads": 1}, clip_actions=True)
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=k,
            gym_env_vectorize_mode=gym.VectorizeMode.VECTOR_ENTRY_POINT,
            num_cpus_per_env_runner=1,
        )
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64], vf_share_layers=False))
        .learners(num_learners=0)
        .callbacks(callbacks_class())
        .debugging(seed=0, log_level="ERROR")
    )


def rllib_rate(k: int, steps: int, settings: dict[str, Any], repeats: int) -> tuple[float, float]:
    """The wall-clock rate of both runners sampling at once, and the sum of the runners' own
    rates (time inside ``EnvRunner.sample``: the difference is Ray's call overhead)."""
    algo = _config(k, settings, num_env_runners=RUNNERS).build_algo()
    per_runner = steps // RUNNERS
    threads = algo.env_runner_group.foreach_env_runner(
        lambda r: __import__("torch").get_num_threads(), local_env_runner=False
    )
    assert threads == [1] * RUNNERS, f"torch threads of the env runners: {threads}"

    inside: list[float] = []

    def once() -> float:
        t0 = time.perf_counter()
        done = algo.env_runner_group.foreach_env_runner(
            lambda r: _sample(r, per_runner), local_env_runner=False
        )
        wall = time.perf_counter() - t0
        # What the runners sampled per second of their own sample() calls, summed over both.
        inside.append(sum(n / s for n, s in done))
        return sum(n for n, _ in done) / wall

    try:
        rate = median_rate(once, repeats)
        return rate, statistics.median(inside[1:])
    finally:
        algo.stop()


def rllib_local_rate(k: int, steps: int, settings: dict[str, Any], repeats: int) -> float:
    """One SingleAgentEnvRunner of ``k`` sub-envs in this process (no Ray actor): RLlib's own
    per-step cost (inference, connectors, episodes) without Ray's scheduling."""
    import torch
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    torch.set_num_threads(1)
    runner = SingleAgentEnvRunner(config=_config(k, settings, num_env_runners=0))

    def once() -> float:
        n, s = _sample(runner, steps // RUNNERS)
        return n / s

    try:
        return median_rate(once, repeats)
    finally:
        runner.stop()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--envs-per-runner", type=int, nargs="+", default=[64, 16], metavar="K")
    p.add_argument("--steps", type=int, default=4096, help="env steps per repeat")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--cheap", action="store_true", help="physics step 5 ms, control 20 ms")
    args = p.parse_args()
    import ray

    from ridegym import ray as rg_ray

    # connect(): a local Ray whose workers run at niceness 0, as the raw env in this process
    # does (at Ray's default of 15 the ratio measured the scheduler, not RLlib: 8 % CPU inside
    # `sample` at load 5 on 2026-12-19).
    rg_ray.connect(None, num_cpus=RUNNERS)
    settings = dict(CHEAP) if args.cheap else {}
    label = "cheap (dt 5 ms, control 20 ms)" if args.cheap else "default (dt 1 ms, control 100 ms)"
    print(
        f"== {label}, SpeedBumps-v1: env steps per second, median of {args.repeats} "
        f"({args.steps} steps each), 2 cores"
    )
    print(
        f"{'K':>4} {'N':>4} {'raw':>9} {'sb3':>9} {'rllib':>9} {'in-runner':>9} "
        f"{'rllib/raw':>9} {'rllib/sb3':>9} | {'raw 1T K':>9} {'local':>9} {'local/raw':>9}"
    )
    try:
        for k in args.envs_per_runner:
            n = RUNNERS * k
            raw = raw_rate(n, args.steps, settings, args.repeats)
            sb3 = sb3_rate(n, args.steps, settings, args.repeats)
            rl, inside = rllib_rate(k, args.steps, settings, args.repeats)
            raw1 = raw_rate(k, args.steps // RUNNERS, settings, args.repeats, threads=1)
            local = rllib_local_rate(k, args.steps, settings, args.repeats)
            print(
                f"{k:>4} {n:>4} {raw:>9.0f} {sb3:>9.0f} {rl:>9.0f} {inside:>9.0f} "
                f"{rl / raw:>9.3f} {rl / sb3:>9.3f} | {raw1:>9.0f} {local:>9.0f} "
                f"{local / raw1:>9.3f}",
                flush=True,
            )
    finally:
        ray.shutdown()


if __name__ == "__main__":
    main()
