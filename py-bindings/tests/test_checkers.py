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


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_semi_active_check_env_with_render_is_clean_with_warnings_as_errors(render_mode):
    # As SpeedBumps' above: with render_mode None the checker also makes the env of each
    # declared render mode through the spec and checks its render.
    env = gym.make(ridegym.SEMI_ACTIVE_ENV_ID, render_mode=render_mode, road_length_m=30.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
    if render_mode is not None:
        frame = env.unwrapped.render()
        assert frame.shape == (*ridegym.envs.RENDER_SIZE, 3) and frame.dtype == np.uint8
        assert frame.std() > 0, "a blank frame"


def test_semi_active_render_does_not_change_the_trajectory():
    runs = []
    for render_mode in [None, "rgb_array"]:
        env = ridegym.SemiActiveEnv(render_mode=render_mode, road_length_m=30.0)
        obs, _ = env.reset(seed=3)
        trace = [obs]
        for k in range(40):
            obs, *_ = env.step(np.full(4, (k % 5) / 2.0 - 1.0, dtype=np.float32))
            if render_mode is not None:
                env.render()
            trace.append(obs)
        runs.append(np.array(trace))
    assert runs[0].tobytes() == runs[1].tobytes()
