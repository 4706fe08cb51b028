"""``ridegym-rl train``: stable-baselines3 PPO, SAC or TD3 on the native ``ridegym.sb3.VecEnv``,
or CMA-ES over an MLP policy (``--algo cmaes``, :mod:`ridegym.rl.es`), or (``--backend rllib``)
RLlib's PPO over Ray env runners (:mod:`ridegym.rl.rllib_train`).

Everything the run needs is checked before training starts (algorithm, hyperparameter file,
env settings: :func:`prepare`); bad input raises :class:`UsageError` (exit code 2).

Run directory ``<out>/<algo>-seed<k>/`` (the layout ``ridegym-rl compare`` reads):
``meta.json``, ``model.zip`` (+ ``vecnormalize.pkl``), ``checkpoints/step_<N>.zip`` (+
``step_<N>_vecnormalize.pkl``) listed in ``checkpoints/index.csv`` (``env_steps,wall_s,path``),
``progress.csv`` and TensorBoard event files, and ``checkpoints/resume/`` (the state
``--resume`` continues from: model, normalisation, replay buffer, step and wall-clock counters).

Checkpoints are taken where the model's parameters account for exactly the env steps counted:
for PPO at the start of a rollout (after the update of the previous one), for SAC/TD3 with the
replay buffer saved. Ctrl-C or SIGTERM writes a resume state first (PPO: the parameters of the
rollout start, counted at that rollout's start, since the interrupted rollout is not yet
learnt from); a killed process (SIGKILL) resumes from the last checkpoint. What resume cannot
restore is the envs' mid-episode state: the resumed run starts fresh episodes, seeded
``(seed + env_steps) mod 1_000_000`` so that they are new ones, still below the held-out seeds.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shlex
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import DEFAULT_ENV_ID, ENV_VERSION_SETTINGS, SEMI_ACTIVE_ENV_ID, TRAINING_SEED_LIMIT
from . import hyperparams_schema as hps
from .hyperparams_schema import HyperparamError

CHECKPOINT_COUNT = 20  # default number of learning-curve checkpoints over the budget
#: Episode-end infos logged as ``rollout/<key>`` (SpeedBumps': peaks and times; SemiActive's:
#: the Wk-weighted RMS it rewards).
EPISODE_METRICS = (
    "mean_bump_accel_peak_m_per_s2",
    "traverse_time_s",
    "episode_time_s",
    "weighted_rms_m_per_s2",
)


class UsageError(Exception):
    """Bad input found before training: printed, exit code 2."""


@dataclass
class RunConfig:
    """A validated training run."""

    algo: str
    seed: int
    env_id: str
    hyperparams: dict[str, Any]
    hyperparams_file: str
    settings: dict[str, Any]  # env settings (env_kwargs and --set), without the version's own
    budget: dict[str, float]  # {"steps": N} or {"wall_s": S}
    run_dir: Path
    resume: bool
    physics_threads: int
    torch_threads: int
    checkpoint_every_steps: int | None
    checkpoint_every_s: float | None
    progress: bool
    command: str
    extra: dict[str, Any] = field(default_factory=dict)
    backend: str = "sb3"
    env_runners: int = 0  # rllib: remote env runners
    envs_per_runner: int = 0  # rllib: sub-envs of each (the Rust vector env)
    address: str | None = None  # rllib: the Ray cluster (None: RAY_ADDRESS or a local Ray)


BACKENDS = ("sb3", "rllib")
DEFAULT_ENV_RUNNERS = 2


def run_dir_name(algo: str, seed: int, backend: str) -> str:
    """``<algo>-seed<k>`` (SB3) or ``<algo>-rllib-seed<k>`` (RLlib)."""
    return f"{algo}-seed{seed}" if backend == "sb3" else f"{algo}-{backend}-seed{seed}"


def add_arguments(p: Any) -> None:
    p.add_argument(
        "--algo", required=True, help="ppo, sac, td3, or cmaes (an evolution strategy); rllib: ppo"
    )
    p.add_argument(
        "--backend",
        default="sb3",
        choices=BACKENDS,
        help="sb3 (stable-baselines3, one process) or rllib (RLlib PPO over Ray env runners)",
    )
    p.add_argument(
        "--env-runners",
        type=int,
        help=f"rllib: number of Ray env runners (default {DEFAULT_ENV_RUNNERS})",
    )
    p.add_argument(
        "--envs-per-runner",
        type=int,
        metavar="K",
        help="rllib: sub-envs of each env runner (default: num_envs_per_env_runner of the file)",
    )
    p.add_argument(
        "--address",
        help="rllib: the Ray cluster, host:port (default: RAY_ADDRESS, else a local Ray)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help=f"training seed, in [0, {TRAINING_SEED_LIMIT})"
    )
    b = p.add_mutually_exclusive_group()
    b.add_argument(
        "--steps", type=int, help="budget in env steps (default: n_timesteps of the file)"
    )
    b.add_argument("--wall-s", type=float, help="budget in seconds of wall time spent learning")
    p.add_argument(
        "--out", default="runs", help="parent directory of the run directory (default: runs)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in <out>/<algo>-seed<k> from its last checkpoint",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an env setting (repeatable)",
    )
    p.add_argument(
        "--hp",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a hyperparameter, dotted for nested keys (policy_kwargs.net_arch=[32,32])",
    )
    p.add_argument(
        "--hparams", help="hyperparameter file (default: the package's hyperparams/<algo>.yml)"
    )
    p.add_argument("--env-id", default=DEFAULT_ENV_ID, help=f"env id (default {DEFAULT_ENV_ID})")
    p.add_argument(
        "--physics-threads",
        type=int,
        default=1,
        help="threads stepping the envs (rllib: of each env runner; 0: all cores)",
    )
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument(
        "--checkpoint-every",
        type=int,
        metavar="STEPS",
        help="learning-curve checkpoint interval (env steps)",
    )
    p.add_argument(
        "--checkpoint-every-s",
        type=float,
        metavar="S",
        help="learning-curve checkpoint interval (wall s)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def prepare(args: Any, argv: list[str] | None = None) -> RunConfig:
    """Checks everything about the run; raises UsageError before anything is trained."""
    backend = getattr(args, "backend", "sb3")
    try:
        algo = hps.check_algo(args.algo, backend)
        schema = hps.schema_name(algo, backend)
    except HyperparamError as e:
        raise UsageError(str(e)) from None
    if backend == "sb3":
        for flag in ("env_runners", "envs_per_runner", "address"):
            if getattr(args, flag, None) is not None:
                raise UsageError(f"--{flag.replace('_', '-')} is an option of --backend rllib")
    if args.env_id not in ENV_VERSION_SETTINGS:
        raise UsageError(
            f"unknown env id {args.env_id!r} (allowed: {', '.join(ENV_VERSION_SETTINGS)})"
        )
    if not 0 <= args.seed < TRAINING_SEED_LIMIT:
        raise UsageError(
            f"--seed = {args.seed} (allowed: [0, {TRAINING_SEED_LIMIT}); larger seeds are held out)"
        )
    run_dir = Path(args.out) / run_dir_name(algo, args.seed, backend)
    meta_path = run_dir / "meta.json"
    if args.resume:
        if not meta_path.is_file():
            raise UsageError(f"--resume: no run to resume in {str(run_dir)!r} (no meta.json)")
        meta = json.loads(meta_path.read_text())
        if args.set or args.hp or args.hparams:
            raise UsageError(
                "--resume takes the run's own hyperparameters and settings: "
                "drop --set/--hp/--hparams"
            )
        if meta["env_id"] != args.env_id and args.env_id != DEFAULT_ENV_ID:
            raise UsageError(f"--resume: the run is for {meta['env_id']!r}, not {args.env_id!r}")
        if backend == "rllib":
            # The run's own runner layout (its seeds depend on it), unless given again.
            for flag in ("env_runners", "envs_per_runner"):
                if getattr(args, flag) is None:
                    setattr(args, flag, meta.get(flag))
        try:
            hp = hps.validate(schema, meta["hyperparams"], source=str(meta_path))
        except HyperparamError as e:
            raise UsageError(str(e)) from None
        budget = _budget(args, hp) if (args.steps or args.wall_s) else meta["budget"]
        return _config(
            args,
            algo,
            meta["env_id"],
            hp,
            meta["hyperparams_file"],
            meta["settings"],
            budget,
            run_dir,
            True,
            argv,
        )
    if meta_path.exists():
        raise UsageError(
            f"{str(run_dir)!r} already holds a run: --resume it, or give another --out"
        )
    env_id = args.env_id
    try:
        raw = hps.load(schema, env_id, args.hparams)
        raw = hps.apply_overrides(raw, [hps.parse_assignment(a, "--hp") for a in args.hp])
        source = args.hparams or f"hyperparams/{schema}.yml"
        hp = hps.validate(schema, raw, source=source)
        sets = dict(hps.parse_assignment(a, "--set") for a in args.set)
    except HyperparamError as e:
        raise UsageError(str(e)) from None
    settings = {**dict(hp.get("env_kwargs") or {}), **sets}
    check_settings(env_id, settings)
    if algo == "cmaes":
        from .es import policy_head

        try:
            policy_head(env_id, hp, settings)
        except ValueError as e:
            raise UsageError(str(e)) from None
    hp_file = (
        str(Path(args.hparams).resolve())
        if args.hparams
        else f"ridegym/rl/hyperparams/{schema}.yml"
    )
    return _config(
        args, algo, env_id, hp, hp_file, settings, _budget(args, hp), run_dir, False, argv
    )


def _budget(args: Any, hp: dict[str, Any]) -> dict[str, float]:
    if args.wall_s is not None:
        if not (math.isfinite(args.wall_s) and args.wall_s > 0):
            raise UsageError(f"--wall-s = {args.wall_s} (allowed: > 0 s)")
        return {"wall_s": float(args.wall_s)}
    steps = args.steps if args.steps is not None else hp.get("n_timesteps", 100_000)
    if steps < 1:
        raise UsageError(f"--steps = {steps} (allowed: >= 1)")
    return {"steps": int(steps)}


def _config(
    args: Any,
    algo: str,
    env_id: str,
    hp: dict[str, Any],
    hp_file: str,
    settings: dict[str, Any],
    budget: dict[str, float],
    run_dir: Path,
    resume: bool,
    argv: list[str] | None,
) -> RunConfig:
    for name in ("physics_threads", "torch_threads"):
        v = getattr(args, name)
        lowest = 0 if name == "physics_threads" else 1
        if v < lowest:
            raise UsageError(f"--{name.replace('_', '-')} = {v} (allowed: >= {lowest})")
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise UsageError(f"--checkpoint-every = {args.checkpoint_every} (allowed: >= 1 env step)")
    if args.checkpoint_every_s is not None and not args.checkpoint_every_s > 0:
        raise UsageError(f"--checkpoint-every-s = {args.checkpoint_every_s} (allowed: > 0 s)")
    every_steps, every_s = args.checkpoint_every, args.checkpoint_every_s
    if every_steps is None and every_s is None:
        if "steps" in budget:
            every_steps = max(1, int(budget["steps"]) // CHECKPOINT_COUNT)
        else:
            every_s = budget["wall_s"] / CHECKPOINT_COUNT
    command = "ridegym-rl train " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[2:])
    )
    backend = getattr(args, "backend", "sb3")
    runners, per_runner = 0, 0
    if backend == "rllib":
        runners = DEFAULT_ENV_RUNNERS if args.env_runners is None else args.env_runners
        per_runner = (
            int(hp.get("num_envs_per_env_runner", 1))
            if args.envs_per_runner is None
            else args.envs_per_runner
        )
        if runners < 1:
            raise UsageError(f"--env-runners = {runners} (allowed: >= 1)")
        if not 1 <= per_runner <= 1024:
            raise UsageError(f"--envs-per-runner = {per_runner} (allowed: [1, 1024])")
    cfg = RunConfig(
        algo,
        args.seed,
        env_id,
        hp,
        hp_file,
        settings,
        budget,
        run_dir,
        resume,
        args.physics_threads,
        args.torch_threads,
        every_steps,
        every_s,
        not args.no_progress,
        command,
        backend=backend,
        env_runners=runners,
        envs_per_runner=per_runner,
        address=getattr(args, "address", None),
    )
    return cfg


def check_settings(env_id: str, settings: dict[str, Any]) -> dict[str, Any]:
    """The env's own validation of the settings (its error names the key)."""
    import ridegym
    from ridegym._settings import resolve

    try:
        if env_id == SEMI_ACTIVE_ENV_ID:
            from ridegym.semi_active import _resolve

            return dict(json.loads(_resolve(settings)[0]))
        return resolve({**ENV_VERSION_SETTINGS[env_id], **settings})
    except ridegym.RideGymError as e:
        raise UsageError(f"bad env setting: {e}") from None


# ----------------------------------------------------------------------------- training


def _activation(name: str) -> Any:
    from torch import nn

    return {
        "tanh": nn.Tanh,
        "relu": nn.ReLU,
        "elu": nn.ELU,
        "leaky_relu": nn.LeakyReLU,
        "gelu": nn.GELU,
    }[name]


def _schedule(v: Any) -> Any:
    if isinstance(v, str) and v.startswith("lin_"):
        x = float(v[4:])
        return lambda progress_remaining: progress_remaining * x
    return v


def model_kwargs(algo: str, hp: dict[str, Any]) -> dict[str, Any]:
    """SB3 constructor arguments of validated hyperparameters (the zoo's own keys removed)."""
    kw = {
        k: v
        for k, v in hp.items()
        if k
        not in {
            "n_envs",
            "n_timesteps",
            "policy",
            "normalize",
            "env_kwargs",
            "noise_type",
            "noise_std",
        }
    }
    for k in ("learning_rate", "clip_range"):
        if k in kw:
            kw[k] = _schedule(kw[k])
    pk = dict(hp.get("policy_kwargs") or {})
    if "activation_fn" in pk:
        pk["activation_fn"] = _activation(pk["activation_fn"])
    if pk:
        kw["policy_kwargs"] = pk
    if (
        algo == "td3"
        and hp.get("noise_type", "normal") == "normal"
        and hp.get("noise_std", 0.1) > 0
    ):
        import numpy as np
        from stable_baselines3.common.noise import NormalActionNoise

        kw["action_noise"] = NormalActionNoise(
            np.zeros(1), np.full(1, float(hp.get("noise_std", 0.1)))
        )
    return kw


def _normalize_kwargs(hp: dict[str, Any]) -> dict[str, Any] | None:
    n = hp.get("normalize", False)
    if n is False:
        return None
    kw = {"norm_obs": True, "norm_reward": False}
    if isinstance(n, dict):
        kw.update(n)
    if "gamma" in hp:
        kw["gamma"] = hp["gamma"]
    return kw


def make_vec_env(
    env_id: str, n_envs: int, seed: int, physics_threads: int, settings: dict[str, Any]
) -> Any:
    """The native SB3 VecEnv of ``env_id`` with ``settings``."""
    import inspect

    from ridegym.sb3 import SemiActiveVecEnv, VecEnv

    kwargs: dict[str, Any] = {"seed": seed, "num_threads": physics_threads}
    if env_id == SEMI_ACTIVE_ENV_ID:
        return SemiActiveVecEnv(n_envs, **kwargs, **settings)
    if "env_id" in inspect.signature(VecEnv.__init__).parameters:
        # The VecEnv picks the version itself (and its default is not v0).
        return VecEnv(n_envs, env_id=env_id, **kwargs, **settings)
    return VecEnv(n_envs, **kwargs, **{**ENV_VERSION_SETTINGS[env_id], **settings})


class _TimedVecEnv:
    """Times the physics (the native VecEnv's step) for the throughput split."""

    def __init__(self, venv: Any) -> None:
        self.physics_s = 0.0
        inner_step_wait = venv.step_wait

        def step_wait() -> Any:
            t = time.perf_counter()
            out = inner_step_wait()
            self.physics_s += time.perf_counter() - t
            return out

        venv.step_wait = step_wait


def _resumable_csv(path: Path, keep_until_steps: int) -> Any:
    """SB3's CSV writer over ``path``, keeping the rows up to ``keep_until_steps`` of a
    previous (interrupted) run of the same directory."""
    from stable_baselines3.common.logger import CSVOutputFormat

    rows: list[list[str]] = []
    header: list[str] = []
    if path.exists() and keep_until_steps > 0:
        with path.open(newline="") as f:
            r = list(csv.reader(f))
        if r:
            header = r[0]
            col = header.index("time/total_timesteps") if "time/total_timesteps" in header else None
            for row in r[1:]:
                try:
                    if col is None or int(float(row[col])) <= keep_until_steps:
                        rows.append(row)
                except (ValueError, IndexError):
                    pass
    out = CSVOutputFormat(str(path))
    if header:
        w = csv.writer(out.file, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
        out.file.flush()
        out.keys = list(header)
    return out


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _atomic_save(save: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    save(str(tmp))
    # SB3's save appends .zip to a path without it.
    if not tmp.exists() and Path(str(tmp) + ".zip").exists():
        tmp = Path(str(tmp) + ".zip")
    os.replace(tmp, path)


class Trainer:
    """One run: builds or restores the model and learns within the budget."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.ckpt_dir = cfg.run_dir / "checkpoints"
        self.resume_dir = self.ckpt_dir / "resume"
        self.env_steps0 = 0
        self.wall_s0 = 0.0
        self.started = 0.0
        self.rollout_start_steps = 0
        self.in_rollout = False
        self.last_ckpt_steps = 0
        self.last_ckpt_wall = 0.0

    # --- counters
    def wall_s(self) -> float:
        return self.wall_s0 + (time.perf_counter() - self.started)

    def meta(self, env_steps: int, wall_s: float, status: str) -> dict[str, Any]:
        import ridegym

        c = self.cfg
        version = ENV_VERSION_SETTINGS[c.env_id].get("env_version", c.env_id.rsplit("-", 1)[-1])
        return {
            "env_id": c.env_id,
            "env_version": version,
            "algo": c.algo,
            "seed": c.seed,
            "hyperparams_file": c.hyperparams_file,
            "hyperparams": c.hyperparams,
            "settings": c.settings,
            "budget": c.budget,
            "env_steps": env_steps,
            "wall_s": round(wall_s, 3),
            "ridegym_version": ridegym.__version__,
            "command": c.command,
            "status": status,
            **c.extra,
        }

    def record_throughput(
        self,
        steps: int,
        learn_wall: float,
        physics_s: float | None,
        torch_threads: int,
        *,
        curves_s: float | None = None,
    ) -> None:
        """Puts this process's training throughput into the run's meta (``throughput``):
        env steps per wall second, and with ``physics_s`` (the time inside the env's step) the
        learner's share; ``curves_s``: physics outside the learner's env steps (the constant-
        speed curves of a matched-time fitness), its own share, not the learner's. A resumed
        run that trains no further step (its budget was spent) keeps the record of the process
        that did the training (regression: it was overwritten with 0 steps/s)."""
        c = self.cfg
        if steps == self.env_steps0 and c.resume:
            meta_path = c.run_dir / "meta.json"
            previous = (
                json.loads(meta_path.read_text()).get("throughput") if meta_path.is_file() else None
            )
            if previous is not None:
                c.extra["throughput"] = previous
                return
        record: dict[str, Any] = {
            "env_steps_this_process": steps - self.env_steps0,
            "wall_s_this_process": round(learn_wall, 3),
            "env_steps_per_s": round((steps - self.env_steps0) / max(learn_wall, 1e-9), 2),
        }
        if physics_s is not None:
            record["physics_s"] = round(physics_s, 3)
            other = 0.0
            if curves_s is not None:
                record["fitness_curves_s"] = round(curves_s, 3)
                record["fitness_curves_share"] = round(curves_s / max(learn_wall, 1e-9), 4)
                other = curves_s
            record["learner_share"] = round(1.0 - (physics_s + other) / max(learn_wall, 1e-9), 4)
        record["physics_threads"] = c.physics_threads
        record["torch_threads"] = torch_threads
        c.extra["throughput"] = record

    def checkpoint_due(self, env_steps: int) -> bool:
        """Whether a checkpoint is due at `env_steps`: past the last one, and either
        `--checkpoint-every` env steps or `--checkpoint-every-s` seconds since it (one rule for
        both backends)."""
        c = self.cfg
        due_steps = (
            c.checkpoint_every_steps is not None
            and env_steps - self.last_ckpt_steps >= c.checkpoint_every_steps
        )
        due_wall = (
            c.checkpoint_every_s is not None
            and self.wall_s() - self.last_ckpt_wall >= c.checkpoint_every_s
        )
        return env_steps > self.last_ckpt_steps and (due_steps or due_wall)

    # --- saving
    def save_model(self, model: Any, path: Path) -> None:
        _atomic_save(model.save, path)
        venv = model.get_vec_normalize_env()
        if venv is not None:
            _atomic_save(
                venv.save,
                path.with_name(path.stem + "_vecnormalize.pkl")
                if path.stem != "model"
                else path.with_name("vecnormalize.pkl"),
            )

    def save_resume_state(self, model: Any, env_steps: int, wall_s: float) -> None:
        """The state --resume continues from, replaced atomically (a pointer file names the
        complete state directory)."""
        d = self.ckpt_dir / f"resume-{env_steps}"
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        saved_steps = model.num_timesteps
        model.num_timesteps = env_steps
        try:
            model.save(str(d / "model.zip"))
        finally:
            model.num_timesteps = saved_steps
        venv = model.get_vec_normalize_env()
        if venv is not None:
            venv.save(str(d / "vecnormalize.pkl"))
        if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
            model.save_replay_buffer(str(d / "replay_buffer.pkl"))
        _write_json(d / "state.json", {"env_steps": env_steps, "wall_s": wall_s})
        _write_json(self.ckpt_dir / "resume.json", {"dir": d.name})
        for old in self.ckpt_dir.glob("resume-*"):
            if old != d:
                shutil.rmtree(old, ignore_errors=True)
        _write_json(self.cfg.run_dir / "meta.json", self.meta(env_steps, wall_s, "running"))

    def checkpoint(self, model: Any, env_steps: int, wall_s: float) -> None:
        """A learning-curve checkpoint (listed in index.csv) and the resume state.

        A stop signal that arrives while it is written takes effect once it is complete, and
        the resume state is written before the index row: a row in index.csv therefore always
        has a resume state at or past it (the interrupt test relied on that, and lost the race
        when SIGINT landed between the row and the state)."""
        with _signals_deferred():
            path = self.ckpt_dir / f"step_{env_steps}.zip"
            self.save_model(model, path)
            self.save_resume_state(model, env_steps, wall_s)
            self.append_index(env_steps, wall_s, path.name)

    def append_index(self, env_steps: int, wall_s: float, name: str) -> None:
        """Lists the checkpoint ``checkpoints/name`` in index.csv (both backends) and marks it
        the last one."""
        index = self.ckpt_dir / "index.csv"
        new = not index.exists()
        with index.open("a", newline="") as f:
            w = csv.writer(f)
            if new:
                w.writerow(["env_steps", "wall_s", "path"])
            w.writerow([env_steps, f"{wall_s:.3f}", f"checkpoints/{name}"])
        self.last_ckpt_steps, self.last_ckpt_wall = env_steps, wall_s

    def _trim_index(self, env_steps: int) -> None:
        """Drops index rows past the resume state (written after it, before a kill)."""
        index = self.ckpt_dir / "index.csv"
        if not index.exists():
            return
        with index.open(newline="") as f:
            rows = list(csv.reader(f))
        keep = [rows[0]] + [r for r in rows[1:] if int(r[0]) <= env_steps]
        with index.open("w", newline="") as f:
            csv.writer(f).writerows(keep)

    # --- run
    def build(self) -> tuple[Any, Any]:
        import torch
        from stable_baselines3.common.vec_env import VecNormalize

        from .policy import algo_class

        c = self.cfg
        torch.set_num_threads(c.torch_threads)
        algo_cls = algo_class(c.algo)
        n_envs = int(c.hyperparams.get("n_envs", 1))
        state = None
        if c.resume and (self.ckpt_dir / "resume.json").exists():
            name = json.loads((self.ckpt_dir / "resume.json").read_text())["dir"]
            rdir = self.ckpt_dir / name
            state = json.loads((rdir / "state.json").read_text())
            self.env_steps0, self.wall_s0 = int(state["env_steps"]), float(state["wall_s"])
        env_seed = (c.seed + self.env_steps0) % TRAINING_SEED_LIMIT
        raw = make_vec_env(c.env_id, n_envs, env_seed, c.physics_threads, c.settings)
        self.timer = _TimedVecEnv(raw)
        venv: Any = raw
        norm_kw = _normalize_kwargs(c.hyperparams)
        if state is not None:
            if (rdir / "vecnormalize.pkl").exists():
                venv = VecNormalize.load(str(rdir / "vecnormalize.pkl"), raw)
                venv.training = True
            model = algo_cls.load(str(rdir / "model.zip"), env=venv, device="cpu")
            model.set_random_seed(env_seed)
            if (rdir / "replay_buffer.pkl").exists():
                model.load_replay_buffer(str(rdir / "replay_buffer.pkl"))
            self._trim_index(self.env_steps0)
        else:
            if c.resume:  # killed before its first checkpoint: start over
                shutil.rmtree(self.ckpt_dir, ignore_errors=True)
            if norm_kw is not None:
                venv = VecNormalize(raw, **norm_kw)
            model = algo_cls(
                c.hyperparams.get("policy", "MlpPolicy"),
                venv,
                seed=c.seed,
                device="cpu",
                verbose=0,
                **model_kwargs(c.algo, c.hyperparams),
            )
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        self.last_ckpt_steps, self.last_ckpt_wall = self.env_steps0, self.wall_s0
        return model, venv

    def _logger(self) -> Any:
        from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat

        formats = [_resumable_csv(self.cfg.run_dir / "progress.csv", self.env_steps0)]
        try:
            formats.append(TensorBoardOutputFormat(str(self.cfg.run_dir / "tb")))
        except (ImportError, AssertionError):
            # SB3 asserts (rather than raising ImportError) when tensorboard is missing.
            print(
                "ridegym-rl: tensorboard is not installed: no TensorBoard logs "
                "(pip install tensorboard)",
                file=sys.stderr,
            )
        return Logger(str(self.cfg.run_dir), formats)

    def release(self) -> None:
        """Drops the run directory's lock (regression: it stayed held by the finished trainer
        until garbage collection, so a `--resume` in the same process was refused as "another
        process is training")."""
        lock = getattr(self, "_lock_file", None)
        if lock is not None:
            lock.close()
            self._lock_file = None

    def _lock(self) -> Any:
        """An exclusive lock on the run directory, held until :meth:`release` (or the process
        ends: a killed run leaves no stale lock)."""
        import fcntl

        f = (self.cfg.run_dir / ".lock").open("w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise UsageError(f"another process is training in {str(self.cfg.run_dir)!r}") from None
        return f

    def run(self) -> dict[str, Any]:
        c = self.cfg
        c.run_dir.mkdir(parents=True, exist_ok=True)
        self._lock_file = self._lock()
        model, _ = self.build()
        model.set_logger(self._logger())
        if not c.resume or not (c.run_dir / "meta.json").exists():
            _write_json(
                c.run_dir / "meta.json", self.meta(self.env_steps0, self.wall_s0, "running")
            )
        # With a wall-clock budget, the callback stops it.
        remaining = int(c.budget["steps"]) - self.env_steps0 if "steps" in c.budget else 10**12
        remaining_wall = c.budget.get("wall_s", math.inf) - self.wall_s0
        status = "done"
        callback = _Callback(self, remaining_wall)
        self.started = time.perf_counter()
        # SIGINT too: a background job of a non-interactive shell starts with it ignored.
        previous = {s: signal.getsignal(s) for s in _STOP_SIGNALS}
        for s in previous:
            signal.signal(s, _raise_interrupt)
        try:
            if remaining > 0 and remaining_wall > 0:
                model.learn(
                    total_timesteps=remaining,
                    callback=callback,
                    reset_num_timesteps=False,
                    progress_bar=False,
                )
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
            callback.close()
        wall = self.wall_s()
        if status == "interrupted":
            if self.in_rollout or c.algo != "ppo":
                steps = self.rollout_start_steps if c.algo == "ppo" else model.num_timesteps
                self.save_resume_state(model, steps, wall)
                where = f"env step {steps}"
            else:  # stopped inside a PPO update: its parameters are half-way; keep the last state
                where = f"env step {self.last_ckpt_steps} (the last checkpoint)"
            print(
                f"\nridegym-rl: interrupted; resume from {where} with: {c.command} --resume"
                if "--resume" not in c.command
                else f"\nridegym-rl: interrupted; resume from {where}: {c.command}",
                file=sys.stderr,
            )
            return {"status": status}
        steps = model.num_timesteps
        if c.algo == "ppo" and self.in_rollout:
            # Stopped by the budget inside a rollout, which PPO does not learn from: those env
            # steps are not counted.
            steps = model.num_timesteps = self.rollout_start_steps
        if steps > self.last_ckpt_steps:
            self.checkpoint(model, steps, wall)
        self.save_model(model, c.run_dir / "model.zip")
        learn_wall = time.perf_counter() - self.started
        self.record_throughput(steps, learn_wall, self.timer.physics_s, c.torch_threads)
        meta = self.meta(steps, wall, "done")
        _write_json(c.run_dir / "meta.json", meta)
        return meta


_STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Holds SIGINT/SIGTERM while a checkpoint is written, then raises KeyboardInterrupt if
    one came (only where the trainer installed `_raise_interrupt`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = {s: signal.getsignal(s) for s in _STOP_SIGNALS}
    active = [s for s, h in previous.items() if h is _raise_interrupt]
    for s in active:
        signal.signal(s, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for s in active:
            signal.signal(s, previous[s])
    if pending:
        raise KeyboardInterrupt


def _callback_base() -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class _Callback(_callback_base()):  # type: ignore[misc]
    """Budget, checkpoints, episode metrics, throughput and the progress bar."""

    def __init__(self, trainer: Trainer, remaining_wall: float) -> None:
        super().__init__()
        self.t = trainer
        self.remaining_wall = remaining_wall
        self.bar: Any = None
        self.episodes: list[dict[str, float]] = []
        self.finished = 0
        self.rollout_step = 0

    def _on_training_start(self) -> None:
        c = self.t.cfg
        if not c.progress:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            print("ridegym-rl: tqdm is not installed: no progress bar", file=sys.stderr)
            return
        if "steps" in c.budget:
            self.bar = tqdm(
                total=int(c.budget["steps"]),
                initial=self.t.env_steps0,
                unit="step",
                dynamic_ncols=True,
                file=sys.stderr,
            )
        else:
            self.bar = tqdm(
                total=round(c.budget["wall_s"]),
                initial=round(self.t.wall_s0),
                unit="s",
                dynamic_ncols=True,
                file=sys.stderr,
            )

    def _on_rollout_start(self) -> None:
        t = self.t
        steps = self.model.num_timesteps
        if t.checkpoint_due(steps):
            t.checkpoint(self.model, steps, t.wall_s())
        t.rollout_start_steps = steps
        t.in_rollout = True
        self.rollout_step = 0

    def _on_rollout_end(self) -> None:
        self.t.in_rollout = False
        t = self.t
        wall = time.perf_counter() - t.started
        self.logger.record("time/physics_s", round(t.timer.physics_s, 3))
        self.logger.record(
            "time/learner_share", round(1.0 - t.timer.physics_s / max(wall, 1e-9), 4)
        )
        self.logger.record("time/wall_s", round(t.wall_s(), 3))
        if self.episodes:
            for key in self.episodes[0]:
                vals = [e[key] for e in self.episodes if key in e]
                self.logger.record(f"rollout/{key}", sum(vals) / len(vals))
            self.logger.record("rollout/finished_fraction", self.finished / len(self.episodes))
            self.episodes, self.finished = [], 0

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            if "episode" in info:
                e = {k: float(info[k]) for k in EPISODE_METRICS if k in info}
                self.episodes.append(e)
                self.finished += "traverse_time_s" in info
        if self.bar is not None:
            if "steps" in self.t.cfg.budget:
                self.bar.n = min(self.model.num_timesteps, self.bar.total)
            else:
                self.bar.n = min(round(self.t.wall_s()), self.bar.total)
            self.bar.refresh() if self.n_calls % 16 == 0 else None
        self.rollout_step += 1
        if self.t.cfg.algo == "ppo" and self.rollout_step > 1:
            # PPO stops on the wall clock at a rollout boundary only (the first step of the
            # next rollout, which is not counted), so no collected rollout goes unlearnt.
            return True
        return self.t.wall_s() - self.t.wall_s0 < self.remaining_wall

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run(args: Any, argv: list[str] | None = None) -> int:
    """The ``train`` subcommand: 0 done, 2 bad input, 130 interrupted."""
    try:
        cfg = prepare(args, argv)
    except UsageError as e:
        print(f"ridegym-rl train: error: {e}", file=sys.stderr)
        return 2
    trainer: Trainer
    if cfg.algo == "cmaes":
        from .es import EsTrainer

        trainer = EsTrainer(cfg)
    elif cfg.backend == "rllib":
        from .rllib_train import RLlibTrainer

        trainer = RLlibTrainer(cfg)
    else:
        trainer = Trainer(cfg)
    try:
        out = trainer.run()
    except UsageError as e:
        print(f"ridegym-rl train: error: {e}", file=sys.stderr)
        return 2
    finally:
        trainer.release()
    if out["status"] == "interrupted":
        return 130
    tp = out.get("throughput", {})
    share = f", learner share {100 * tp['learner_share']:.0f}%" if "learner_share" in tp else ""
    if "fitness_curves_share" in tp:
        share += f", fitness curves {100 * tp['fitness_curves_share']:.0f}%"
    on = f" ({cfg.env_runners} env runners x {cfg.envs_per_runner} envs)" if cfg.env_runners else ""
    print(
        f"trained {cfg.algo} seed {cfg.seed} on {cfg.env_id}{on}: {out['env_steps']} env steps "
        f"in {out['wall_s']:.1f} s ({tp.get('env_steps_per_s', 0):.0f} steps/s{share}) -> "
        f"{cfg.run_dir}"
    )
    return 0
