"""``ridegym-rl train --algo cmaes``: an evolution strategy, CMA-ES (Hansen's, the ``cma``
package) over the weights of a small MLP acting on the env's raw observations.

Why a second learner family beside SB3's PPO, SAC and TD3: the episode return of SpeedBumps-v1
is a telescoped sum (README: the mean bump peak over a_ref plus w_time times the traverse
time) of about 100 control steps, most of whose rewards are zero until a peak grows. Policy
gradients must assign that credit through a discounted value function, and on v1 PPO drifts
(the comparison report: -2.3 % against the constant-speed curve). An evolution strategy
optimises the undiscounted return of whole deterministic episodes directly, with no value
function, which is what this env asks for. It is a standard RL baseline (Salimans et al.
2017, "Evolution Strategies as a Scalable Alternative to Reinforcement Learning"; Mania et al.
2018, random search for linear policies).

- **Fitness** of a candidate: its mean undiscounted return over the generation's training
  episodes, the same episodes for every candidate (common random numbers, so the ranking
  compares policies, not roads). ``train_episodes: env`` uses the env's own settings (the
  default SpeedBumps-v1 episode is deterministic: the paper's road at 25 km/h);
  ``train_episodes: random`` takes ``episodes_per_generation`` episodes a generation from a
  pool of ``episode_pool`` draws from the held-out random set's ranges
  (:data:`ridegym.rl.episodes.RANDOM_RANGES`), fixed by the training seed: the distribution
  the preview controller is tuned on, never a held-out episode.
- **Policy**: deterministic, ``tanh`` hidden layers and a ``tanh`` output in [-1, 1]. The saved
  model is the search distribution's mean (less noisy than the best sample), written as
  ``ridegym-mlp-1`` JSON (``model.json``), the shipped pretrained policy's format, so
  ``compare``, ``evaluate``, :func:`ridegym.rl.pretrained` and the Rust ``MlpPolicy`` read it.
- **Fitness**: ``fitness: return`` (default) is the undiscounted env return above;
  ``fitness: matched_time`` is the comparison's headline metric itself, the mean over the
  episodes of the mean peak's reduction against each episode's constant-speed curve at the
  candidate's own traverse time (an unfinished episode scores -1), i.e. the objective the
  preview controller's parameters are tuned on (:func:`ridegym.rl.preview.tune`). The
  curves are simulated once per training episode.
- **Residual learning** (``base: preview``): the action is the preview controller's
  (:class:`ridegym.rl.preview.PreviewControllerV1`, the tuned shipped parameters) plus the
  MLP's output, clipped to [-1, 1] (Silver et al. 2018, "Residual Policy Learning";
  Johannink et al. 2019). The search starts at zero weights, i.e. at the preview controller
  itself, so the learner refines a strong planner instead of rediscovering it. The policy
  then needs the episode's road (``set_settings``, as the planners do); it is saved as a
  ``ridegym-residual-1`` document (base parameters + the MLP), which ``compare`` and
  ``evaluate`` read, but not the Rust ``MlpPolicy`` or :func:`ridegym.rl.pretrained` (whose
  contract is raw observations only).
- **Action head** (``action``): ``accel`` (default) takes the MLP's output as the env's action
  (a_cmd = output x 2 m/s^2 on v1); ``setpoint`` reads it as a target speed,
  ``v_set = lo + (hi - lo) (y + 1) / 2`` over ``setpoint_kmh: [lo, hi]``, tracked by a
  proportional law ``a = (v_set - v) / setpoint_tau_s`` clipped to the env's authority. A
  set-point policy can hold a speed with zero output gradient and brake into an impact with
  one unit, where an acceleration policy must learn the integrator itself: far fewer
  weights do (measured in docs/comparison.md). Saved as ``ridegym-setpoint-1`` (the MLP plus
  the head's constants), which ``compare``, ``evaluate`` and :func:`ridegym.rl.policy.load`
  read.
- **Inputs** (``obs_fields``): the MLP reads only these v1 fields (default all twelve),
  so a small policy need not learn to ignore the body states.
- **Budget**: env steps (every control step of every candidate counts, as for SB3) or wall
  seconds, checked after each generation; a generation is never half-counted.
- **Checkpoints and resume**: every checkpoint writes ``checkpoints/step_<N>.json`` (listed in
  ``index.csv``) and the resume state (the pickled CMA-ES, the episode RNG, the counters);
  Ctrl-C or SIGTERM stops after the current generation's evaluation is discarded, so resume
  continues from the last complete generation with nothing counted twice.
"""

from __future__ import annotations

import csv
import json
import math
import pickle
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import TRAINING_SEED_LIMIT
from .episodes import COMPARISON_PHYSICS, RANDOM_RANGES
from .policy import MLP_FORMAT, _f32
from .train import (
    _STOP_SIGNALS,
    Trainer,
    _raise_interrupt,
    _signals_deferred,
    _write_json,
)

__all__ = [
    "RESIDUAL_FORMAT",
    "SETPOINT_FORMAT",
    "EsTrainer",
    "MlpShape",
    "ResidualPolicy",
    "SetpointHead",
    "load_residual",
    "load_setpoint",
]

#: Format tag of a residual policy document (a base controller plus a ``ridegym-mlp-1`` MLP).
RESIDUAL_FORMAT = "ridegym-residual-1"
#: Format tag of a set-point policy document (an MLP on some observation fields, read as a
#: target speed and tracked by a proportional law).
SETPOINT_FORMAT = "ridegym-setpoint-1"


class SetpointHead:
    """The set-point action head: MLP output y in [-1, 1] -> target speed (m/s) in
    ``setpoint_kmh`` -> commanded acceleration ``(v_set - v) / tau_s`` (m/s^2), clipped to
    +-``accel_max_m_per_s2`` -> the env's action (a_cmd / accel_max). ``speed_index`` and
    ``speed_scale_m_per_s`` read the speed from the raw observation (v1: field ``speed``,
    speed / 20 m/s)."""

    def __init__(
        self,
        setpoint_kmh: tuple[float, float],
        tau_s: float,
        accel_max_m_per_s2: float,
        speed_index: int,
        speed_scale_m_per_s: float,
    ) -> None:
        self.lo, self.hi = setpoint_kmh[0] / 3.6, setpoint_kmh[1] / 3.6
        self.tau_s = tau_s
        self.accel_max = accel_max_m_per_s2
        self.speed_index = speed_index
        self.speed_scale = speed_scale_m_per_s

    def actions(self, y: np.ndarray, obs: np.ndarray) -> np.ndarray:
        v_set = self.lo + (self.hi - self.lo) * 0.5 * (np.asarray(y, np.float64) + 1.0)
        v = np.asarray(obs, np.float64)[:, self.speed_index] * self.speed_scale
        return np.clip((v_set - v) / (self.tau_s * self.accel_max), -1.0, 1.0)

    def document(self) -> dict[str, Any]:
        return {
            "setpoint_kmh": [self.lo * 3.6, self.hi * 3.6],
            "tau_s": self.tau_s,
            "accel_max_m_per_s2": self.accel_max,
            "speed_index": self.speed_index,
            "speed_scale_m_per_s": self.speed_scale,
        }


class MlpShape:
    """The layer sizes of a flat weight vector: ``obs_dim -> net_arch... -> 1``."""

    def __init__(self, obs_dim: int, net_arch: list[int]) -> None:
        self.sizes = [obs_dim, *net_arch, 1]
        self.n_params = sum((a + 1) * b for a, b in zip(self.sizes, self.sizes[1:], strict=False))

    def layers(self, theta: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(weight (..., out, in), bias (..., out)) per layer of one vector or a batch."""
        theta = np.asarray(theta, dtype=np.float64)
        lead = theta.shape[:-1]
        out, i = [], 0
        for a, b in zip(self.sizes, self.sizes[1:], strict=False):
            w = theta[..., i : i + a * b].reshape(*lead, b, a)
            i += a * b
            out.append((w, theta[..., i : i + b]))
            i += b
        return out

    def act(self, thetas: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Actions (n,) of n sub-envs, sub-env i acting with ``thetas[i]`` on ``obs[i]``."""
        h = np.asarray(obs, dtype=np.float64)
        for w, b in self.layers(thetas):
            h = np.tanh(np.einsum("noi,ni->no", w, h) + b)
        return h[:, 0]

    def document(self, theta: np.ndarray, env_id: str, obs_fields: list[str]) -> dict[str, Any]:
        """The ``ridegym-mlp-1`` document of one weight vector (float32 weights: the export
        format's precision; the forward pass is float64 either way)."""
        return {
            "format": MLP_FORMAT,
            "env_id": env_id,
            "algo": "cmaes",
            "obs_fields": obs_fields,
            "obs_norm": None,
            "layers": [
                {"weight": _f32(w), "bias": _f32(b), "activation": "tanh"}
                for w, b in self.layers(theta)
            ],
            "output": "identity",  # the last layer's tanh already bounds it to [-1, 1]
            "action_low": [-1.0],
            "action_high": [1.0],
        }


def _obs_fields(env_id: str) -> list[str]:
    import ridegym

    return list(
        ridegym.OBSERVATION_FIELDS_V1 if env_id.endswith("-v1") else ridegym.OBSERVATION_FIELDS
    )


def _idle_settings() -> dict[str, Any]:
    from .methods import _IDLE_SETTINGS

    return dict(_IDLE_SETTINGS)


def policy_head(
    env_id: str, hp: dict[str, Any], settings: dict[str, Any] | None = None
) -> tuple[list[str], SetpointHead | None]:
    """The MLP's input fields and the action head of a run's hyperparameters; ``ValueError``
    naming the key for a field the env does not have or a combination that cannot be saved."""
    fields = _obs_fields(env_id)
    inputs = list(hp.get("obs_fields", fields))
    unknown = [f for f in inputs if f not in fields]
    if unknown:
        raise ValueError(
            f"hyperparameter obs_fields: {unknown} are not observation fields of {env_id} "
            f"(allowed: {', '.join(fields)})"
        )
    if str(hp.get("action", "accel")) == "setpoint":
        if not env_id.endswith("-v1"):
            raise ValueError(
                f"hyperparameter action = setpoint: v1 only (v1's scales), not {env_id}"
            )
        if hp.get("base", "none") != "none":
            raise ValueError("hyperparameter action = setpoint: not with a base controller")
        lo, hi = hp.get("setpoint_kmh", SETPOINT_KMH)
        return inputs, _v1_setpoint_head(
            (float(lo), float(hi)),
            float(hp.get("setpoint_tau_s", SETPOINT_TAU_S)),
            fields.index("speed"),
            settings or {},
        )
    if inputs != fields:
        # An acceleration policy is saved as ridegym-mlp-1 (the Rust MlpPolicy, pretrained()),
        # which reads every field.
        raise ValueError(
            f"hyperparameter obs_fields: a subset {inputs} needs action = setpoint "
            "(an acceleration policy reads every field)"
        )
    return inputs, None


class EsTrainer(Trainer):
    """One CMA-ES run in the layout of :class:`ridegym.rl.train.Trainer`'s runs."""

    def __init__(self, cfg: Any) -> None:
        super().__init__(cfg)
        hp = cfg.hyperparams
        self.inputs, self.head = policy_head(cfg.env_id, hp, dict(cfg.settings))
        fields = _obs_fields(cfg.env_id)
        self.input_idx = np.array([fields.index(f) for f in self.inputs], dtype=int)
        self.shape = MlpShape(len(self.inputs), list(hp.get("net_arch", [16])))
        self.popsize = int(hp.get("popsize", 16))
        self.k = int(hp.get("episodes_per_generation", 1))
        self.mode = str(hp.get("train_episodes", "env"))
        self.base = str(hp.get("base", "none"))
        self.fitness = str(hp.get("fitness", "return"))
        self._curves: dict[str, Any] = {}
        self.physics_s = 0.0
        # Simulating the matched-time fitness's constant-speed curves: physics, but no env step
        # of the learner's (kept apart so the learner's share is not overstated).
        self.curves_s = 0.0
        # The comparison's group name: a residual learner is not the from-scratch one.
        cfg.extra["method"] = (
            f"cmaes-residual-{self.base}"
            if self.base != "none"
            else ("cmaes-setpoint" if self.head is not None else "cmaes")
        )

    # --- episodes
    def _episodes(self, rng: np.random.Generator) -> tuple[list[dict[str, Any]], int]:
        """The generation's training episodes (settings per episode) and its reset seed."""
        seed = int(rng.integers(TRAINING_SEED_LIMIT))
        base = {**COMPARISON_PHYSICS, **self.cfg.settings}
        if self.mode == "random":
            pool = self._pool()
            pick = rng.choice(len(pool), size=min(self.k, len(pool)), replace=False)
            return [{**base, **pool[int(j)]} for j in pick], seed
        return [dict(base) for _ in range(self.k)], seed

    def _pool(self) -> list[dict[str, Any]]:
        """The run's training episodes (``train_episodes: random``): ``episode_pool`` draws
        from the random set's ranges, fixed by the run's seed (so a resumed run has the same),
        of which each generation takes ``episodes_per_generation``. A fixed pool lets the
        constant-speed curves of ``fitness: matched_time`` be simulated once per episode."""
        if not hasattr(self, "_pool_cache"):
            rng = np.random.default_rng([self.cfg.seed, 8608])
            n = int(self.cfg.hyperparams.get("episode_pool", 16))
            self._pool_cache = [
                {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in RANDOM_RANGES.items()}
                for _ in range(n)
            ]
        return self._pool_cache

    def evaluate(
        self, thetas: np.ndarray, episodes: list[dict[str, Any]], seed: int
    ) -> tuple[np.ndarray, int]:
        """Mean return of each candidate over ``episodes`` and the env steps it took: one
        native vector env, candidate c on episode k in sub-env c * K + k, each sub-env's
        first episode only (the autoreset after it runs a one-bump idle episode)."""
        import gymnasium as gym

        c, k = len(thetas), len(episodes)
        n = c * k
        venv = gym.make_vec(
            self.cfg.env_id,
            num_envs=n,
            vectorization_mode="vector_entry_point",
            per_env_settings=[episodes[j % k] for j in range(n)],
            num_threads=self.cfg.physics_threads,
        )
        try:
            native: Any = venv.unwrapped
            # The same reset seed for every sub-env is not available (sub-env i gets seed + i);
            # the episodes are fixed values, so the seed only sets the env RNG (unused by them).
            obs, _ = venv.reset(seed=seed)
            base = _base_controller(self.base)
            if base is not None:
                # The running episodes' settings (any range already drawn), before the idle
                # settings are queued for the autoreset.
                base.set_settings([native.env_episode_settings(i) for i in range(n)])
                base.reset()
            for i in range(n):
                native.update_env_settings(i, **_idle_settings())
            th = np.repeat(np.asarray(thetas, dtype=np.float64), k, axis=0)
            ret = np.zeros(n)
            done = np.zeros(n, dtype=bool)
            peak = np.full(n, np.nan)
            traverse = np.full(n, np.nan)
            steps = 0
            while not done.all():
                a = self.act(th, obs)
                if base is not None:
                    a = np.clip(base.actions(obs) + a, -1.0, 1.0)
                a = a.astype(np.float32).reshape(n, 1)
                t = time.perf_counter()
                obs, r, term, trunc, info = venv.step(a)
                self.physics_s += time.perf_counter() - t
                ret += np.where(done, 0.0, r)
                steps += int((~done).sum())
                for i in map(int, np.nonzero((term | trunc) & ~done)[0]):
                    if term[i] and _info(info, "traverse_time_s", i) is not None:
                        traverse[i] = float(_info(info, "traverse_time_s", i))
                        peak[i] = float(_info(info, "mean_bump_accel_peak_m_per_s2", i))
                done |= term | trunc
        finally:
            venv.close()
        if self.fitness == "matched_time":
            score = self._matched(episodes, peak.reshape(c, k), traverse.reshape(c, k))
            return score.mean(axis=1), steps
        return ret.reshape(c, k).mean(axis=1), steps

    def act(self, thetas: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Actions (n,) of n sub-envs (candidate weights ``thetas[i]`` on ``obs[i]``)."""
        y = self.shape.act(thetas, np.asarray(obs)[:, self.input_idx])
        return y if self.head is None else self.head.actions(y, obs)

    def _matched(
        self, episodes: list[dict[str, Any]], peak: np.ndarray, traverse: np.ndarray
    ) -> np.ndarray:
        """Matched-time reduction of each (candidate, episode); -1 where unfinished."""
        from . import metrics
        from .episodes import Episode
        from .methods import constant_speed_curves, extend_curves

        eps = [Episode(f"train-{j}", e, j, {"set": "training"}) for j, e in enumerate(episodes)]
        keys = [json.dumps(e, sort_keys=True) for e in episodes]
        t0 = time.perf_counter()
        missing = [j for j, key in enumerate(keys) if key not in self._curves]
        if missing:
            for j, curve in zip(
                missing,
                constant_speed_curves(
                    [eps[j] for j in missing], num_threads=self.cfg.physics_threads
                ),
                strict=True,
            ):
                self._curves[keys[j]] = curve
        self.curves_s += time.perf_counter() - t0
        out = np.full(peak.shape, -1.0)
        for j, key in enumerate(keys):
            curve = self._curves[key]
            curve.episode = eps[j].name
            ok = np.isfinite(traverse[:, j])
            t0 = time.perf_counter()
            try:
                curve = extend_curves(
                    [curve],
                    [eps[j]],
                    {eps[j].name: list(traverse[ok, j])},
                    num_threads=self.cfg.physics_threads,
                )[0]
                self._curves[key] = curve
            except ValueError:
                pass
            self.curves_s += time.perf_counter() - t0
            for ci in np.nonzero(ok)[0]:
                try:
                    out[ci, j] = metrics.matched_time_reduction(
                        peak[ci, j], traverse[ci, j], curve.times, curve.peaks
                    )
                except (metrics.CurveRangeError, ValueError):
                    out[ci, j] = -1.0
        return out

    # --- saving
    def save_mlp(self, theta: np.ndarray, path: Path, env_steps: int, wall_s: float) -> None:
        doc = self.shape.document(theta, self.cfg.env_id, self.inputs)
        if self.head is not None:
            doc = {
                "format": SETPOINT_FORMAT,
                "env_id": self.cfg.env_id,
                "algo": "cmaes",
                "obs_fields": _obs_fields(self.cfg.env_id),
                "input_fields": self.inputs,
                "head": self.head.document(),
                "mlp": doc,
            }
        if self.base != "none":
            doc = {
                "format": RESIDUAL_FORMAT,
                "env_id": self.cfg.env_id,
                "algo": "cmaes",
                "base": _base_document(self.base),
                "residual": doc,
            }
        doc["provenance"] = {
            **{k: v for k, v in self.meta(env_steps, wall_s, "running").items() if k != "status"},
            "model": path.name,
        }
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
        tmp.replace(path)

    def save_es_state(self, state: dict[str, Any], env_steps: int, wall_s: float) -> None:
        d = self.resume_dir
        d.mkdir(parents=True, exist_ok=True)
        tmp = d / "es.pkl.tmp"
        with tmp.open("wb") as f:
            pickle.dump(state, f)
        tmp.replace(d / "es.pkl")
        _write_json(d / "state.json", {"env_steps": env_steps, "wall_s": wall_s})
        _write_json(self.cfg.run_dir / "meta.json", self.meta(env_steps, wall_s, "running"))

    def es_checkpoint(self, state: dict[str, Any], env_steps: int, wall_s: float) -> None:
        """A learning-curve checkpoint and the resume state, written whole (see
        :meth:`Trainer.checkpoint`: the state before the index row)."""
        with _signals_deferred():
            path = self.ckpt_dir / f"step_{env_steps}.json"
            self.save_mlp(state["es"].mean, path, env_steps, wall_s)
            self.save_es_state(state, env_steps, wall_s)
            self.append_index(env_steps, wall_s, path.name)

    def _progress_rows(self, keep_until: int) -> list[dict[str, Any]]:
        path = self.cfg.run_dir / "progress.csv"
        if not path.exists() or keep_until <= 0:
            return []
        with path.open(newline="") as f:
            return [r for r in csv.DictReader(f) if int(r["env_steps"]) <= keep_until]

    # --- run
    def run(self) -> dict[str, Any]:
        import cma  # type: ignore[import-untyped]

        c = self.cfg
        c.run_dir.mkdir(parents=True, exist_ok=True)
        self._lock_file = self._lock()
        state: dict[str, Any]
        if c.resume and (self.resume_dir / "es.pkl").exists():
            with (self.resume_dir / "es.pkl").open("rb") as f:
                state = pickle.load(f)
            s = json.loads((self.resume_dir / "state.json").read_text())
            self.env_steps0, self.wall_s0 = int(s["env_steps"]), float(s["wall_s"])
            self._trim_index(self.env_steps0)
        else:
            if c.resume:
                import shutil

                shutil.rmtree(self.ckpt_dir, ignore_errors=True)
            es = cma.CMAEvolutionStrategy(
                np.zeros(self.shape.n_params),
                float(c.hyperparams.get("sigma0", 0.5)),
                {
                    "popsize": self.popsize,
                    "seed": c.seed + 1,
                    "verbose": -9,
                    "CMA_diagonal": bool(c.hyperparams.get("diagonal", False)),
                },
            )
            state = {"es": es, "rng": np.random.default_rng(c.seed), "generation": 0}
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        self.last_ckpt_steps, self.last_ckpt_wall = self.env_steps0, self.wall_s0
        if not c.resume or not (c.run_dir / "meta.json").exists():
            _write_json(
                c.run_dir / "meta.json", self.meta(self.env_steps0, self.wall_s0, "running")
            )
        rows = self._progress_rows(self.env_steps0)
        max_steps = int(c.budget.get("steps", 10**15))
        max_wall = float(c.budget.get("wall_s", math.inf))
        steps = self.env_steps0
        status = "done"
        bar = None
        if c.progress:
            from tqdm import tqdm

            bar = tqdm(total=max_steps if "steps" in c.budget else None, initial=steps, unit="step")
        self.started = time.perf_counter()
        previous = {s: signal.getsignal(s) for s in _STOP_SIGNALS}
        for s in previous:
            signal.signal(s, _raise_interrupt)
        try:
            while steps < max_steps and self.wall_s() < max_wall:
                es = state["es"]
                # The candidates and episodes are drawn on copies, so an interrupted
                # generation leaves the saved state as it was.
                rng = pickle.loads(pickle.dumps(state["rng"]))
                episodes, seed = self._episodes(rng)
                xs = es.ask()
                fit, n = self.evaluate(np.asarray(xs), episodes, seed)
                with _signals_deferred():
                    es.tell(xs, list(-fit))
                    state["rng"] = rng
                    state["generation"] += 1
                    steps += n
                    rows.append(
                        {
                            "generation": state["generation"],
                            "env_steps": steps,
                            "wall_s": round(self.wall_s(), 3),
                            "fitness_mean": float(fit.mean()),
                            "fitness_best": float(fit.max()),
                            "sigma": float(es.sigma),
                        }
                    )
                    self._write_progress(rows)
                if bar is not None:
                    bar.update(n)
                    bar.set_postfix(ret=f"{fit.max():.3f}", gen=state["generation"])
                due_steps = c.checkpoint_every_steps is not None and (
                    steps - self.last_ckpt_steps >= c.checkpoint_every_steps
                )
                due_wall = c.checkpoint_every_s is not None and (
                    self.wall_s() - self.last_ckpt_wall >= c.checkpoint_every_s
                )
                if due_steps or due_wall:
                    self.es_checkpoint(state, steps, self.wall_s())
        except KeyboardInterrupt:
            status = "interrupted"
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
            if bar is not None:
                bar.close()
        wall = self.wall_s()
        if status == "interrupted":
            # The last complete generation is in `state`; an interrupted one was discarded.
            self.save_es_state(state, steps, wall)
            print(
                f"\nridegym-rl: interrupted; resume from env step {steps}: "
                f"{c.command}{'' if '--resume' in c.command else ' --resume'}",
                file=__import__("sys").stderr,
            )
            return {"status": status}
        if steps > self.last_ckpt_steps:
            self.es_checkpoint(state, steps, wall)
        self.save_mlp(state["es"].mean, c.run_dir / "model.json", steps, wall)
        learn_wall = time.perf_counter() - self.started
        self.record_throughput(steps, learn_wall, self.physics_s, 0, curves_s=self.curves_s)
        c.extra["generations"] = state["generation"]
        meta = self.meta(steps, wall, "done")
        _write_json(c.run_dir / "meta.json", meta)
        return meta

    def _write_progress(self, rows: list[dict[str, Any]]) -> None:
        path = self.cfg.run_dir / "progress.csv"
        tmp = path.with_name(path.name + ".tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        tmp.replace(path)


#: Default set-point range (km/h) and tracking time constant (s) of ``action: setpoint``: the
#: range spans the held-out episodes' speeds (15-45 km/h) with room below for the crossings
#: and above the v1 floor (5 km/h); 0.3 s is three control steps, quick enough to brake
#: into an impact 1 m ahead at town speeds without a dead-beat law's step-to-step chatter.
SETPOINT_KMH = (6.0, 54.0)
SETPOINT_TAU_S = 0.3


def _v1_setpoint_head(
    setpoint_kmh: tuple[float, float], tau_s: float, speed_index: int, settings: dict[str, Any]
) -> SetpointHead:
    """The set-point head on v1's action and speed scales (the action's from the run's
    settings over v1's defaults)."""
    from .._settings import default_settings

    s = {**default_settings("v1"), **settings}
    if s["a_drive_max_m_per_s2"] != s["a_brake_max_m_per_s2"]:
        raise ValueError(
            "hyperparameter action = setpoint: needs a symmetric action map "
            f"(a_drive_max_m_per_s2 = {s['a_drive_max_m_per_s2']}, "
            f"a_brake_max_m_per_s2 = {s['a_brake_max_m_per_s2']})"
        )
    return SetpointHead(
        setpoint_kmh, tau_s, float(s["a_drive_max_m_per_s2"]), speed_index, V1_SPEED_SCALE_M_PER_S
    )


#: v1's speed observation scale (m/s): README's observation table, `scale_v1::SPEED_M_PER_S`.
V1_SPEED_SCALE_M_PER_S = 20.0


class SetpointPolicy:
    """A saved set-point policy (``ridegym-setpoint-1``) with SB3's ``predict`` on raw v1
    observations."""

    def __init__(self, doc: dict[str, Any], path: str) -> None:
        from .policy import MlpForward

        if doc.get("format") != SETPOINT_FORMAT:
            raise ValueError(f"{path}: not a {SETPOINT_FORMAT} document")
        self.env_id = str(doc["env_id"])
        fields = list(doc["obs_fields"])
        self.obs_dim = len(fields)
        self.input_idx = np.array([fields.index(f) for f in doc["input_fields"]], dtype=int)
        h = doc["head"]
        self.head = SetpointHead(
            (float(h["setpoint_kmh"][0]), float(h["setpoint_kmh"][1])),
            float(h["tau_s"]),
            float(h["accel_max_m_per_s2"]),
            int(h["speed_index"]),
            float(h["speed_scale_m_per_s"]),
        )
        self.mlp = MlpForward(doc["mlp"])
        self.meta = {**doc.get("provenance", {}), "weights": path}

    def check_env_id(self, env_id: str) -> None:
        from .policy import EnvVersionMismatch

        if env_id != self.env_id:
            raise EnvVersionMismatch(
                f"this policy was trained on {self.env_id!r}; it cannot act for {env_id!r}"
            )

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if batch.shape[1] != self.obs_dim:
            from .policy import EnvVersionMismatch

            raise EnvVersionMismatch(
                f"observations of shape {obs.shape}: this policy ({self.env_id}) takes "
                f"{self.obs_dim} fields per observation"
            )
        y = self.mlp(batch[:, self.input_idx])[:, 0]
        a = self.head.actions(y, batch).astype(np.float32)
        return (a.reshape(1) if single else a.reshape(-1, 1)), None


def load_setpoint(path: str | Path) -> SetpointPolicy:
    return SetpointPolicy(json.loads(Path(path).read_text()), str(path))


def _base_controller(kind: str) -> Any:
    """The base controller of a residual learner (None: no base)."""
    if kind == "none":
        return None
    from .preview import PreviewControllerV1

    return PreviewControllerV1()


def _base_document(kind: str) -> dict[str, Any]:
    from dataclasses import asdict

    from .preview import load_params

    return {"kind": kind, "params": asdict(load_params())}


class ResidualPolicy:
    """A saved residual policy: the base controller's action plus the MLP's, clipped to
    [-1, 1]; ``set_settings`` (one settings dict per sub-env) before the first step, as the
    planners of :mod:`ridegym.rl.methods`."""

    def __init__(self, doc: dict[str, Any], path: str) -> None:
        from .policy import MlpForward
        from .preview import PreviewControllerV1, PreviewParams

        if doc.get("format") != RESIDUAL_FORMAT or doc["base"]["kind"] != "preview":
            raise ValueError(f"{path}: not a {RESIDUAL_FORMAT} document with a preview base")
        self.base = PreviewControllerV1(PreviewParams(**doc["base"]["params"]))
        self.mlp = MlpForward(doc["residual"])
        self.env_id = str(doc["env_id"])
        self.meta = {**doc.get("provenance", {}), "weights": path}
        self.obs_dim = self.mlp.obs_dim

    def check_env_id(self, env_id: str) -> None:
        from .policy import EnvVersionMismatch

        if env_id != self.env_id:
            raise EnvVersionMismatch(
                f"this policy was trained on {self.env_id!r}; it cannot act for {env_id!r}"
            )

    def set_settings(self, settings: Any) -> None:
        self.base.set_settings(settings)

    def reset(self, index: int | None = None) -> None:
        self.base.reset(index)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        if episode_start is not None:
            for i in np.nonzero(np.asarray(episode_start).reshape(-1))[0]:
                self.base.reset(int(i))
        a = np.clip(self.base.actions(batch) + self.mlp(batch)[:, 0], -1.0, 1.0)
        a = a.astype(np.float32)
        return (a.reshape(1) if single else a.reshape(-1, 1)), None


def load_residual(path: str | Path) -> ResidualPolicy:
    return ResidualPolicy(json.loads(Path(path).read_text()), str(path))


def _info(info: dict[str, Any], key: str, i: int) -> Any:
    from .methods import _info_value

    return _info_value(info, key, i)
