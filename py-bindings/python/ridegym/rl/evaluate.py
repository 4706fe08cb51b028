"""``ridegym-rl evaluate``: deterministic episodes of a trained run, a model zip, an exported MLP
or the pretrained policy, on ``gymnasium.make(env_id, **settings)``; prints one JSON line per
episode and a summary."""

from __future__ import annotations

import json
import sys
from typing import Any, cast

import numpy as np

from . import DEFAULT_ENV_ID, ENV_VERSION_SETTINGS

SUMMARY_KEYS = (
    "mean_bump_accel_peak_m_per_s2",
    "traverse_time_s",
    "episode_time_s",
    "weighted_rms_m_per_s2",
    "vdv_m_per_s1_75",
    "mean_bump_displacement_peak_m",
    "final_speed_m_per_s",
    "episode_return",
)


def run_episode(
    policy: Any, env_id: str, settings: dict[str, Any] | None = None, seed: int = 0
) -> dict[str, Any]:
    """One deterministic episode of ``policy`` (SB3-style ``predict``) on
    ``gymnasium.make(env_id, **settings)`` seeded ``seed``; the end-of-episode info, with
    ``finished`` (the road traversed before the time limit) and the action sequence."""
    import gymnasium as gym

    import ridegym  # noqa: F401  (registers the ids)

    env = gym.make(env_id, **(settings or {}))
    try:
        obs, _ = env.reset(seed=seed)
        if hasattr(policy, "set_settings"):
            # A policy that plans on the road (the residual learner over the preview
            # controller) gets the episode's settings, drawn ranges included.
            policy.set_settings([cast(Any, env.unwrapped).episode_settings])
            policy.reset()
        actions: list[float] = []
        while True:
            a, _ = policy.predict(obs, deterministic=True)
            actions.append(float(np.asarray(a).reshape(-1)[0]))
            obs, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
    finally:
        env.close()
    out = {
        k: (float(info[k]) if np.isscalar(info.get(k)) else info.get(k))
        for k in SUMMARY_KEYS
        if k in info
    }
    out["bump_accel_peaks_m_per_s2"] = [float(x) for x in info.get("bump_accel_peaks_m_per_s2", [])]
    out["finished"] = bool(terminated and "traverse_time_s" in info)
    out["actions"] = actions
    return out


def add_arguments(p: Any) -> None:
    p.add_argument(
        "policy",
        nargs="?",
        help="run directory, model zip or exported .json (default: the pretrained policy)",
    )
    p.add_argument("--env-id", default=None, help="env id (default: the policy's own)")
    p.add_argument("--episodes", type=int, default=1, help="number of episodes (default 1)")
    p.add_argument(
        "--seed",
        type=int,
        default=1_000_000_000,
        help="seed of the first episode (held-out: >= 10**9)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an env setting (repeatable), over the run's own training settings",
    )


def run(args: Any) -> int:
    from . import pretrained
    from .hyperparams_schema import HyperparamError, parse_assignment
    from .policy import EnvVersionMismatch, load
    from .train import UsageError, check_settings

    try:
        policy = pretrained() if args.policy is None else load(args.policy)
        env_id = args.env_id or policy.env_id
        if env_id not in ENV_VERSION_SETTINGS:
            raise UsageError(
                f"unknown env id {env_id!r} (allowed: {', '.join(ENV_VERSION_SETTINGS)})"
            )
        policy.check_env_id(env_id)
        # The run's own training settings (a v0 run's action map, say), then --set.
        settings = {
            **dict(policy.meta.get("settings") or {}),
            **dict(parse_assignment(a, "--set") for a in args.set),
        }
        check_settings(env_id, settings)
        if args.episodes < 1:
            raise UsageError(f"--episodes = {args.episodes} (allowed: >= 1)")
    except (UsageError, HyperparamError, EnvVersionMismatch, FileNotFoundError, ValueError) as e:
        print(f"ridegym-rl evaluate: error: {e}", file=sys.stderr)
        return 2
    rows = []
    for k in range(args.episodes):
        r = run_episode(policy, env_id, settings, args.seed + k)
        r.pop("actions")
        rows.append(r)
        print(json.dumps({"seed": args.seed + k, **r}))
    peaks = [r["mean_bump_accel_peak_m_per_s2"] for r in rows]
    times = [r.get("traverse_time_s", float("nan")) for r in rows]
    print(
        json.dumps(
            {
                "episodes": len(rows),
                "finished": sum(r["finished"] for r in rows),
                "mean_peak_m_per_s2": float(np.mean(peaks)),
                "mean_traverse_time_s": float(np.mean(times)),
                "env_id": env_id,
                "default_env_id": DEFAULT_ENV_ID,
            }
        )
    )
    return 0
