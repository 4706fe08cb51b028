"""ridegym: vehicle-on-speed-bumps reinforcement-learning environments on a Rust multibody
engine.

`import ridegym` registers ``ridegym/SpeedBumps-v1`` (the default) and
``ridegym/SpeedBumps-v0``, and ``ridegym/SemiActive-v0`` (:mod:`ridegym.semi_active`, damping
as the action): ``gymnasium.make`` gives a :class:`SpeedBumpsEnv`,
``gymnasium.make_vec`` the Rust-vectorised :class:`SpeedBumpsVectorEnv`; :mod:`ridegym.sb3`
has a stable-baselines3 ``VecEnv`` (v1 by default). :func:`simulate` and
:func:`simulate_batch` run whole episodes under a built-in policy (:mod:`ridegym.batch`);
:mod:`ridegym.ray` runs such batches on a Ray cluster (the ``ray`` extra).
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
from .batch import BatchResult, EpisodeSummary, simulate, simulate_batch
from .envs import (
    OBS_DIM,
    OBS_DIM_V1,
    OBSERVATION_FIELDS,
    OBSERVATION_FIELDS_V1,
    STEP_INFO_FIELDS,
    SpeedBumpsEnv,
    SpeedBumpsVectorEnv,
)
from .semi_active import DampingBaseline, SemiActiveEnv, SemiActiveVectorEnv

ENV_ID = "ridegym/SpeedBumps-v0"
"""SpeedBumps-v0, kept bit for bit (the first version)."""
ENV_ID_V1 = "ridegym/SpeedBumps-v1"
"""SpeedBumps-v1, the documented default: symmetric action, no absorbing standstill, the
comparison's metric as reward, order-one observations."""
DEFAULT_ENV_ID = ENV_ID_V1
SEMI_ACTIVE_ENV_ID = "ridegym/SemiActive-v0"
"""SemiActive-v0: the four dampers' damping as the action, on ISO 8608 class C at 45 km/h."""

for _id, _version in ((ENV_ID, "v0"), (ENV_ID_V1, "v1")):
    if _id not in gym.registry:
        gym.register(
            id=_id,
            # The entry point applies ridegym's own passive checker (gymnasium's, surviving a
            # refused first reset), so the spec turns the stock one off.
            entry_point="ridegym.envs:make_env",
            vector_entry_point="ridegym.envs:make_vector_env",
            disable_env_checker=True,
            kwargs={"env_version": _version},
        )
if SEMI_ACTIVE_ENV_ID not in gym.registry:
    gym.register(
        id=SEMI_ACTIVE_ENV_ID,
        entry_point="ridegym.semi_active:make_env",
        vector_entry_point="ridegym.semi_active:make_vector_env",
        disable_env_checker=True,
    )

__all__ = [
    "DEFAULT_ENV_ID",
    "ENV_ID",
    "ENV_ID_V1",
    "OBSERVATION_FIELDS",
    "OBSERVATION_FIELDS_V1",
    "OBS_DIM",
    "OBS_DIM_V1",
    "SEMI_ACTIVE_ENV_ID",
    "STEP_INFO_FIELDS",
    "BatchResult",
    "DampingBaseline",
    "EpisodeSummary",
    "InvalidActionError",
    "InvalidSettingError",
    "RideGymError",
    "SemiActiveEnv",
    "SemiActiveVectorEnv",
    "SimulationError",
    "SpeedBumpsEnv",
    "SpeedBumpsVectorEnv",
    "__version__",
    "default_settings",
    "simulate",
    "simulate_batch",
]
