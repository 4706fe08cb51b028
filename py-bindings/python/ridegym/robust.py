"""The robust suspension study (``ridegym optimize --robust FILE.toml``) from Python, its true
simulations local or on a Ray cluster.

:func:`run` takes the same TOML file as the CLI (``examples/robust.toml`` lists every key) and
returns the same result, the dict of ``ridegym optimize --robust FILE --json``. The design, the
statistics, the response surfaces, NLPQL and the bootstrap run in Rust in this process; the
study's two waves of independent simulations (every design on every training scenario and the
nominal one, then the checked points on the training and held-out scenarios and the Pareto
front) run either here on a rayon pool (no Ray needed) or as Ray tasks of ``chunk`` simulations
each through :func:`ridegym.ray.run_chunks`, the machinery of :func:`ridegym.ray.sweep`
(retries on a dead node, results in input order). Each task runs the Rust function the local
pool runs on the same inputs (JSON floats round-trip exactly), so the two give the same result
bit for bit, apart from ``wall_time_s`` and ``threads``.

Errors: a bad key of the file raises :class:`ridegym.InvalidSettingError` naming it before
anything runs (and before Ray starts); a simulation that fails raises
:class:`ridegym.SimulationError` naming its task, as the CLI stops on it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from . import _ridegym

__all__ = ["check", "run"]


def _text(study: str | os.PathLike[str] | None, text: str | None) -> str:
    if (study is None) == (text is None):
        raise _ridegym.InvalidSettingError(
            "invalid arguments: give one of `study` (a TOML file) and `text` (its contents)"
        )
    if text is not None:
        return text
    assert study is not None
    try:
        return Path(study).read_text()
    except OSError as e:
        raise _ridegym.InvalidSettingError(f"cannot read robust study file {study}: {e}") from None


def check(study: str | os.PathLike[str] | None = None, *, text: str | None = None) -> int:
    """Checks a robust-study file (or its ``text``) and returns the number of simulations it
    runs; a bad key raises :class:`ridegym.InvalidSettingError` naming it."""
    return int(_ridegym.robust_check(_text(study, text))[1])


def run(
    study: str | os.PathLike[str] | None = None,
    *,
    text: str | None = None,
    address: str | None = None,
    use_ray: bool | None = None,
    chunk: int = 64,
    threads: int | None = None,
    threads_per_task: int = 1,
    max_retries: int = 3,
    progress: bool = True,
    out: str | os.PathLike[str] | None = None,
    connect_timeout_s: float = 5.0,
) -> dict[str, Any]:
    """Runs the robust study of the TOML file ``study`` (or of ``text``) and returns its
    result (``ridegym optimize --robust FILE --json``'s dict).

    Where the simulations run: on Ray if ``use_ray`` is true, or if it is None and an
    ``address`` is given or Ray is already initialised (``ridegym.ray.connect``: an address that
    does not answer raises within ``connect_timeout_s``), as tasks of ``chunk`` simulations on
    ``threads_per_task`` CPUs each; else here on ``threads`` threads (None: one per core), as
    the CLI does. ``out``: also write the report folder (study.md, CSVs, pareto.png)."""
    toml_text = _text(study, text)
    simulation_json, _ = _ridegym.robust_check(toml_text)
    out_path = None if out is None else Path(out)
    if use_ray is None:
        use_ray = address is not None or _ray_initialized()
    if not use_ray:
        if threads is not None and (isinstance(threads, bool) or threads < 1):
            raise _ridegym.InvalidSettingError(
                f"invalid value for `threads`: {threads!r} (allowed: an int >= 1, or None)"
            )
        return dict(json.loads(_ridegym.robust_run_json(toml_text, threads, None, out_path)))
    from . import ray as ridegym_ray

    ridegym_ray.check_chunking(chunk, threads_per_task, max_retries)
    ridegym_ray.connect(address, connect_timeout_s)
    evaluate = _RayEvaluator(simulation_json, chunk, threads_per_task, max_retries, progress)
    try:
        return dict(json.loads(_ridegym.robust_run_json(toml_text, None, evaluate, out_path)))
    finally:
        evaluate.close()


def _ray_initialized() -> bool:
    try:
        import ray
    except ImportError:
        return False
    return bool(ray.is_initialized())


def _simulate_chunk(
    simulation_json: str, scenarios_json: str, tasks: list[Any], threads: int
) -> tuple[list[Any], str]:
    """The Ray task: one chunk of a wave through the Rust function the local pool runs, and the
    node it ran on."""
    import ray

    wave = f'{{"scenarios": {scenarios_json}, "tasks": {json.dumps(tasks)}}}'
    slots = json.loads(_ridegym.robust_simulate_wave_json(simulation_json, wave, threads))
    return slots, ray.get_runtime_context().get_node_id()


class _RayEvaluator:
    """``robust_run_json``'s ``evaluate``: a wave's tasks as Ray tasks of ``chunk`` each."""

    def __init__(
        self, simulation_json: str, chunk: int, threads: int, retries: int, progress: bool
    ) -> None:
        import ray

        self.simulation: Any = ray.put(simulation_json)
        self.chunk, self.threads, self.retries = chunk, threads, retries
        self.progress = progress
        self.waves = 0

    def __call__(self, wave_json: str) -> str:
        import ray

        from . import ray as ridegym_ray

        wave = json.loads(wave_json)
        tasks = wave["tasks"]
        scenarios = ray.put(json.dumps(wave["scenarios"]))
        self.waves += 1
        n, c = len(tasks), self.chunk
        chunks = [
            (
                start,
                min(start + c, n) - start,
                (self.simulation, scenarios, tasks[start : start + c], self.threads),
            )
            for start in range(0, n, c)
        ]
        parts = ridegym_ray.run_chunks(
            _simulate_chunk,
            chunks,
            failed=lambda start, why: [
                {"Err": f"its Ray task failed: {why}"} for _ in range(min(start + c, n) - start)
            ],
            threads_per_task=self.threads,
            max_retries=self.retries,
            progress=f"robust study, wave {self.waves}" if self.progress else None,
            unit="simulation",
        )
        return json.dumps([slot for part in parts for slot in part])

    def close(self) -> None:
        self.simulation = None
