"""The stable-baselines3 VecEnv: SB3 conventions, and a short PPO run."""

import numpy as np
from conftest import SHORT

import ridegym
import ridegym.sb3


def test_sb3_conventions():
    env = ridegym.sb3.VecEnv(2, per_env_settings=[None, {"time_limit_s": 1.0}], **SHORT)
    env.seed(4)
    obs = env.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (2, ridegym.OBS_DIM)
    # Same seeding as the gymnasium vector env: sub-env i gets 4 + i.
    first1 = ridegym.SpeedBumpsEnv(**dict(SHORT, time_limit_s=1.0)).reset(seed=5)[0]
    assert np.array_equal(obs[1], first1)
    for _ in range(9):
        env.step_async(np.array([[-1.0], [-1.0]], np.float32))
        obs, _r, dones, infos = env.step_wait()
        assert not dones[1]
    env.step_async(np.array([[-1.0], [-1.0]], np.float32))
    obs, _r, dones, infos = env.step_wait()
    assert dones[1] and not dones[0]
    assert infos[1]["TimeLimit.truncated"] is True
    assert infos[1]["terminal_observation"].shape == (ridegym.OBS_DIM,)
    assert infos[1]["episode"]["l"] == 10
    # Immediate reset: the returned row is the next episode's first observation.
    assert np.array_equal(obs[1], first1)
    assert env.get_attr("render_mode") == [None, None]
    assert env.get_attr("settings", 1)[0]["time_limit_s"] == 1.0
    env.set_attr("bump_height_m", 0.03, indices=[0])
    assert env.get_attr("settings")[0]["bump_height_m"] == 0.03
    assert env.env_method("update_settings", n_bumps=3, indices=1) == [None]
    assert env.get_attr("settings", 1)[0]["n_bumps"] == 3
    assert env.env_is_wrapped(object) == [False, False]
    env.close()


def test_short_ppo_run_completes():
    from stable_baselines3 import PPO

    env = ridegym.sb3.VecEnv(4, seed=0, **SHORT)
    model = PPO(
        "MlpPolicy", env, n_steps=512, batch_size=256, n_epochs=2, seed=0, device="cpu", verbose=0
    )
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    obs = env.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (4, 1)
