"""ridegym: vehicle-on-speed-bumps reinforcement-learning environments on a Rust multibody
engine.

`import ridegym` registers ``ridegym/SpeedBumps-v0``: ``gymnasium.make`` gives a
:class:`SpeedBumpsEnv`, ``gymnasium.make_vec`` the Rust-vectorised
:class:`SpeedBumpsVectorEnv`; :mod:`ridegym.sb3` has a stable-baselines3 ``VecEnv``.
"""

from __future__ import annotations

import gymnasium as gym

from ._ridegym import (
    InvalidActionError,
    InvalidSettingError,
    RideGymError,
    SimulationError,
    __version__,
)
from ._settings import default_settings
from .envs import OBS_DIM, OBSERVATION_FIELDS, SpeedBumpsEnv, SpeedBumpsVectorEnv

ENV_ID = "ridegym/SpeedBumps-v0"

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        # The entry point applies ridegym's own passive checker (gymnasium's, surviving a
        # refused first reset), so the spec turns the stock one off.
        entry_point="ridegym.envs:make_env",
        vector_entry_point="ridegym.envs:make_vector_env",
        disable_env_checker=True,
    )

__all__ = [
    "ENV_ID",
    "OBSERVATION_FIELDS",
    "OBS_DIM",
    "InvalidActionError",
    "InvalidSettingError",
    "RideGymError",
    "SimulationError",
    "SpeedBumpsEnv",
    "SpeedBumpsVectorEnv",
    "__version__",
    "default_settings",
]
