"""ridegym-rl train --algo cmaes (ridegym.rl.es, issue 9): the evolution strategy's run layout,
its saved policy, resume and bad input. CI-sized: a few generations of 4 candidates on one
episode (seconds). How well it learns is a benchmark (README, Training), not a test.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cma")
pytest.importorskip("yaml")

from ridegym.rl import DEFAULT_ENV_ID
from ridegym.rl.__main__ import main
from ridegym.rl.compare import find_runs
from ridegym.rl.es import MlpShape
from ridegym.rl.policy import load

TINY = ["--hp", "popsize=4", "--hp", "net_arch=[4]"]


def _args(tmp_path: Path, seed: int, *extra: str, tiny: bool = True) -> list[str]:
    return [
        "train",
        "--algo",
        "cmaes",
        "--seed",
        str(seed),
        "--out",
        str(tmp_path),
        "--no-progress",
        *(TINY if tiny else []),
        *extra,
    ]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_cmaes_run_saves_an_mlp_policy_that_compare_and_evaluate_read(tmp_path: Path) -> None:
    assert main(_args(tmp_path, 0, "--steps", "1500", "--checkpoint-every", "500")) == 0
    run = tmp_path / "cmaes-seed0"
    meta = json.loads((run / "meta.json").read_text())
    assert meta["algo"] == "cmaes" and meta["env_id"] == DEFAULT_ENV_ID
    assert meta["status"] == "done" and meta["env_steps"] >= 1500
    progress = _rows(run / "progress.csv")
    # Generations are whole: the budget is checked after each, and each row's counter is the
    # sum of its generation's steps.
    assert [int(r["generation"]) for r in progress] == list(range(1, len(progress) + 1))
    assert int(progress[-1]["env_steps"]) == meta["env_steps"]
    assert len(progress) >= 2 and int(progress[-2]["env_steps"]) < 1500
    index = _rows(run / "checkpoints" / "index.csv")
    assert [int(r["env_steps"]) for r in index][-1] == meta["env_steps"]
    assert all((run / r["path"]).is_file() for r in index)

    # The saved policy is the search mean through a tanh MLP: the loaded policy's action
    # equals MlpShape's forward pass of the document's (float32) weights.
    doc = json.loads((run / "model.json").read_text())
    theta = np.concatenate(
        [
            np.concatenate([np.ravel(layer["weight"]), np.ravel(layer["bias"])])
            for layer in doc["layers"]
        ]
    )
    shape = MlpShape(len(doc["obs_fields"]), [4])
    assert theta.size == shape.n_params
    policy = load(run)
    import gymnasium as gym

    env = gym.make(DEFAULT_ENV_ID)
    obs, _ = env.reset(seed=3)
    for _ in range(10):
        a, _ = policy.predict(obs)
        want = shape.act(theta[None, :], obs[None, :].astype(np.float64))
        np.testing.assert_allclose(a, want.astype(np.float32), rtol=1e-6, atol=1e-7)
        obs, *_ = env.step(a)
    assert find_runs([tmp_path]) == {"cmaes": [run]}
    assert main(["evaluate", str(run), "--episodes", "1"]) == 0


def test_cmaes_resume_after_sigint_continues_from_the_last_complete_generation(
    tmp_path: Path,
) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "ridegym.rl", *_args(tmp_path, 3, tiny=False)]
    proc = subprocess.Popen(
        [*cmd, *TINY, "--steps", "2000", "--checkpoint-every", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    run = tmp_path / "cmaes-seed3"
    t0 = time.monotonic()
    while not (
        (run / "checkpoints" / "index.csv").exists()
        and len(_rows(run / "checkpoints" / "index.csv")) >= 2
    ):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < 120, "no checkpoint in time"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "resume" in err
    state = json.loads((run / "checkpoints" / "resume" / "state.json").read_text())
    generations_then = len(_rows(run / "progress.csv"))
    assert state["env_steps"] == int(_rows(run / "progress.csv")[-1]["env_steps"])
    resumed = subprocess.run(
        [*cmd, "--resume"], capture_output=True, text=True, env=env, timeout=300
    )
    assert resumed.returncode == 0, resumed.stderr
    meta = json.loads((run / "meta.json").read_text())
    assert meta["status"] == "done" and meta["env_steps"] >= 2000
    progress = _rows(run / "progress.csv")
    # Nothing lost or counted twice: the generations run on from the saved state, and the
    # step counter of each row is the previous one's plus a positive generation.
    assert len(progress) > generations_then
    assert [int(r["generation"]) for r in progress] == list(range(1, len(progress) + 1))
    steps = [int(r["env_steps"]) for r in progress]
    assert all(b > a for a, b in itertools.pairwise(steps))
    index = [int(r["env_steps"]) for r in _rows(run / "checkpoints" / "index.csv")]
    assert index == sorted(set(index)) and index[-1] == meta["env_steps"]


@pytest.mark.parametrize(
    ("hp", "names"),
    [
        ("popsize=1", ["popsize", "1"]),
        ("net_arch=[0]", ["net_arch"]),
        ("train_episodes=all", ["train_episodes", "env, random"]),
        ("learning_rate=0.1", ["learning_rate"]),
    ],
)
def test_bad_cmaes_hyperparameter_names_the_key_and_trains_nothing(
    tmp_path: Path, capsys, hp: str, names: list[str]
) -> None:
    code = main(_args(tmp_path, 0, "--hp", hp))
    err = capsys.readouterr().err
    assert code == 2
    for n in names:
        assert n in err, err
    assert not any(tmp_path.iterdir())


def test_residual_policy_with_zero_weights_is_the_preview_controller(tmp_path: Path) -> None:
    """The residual learner starts at its base: with a zero MLP its saved policy drives the
    held-out paper episode exactly as the preview controller does (on v0, whose action map
    gives the same commands within [-2, +2] m/s^2)."""
    from ridegym.rl.episodes import paper_episodes
    from ridegym.rl.es import RESIDUAL_FORMAT, ResidualPolicy, _base_document
    from ridegym.rl.methods import V0_ENV_ID, rollout
    from ridegym.rl.preview import PreviewController

    shape = MlpShape(12, [4])
    doc = {
        "format": RESIDUAL_FORMAT,
        "env_id": DEFAULT_ENV_ID,
        "algo": "cmaes",
        "base": _base_document("preview"),
        "residual": shape.document(np.zeros(shape.n_params), DEFAULT_ENV_ID, []),
    }
    path = tmp_path / "model.json"
    path.write_text(json.dumps(doc))
    pol = load(path)
    assert isinstance(pol, ResidualPolicy)
    eps = paper_episodes()[:1]
    (got,) = rollout(pol, eps, method="residual", env_id=DEFAULT_ENV_ID)
    (want,) = rollout(PreviewController(), eps, method="preview", env_id=V0_ENV_ID)
    assert got.finished and want.finished
    assert got.traverse_time == want.traverse_time
    # Not bit for bit: v1 observes speed / 20 m/s in float32, v0 speed itself, so the decoded
    # speeds differ by float32 rounding (~6e-8 relative), which moves the estimated position
    # and the dead-beat command by as little; a real difference of policy would show in
    # the first digits.
    np.testing.assert_allclose(got.peaks, want.peaks, rtol=1e-6)


SETPOINT = [
    "--hp",
    "action=setpoint",
    "--hp",
    "obs_fields=[speed,front_next_bump_distance,rear_next_bump_distance]",
]


def test_setpoint_head_tracks_the_target_speed_within_the_authority() -> None:
    """The set-point head's command, against the law written out by hand: target speed
    lo + (hi - lo) (y + 1) / 2, acceleration (v_set - v) / tau, clipped to +-2 m/s^2 (v1's
    authority), as the action a_cmd / 2 m/s^2."""
    from ridegym.rl.es import SetpointHead

    head = SetpointHead((6.0, 54.0), 0.3, 2.0, 0, 20.0)
    v = np.array([20.0, 20.0, 20.0, 5.0]) / 3.6  # m/s
    y = np.array([0.0, -1.0, 1.0, -1.0])
    obs = np.zeros((4, 3))
    obs[:, 0] = v / 20.0
    got = head.actions(y, obs)
    v_set = np.array([30.0, 6.0, 54.0, 6.0]) / 3.6
    want = np.clip((v_set - v) / 0.3 / 2.0, -1.0, 1.0)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # 30 km/h from 20 km/h is 2.78 m/s in 0.3 s: beyond the authority, full drive; 6 km/h
    # from 5 km/h is 0.28 m/s: a partial command of 0.46.
    assert got[0] == 1.0 and got[1] == -1.0 and 0.4 < got[3] < 0.5


def test_setpoint_run_saves_a_policy_that_loads_and_acts_as_trained(tmp_path: Path) -> None:
    """A set-point run's model.json (ridegym-setpoint-1) loads through the comparison's
    loader; its actions are the head's law applied to the MLP's output on the chosen fields
    (MlpShape's forward pass of the saved float32 weights), and compare and evaluate take it."""
    from ridegym.rl.es import SETPOINT_FORMAT, SetpointHead

    assert main(_args(tmp_path, 0, "--steps", "600", *SETPOINT)) == 0
    run = tmp_path / "cmaes-seed0"
    doc = json.loads((run / "model.json").read_text())
    assert doc["format"] == SETPOINT_FORMAT and doc["env_id"] == DEFAULT_ENV_ID
    assert doc["input_fields"] == ["speed", "front_next_bump_distance", "rear_next_bump_distance"]
    mlp = doc["mlp"]
    theta = np.concatenate(
        [
            np.concatenate([np.ravel(layer["weight"]), np.ravel(layer["bias"])])
            for layer in mlp["layers"]
        ]
    )
    shape = MlpShape(3, [4])
    assert theta.size == shape.n_params
    fields = list(doc["obs_fields"])
    idx = [fields.index(f) for f in doc["input_fields"]]
    head = SetpointHead((6.0, 54.0), 0.3, 2.0, fields.index("speed"), 20.0)
    policy = load(run)
    import gymnasium as gym

    env = gym.make(DEFAULT_ENV_ID)
    obs, _ = env.reset(seed=3)
    for _ in range(10):
        a, _ = policy.predict(obs)
        o = obs[None, :].astype(np.float64)
        want = head.actions(shape.act(theta[None, :], o[:, idx]), o)
        np.testing.assert_allclose(a, want.astype(np.float32), rtol=1e-6, atol=1e-7)
        obs, *_ = env.step(a)
    assert find_runs([tmp_path]) == {"cmaes-setpoint": [run]}
    assert main(["evaluate", str(run), "--episodes", "1"]) == 0
    with pytest.raises(ValueError, match="SpeedBumps-v0"):
        load(run, env_id="ridegym/SpeedBumps-v0")


@pytest.mark.parametrize(
    ("extra", "names"),
    [
        (["--hp", "obs_fields=[speed,wheel_speed]"], ["obs_fields", "wheel_speed"]),
        (["--hp", "obs_fields=[speed]"], ["obs_fields", "action = setpoint"]),
        (["--hp", "action=setpoint", "--hp", "setpoint_kmh=[40,20]"], ["setpoint_kmh"]),
        (["--hp", "action=setpoint", "--hp", "base=preview"], ["action = setpoint", "base"]),
    ],
)
def test_bad_setpoint_hyperparameter_names_the_key_and_trains_nothing(
    tmp_path: Path, capsys, extra: list[str], names: list[str]
) -> None:
    code = main(_args(tmp_path, 0, *extra))
    err = capsys.readouterr().err
    assert code == 2
    for n in names:
        assert n in err, err
    assert not any(tmp_path.iterdir())
