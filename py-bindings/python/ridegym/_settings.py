"""Settings plumbing: Python dicts <-> the native module's JSON."""

from __future__ import annotations

import json
import math
import secrets
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import _ridegym


def _refuse(key: str, value: Any) -> _ridegym.InvalidSettingError:
    """The core's refusal of `value` for `key` (names the key, the value and what it accepts)."""
    return _ridegym.InvalidSettingError(_ridegym.setting_refusal_message(key, repr(value)))


def _plain(key: str, value: Any) -> Any:
    """`value` as plain JSON data (numpy scalars and arrays, tuples allowed), or the refusal
    naming `key` for what JSON cannot carry faithfully: NaN and infinities (JSON has no token
    for them), bytes, sets and other objects."""
    if isinstance(value, np.generic):
        value = value.item()
    elif isinstance(value, np.ndarray):
        value = value.tolist()
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise _refuse(key, value)
        return value
    if isinstance(value, (list, tuple)):
        try:
            return [_plain(key, v) for v in value]
        except _ridegym.InvalidSettingError:
            raise _refuse(key, value) from None
    if isinstance(value, Mapping):
        return {str(k): _plain(f"{key}.{k}", v) for k, v in value.items()}
    raise _refuse(key, value)


def to_json(settings: Mapping[str, Any] | list[Mapping[str, Any] | None]) -> str:
    """JSON text of settings (or of a list of settings dicts and Nones)."""
    if isinstance(settings, list):
        return json.dumps(
            [None if s is None else {str(k): _plain(str(k), v) for k, v in s.items()} for s in settings],
            allow_nan=False,
        )
    return json.dumps({str(k): _plain(str(k), v) for k, v in settings.items()}, allow_nan=False)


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
