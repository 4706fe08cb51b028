"""ridegym.rl: training learned speed policies (stable-baselines3) and comparing them with the
baselines (issue 9).

Needs the ``rl`` extra (stable-baselines3, pyyaml, matplotlib, tqdm, rich); the heavy imports
are inside functions, so ``import ridegym.rl`` needs neither torch nor SB3.

- ``ridegym-rl train`` (:mod:`ridegym.rl.train`): PPO, SAC or TD3 on the native VecEnv, with
  the hyperparameter files in ``ridegym/rl/hyperparams/``.
- :func:`ridegym.rl.policy.load`: a trained run (or model zip) as a policy acting on raw
  observations.
- :func:`pretrained`: the small policy shipped in the package.
"""

from __future__ import annotations

from typing import Any

#: The env id that training, loading and the pretrained policy use by default: the package's
#: documented default (SpeedBumps-v1), defined once in ``ridegym``.
from .. import DEFAULT_ENV_ID

#: The semi-active suspension env (issue 11): ``ridegym-rl train`` trains SB3's PPO, SAC and
#: TD3 on it (its own settings keys; the speed-specific methods, CMA-ES and the comparison of
#: speed policies, are for SpeedBumps only).
SEMI_ACTIVE_ENV_ID = "ridegym/SemiActive-v0"

#: The settings that select each env id's version (passed to the native envs); its keys are the
#: env ids ``ridegym-rl train`` accepts.
ENV_VERSION_SETTINGS: dict[str, dict[str, Any]] = {
    "ridegym/SpeedBumps-v0": {},
    "ridegym/SpeedBumps-v1": {"env_version": "v1"},
    SEMI_ACTIVE_ENV_ID: {},
}

#: Training seeds are below this; held-out evaluation episodes use seeds >= 10**9.
TRAINING_SEED_LIMIT = 1_000_000


# The submodule first, then the function of the same name over it: `ridegym.rl.pretrained` is
# the function (the contract's); the module stays in `sys.modules`, and later imports of it do
# not rebind the attribute. Both need numpy only.
from .policy import LearnedPolicy  # noqa: E402
from .pretrained import load_pretrained as _load_pretrained  # noqa: E402


def pretrained(name: str = "ppo") -> LearnedPolicy:
    """The pretrained policy shipped in the package (see ``ridegym/rl/weights/``), acting on the
    raw observations of ``gymnasium.make(DEFAULT_ENV_ID)``; needs only numpy."""
    return _load_pretrained(name)


__all__ = [
    "DEFAULT_ENV_ID",
    "ENV_VERSION_SETTINGS",
    "SEMI_ACTIVE_ENV_ID",
    "TRAINING_SEED_LIMIT",
    "pretrained",
]
