"""RLlib over ridegym (``ridegym.ray.register``, ``ridegym-rl train --backend rllib``) on a real
two-node Ray cluster (``ray_cluster.two_node_cluster``: a head and a second node started with
``ray start``, one CPU each, so the two env runners land one on each node).

The tests before the cluster fixture need no Ray running: bad settings are refused up front,
and the env runners' vector env is checked against independently built ridegym envs.
"""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'ridegym[ray]')")
pytest.importorskip("ray.rllib", reason="RLlib's dependencies are not installed")
pytest.importorskip("torch")
pytest.importorskip("yaml")

import gymnasium as gym  # noqa: E402

import ridegym  # noqa: E402
from ridegym import ray as ridegym_ray  # noqa: E402
from ridegym.rl.__main__ import main  # noqa: E402
from ridegym.rl.evaluate import run_episode  # noqa: E402
from ridegym.rl.policy import load  # noqa: E402

# Short episodes, each sub-env a random initial speed (so that the seed shows in the state).
SHORT = dict(n_bumps=2, first_bump_x_m=3.0, run_out_m=1.0, initial_speed_range_kmh=[15.0, 45.0])
# A tiny PPO: 128 samples an iteration (2 runners x 4 envs x 16 steps), one epoch.
TINY = [
    *("--hp", "train_batch_size_per_learner=128"),
    *("--hp", "minibatch_size=64"),
    *("--hp", "num_epochs=1"),
]


def test_register_refuses_bad_settings_naming_the_key_before_ray_starts():
    assert not ray.is_initialized()
    with pytest.raises(ridegym.InvalidSettingError, match=r"bump_width_m.*99"):
        ridegym_ray.register(settings={"bump_width_m": 99.0})
    with pytest.raises(ridegym.InvalidSettingError, match=r"`num_envs`: 0"):
        ridegym_ray.check_env_config(ridegym.ENV_ID_V1, {"num_envs": 0})
    with pytest.raises(ridegym.InvalidSettingError, match="unknown env id"):
        ridegym_ray.register("ridegym/SpeedBumps-v9")
    # The creator checks an algorithm's env_config (overriding the registered settings) too.
    creator = ridegym_ray.EnvCreator(ridegym.ENV_ID_V1, SHORT)
    with pytest.raises(ridegym.InvalidSettingError, match=r"n_bumps"):
        creator({"n_bumps": -1, "num_envs": 2})
    assert not ray.is_initialized()


def test_cli_refuses_bad_settings_and_options_before_ray_starts(tmp_path: Path, capsys):
    for args, message in [
        (["--set", "bump_width_m=99"], r"bump_width_m.*99"),
        (["--hp", "num_epochs=0"], r"num_epochs = 0"),
        (["--hp", "model.fcnet_activation=swish"], r"model.fcnet_activation"),
        (["--env-runners", "0"], r"--env-runners = 0"),
        (["--envs-per-runner", "2000"], r"--envs-per-runner = 2000"),
    ]:
        code = main(["train", "--backend", "rllib", "--algo", "ppo", "--out", str(tmp_path), *args])
        assert code == 2, args
        assert __import__("re").search(message, capsys.readouterr().err), args
    assert main(["train", "--algo", "ppo", "--env-runners", "2", "--out", str(tmp_path)]) == 2
    assert "--backend rllib" in capsys.readouterr().err
    assert main(["train", "--backend", "rllib", "--algo", "sac", "--out", str(tmp_path)]) == 2
    assert not ray.is_initialized()
    assert not any(tmp_path.iterdir()), "nothing is written for a refused run"


def test_env_runner_vector_env_is_the_rust_env_with_disjoint_seed_blocks():
    """Sub-env i of the runner reset with seed r is the ridegym env seeded r * K + i (built
    here on its own), so runners r and r + 1 share no episode."""
    k = 3
    venv = ridegym_ray.EnvCreator(ridegym.ENV_ID_V1, SHORT)({"num_envs": k})
    assert isinstance(venv, ridegym.SpeedBumpsVectorEnv)
    assert venv.num_envs == k
    for r in (5, 6):
        obs, _ = venv.reset(seed=r)
        speeds = [venv.env_episode_settings(i)["initial_speed_kmh"] for i in range(k)]
        for i in range(k):
            env = gym.make(ridegym.ENV_ID_V1, **SHORT)
            single, _ = env.reset(seed=r * k + i)
            assert single.tobytes() == obs[i].tobytes()
            assert env.unwrapped.episode_settings["initial_speed_kmh"] == speeds[i]
    single_env = ridegym_ray.EnvCreator(ridegym.ENV_ID_V1)({})
    assert single_env.observation_space == venv.single_observation_space


def test_rllib_ppo_trains_with_two_env_runners_on_two_nodes(cluster, tmp_path: Path):
    _, _, head, worker = cluster
    code = main(
        [
            "train",
            "--backend",
            "rllib",
            "--algo",
            "ppo",
            "--env-runners",
            "2",
            "--envs-per-runner",
            "4",
            "--steps",
            "256",
            "--checkpoint-every",
            "128",
            "--out",
            str(tmp_path),
            "--no-progress",
            *TINY,
            *[a for key, v in SHORT.items() for a in ("--set", f"{key}={json.dumps(v)}")],
        ]
    )
    assert code == 0
    run = tmp_path / "ppo-rllib-seed0"
    meta = json.loads((run / "meta.json").read_text())
    assert meta["status"] == "done" and meta["backend"] == "rllib"
    assert meta["env_steps"] >= 256
    # One env runner on each node (each node has one CPU, each runner asks for one).
    assert sorted(meta["env_runner_nodes"]) == sorted([head, worker])
    with (run / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 2
    steps = [int(r["time/total_timesteps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] == meta["env_steps"]
    assert all(np.isfinite(float(r["train/policy_loss"])) for r in rows)
    with (run / "checkpoints" / "index.csv").open() as f:
        index = list(csv.DictReader(f))
    assert [int(r["env_steps"]) for r in index] == steps
    # The exported policy equals RLlib's own deterministic action on the same observations
    # (the checkpointed module behind the checkpointed MeanStdFilter): float32 weights, so
    # within a few float32 ulps of an O(1) action.
    last = run / "checkpoints" / f"step_{steps[-1]}"
    env = gym.make(ridegym.ENV_ID_V1, **SHORT)
    obs, _ = env.reset(seed=7)
    batch = []
    for _ in range(20):
        batch.append(obs)
        obs, *_ = env.step(np.array([0.3], np.float32))
    observations = np.array(batch, np.float32)
    exported, _ = load(run).predict(observations)
    np.testing.assert_allclose(exported, _rllib_actions(last, observations), atol=1e-5)
    # And that policy drives ridegym-rl evaluate's episode to its end.
    episode = run_episode(load(run), ridegym.ENV_ID_V1, SHORT, seed=10**9)
    assert np.isfinite(episode["mean_bump_accel_peak_m_per_s2"])
    # --resume restores the last checkpoint and counts on from its env steps.
    resumed = [
        *("train", "--backend", "rllib", "--algo", "ppo", "--resume", "--steps", "384"),
        *("--out", str(tmp_path), "--no-progress"),
    ]
    assert main(resumed) == 0
    meta2 = json.loads((run / "meta.json").read_text())
    assert meta2["status"] == "done" and meta2["env_steps"] >= 384
    assert meta2["envs_per_runner"] == 4 and meta2["hyperparams"] == meta["hyperparams"]
    with (run / "progress.csv").open() as f:
        rows2 = list(csv.DictReader(f))
    steps2 = [int(r["time/total_timesteps"]) for r in rows2]
    assert steps2[: len(steps)] == steps and len(steps2) > len(steps)
    assert steps2 == sorted(steps2) and steps2[-1] == meta2["env_steps"]


def _rllib_actions(checkpoint: Path, observations: np.ndarray) -> np.ndarray:
    """RLlib's deterministic actions from its checkpoint: the learner's RLModule after the env
    runner's MeanStdFilter (RLlib's filter class, its saved state), clipped to the box."""
    import pickle

    import torch
    from ray.rllib.core.rl_module.rl_module import RLModule
    from ray.rllib.utils.filter import MeanStdFilter, RunningStat

    module = RLModule.from_checkpoint(
        checkpoint / "learner_group" / "learner" / "rl_module" / "default_policy"
    )
    state_file = checkpoint / "env_runner" / "env_to_module_connector" / "MeanStdFilter"
    state = pickle.loads((state_file / "state.pkl").read_bytes())[None]
    filt = MeanStdFilter(
        state["shape"],
        demean=state["de_mean_to_zero"],
        destd=state["de_std_to_one"],
        clip=state["clip_by_value"],
    )
    filt.running_stats = RunningStat.from_state(state["running_stats"][0])
    normed = np.stack([filt(o, update=False) for o in observations]).astype(np.float32)
    out = module.forward_inference({"obs": torch.from_numpy(normed)})
    dist = module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
    return np.clip(dist.to_deterministic().sample().detach().numpy(), -1.0, 1.0)


def test_shipped_rllib_hyperparameter_file_is_valid_for_both_env_ids():
    from ridegym.rl import hyperparams_schema as hps

    for env_id in (ridegym.ENV_ID, ridegym.ENV_ID_V1):
        hp = hps.validate("rllib_ppo", hps.load("rllib_ppo", env_id))
        assert hp["num_envs_per_env_runner"] >= 1 and hp["model"]["fcnet_hiddens"]
