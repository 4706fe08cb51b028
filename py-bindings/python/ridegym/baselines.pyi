from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["LQR", "PID", "ConstantSpeed"]

class _Baseline:
    @property
    def name(self) -> str: ...
    def set_settings(self, settings: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> None: ...
    def reset(self, index: int | None = None) -> None: ...
    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]: ...

class ConstantSpeed(_Baseline):
    def __init__(self, settings: Any = None) -> None: ...

class PID(_Baseline):
    def __init__(
        self,
        reference_speed_m_per_s: float | None = None,
        closed_loop_tau_s: float = 0.5,
        settings: Any = None,
    ) -> None: ...

class LQR(_Baseline):
    def __init__(
        self,
        reference_speed_m_per_s: float | None = None,
        weights: Mapping[str, float] | None = None,
        threshold_m: float | None = None,
        settings: Any = None,
    ) -> None: ...
