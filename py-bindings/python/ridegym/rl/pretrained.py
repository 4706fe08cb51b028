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


def export_pretrained(
    run: str | Path, name: str = "ppo", out_dir: str | Path = WEIGHTS_DIR
) -> Path:
    """Exports a trained run as the shipped policy ``name``: ``<name>.json`` (the MLP) and
    ``<name>.meta.json`` (its provenance and its episode on ``gymnasium.make(env_id)``'s
    default settings, seed 0, which the tests and the Rust ``MlpPolicy`` check against)."""
    from .evaluate import run_episode
    from .policy import export_mlp

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = export_mlp(run, out / f"{name}.json")
    policy = load_mlp(out / f"{name}.json")
    episode = run_episode(policy, doc["env_id"], {}, seed=0)
    episode.pop("actions")
    meta = {
        "name": name,
        "env_id": doc["env_id"],
        "made_by": doc["provenance"],
        "reference_episode": {"settings": "gymnasium.make(env_id) defaults", "seed": 0, **episode},
    }
    (out / f"{name}.meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return out / f"{name}.json"
