"""``ridegym-rl train --backend rllib``: RLlib's PPO (new API stack) over Ray env runners, each
stepping the Rust vector env.

The env comes from :func:`ridegym.ray.register` (Ray Tune's env registry, so every node builds
it from the same creator) with ``gym_env_vectorize_mode=VECTOR_ENTRY_POINT``: RLlib asks the
creator for ``num_envs_per_env_runner`` envs at once and gets one
:class:`ridegym.ray.EnvRunnerVectorEnv` (the sub-envs stepped in Rust, GIL released), not
``K`` Python envs. The learner runs in this process (``num_learners=0``).

What the flags mean is what they mean for the SB3 backend: ``--steps`` counts env steps
(sampled and learnt from: an iteration is trained whole, so the run stops at the first
iteration boundary at or past the budget, as SB3's PPO stops at a rollout boundary);
``--wall-s`` is checked at iteration boundaries; ``--seed`` seeds RLlib (torch, numpy) and the
envs (sub-env ``i`` of env runner ``w`` starts from seed ``(seed + w) * K + i``, see
``EnvRunnerVectorEnv``); ``--physics-threads`` is the threads of each runner's vector env;
``--torch-threads`` the learner's.

Run directory ``<out>/<algo>-rllib-seed<k>/``: ``meta.json`` (``"backend": "rllib"``),
``progress.csv`` (one row per iteration, ``time/total_timesteps`` first, SB3's column names
where the quantity is the same), ``model.json`` (the trained deterministic actor and its
observation filter as ``ridegym-mlp-1``, which ``ridegym-rl evaluate`` and ``compare`` read,
numpy only), ``checkpoints/step_<N>/`` (RLlib's own checkpoint of the whole algorithm) with
``checkpoints/step_<N>.json`` (its policy) listed in ``checkpoints/index.csv``. ``--resume``
restores the last checkpoint (``checkpoints/resume.json`` names it); the resumed run's envs
start fresh episodes, seeded from ``(seed + env_steps) mod 1_000_000`` as the SB3 backend's.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import TRAINING_SEED_LIMIT
from .policy import MLP_FORMAT, _f32
from .train import (
    _STOP_SIGNALS,
    RunConfig,
    Trainer,
    UsageError,
    _raise_interrupt,
    _signals_deferred,
    _write_json,
)

#: The keys of rllib_ppo.yml that go to ``PPOConfig.training()`` as they are.
TRAINING_KEYS = (
    "train_batch_size_per_learner",
    "minibatch_size",
    "num_epochs",
    "gamma",
    "lambda_",
    "lr",
    "clip_param",
    "vf_clip_param",
    "entropy_coeff",
    "vf_loss_coeff",
    "use_kl_loss",
    "kl_coeff",
    "kl_target",
    "grad_clip",
)

#: The episode-end info fields averaged into ``progress.csv`` (as the SB3 backend's rollout/*).
EPISODE_FIELDS = ("mean_bump_accel_peak_m_per_s2", "traverse_time_s", "episode_time_s")

#: progress.csv's columns: the CSV's name and where RLlib's result has it.
CSV_COLUMNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("rollout/ep_rew_mean", ("env_runners", "episode_return_mean")),
    ("rollout/ep_len_mean", ("env_runners", "episode_len_mean")),
    *(
        (f"rollout/{k}", ("env_runners", f"ridegym/{k}"))
        for k in (*EPISODE_FIELDS, "finished_fraction")
    ),
    ("train/policy_loss", ("learners", "default_policy", "policy_loss")),
    ("train/value_loss", ("learners", "default_policy", "vf_loss")),
    ("train/entropy", ("learners", "default_policy", "entropy")),
    ("train/explained_variance", ("learners", "default_policy", "vf_explained_var")),
)

HELD_OUT_SEED_BASE = 10**9


def check_runner_seeds(env_runners: int, envs_per_runner: int) -> None:
    """Refuses a runner layout whose sub-env seeds, ``(seed + w) * K + i`` with ``seed`` below
    ``TRAINING_SEED_LIMIT`` (a resumed run's too), could reach the held-out seeds."""
    top = (TRAINING_SEED_LIMIT + env_runners) * envs_per_runner + envs_per_runner
    if top > HELD_OUT_SEED_BASE:
        raise UsageError(
            f"--envs-per-runner = {envs_per_runner} with --env-runners = {env_runners}: the "
            f"envs' seeds would reach {top}, past the held-out seeds (>= {HELD_OUT_SEED_BASE})"
        )


def callbacks_class() -> Any:
    """The RLlib callbacks of a ridegym run: one torch thread in each env runner (it is given
    one CPU, and torch's default of a thread per core made its 8-row inference slower than
    the physics: measured 110 against 243 env steps/s of one runner of 8 envs), and the
    episode-end metrics of ridegym's info."""
    from ray.rllib.callbacks.callbacks import RLlibCallback

    class EpisodeMetrics(RLlibCallback):  # type: ignore[misc]
        def on_environment_created(self, *, env_runner: Any = None, **kw: Any) -> None:
            import torch

            torch.set_num_threads(1)

        def on_episode_end(self, *, episode: Any, metrics_logger: Any = None, **kw: Any) -> None:
            info = episode.get_infos(-1)
            for key in EPISODE_FIELDS:
                if key in info:
                    metrics_logger.log_value(f"ridegym/{key}", float(info[key]), reduce="mean")
            finished = float("traverse_time_s" in info)
            metrics_logger.log_value("ridegym/finished_fraction", finished, reduce="mean")

    return EpisodeMetrics


def _node_id(env_runner: Any) -> str:
    import ray

    return str(ray.get_runtime_context().get_node_id())


def _dig(result: dict[str, Any], path: tuple[str, ...]) -> Any:
    node: Any = result
    for key in path:
        if not isinstance(node, dict) or key not in node:
            return None
        node = node[key]
    return node


def env_steps_of(result: dict[str, Any]) -> int:
    """The env steps sampled over the algorithm's life (in this process), from a result."""
    for path in (
        ("env_runners", "num_env_steps_sampled_lifetime"),
        ("num_env_steps_sampled_lifetime",),
    ):
        v = _dig(result, path)
        if v is not None:
            return int(v)
    raise KeyError("RLlib's result has no num_env_steps_sampled_lifetime")


def _linears(seq: Any) -> list[tuple[Any, str]]:
    """The Linear layers of a torch Sequential with the activation after each."""
    from torch import nn

    out: list[tuple[Any, str]] = []
    for m in seq:
        if isinstance(m, nn.Linear):
            out.append((m, "identity"))
        elif out and not isinstance(m, nn.Identity):
            name = {nn.Tanh: "tanh", nn.ReLU: "relu"}.get(type(m))
            if name is None:
                raise ValueError(f"cannot export activation {type(m).__name__} (tanh and relu)")
            out[-1] = (out[-1][0], name)
    return out


def actor_layers(module: Any) -> list[dict[str, Any]]:
    """The deterministic actor of RLlib's default PPO torch module: the actor encoder's layers
    and the rows of the policy head that give the Gaussian's mean (the other half is its
    log-std), as ridegym-mlp-1 layers."""
    encoder = module.encoder
    actor = encoder.actor_encoder if hasattr(encoder, "actor_encoder") else encoder.encoder
    layers = _linears(actor.net.mlp) + _linears(module.pi.net.mlp)
    act_dim = int(np.prod(module.action_space.shape))
    out = []
    for i, (lin, act) in enumerate(layers):
        w = lin.weight.detach().cpu().numpy()
        b = lin.bias.detach().cpu().numpy()
        if i == len(layers) - 1:
            w, b = w[:act_dim], b[:act_dim]
        out.append({"weight": _f32(w), "bias": _f32(b), "activation": act})
    return out


def obs_norm_of(connector_state: Any) -> dict[str, Any] | None:
    """RLlib's MeanStdFilter state as ridegym-mlp-1's ``obs_norm``: the filter computes
    ``clip((x - mean) / (std + 1e-8))``, so the export's variance is ``(std + 1e-8)^2`` with
    epsilon 0 (MlpForward divides by ``sqrt(var + epsilon)``)."""
    from ray.rllib.utils.filter import RunningStat

    def find(node: Any) -> dict[str, Any] | None:
        if isinstance(node, dict):
            if "running_stats" in node and "clip_by_value" in node:
                return node
            for v in node.values():
                f = find(v)
                if f is not None:
                    return f
        return None

    state = find(connector_state)
    if state is None:
        return None
    rs = RunningStat.from_state(state["running_stats"][0])
    std = np.asarray(rs.std, np.float64) + 1e-8
    return {
        "mean": _f32(rs.mean),
        "var": _f32(std * std),
        "clip": float(state["clip_by_value"]),
        "epsilon": 0.0,
    }


class RLlibTrainer(Trainer):
    """One RLlib run: builds or restores the algorithm and trains it within the budget."""

    def __init__(self, cfg: RunConfig) -> None:
        super().__init__(cfg)
        check_runner_seeds(cfg.env_runners, cfg.envs_per_runner)
        self.algo: Any = None
        self.started_ray = False
        self.in_train = False

    def meta(self, env_steps: int, wall_s: float, status: str) -> dict[str, Any]:
        return {
            **super().meta(env_steps, wall_s, status),
            "backend": "rllib",
            # compare's group: apart from the SB3 backend's PPO runs.
            "method": f"{self.cfg.algo}-rllib",
            "env_runners": self.cfg.env_runners,
            "envs_per_runner": self.cfg.envs_per_runner,
        }

    # --- the algorithm
    def algo_config(self, seed: int) -> Any:
        """RLlib's PPOConfig of the run (env runners seeded from ``seed``)."""
        import gymnasium as gym
        from ray.rllib.algorithms.ppo import PPOConfig
        from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

        from ridegym import ray as rg_ray

        c = self.cfg
        hp = c.hyperparams
        (name,) = rg_ray.register(c.env_id)
        env_config = {**c.settings, "num_threads": c.physics_threads}
        try:
            rg_ray.check_env_config(c.env_id, env_config)
        except Exception as e:
            raise UsageError(f"bad env setting: {e}") from None
        connector = None
        if hp.get("normalize_obs", False):
            from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

            def connector(env: Any, spaces: Any = None, device: Any = None) -> Any:
                return MeanStdFilter()

        return (
            PPOConfig()
            .environment(env=name, env_config=env_config, clip_actions=True)
            .env_runners(
                num_env_runners=c.env_runners,
                num_envs_per_env_runner=c.envs_per_runner,
                gym_env_vectorize_mode=gym.VectorizeMode.VECTOR_ENTRY_POINT,
                num_cpus_per_env_runner=1,
                rollout_fragment_length="auto",
                env_to_module_connector=connector,
            )
            .training(
                **{k: hp[k] for k in TRAINING_KEYS if k in hp},
                grad_clip_by="global_norm",
            )
            .rl_module(model_config=DefaultModelConfig(**dict(hp.get("model") or {})))
            .learners(num_learners=0)
            .callbacks(callbacks_class())
            .debugging(seed=seed, log_level="ERROR")
        )

    def _set_log_std(self, value: float) -> None:
        """The initial log-std: the bias of the policy head's log-std rows (its weights are
        small at init, so the std starts near e^value), then the weights go to the runners."""
        import torch

        def set_bias(learner: Any) -> None:
            module = learner.module["default_policy"]
            last = _linears(module.pi.net.mlp)[-1][0]
            act_dim = int(np.prod(module.action_space.shape))
            with torch.no_grad():
                last.bias[act_dim:] = value

        self.algo.learner_group.foreach_learner(set_bias)
        self.algo.env_runner_group.sync_weights(
            from_worker_or_learner_group=self.algo.learner_group, inference_only=True
        )

    def build(self) -> Any:
        import torch

        from ridegym import ray as rg_ray

        c = self.cfg
        torch.set_num_threads(c.torch_threads)
        resume_state = None
        if c.resume and (self.ckpt_dir / "resume.json").exists():
            resume_state = json.loads((self.ckpt_dir / "resume.json").read_text())
            self.env_steps0 = int(resume_state["env_steps"])
            self.wall_s0 = float(resume_state["wall_s"])
        elif c.resume:  # killed before its first checkpoint: start over
            shutil.rmtree(self.ckpt_dir, ignore_errors=True)
        seed = (c.seed + self.env_steps0) % TRAINING_SEED_LIMIT
        config = self.algo_config(seed)
        self.started_ray = rg_ray.connect(c.address, 5.0)
        self.algo = config.build_algo()
        if resume_state is not None:
            self.algo.restore_from_path(str((self.ckpt_dir / resume_state["dir"]).resolve()))
            self._trim_index(self.env_steps0)
        elif "log_std_init" in c.hyperparams:
            self._set_log_std(float(c.hyperparams["log_std_init"]))
        # Where the sampling runs (Ray node ids, one per env runner), for the record.
        c.extra["env_runner_nodes"] = self.algo.env_runner_group.foreach_env_runner(
            _node_id, local_env_runner=False
        )
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        self.last_ckpt_steps, self.last_ckpt_wall = self.env_steps0, self.wall_s0
        return self.algo

    # --- saving
    def export_policy(self, path: Path, env_steps: int, wall_s: float) -> dict[str, Any]:
        """The learner's deterministic actor and the runners' observation filter as a
        ridegym-mlp-1 document at ``path``."""
        import ridegym

        c = self.cfg
        module = self.algo.learner_group._learner.module["default_policy"]
        norm = None
        if c.hyperparams.get("normalize_obs", False):
            from ray.rllib.core import COMPONENT_ENV_RUNNER, COMPONENT_ENV_TO_MODULE_CONNECTOR

            state = self.algo.get_state(
                components=f"{COMPONENT_ENV_RUNNER}/{COMPONENT_ENV_TO_MODULE_CONNECTOR}"
            )
            norm = obs_norm_of(state)
            if norm is None:
                raise RuntimeError("normalize_obs: no MeanStdFilter state in the algorithm")
        v1 = c.env_id.endswith("-v1")
        doc = {
            "format": MLP_FORMAT,
            "env_id": c.env_id,
            "algo": c.algo,
            "obs_fields": list(ridegym.OBSERVATION_FIELDS_V1 if v1 else ridegym.OBSERVATION_FIELDS),
            "obs_norm": norm,
            "layers": actor_layers(module),
            "output": "clip",
            "action_low": [-1.0],
            "action_high": [1.0],
            "provenance": {
                **{
                    k: v
                    for k, v in self.meta(env_steps, wall_s, "running").items()
                    if k
                    in (
                        "env_id",
                        "algo",
                        "backend",
                        "seed",
                        "command",
                        "hyperparams",
                        "settings",
                        "ridegym_version",
                    )
                },
                "env_steps": env_steps,
                "wall_s": round(wall_s, 3),
                "model": path.name,
            },
        }
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
        tmp.replace(path)
        return doc

    def checkpoint(self, model: Any, env_steps: int, wall_s: float) -> None:
        """RLlib's checkpoint of the algorithm and its policy, then the resume pointer, then
        the index row (a row always has its checkpoint; a stop signal waits for all three)."""
        with _signals_deferred():
            d = self.ckpt_dir / f"step_{env_steps}"
            if d.exists():
                shutil.rmtree(d)
            self.algo.save_to_path(str(d.resolve()))
            self.export_policy(self.ckpt_dir / f"step_{env_steps}.json", env_steps, wall_s)
            _write_json(
                self.ckpt_dir / "resume.json",
                {"dir": d.name, "env_steps": env_steps, "wall_s": wall_s},
            )
            _write_json(self.cfg.run_dir / "meta.json", self.meta(env_steps, wall_s, "running"))
            self.append_index(env_steps, wall_s, d.name)

    # --- the CSV log
    def _csv(self) -> tuple[Any, Any]:
        """progress.csv, keeping a resumed run's rows up to its resume point."""
        path = self.cfg.run_dir / "progress.csv"
        fields = [
            "time/total_timesteps",
            "time/iterations",
            "time/wall_s",
            "time/env_steps_per_s",
            *(name for name, _ in CSV_COLUMNS),
        ]
        rows: list[dict[str, str]] = []
        if path.exists() and self.env_steps0 > 0:
            with path.open(newline="") as f:
                rows = [
                    r
                    for r in csv.DictReader(f)
                    if int(float(r["time/total_timesteps"])) <= self.env_steps0
                ]
        f = path.open("w", newline="")
        w = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        f.flush()
        return f, w

    def _progress_bar(self) -> Any:
        c = self.cfg
        if not c.progress:
            return None
        try:
            from tqdm import tqdm
        except ImportError:
            print("ridegym-rl: tqdm is not installed: no progress bar", file=sys.stderr)
            return None
        if "steps" in c.budget:
            total, initial, unit = int(c.budget["steps"]), self.env_steps0, "step"
        else:
            total, initial, unit = round(c.budget["wall_s"]), round(self.wall_s0), "s"
        return tqdm(total=total, initial=initial, unit=unit, dynamic_ncols=True, file=sys.stderr)

    # --- run
    def run(self) -> dict[str, Any]:
        c = self.cfg
        c.run_dir.mkdir(parents=True, exist_ok=True)
        self._lock_file = self._lock()
        try:
            return self._run()
        finally:
            if self.algo is not None:
                self.algo.stop()
            if self.started_ray:
                import ray

                ray.shutdown()

    def _run(self) -> dict[str, Any]:
        c = self.cfg
        self.build()
        if not c.resume or not (c.run_dir / "meta.json").exists():
            _write_json(
                c.run_dir / "meta.json", self.meta(self.env_steps0, self.wall_s0, "running")
            )
        budget_steps = int(c.budget["steps"]) if "steps" in c.budget else None
        budget_wall = c.budget.get("wall_s", math.inf)
        csv_file, log = self._csv()
        bar = self._progress_bar()
        steps = self.env_steps0
        sampled0: int | None = None
        iterations = 0
        status = "done"
        sample_s = 0.0
        self.started = time.perf_counter()
        previous = {s: signal.getsignal(s) for s in _STOP_SIGNALS}
        for s in previous:
            signal.signal(s, _raise_interrupt)
        try:
            while (budget_steps is None or steps < budget_steps) and self.wall_s() < budget_wall:
                if self.checkpoint_due(steps):
                    self.checkpoint(None, steps, self.wall_s())
                self.in_train = True
                result = self.algo.train()
                self.in_train = False
                iterations += 1
                lifetime = env_steps_of(result)
                if sampled0 is None:
                    # The lifetime counter before this process's first iteration (a restored
                    # algorithm's may carry the run's earlier steps).
                    this = _dig(result, ("env_runners", "num_env_steps_sampled"))
                    sampled0 = lifetime - int(this or 0)
                steps = self.env_steps0 + lifetime - sampled0
                sample_s += float(_dig(result, ("env_runners", "sample")) or 0.0)
                wall = self.wall_s()
                row: dict[str, Any] = {
                    "time/total_timesteps": steps,
                    "time/iterations": iterations,
                    "time/wall_s": round(wall, 3),
                    "time/env_steps_per_s": round(
                        (steps - self.env_steps0) / max(time.perf_counter() - self.started, 1e-9),
                        2,
                    ),
                }
                for name, path in CSV_COLUMNS:
                    v = _dig(result, path)
                    if isinstance(v, (int, float, np.floating)) and math.isfinite(float(v)):
                        row[name] = float(v)
                log.writerow(row)
                csv_file.flush()
                if bar is not None:
                    bar.n = min(steps if budget_steps else round(wall), bar.total)
                    bar.refresh()
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
            csv_file.close()
            if bar is not None:
                bar.close()
        wall = self.wall_s()
        if status == "interrupted":
            if not self.in_train and steps > self.last_ckpt_steps:
                self.checkpoint(None, steps, wall)
            where = f"env step {self.last_ckpt_steps}"
            print(
                f"\nridegym-rl: interrupted; resume from {where} with: {c.command} --resume"
                if "--resume" not in c.command
                else f"\nridegym-rl: interrupted; resume from {where}: {c.command}",
                file=sys.stderr,
            )
            return {"status": status}
        if steps > self.last_ckpt_steps:
            self.checkpoint(None, steps, wall)
        self.export_policy(c.run_dir / "model.json", steps, wall)
        learn_wall = time.perf_counter() - self.started
        self.record_throughput(steps, learn_wall, None, c.torch_threads)
        meta = self.meta(steps, wall, "done")
        _write_json(c.run_dir / "meta.json", meta)
        return meta
