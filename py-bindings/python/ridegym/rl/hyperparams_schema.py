"""Hyperparameter files: loading, overrides and validation (before any training starts).

A file is rl-baselines3-zoo's format: a YAML mapping from env id to a mapping of
hyperparameters, or (for a file written for one run, such as ``meta.json``'s ``hyperparams``) a
flat mapping of hyperparameters. Every key is checked against the algorithm's schema below; an
unknown key or a value of the wrong type raises :class:`HyperparamError` naming the key.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"
ALGOS = ("ppo", "sac", "td3", "cmaes")
#: The algorithms of ``--backend rllib``, each with its schema and file ``rllib_<algo>``.
RLLIB_ALGOS = ("ppo",)
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu")


class HyperparamError(ValueError):
    """A bad hyperparameter file, key or value."""


Check = Callable[[Any], str | None]  # None if fine, else what is allowed


def _int(lo: int | None = None, hi: int | None = None) -> Check:
    def check(v: Any) -> str | None:
        ok = (isinstance(v, int) and not isinstance(v, bool)) or (
            isinstance(v, float) and v.is_integer()
        )
        if ok and (lo is None or v >= lo) and (hi is None or v <= hi):
            return None
        return (
            f"an integer in [{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        )

    check.is_int = True  # type: ignore[attr-defined]
    return check


def _float(lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> Check:
    def check(v: Any) -> str | None:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if ok and (lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or v <= hi):
            return None
        left = "(" if lo_open else "["
        lo_s, hi_s = lo if lo is not None else "-inf", hi if hi is not None else "inf"
        return f"a finite number in {left}{lo_s}, {hi_s}]"

    return check


def _bool(v: Any) -> str | None:
    return None if isinstance(v, bool) else "true or false"


def _choice(*options: str) -> Check:
    def check(v: Any) -> str | None:
        return None if v in options else "one of " + ", ".join(options)

    return check


def _schedule(lo_open: float = 0.0, hi: float | None = None) -> Check:
    """A positive number, or ``lin_<x>`` (x decays linearly to 0)."""
    number = _float(lo_open, hi, lo_open=True)

    def check(v: Any) -> str | None:
        if isinstance(v, str) and v.startswith("lin_"):
            try:
                return number(float(v[4:]))
            except ValueError:
                pass
            return f"'lin_<x>' with x {number(-1.0)}"
        return None if number(v) is None else f"{number(v)} or 'lin_<x>'"

    return check


def _ent_coef(v: Any) -> str | None:
    if v == "auto":
        return None
    if isinstance(v, str) and v.startswith("auto_"):
        try:
            if float(v[5:]) > 0:
                return None
        except ValueError:
            pass
    if _float(0.0)(v) is None:
        return None
    return "a number >= 0, 'auto' or 'auto_<initial value>'"


def _net_arch(v: Any) -> str | None:
    def layers(x: Any) -> bool:
        return (
            isinstance(x, list)
            and len(x) >= 1
            and all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 4096 for n in x)
        )

    if layers(v):
        return None
    if (
        isinstance(v, dict)
        and set(v) <= {"pi", "vf", "qf"}
        and v
        and all(layers(x) for x in v.values())
    ):
        return None
    return "a list of layer widths in [1, 4096], or a mapping {pi: [...], vf|qf: [...]}"


POLICY_KWARGS: dict[str, Check] = {
    "net_arch": _net_arch,
    "activation_fn": _choice(*ACTIVATIONS),
    "log_std_init": _float(-10.0, 5.0),
    "ortho_init": _bool,
    "squash_output": _bool,
}


def _normalize(v: Any) -> str | None:
    if isinstance(v, bool):
        return None
    allowed = {
        "norm_obs": _bool,
        "norm_reward": _bool,
        "clip_obs": _float(0.0, lo_open=True),
        "clip_reward": _float(0.0, lo_open=True),
    }
    if isinstance(v, dict) and all(k in allowed and allowed[k](x) is None for k, x in v.items()):
        return None
    return "true, false or a mapping of norm_obs, norm_reward (bools), clip_obs, clip_reward (> 0)"


def _mapping(v: Any) -> str | None:
    return None if isinstance(v, dict) else "a mapping"


def _policy(v: Any) -> str | None:
    return None if v == "MlpPolicy" else "MlpPolicy"


COMMON: dict[str, Check] = {
    "n_envs": _int(1, 1024),
    "n_timesteps": _int(1),
    "policy": _policy,
    "normalize": _normalize,
    "policy_kwargs": _mapping,  # keys checked against POLICY_KWARGS
    "env_kwargs": _mapping,  # checked by the env itself
    "learning_rate": _schedule(),
    "gamma": _float(0.0, 1.0),
    "batch_size": _int(1),
}
OFF_POLICY: dict[str, Check] = {
    "buffer_size": _int(1),
    "learning_starts": _int(0),
    "tau": _float(0.0, 1.0, lo_open=True),
    "train_freq": _int(1),
    "gradient_steps": _int(-1),
}
SCHEMAS: dict[str, dict[str, Check]] = {
    "ppo": {
        **COMMON,
        "n_steps": _int(2),
        "n_epochs": _int(1),
        "gae_lambda": _float(0.0, 1.0),
        "clip_range": _schedule(),
        "clip_range_vf": _float(0.0, lo_open=True),
        "normalize_advantage": _bool,
        "ent_coef": _float(0.0),
        "vf_coef": _float(0.0),
        "use_sde": _bool,
        "sde_sample_freq": _int(-1),
        "target_kl": _float(0.0, lo_open=True),
        "max_grad_norm": _float(0.0, lo_open=True),
    },
    "sac": {
        **COMMON,
        **OFF_POLICY,
        "ent_coef": _ent_coef,
        "target_update_interval": _int(1),
        "target_entropy": _float(),
        "use_sde": _bool,
        "sde_sample_freq": _int(-1),
    },
    "td3": {
        **COMMON,
        **OFF_POLICY,
        "policy_delay": _int(1),
        "target_policy_noise": _float(0.0),
        "target_noise_clip": _float(0.0),
        "noise_type": _choice("normal", "none"),
        "noise_std": _float(0.0),
    },
}


def _layer_widths(v: Any) -> str | None:
    ok = isinstance(v, list) and all(
        isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 256 for n in v
    )
    return None if ok else "a list of hidden layer widths in [1, 256] (may be empty: linear)"


def _setpoint_kmh(v: Any) -> str | None:
    ok = (
        isinstance(v, list)
        and len(v) == 2
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        and 5.0 <= v[0] < v[1] <= 150.0
    )
    return None if ok else "[lo, hi] in km/h with 5 <= lo < hi <= 150"


def _obs_fields(v: Any) -> str | None:
    ok = isinstance(v, list) and len(v) >= 1 and all(isinstance(x, str) for x in v)
    return None if ok else "a non-empty list of observation field names (the env's own)"


#: The evolution strategy's keys (ridegym.rl.es), not SB3 arguments.
SCHEMAS["cmaes"] = {
    "n_timesteps": _int(1),
    "env_kwargs": _mapping,
    "net_arch": _layer_widths,
    "popsize": _int(2, 1024),
    "sigma0": _float(0.0, 10.0, lo_open=True),
    "episodes_per_generation": _int(1, 256),
    "train_episodes": _choice("env", "random"),
    "diagonal": _bool,
    "base": _choice("none", "preview"),
    "fitness": _choice("return", "matched_time"),
    "episode_pool": _int(1, 4096),
    "action": _choice("accel", "setpoint"),
    "setpoint_kmh": _setpoint_kmh,
    "setpoint_tau_s": _float(0.05, 5.0),
    "obs_fields": _obs_fields,
}


def _layers(v: Any) -> str | None:
    ok = (
        isinstance(v, list)
        and len(v) >= 1
        and all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 4096 for n in v)
    )
    return None if ok else "a list of layer widths in [1, 4096]"


#: RLlib's DefaultModelConfig keys that the exported policy (ridegym-mlp-1) can carry.
RLLIB_MODEL: dict[str, Check] = {
    "fcnet_hiddens": _layers,
    "fcnet_activation": _choice("tanh", "relu"),
    "vf_share_layers": _bool,
}

# RLlib's PPOConfig.training() keys (its names), and ridegym's own (see rllib_ppo.yml).
SCHEMAS["rllib_ppo"] = {
    "n_timesteps": _int(1),
    "num_envs_per_env_runner": _int(1, 1024),
    "normalize_obs": _bool,
    "log_std_init": _float(-10.0, 5.0),
    "env_kwargs": _mapping,
    "model": _mapping,  # keys checked against RLLIB_MODEL
    "train_batch_size_per_learner": _int(2),
    "minibatch_size": _int(1),
    "num_epochs": _int(1),
    "gamma": _float(0.0, 1.0),
    "lambda_": _float(0.0, 1.0),
    "lr": _float(0.0, lo_open=True),
    "clip_param": _float(0.0, lo_open=True),
    "vf_clip_param": _float(0.0, lo_open=True),
    "entropy_coeff": _float(0.0),
    "vf_loss_coeff": _float(0.0),
    "use_kl_loss": _bool,
    "kl_coeff": _float(0.0),
    "kl_target": _float(0.0, lo_open=True),
    "grad_clip": _float(0.0, lo_open=True),
}


def check_algo(algo: str, backend: str = "sb3") -> str:
    """``algo`` if ``backend`` has it; its schema (and file) name is :func:`schema_name`."""
    allowed = RLLIB_ALGOS if backend == "rllib" else ALGOS
    if algo not in allowed:
        raise HyperparamError(
            f"unknown algorithm {algo!r} for the {backend} backend (allowed: {', '.join(allowed)})"
        )
    return algo


def schema_name(algo: str, backend: str = "sb3") -> str:
    """The name of ``algo``'s schema and shipped file on ``backend``: ``ppo``, ``rllib_ppo``."""
    check_algo(algo, backend)
    return f"rllib_{algo}" if backend == "rllib" else algo


def _check_schema(name: str) -> str:
    if name not in SCHEMAS:
        raise HyperparamError(f"unknown algorithm {name!r} (allowed: {', '.join(ALGOS)})")
    return name


def default_file(algo: str) -> Path:
    """The shipped hyperparameter file of ``algo`` (a schema name: ``ppo``, ``rllib_ppo``)."""
    return HYPERPARAMS_DIR / f"{_check_schema(algo)}.yml"


def _read_yaml(path: Path) -> Any:
    import yaml

    try:
        text = path.read_text()
    except OSError as e:
        raise HyperparamError(f"hyperparameter file {str(path)!r}: {e.strerror}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise HyperparamError(f"hyperparameter file {str(path)!r} is not valid YAML: {e}") from None


def load(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The (unvalidated) hyperparameters of ``algo`` for ``env_id`` from ``path`` (default: the
    shipped file)."""
    file = Path(path) if path is not None else default_file(algo)
    data = _read_yaml(file)
    if not isinstance(data, dict):
        raise HyperparamError(
            f"hyperparameter file {str(file)!r}: expected a mapping at the top level"
        )
    if env_id in data:
        entry = data[env_id]
        where = f"{file}: {env_id}"
    elif any("/" in str(k) or str(k).endswith(("-v0", "-v1")) for k in data):
        raise HyperparamError(
            f"hyperparameter file {str(file)!r} has no entry for env id {env_id!r} "
            f"(it has: {', '.join(map(str, data))})"
        )
    else:
        entry, where = data, str(file)
    if not isinstance(entry, dict):
        raise HyperparamError(
            f"hyperparameter file {where!r}: expected a mapping of hyperparameters"
        )
    return copy.deepcopy(entry)


def parse_assignment(text: str, what: str) -> tuple[str, Any]:
    """``key=value`` with the value read as YAML (so ``3``, ``1e-3``, ``true``, ``[64, 64]``)."""
    import yaml

    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise HyperparamError(f"{what} {text!r}: expected key=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    if isinstance(value, str) and _looks_float(value):
        value = float(value)  # YAML 1.1 reads "1e-3" as a string
    return key, value


def _looks_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def apply_overrides(hp: dict[str, Any], overrides: list[tuple[str, Any]]) -> dict[str, Any]:
    """Sets ``key`` (dotted for nested mappings: ``policy_kwargs.net_arch``) to each value."""
    out = copy.deepcopy(hp)
    for key, value in overrides:
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            child = node.get(p)
            if child is None:
                child = node[p] = {}
            if not isinstance(child, dict):
                raise HyperparamError(f"hyperparameter {key!r}: {p!r} is not a mapping")
            node = child
        node[parts[-1]] = value
    return out


def validate(algo: str, hp: Mapping[str, Any], source: str = "hyperparameters") -> dict[str, Any]:
    """Checks every key and value of ``algo``'s schema (``ppo``, ``rllib_ppo``...); returns a
    normalised copy (integers as int)."""
    schema = SCHEMAS[_check_schema(algo)]
    out: dict[str, Any] = {}
    for key, value in hp.items():
        if key not in schema:
            raise HyperparamError(
                f"{source}: unknown {algo} hyperparameter {key!r} "
                f"(allowed: {', '.join(sorted(schema))})"
            )
        allowed = schema[key](value)
        if allowed is not None:
            raise HyperparamError(f"{source}: {key} = {value!r} (allowed: {allowed})")
        if getattr(schema[key], "is_int", False):
            value = int(value)  # YAML's 2e5 is a float
        out[key] = value
    for key, value in dict(out.get("policy_kwargs") or {}).items():
        if key not in POLICY_KWARGS:
            raise HyperparamError(
                f"{source}: unknown policy_kwargs key {key!r} "
                f"(allowed: {', '.join(sorted(POLICY_KWARGS))})"
            )
        allowed = POLICY_KWARGS[key](value)
        if allowed is not None:
            raise HyperparamError(f"{source}: policy_kwargs.{key} = {value!r} (allowed: {allowed})")
    for key, value in dict(out.get("model") or {}).items() if algo == "rllib_ppo" else []:
        if key not in RLLIB_MODEL:
            raise HyperparamError(
                f"{source}: unknown model key {key!r} (allowed: {', '.join(sorted(RLLIB_MODEL))})"
            )
        allowed = RLLIB_MODEL[key](value)
        if allowed is not None:
            raise HyperparamError(f"{source}: model.{key} = {value!r} (allowed: {allowed})")
    if algo == "rllib_ppo":
        batch, minibatch = out.get("train_batch_size_per_learner", 4000), out.get("minibatch_size")
        if minibatch is not None and minibatch > batch:
            raise HyperparamError(
                f"{source}: minibatch_size = {minibatch} "
                f"(allowed: at most train_batch_size_per_learner = {batch})"
            )
    if algo == "ppo":
        n_steps, n_envs = out.get("n_steps", 2048), out.get("n_envs", 1)
        batch = out.get("batch_size", 64)
        if n_steps * n_envs < 2:
            raise HyperparamError(f"{source}: n_steps x n_envs must be > 1")
        if batch > n_steps * n_envs:
            raise HyperparamError(
                f"{source}: batch_size = {batch} "
                f"(allowed: at most n_steps x n_envs = {n_steps * n_envs})"
            )
    return out
