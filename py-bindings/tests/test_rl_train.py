"""ridegym-rl train / evaluate / policy loading / the pretrained policy (issue 9).

CI-sized: every training run here is a few hundred env steps (seconds). Real training runs are
benchmarks (see the README's Training section), not tests.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from ridegym.rl import DEFAULT_ENV_ID, pretrained
from ridegym.rl.__main__ import main
from ridegym.rl.evaluate import run_episode
from ridegym.rl.policy import EnvVersionMismatch, export_mlp, load

SB3_ALGOS = ("ppo", "sac", "td3")

# A tiny PPO: 2 envs x 32 steps per update.
TINY_PPO = ["--hp", "n_envs=2", "--hp", "n_steps=32", "--hp", "batch_size=32", "--hp", "n_epochs=1"]


def _train(tmp_path: Path, *extra: str, algo: str = "ppo", seed: int = 0) -> int:
    return main(
        [
            "train",
            "--algo",
            algo,
            "--seed",
            str(seed),
            "--out",
            str(tmp_path),
            "--no-progress",
            *extra,
        ]
    )


def _index(run: Path) -> list[dict[str, str]]:
    with (run / "checkpoints" / "index.csv").open() as f:
        return list(csv.DictReader(f))


def test_train_save_load_evaluate_round_trip(tmp_path: Path) -> None:
    assert _train(tmp_path, "--steps", "128", "--checkpoint-every", "64", *TINY_PPO) == 0
    run = tmp_path / "ppo-seed0"
    meta = json.loads((run / "meta.json").read_text())
    assert meta["env_id"] == DEFAULT_ENV_ID and meta["algo"] == "ppo" and meta["seed"] == 0
    assert meta["env_steps"] == 128 and meta["status"] == "done"
    assert meta["hyperparams"]["n_steps"] == 32  # the override is what was trained and recorded
    assert (run / "model.zip").is_file() and (run / "vecnormalize.pkl").is_file()
    assert (run / "progress.csv").is_file()
    rows = _index(run)
    assert [int(r["env_steps"]) for r in rows] == [64, 128]
    assert all((run / r["path"]).is_file() for r in rows)
    assert float(rows[0]["wall_s"]) < float(rows[1]["wall_s"])

    policy = load(run)
    assert policy.env_id == DEFAULT_ENV_ID
    # The loaded policy acts on raw observations, the saved normalisation inside: it must equal
    # SB3's own prediction on the VecNormalize-normalised observation.
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    env = gym.make(DEFAULT_ENV_ID, **meta["settings"])
    obs, _ = env.reset(seed=5)
    a, _ = policy.predict(obs)
    model = PPO.load(run / "model.zip", device="cpu")
    vn = VecNormalize.load(str(run / "vecnormalize.pkl"), venv=_DummyVec(env))
    want, _ = model.predict(vn.normalize_obs(obs), deterministic=True)
    np.testing.assert_array_equal(a, want)
    batch, _ = policy.predict(np.stack([obs, obs]))
    assert batch.shape == (2, 1)

    ep = run_episode(policy, DEFAULT_ENV_ID, meta["settings"], seed=7)
    assert np.isfinite(ep["mean_bump_accel_peak_m_per_s2"])
    assert all(-1.0 <= x <= 1.0 for x in ep["actions"])
    assert main(["evaluate", str(run), "--episodes", "1"]) == 0

    # The exported MLP (no torch at run time) acts like the SB3 model: float64 numpy forward
    # of float32 weights against torch's float32 forward, so they agree to float32 round-off
    # accumulated over three layers (~1e-6 of an order-one action).
    out = tmp_path / "mlp.json"
    export_mlp(run, out)
    mlp = load(out)
    for seed in range(3):
        o, _ = env.reset(seed=100 + seed)
        for _ in range(20):
            a_sb3, _ = policy.predict(o)
            a_mlp, _ = mlp.predict(o)
            np.testing.assert_allclose(a_mlp, a_sb3, atol=2e-5)
            o, *_ = env.step(a_sb3)
    assert out.stat().st_size < 200_000


class _DummyVec:
    """Just enough of a VecEnv for VecNormalize.load."""

    def __init__(self, env) -> None:
        self.observation_space = env.observation_space
        self.action_space = env.action_space
        self.num_envs = 1
        self.render_mode = None


def test_wall_clock_budget_stops_training(tmp_path: Path) -> None:
    assert _train(tmp_path, "--wall-s", "2", "--checkpoint-every-s", "1", *TINY_PPO) == 0
    meta = json.loads((tmp_path / "ppo-seed0" / "meta.json").read_text())
    assert meta["budget"] == {"wall_s": 2.0}
    # It stops at the first rollout boundary past the budget: one update of 64 steps at the
    # slowest is well under 10 s here.
    assert 2.0 <= meta["wall_s"] < 12.0
    assert meta["env_steps"] % 64 == 0 and meta["env_steps"] >= 64


def test_resume_of_a_finished_run_keeps_its_throughput_record(tmp_path: Path) -> None:
    """Regression: `--resume` of a run whose budget was spent trained 0 steps and wrote
    0 steps/s over the throughput of the process that trained it."""
    assert _train(tmp_path, "--steps", "64", *TINY_PPO) == 0
    run = tmp_path / "ppo-seed0"
    first = json.loads((run / "meta.json").read_text())["throughput"]
    assert first["env_steps_this_process"] == 64 and first["env_steps_per_s"] > 0
    assert _train(tmp_path, "--resume") == 0
    meta = json.loads((run / "meta.json").read_text())
    assert meta["env_steps"] == 64 and meta["status"] == "done"
    assert meta["throughput"] == first


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_algorithms_train_and_save_their_replay_buffer(
    tmp_path: Path, algo: str
) -> None:
    hp = [
        "--hp",
        "n_envs=2",
        "--hp",
        "learning_starts=32",
        "--hp",
        "batch_size=32",
        "--hp",
        "train_freq=4",
        "--hp",
        "gradient_steps=1",
    ]
    assert _train(tmp_path, "--steps", "96", "--checkpoint-every", "48", *hp, algo=algo) == 0
    run = tmp_path / f"{algo}-seed0"
    resume = json.loads((run / "checkpoints" / "resume.json").read_text())["dir"]
    assert (run / "checkpoints" / resume / "replay_buffer.pkl").is_file()
    pol = load(run)
    obs = np.zeros(pol.obs_dim, np.float32)
    a, _ = pol.predict(obs)
    assert a.shape == (1,) and -1.0 <= a[0] <= 1.0
    mlp_path = tmp_path / "mlp.json"
    export_mlp(run, mlp_path)
    np.testing.assert_allclose(load(mlp_path).predict(obs)[0], a, atol=2e-5)


def _cli(tmp_path: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ridegym.rl",
            "train",
            "--algo",
            "ppo",
            "--seed",
            "4",
            "--out",
            str(tmp_path),
            "--no-progress",
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for_checkpoints(
    run: Path, n: int, proc: subprocess.Popen, timeout_s: float = 120.0
) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        index = run / "checkpoints" / "index.csv"
        if index.exists() and len(_index(run)) >= n:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.kill()
    pytest.fail("no checkpoint in time")


@pytest.mark.parametrize("how", ["sigkill", "sigint"])
def test_resume_after_interruption_continues_from_the_checkpoint(tmp_path: Path, how: str) -> None:
    budget = ["--steps", "640", "--checkpoint-every", "64", *TINY_PPO]
    run = tmp_path / "ppo-seed4"
    proc = _cli(tmp_path, *budget)
    _wait_for_checkpoints(run, 2, proc)
    if how == "sigkill":
        proc.kill()
        proc.wait()
    else:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert "resume" in err
    state_dir = json.loads((run / "checkpoints" / "resume.json").read_text())["dir"]
    state = json.loads((run / "checkpoints" / state_dir / "state.json").read_text())
    at = state["env_steps"]
    assert at >= 128 and at % 64 == 0  # PPO resumes at a rollout boundary
    resumed = _cli(tmp_path, "--resume")
    _, resumed_err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, resumed_err
    meta = json.loads((run / "meta.json").read_text())
    assert meta["env_steps"] == 640 and meta["status"] == "done"
    steps = [int(r["env_steps"]) for r in _index(run)]
    # One row per checkpoint, no gap and no repeat: the resumed run's counter continued from
    # the state it loaded (not from 0), and rows written after that state were dropped.
    assert steps == list(range(64, 641, 64)), steps
    walls = [float(r["wall_s"]) for r in _index(run)]
    assert walls == sorted(walls)
    from stable_baselines3 import PPO

    assert PPO.load(run / "model.zip", device="cpu").num_timesteps == 640


def test_resume_of_a_missing_run_and_a_second_run_in_the_same_directory_are_refused(
    tmp_path: Path, capsys
) -> None:
    assert _train(tmp_path, "--resume") == 2
    assert "no run to resume" in capsys.readouterr().err
    assert _train(tmp_path, "--steps", "64", *TINY_PPO) == 0
    assert _train(tmp_path, "--steps", "64", *TINY_PPO) == 2
    assert "already holds a run" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--algo", "dqn"], ["dqn", "ppo, sac, td3"]),
        (["--algo", "ppo", "--hp", "n_stepz=64"], ["n_stepz"]),
        (["--algo", "ppo", "--hp", "n_steps=many"], ["n_steps", "many"]),
        (["--algo", "sac", "--hp", "ent_coef=-1"], ["ent_coef"]),
        (
            ["--algo", "ppo", "--hp", "policy_kwargs.activation_fn=sigmoid"],
            ["policy_kwargs.activation_fn", "tanh"],
        ),
        (["--algo", "ppo", "--hp", "policy_kwargs.widths=[3]"], ["widths"]),
        (["--algo", "ppo", "--set", "bump_height_m=9"], ["bump_height_m"]),
        (["--algo", "ppo", "--set", "bump_heigth_m=0.05"], ["bump_heigth_m"]),
        (["--algo", "ppo", "--seed", "1000000000"], ["--seed", "held out"]),
    ],
)
def test_bad_input_names_the_key_and_trains_nothing(
    tmp_path: Path, capsys, args: list[str], names: list[str]
) -> None:
    code = main(["train", "--out", str(tmp_path), "--no-progress", *args])
    err = capsys.readouterr().err
    assert code == 2
    for n in names:
        assert n in err, err
    assert not any(tmp_path.iterdir()), "nothing may be written before the input is checked"


def test_bad_hyperparameter_file_names_the_key(tmp_path: Path, capsys) -> None:
    f = tmp_path / "hp.yml"
    f.write_text(f"{DEFAULT_ENV_ID}:\n  n_envs: 2\n  learning_rat: 0.001\n")
    assert main(["train", "--algo", "ppo", "--hparams", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "learning_rat" in capsys.readouterr().err
    f.write_text(f"{DEFAULT_ENV_ID}:\n  gamma: high\n")
    assert main(["train", "--algo", "ppo", "--hparams", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "gamma = 'high'" in capsys.readouterr().err
    f.write_text("other/Env-v0:\n  gamma: 0.9\n")
    assert main(["train", "--algo", "ppo", "--hparams", str(f), "--out", str(tmp_path / "o")]) == 2
    assert DEFAULT_ENV_ID in capsys.readouterr().err
    f.write_text("gamma: [0.9\n")
    assert main(["train", "--algo", "ppo", "--hparams", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_shipped_hyperparameter_files_are_valid_for_every_algorithm() -> None:
    from ridegym.rl import ENV_VERSION_SETTINGS, SEMI_ACTIVE_ENV_ID
    from ridegym.rl import hyperparams_schema as hps

    assert DEFAULT_ENV_ID in ENV_VERSION_SETTINGS
    for algo in hps.ALGOS:
        # SemiActive-v0 is for SB3's algorithms (the others act on speed).
        env_ids = [e for e in ENV_VERSION_SETTINGS if e != SEMI_ACTIVE_ENV_ID or algo in SB3_ALGOS]
        for env_id in env_ids:
            hp = hps.validate(algo, hps.load(algo, env_id))
            assert hp["n_timesteps"] >= 1
            # SB3's vectorised envs, or the evolution strategy's population.
            assert hp.get("n_envs", hp.get("popsize", 0)) >= 1


def test_sac_trains_on_semi_active_and_the_loaded_policy_drives_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`ridegym-rl train --env-id ridegym/SemiActive-v0`: SB3 on the semi-active env's own
    settings (a bad one named), saved and loaded as a policy acting on its raw observations."""
    import gymnasium as gym

    from ridegym.rl import SEMI_ACTIVE_ENV_ID

    short = ["--set", "road_length_m=20", "--set", "damper_action=axle"]
    tiny = ["--hp", "n_envs=2", "--hp", "learning_starts=32", "--hp", "batch_size=32"]
    env_flag = ["--env-id", SEMI_ACTIVE_ENV_ID]
    assert _train(tmp_path, *env_flag, "--steps", "128", *short, *tiny, algo="sac") == 0
    run = tmp_path / "sac-seed0"
    meta = json.loads((run / "meta.json").read_text())
    assert meta["env_id"] == SEMI_ACTIVE_ENV_ID and meta["env_steps"] == 128
    assert meta["settings"]["damper_action"] == "axle"
    policy = load(run)
    env = gym.make(SEMI_ACTIVE_ENV_ID, road_length_m=20.0, damper_action="axle")
    obs, _ = env.reset(seed=10**9)
    for _ in range(20):
        a, _ = policy.predict(obs)
        assert a.shape == env.action_space.shape and env.action_space.contains(a)
        obs, r, terminated, truncated, _ = env.step(a)
        assert np.isfinite(r) and env.observation_space.contains(obs)
        if terminated or truncated:
            break
    env.close()
    # A bad semi-active setting is refused before training, naming the key.
    capsys.readouterr()
    bad = _train(tmp_path / "bad", *env_flag, "--steps", "64", "--set", "damper_action=wheel")
    assert bad == 2 and not (tmp_path / "bad" / "ppo-seed0").exists()
    assert "damper_action" in capsys.readouterr().err
    # CMA-ES acts on speed: no hyperparameters for SemiActive, refused naming the env id.
    assert _train(tmp_path / "es", *env_flag, "--steps", "64", algo="cmaes") == 2
    assert SEMI_ACTIVE_ENV_ID in capsys.readouterr().err


def test_policy_refuses_another_env_version(tmp_path: Path) -> None:
    pol = pretrained()
    other = next(e for e in ("ridegym/SpeedBumps-v0", "ridegym/SpeedBumps-v1") if e != pol.env_id)
    with pytest.raises(EnvVersionMismatch, match="trained on"):
        pol.check_env_id(other)
    with pytest.raises(EnvVersionMismatch, match="fields"):
        pol.predict(np.zeros(pol.obs_dim + 1, np.float32))
    assert main(["evaluate", "--env-id", other]) == 2


def test_pretrained_predict_on_raw_observations_finishes_the_default_episode() -> None:
    import gymnasium as gym

    pol = pretrained()
    assert pol.env_id == DEFAULT_ENV_ID
    env = gym.make(DEFAULT_ENV_ID)
    obs, _ = env.reset(seed=0)
    for _ in range(10_000):
        action, _ = pol.predict(obs, deterministic=True)
        assert env.action_space.contains(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert terminated and not truncated, (
        "the pretrained policy must drive through, not wait out the clock"
    )
    # The reference episode recorded when the weights were exported (same forward pass, same
    # deterministic env): equal up to summation order, far below the 1e-9 asked here.
    ref = pol.meta["reference_episode"]
    assert info["mean_bump_accel_peak_m_per_s2"] == pytest.approx(
        ref["mean_bump_accel_peak_m_per_s2"], rel=1e-9
    )
    assert info["traverse_time_s"] == pytest.approx(ref["traverse_time_s"], rel=1e-9)
