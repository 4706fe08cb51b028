"""gymnasium's and stable-baselines3's own env checkers accept the envs."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode

import ridegym


def test_gymnasium_check_env_passes():
    env = gym.make(ridegym.ENV_ID)
    gym_check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", [ridegym.ENV_ID, ridegym.ENV_ID_V1])
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_gymnasium_check_env_with_render_is_clean_with_warnings_as_errors(env_id, render_mode):
    # With render_mode None the checker also makes the env of each declared render mode
    # through its spec and checks that one's render.
    env = gym.make(env_id, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)


def test_sb3_check_env_passes():
    from stable_baselines3.common.env_checker import check_env

    check_env(ridegym.SpeedBumpsEnv(), warn=True)


def test_registration_gives_the_native_vector_env():
    spec = gym.spec(ridegym.ENV_ID)
    assert spec.entry_point and spec.vector_entry_point
    v = gym.make_vec(ridegym.ENV_ID, num_envs=3, n_bumps=2)
    assert isinstance(v.unwrapped, ridegym.SpeedBumpsVectorEnv)
    assert v.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, _info = v.reset(seed=0)
    assert obs.shape == (3, ridegym.OBS_DIM) and obs.dtype == np.float32
    assert v.single_observation_space.contains(obs[0])
    assert v.env_settings(0)["n_bumps"] == 2


def test_spaces_and_fields():
    env = ridegym.SpeedBumpsEnv()
    assert env.observation_space.shape == (len(ridegym.OBSERVATION_FIELDS),)
    assert env.observation_space.dtype == np.float32
    assert env.action_space.dtype == np.float32 and env.action_space.shape == (1,)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_semi_active_check_env_with_warnings_as_errors_is_clean():
    import warnings

    env = gym.make(ridegym.SEMI_ACTIVE_ENV_ID, road_length_m=30.0).unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env, skip_render_check=True)
