"""The pretrained policies shipped in ``ridegym/rl/weights/``: ``<name>.json`` (the exported MLP,
``ridegym-mlp-1``, see :mod:`ridegym.rl.policy`) and ``<name>.meta.json`` (the command and seed
that made it, and its reference episode)."""

from __future__ import annotations

import json
from pathlib import Path

from .policy import LearnedPolicy, load_mlp

WEIGHTS_DIR = Path(__file__).parent / "weights"


def names() -> list[str]:
    """The shipped policies."""
    return sorted(p.stem for p in WEIGHTS_DIR.glob("*.json") if not p.name.endswith(".meta.json"))


def load_pretrained(name: str = "ppo") -> LearnedPolicy:
    """The shipped policy ``name``."""
    path = WEIGHTS_DIR / f"{name}.json"
    if not path.is_file():
        raise ValueError(f"no pretrained policy {name!r} (shipped: {', '.join(names()) or 'none'})")
    meta_path = WEIGHTS_DIR / f"{name}.meta.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    return load_mlp(path, meta)
