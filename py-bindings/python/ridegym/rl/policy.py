"""Trained policies as objects with stable-baselines3's ``predict``, acting on RAW observations
(the normalisation the model was trained with is applied inside).

- :func:`load` a run directory, a model zip (``model.zip``, ``checkpoints/step_<N>.zip``) or an
  exported MLP (``.json``, see :func:`export_mlp`).
- :func:`export_mlp` writes the deterministic actor of a PPO, SAC or TD3 MLP policy with its
  observation normalisation as plain JSON (``ridegym-mlp-1``): no pickled SB3 objects, no torch
  needed to run it, and the same file is read by the Rust ``MlpPolicy``
  (``ridegym-control``). The forward pass here is float64 numpy, like the Rust one.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

MLP_FORMAT = "ridegym-mlp-1"


class EnvVersionMismatch(ValueError):
    """A policy asked to act for an env id (or observation layout) it was not trained on."""


class LearnedPolicy:
    """A policy acting on raw observations of ``env_id``."""

    def __init__(
        self,
        act: Callable[[np.ndarray, bool], np.ndarray],
        env_id: str,
        meta: dict[str, Any],
        obs_dim: int,
    ) -> None:
        self._act = act
        self.env_id = env_id
        self.meta = meta
        self.obs_dim = obs_dim

    def check_env_id(self, env_id: str) -> None:
        """Raises :class:`EnvVersionMismatch` unless ``env_id`` is the policy's own."""
        if env_id != self.env_id:
            raise EnvVersionMismatch(
                f"this policy was trained on {self.env_id!r}; it cannot act for {env_id!r} "
                f"(another env version has other observations, actions or rewards): "
                f"train one for {env_id!r}"
            )

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """Actions for one observation (shape ``(obs_dim,)`` -> ``(action_dim,)``) or a batch
        (``(n, obs_dim)`` -> ``(n, action_dim)``), SB3's convention."""
        o = np.asarray(obs, dtype=np.float32)
        if o.shape[-1:] != (self.obs_dim,) or o.ndim not in (1, 2):
            raise EnvVersionMismatch(
                f"observations of shape {o.shape}: this policy ({self.env_id}) takes "
                f"{self.obs_dim} "
                f"fields per observation"
            )
        single = o.ndim == 1
        a = self._act(o.reshape(1, -1) if single else o, deterministic)
        # One row per observation, whatever the action's size (regression: `reshape(-1, 1)`
        # split SemiActive-v0's 2- and 4-component actions into rows of one).
        rows = 1 if single else o.shape[0]
        a = np.asarray(a, dtype=np.float32).reshape(rows, -1)
        return (a[0] if single else a), None


# ----------------------------------------------------------------------------- SB3 models


def algo_class(algo: str) -> Any:
    """The stable-baselines3 class of ``algo`` (ppo, sac, td3)."""
    from stable_baselines3 import PPO, SAC, TD3

    classes: dict[str, Any] = {"ppo": PPO, "sac": SAC, "td3": TD3}
    return classes[algo]


def _find_meta(path: Path) -> tuple[dict[str, Any], Path]:
    for d in (path.parent, path.parent.parent):
        if (d / "meta.json").is_file():
            return json.loads((d / "meta.json").read_text()), d
    raise FileNotFoundError(f"no meta.json next to {str(path)!r} (or in its run directory)")


def _vecnormalize_of(zip_path: Path) -> Path | None:
    for p in (
        zip_path.with_name(zip_path.stem + "_vecnormalize.pkl"),
        zip_path.with_name("vecnormalize.pkl"),
    ):
        if p.is_file() and (zip_path.stem == "model" or p.name != "vecnormalize.pkl"):
            return p
    return None


def _load_obs_rms(pkl: Path) -> Any:
    import pickle

    with pkl.open("rb") as f:
        return pickle.load(f)  # a VecNormalize without its venv (SB3's own format)


def load(path: str | Path, env_id: str | None = None) -> LearnedPolicy:
    """The policy of a run directory, model zip or exported MLP JSON. ``env_id``: raise
    :class:`EnvVersionMismatch` unless the policy was trained for it."""
    p = Path(path)
    if p.is_dir() and (p / "model.json").is_file() and not (p / "model.zip").exists():
        p = p / "model.json"  # a CMA-ES run (ridegym.rl.es) saves its policy as an MLP document
    if p.suffix == ".json":
        fmt = json.loads(p.read_text()).get("format")
        if fmt in ("ridegym-residual-1", "ridegym-setpoint-1"):
            from .es import load_residual, load_setpoint

            planner = load_residual(p) if fmt == "ridegym-residual-1" else load_setpoint(p)
            if env_id is not None:
                planner.check_env_id(env_id)
            return planner  # type: ignore[return-value]
        pol = load_mlp(p)
    else:
        zip_path = p / "model.zip" if p.is_dir() else p
        if not zip_path.is_file():
            raise FileNotFoundError(f"no model at {str(zip_path)!r}")
        meta, _ = _find_meta(zip_path)
        pol = _load_sb3(zip_path, meta)
    if env_id is not None:
        pol.check_env_id(env_id)
    return pol


def _load_sb3(zip_path: Path, meta: dict[str, Any]) -> LearnedPolicy:
    algo = meta["algo"]
    model = algo_class(algo).load(str(zip_path), device="cpu")
    vn_path = _vecnormalize_of(zip_path)
    vn = _load_obs_rms(vn_path) if vn_path is not None else None

    def act(obs: np.ndarray, deterministic: bool) -> np.ndarray:
        if vn is not None and vn.norm_obs:
            obs = vn.normalize_obs(obs)
        a, _ = model.predict(obs, deterministic=deterministic)
        return a

    obs_dim = int(model.observation_space.shape[0])
    return LearnedPolicy(act, meta["env_id"], {**meta, "model": str(zip_path)}, obs_dim)


# ----------------------------------------------------------------------------- exported MLPs


def _layers_of(model: Any, algo: str) -> tuple[list[Any], str]:
    """The deterministic actor's torch Linear layers with their activations, and the output map."""
    from torch import nn

    def linears(seq: Any) -> list[tuple[Any, str]]:
        out: list[tuple[Any, str]] = []
        for m in seq:
            if isinstance(m, nn.Linear):
                out.append((m, "identity"))
            elif out and not isinstance(m, (nn.Flatten, nn.Identity)):
                name = {nn.Tanh: "tanh", nn.ReLU: "relu"}.get(type(m))
                if name is None:
                    raise ValueError(
                        f"cannot export activation {type(m).__name__} (tanh and relu only)"
                    )
                out[-1] = (out[-1][0], name)
        return out

    pol = model.policy
    if algo == "ppo":
        if getattr(pol, "use_sde", False) or pol.squash_output:
            raise ValueError("cannot export a PPO policy with gSDE or squashed output")
        return linears(pol.mlp_extractor.policy_net) + linears([pol.action_net]), "clip"
    if algo == "sac":
        actor = pol.actor
        if actor.use_sde:
            raise ValueError("cannot export a SAC policy with gSDE")
        return linears(actor.latent_pi) + linears([actor.mu]), "tanh"
    if algo == "td3":
        layers = linears(pol.actor.mu)
        return layers, "identity"  # its last module is the tanh, already in the layers
    raise ValueError(f"unknown algorithm {algo!r}")


def _f32(x: Any) -> list[Any]:
    """Nested lists of float32 values written in their shortest round-trip decimal form."""
    a = np.asarray(x, dtype=np.float32)
    if a.ndim == 0:
        # The float64 nearest the shortest decimal that reads back to this float32: its JSON
        # repr is that short decimal, and float32() of it is the weight exactly.
        return float(np.format_float_positional(np.float32(a.item()), unique=True, trim="-"))  # type: ignore[return-value]
    return [_f32(v) for v in a]


def export_mlp(
    path: str | Path, out: str | Path, provenance: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Writes the policy of a run directory or model zip as ``ridegym-mlp-1`` JSON at ``out``."""
    p = Path(path)
    zip_path = p / "model.zip" if p.is_dir() else p
    meta, _ = _find_meta(zip_path)
    algo = meta["algo"]
    model = algo_class(algo).load(str(zip_path), device="cpu")
    layers, output = _layers_of(model, algo)
    vn_path = _vecnormalize_of(zip_path)
    vn = _load_obs_rms(vn_path) if vn_path is not None else None
    import ridegym

    obs_fields = (
        list(getattr(ridegym, "OBSERVATION_FIELDS_V1", ridegym.OBSERVATION_FIELDS))
        if meta["env_id"].endswith("-v1")
        else list(ridegym.OBSERVATION_FIELDS)
    )
    doc: dict[str, Any] = {
        "format": MLP_FORMAT,
        "env_id": meta["env_id"],
        "algo": algo,
        "obs_fields": obs_fields,
        "obs_norm": None,
        "layers": [
            {
                "weight": _f32(lin.weight.detach().numpy()),
                "bias": _f32(lin.bias.detach().numpy()),
                "activation": act,
            }
            for lin, act in layers
        ],
        "output": output,
        "action_low": [-1.0],
        "action_high": [1.0],
    }
    if vn is not None and vn.norm_obs:
        doc["obs_norm"] = {
            "mean": _f32(vn.obs_rms.mean),
            "var": _f32(vn.obs_rms.var),
            "clip": float(vn.clip_obs),
            "epsilon": float(vn.epsilon),
        }
    doc["provenance"] = {
        k: meta.get(k)
        for k in (
            "env_id",
            "algo",
            "seed",
            "command",
            "env_steps",
            "wall_s",
            "hyperparams",
            "settings",
            "ridegym_version",
        )
    }
    # A checkpoint's own counters, not its run's latest.
    doc["provenance"]["env_steps"] = int(model.num_timesteps)
    index = zip_path.parent / "index.csv"
    if index.is_file():
        import csv

        with index.open(newline="") as f:
            for row in csv.DictReader(f):
                if Path(row["path"]).name == zip_path.name:
                    doc["provenance"]["wall_s"] = float(row["wall_s"])
    doc["provenance"]["model"] = (
        zip_path.name if zip_path.name != "model.zip" else "model.zip (final)"
    )
    if provenance:
        doc["provenance"].update(provenance)
    Path(out).write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    return doc


class MlpForward:
    """The float64 forward pass of a ``ridegym-mlp-1`` document."""

    def __init__(self, doc: dict[str, Any]) -> None:
        if doc.get("format") != MLP_FORMAT:
            raise ValueError(f"not a {MLP_FORMAT} document (format {doc.get('format')!r})")
        self.layers = [
            (
                np.asarray(layer["weight"], np.float64),
                np.asarray(layer["bias"], np.float64),
                layer["activation"],
            )
            for layer in doc["layers"]
        ]
        norm = doc.get("obs_norm")
        self.norm = (
            None
            if norm is None
            else (
                np.asarray(norm["mean"], np.float64),
                np.sqrt(np.asarray(norm["var"], np.float64) + norm["epsilon"]),
                float(norm["clip"]),
            )
        )
        self.output = doc["output"]
        self.low = np.asarray(doc["action_low"], np.float64)
        self.high = np.asarray(doc["action_high"], np.float64)
        self.obs_dim = self.layers[0][0].shape[1]

    def __call__(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        h = np.asarray(obs, np.float64)
        if self.norm is not None:
            mean, std, clip = self.norm
            h = np.clip((h - mean) / std, -clip, clip)
        for w, b, act in self.layers:
            h = h @ w.T + b
            if act == "tanh":
                h = np.tanh(h)
            elif act == "relu":
                h = np.maximum(h, 0.0)
        if self.output == "tanh":
            h = np.tanh(h)
        return np.clip(h, self.low, self.high)


def load_mlp(path: str | Path, meta: dict[str, Any] | None = None) -> LearnedPolicy:
    """An exported ``ridegym-mlp-1`` policy (numpy only); ``deterministic`` is ignored (the
    export holds the deterministic actor)."""
    doc = json.loads(Path(path).read_text())
    fwd = MlpForward(doc)
    info = {**doc.get("provenance", {}), **(meta or {}), "weights": str(path)}
    return LearnedPolicy(fwd, doc["env_id"], info, fwd.obs_dim)
