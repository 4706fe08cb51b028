"""Settings plumbing: Python dicts <-> the native module's JSON."""

from __future__ import annotations

import json
import secrets
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import _ridegym


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"setting value of type {type(value).__name__} is not supported")


def to_json(settings: Mapping[str, Any] | list[Mapping[str, Any] | None]) -> str:
    """JSON text of settings (numpy scalars and arrays allowed)."""
    try:
        return json.dumps(settings, default=_jsonable, allow_nan=True)
    except TypeError as e:
        raise _ridegym.InvalidSettingError(str(e)) from None


def resolve(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The complete, validated settings (defaults filled in) of a partial settings dict."""
    return json.loads(_ridegym.resolve_settings_json(to_json(dict(settings))))


def default_settings() -> dict[str, Any]:
    """The default episode settings."""
    return json.loads(_ridegym.default_settings_json())


def random_seed() -> int:
    """A fresh 64-bit seed from the OS, for envs made without one."""
    return secrets.randbits(63)


def check_seed(seed: Any) -> int | None:
    """A seed as a non-negative int (or None)."""
    if seed is None:
        return None
    if isinstance(seed, (bool, float)) or not isinstance(seed, (int, np.integer)):
        raise _ridegym.InvalidSettingError(f"seed must be a non-negative int or None, got {seed!r}")
    seed = int(seed)
    if seed < 0 or seed >= 2**64:
        raise _ridegym.InvalidSettingError(f"seed must be in [0, 2**64), got {seed}")
    return seed
