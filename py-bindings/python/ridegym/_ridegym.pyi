"""Type stubs of the private native module ``ridegym._ridegym``.

Checked against the compiled module by stubtest (scripts/lint-python.sh). pyo3 classes take
their arguments in ``__new__`` and cannot be subclassed, hence ``@final``.
"""

import os
from collections.abc import Callable
from typing import final

import numpy as np
import numpy.typing as npt
from typing_extensions import Self

__all__ = [
    "OBSERVATION_FIELDS",
    "OBSERVATION_FIELDS_V1",
    "OBS_DIM",
    "OBS_DIM_V1",
    "RENDER_HEIGHT_RANGE",
    "RENDER_HISTORY_S",
    "RENDER_SIZE",
    "RENDER_WIDTH_RANGE",
    "SCALAR_FIELDS",
    "STEP_INFO_FIELDS",
    "BaselinePolicy",
    "DampingBaseline",
    "Env",
    "InvalidActionError",
    "InvalidSettingError",
    "RideGymError",
    "SemiActiveEnv",
    "SemiActiveVecEnv",
    "SimulationError",
    "VecEnv",
    "__version__",
    "bench_rust_loop",
    "check_batch_json",
    "default_settings_json",
    "observation_bounds_of",
    "observation_fields_of",
    "resolve_settings_json",
    "robust_check",
    "robust_run_json",
    "robust_simulate_wave_json",
    "semi_active_default_settings_json",
    "semi_active_resolve",
    "setting_refusal_message",
    "simulate_batch_arrays",
    "simulate_json",
]

__version__: str
OBS_DIM: int
OBSERVATION_FIELDS: list[str]
OBS_DIM_V1: int
OBSERVATION_FIELDS_V1: list[str]
STEP_INFO_FIELDS: list[str]
SCALAR_FIELDS: list[str]
RENDER_WIDTH_RANGE: tuple[int, int]
RENDER_HEIGHT_RANGE: tuple[int, int]
RENDER_SIZE: tuple[int, int]
RENDER_HISTORY_S: float

class RideGymError(Exception): ...
class InvalidSettingError(RideGymError, ValueError): ...
class InvalidActionError(RideGymError, ValueError): ...
class SimulationError(RideGymError): ...

@final
class Env:
    def __new__(cls, settings_json: str, seed: int) -> Self: ...
    def reset(
        self,
        obs_out: npt.NDArray[np.float32],
        seed: int | None = None,
        options_json: str | None = None,
    ) -> None: ...
    def step(self, action: float, obs_out: npt.NDArray[np.float32]) -> tuple[float, bool, bool]: ...
    @property
    def obs_dim(self) -> int: ...
    def step_info(self) -> list[float]: ...
    def road(self) -> dict[str, object]: ...
    def record_scene_history(self, window_s: float | None = None) -> None: ...
    def render(self, out: npt.NDArray[np.uint8]) -> None: ...
    def episode_info(self) -> dict[str, object] | None: ...
    def settings_json(self) -> str: ...
    def episode_settings_json(self) -> str: ...
    def update_settings_json(self, overrides_json: str) -> None: ...

@final
class VecEnv:
    def __new__(cls, settings_json: list[str], seed: int, num_threads: int = 0) -> Self: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    def step_infos(self, out: npt.NDArray[np.float64]) -> None: ...
    def road(self, index: int) -> dict[str, object]: ...
    def record_scene_history(self, window_s: float | None = None) -> None: ...
    def render(self, index: int, out: npt.NDArray[np.uint8]) -> None: ...
    def reset(
        self,
        obs_out: npt.NDArray[np.float32],
        seed: int | None = None,
        options_json: str | None = None,
    ) -> None: ...
    def step(
        self,
        actions: npt.NDArray[np.float32],
        obs_out: npt.NDArray[np.float32],
        reward_out: npt.NDArray[np.float32],
        terminated_out: npt.NDArray[np.bool_],
        truncated_out: npt.NDArray[np.bool_],
    ) -> None: ...
    def reset_ended(self, obs_out: npt.NDArray[np.float32]) -> int: ...
    def episode_infos(self) -> list[tuple[int, dict[str, object]]]: ...
    def env_settings_json(self, index: int) -> str: ...
    def env_episode_settings_json(self, index: int) -> str: ...
    def update_env_settings_json(self, index: int, overrides_json: str) -> None: ...
    def set_num_threads(self, num_threads: int) -> None: ...

def default_settings_json(env_version: str | None = None) -> str: ...
def resolve_settings_json(settings_json: str) -> str: ...
def observation_bounds_of(settings_json: str) -> tuple[list[float], list[float]]: ...
def setting_refusal_message(key: str, value_text: str) -> str: ...
def observation_fields_of(settings_json: str) -> list[str]: ...
def bench_rust_loop(
    num_envs: int,
    steps: int,
    threads: int,
    settings_json: str | None = None,
    action: float = 0.3,
    seed: int = 0,
) -> float: ...

@final
class BaselinePolicy:
    """A built-in baseline (``constant``, ``pid`` or ``lqr``) with one state per sub-env."""

    def __new__(cls, kind: str, config_json: str | None = None) -> Self: ...
    def name(self) -> str: ...
    def set_settings(self, settings_json: str) -> None: ...
    def reset(self, index: int | None = None) -> None: ...
    def predict_batch(
        self,
        obs: npt.NDArray[np.float32],
        episode_start: npt.NDArray[np.bool_] | None = None,
    ) -> npt.NDArray[np.float32]: ...

def simulate_json(
    settings_json: str, policy: str, seed: int, policy_config_json: str | None = None
) -> str:
    """One episode under a built-in policy; its summary as JSON (``ridegym simulate --json``)."""

def simulate_batch_arrays(
    settings_json: list[str],
    policies: list[str],
    seeds: list[int],
    threads: int,
    policy_config_json: str | None = None,
) -> dict[str, object]:
    """A batch on a local pool of ``threads`` threads: a dict of arrays (``scalars``,
    ``bump_accel_peaks_m_per_s2``, ``bump_displacement_peaks_m``, ``n_bumps``, ``seed``,
    ``completed``) and lists ``policy`` and ``errors`` (see ``ridegym.batch.BatchResult``)."""

def check_batch_json(
    settings_json: list[str],
    policies: list[str],
    seeds: list[int],
    policy_config_json: str | None = None,
) -> None:
    """Checks a batch as ``simulate_batch_arrays`` would, without running it."""

def robust_check(study_toml: str) -> tuple[str, int]:
    """Checks a robust-study file (TOML text): (its simulations' shared part as JSON, the
    number of simulations it runs)."""

def robust_run_json(
    study_toml: str,
    threads: int | None = None,
    evaluate: Callable[[str], str] | None = None,
    out: str | os.PathLike[str] | None = None,
) -> str:
    """Runs the robust study (``ridegym optimize --robust FILE --json``'s result as JSON), its
    waves simulated here or by ``evaluate`` (wave JSON to one ``{"Ok"|"Err": ...}`` per task)."""

def robust_simulate_wave_json(simulation_json: str, wave_json: str, threads: int) -> str:
    """One wave (or chunk) of robust-study simulations: one ``{"Ok"|"Err": ...}`` per task."""

@final
class SemiActiveEnv:
    """One SemiActive-v0 env (``ridegym.SemiActiveEnv`` wraps it)."""

    def __new__(cls, settings_json: str, seed: int) -> Self: ...
    def reset(
        self,
        obs_out: npt.NDArray[np.float32],
        seed: int | None = None,
        options_json: str | None = None,
    ) -> None: ...
    def step(
        self, action: npt.NDArray[np.float32], obs_out: npt.NDArray[np.float32]
    ) -> tuple[float, bool, bool]: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    def episode_info(self) -> dict[str, object] | None: ...
    def step_info(self) -> list[float]: ...
    def record_scene_history(self, window_s: float | None = None) -> None: ...
    def render(self, out: npt.NDArray[np.uint8]) -> None: ...
    def settings_json(self) -> str: ...
    def episode_settings_json(self) -> str: ...
    def update_settings_json(self, overrides_json: str) -> None: ...

@final
class SemiActiveVecEnv:
    """N SemiActive-v0 envs stepped in Rust (``ridegym.SemiActiveVectorEnv`` wraps it)."""

    def __new__(cls, settings_json: list[str], seed: int, num_threads: int = 0) -> Self: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    def reset(
        self,
        obs_out: npt.NDArray[np.float32],
        seed: int | None = None,
        options_json: str | None = None,
    ) -> None: ...
    def step(
        self,
        actions: npt.NDArray[np.float32],
        obs_out: npt.NDArray[np.float32],
        reward_out: npt.NDArray[np.float32],
        terminated_out: npt.NDArray[np.bool_],
        truncated_out: npt.NDArray[np.bool_],
    ) -> None: ...
    def reset_ended(self, obs_out: npt.NDArray[np.float32]) -> int: ...
    def episode_infos(self) -> list[tuple[int, dict[str, object]]]: ...
    def env_settings_json(self, index: int) -> str: ...
    def env_episode_settings_json(self, index: int) -> str: ...
    def update_env_settings_json(self, index: int, overrides_json: str) -> None: ...
    def set_num_threads(self, num_threads: int) -> None: ...

@final
class DampingBaseline:
    """A classical damping policy for SemiActive-v0 (``ridegym.DampingBaseline`` wraps it)."""

    def __new__(cls, kind: str, params: list[float], settings_json: str = "{}") -> Self: ...
    @property
    def name(self) -> str: ...
    def reset_rows(self, rows: list[int]) -> None: ...
    def act(self, obs: npt.NDArray[np.float32], out: npt.NDArray[np.float32]) -> None: ...

def semi_active_default_settings_json() -> str: ...
def semi_active_resolve(settings_json: str) -> tuple[str, list[str], int]: ...
