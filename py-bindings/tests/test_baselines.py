"""The Rust baselines from Python: SB3-style predict, batched and single, and episodes."""

import gymnasium as gym
import numpy as np
import pytest

import ridegym
from ridegym.baselines import LQR, PID, ConstantSpeed


def run(env, policy):
    obs, _ = env.reset(seed=0)
    policy.reset()
    done = False
    while not done:
        action, state = policy.predict(obs)
        assert state is None
        assert action.shape == (1,) and action.dtype == np.float32
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    return terminated, info


def test_constant_is_action_zero():
    actions, _ = ConstantSpeed().predict(np.zeros((3, ridegym.OBS_DIM), dtype=np.float32))
    assert actions.shape == (3, 1)
    assert np.all(actions == 0.0)


@pytest.mark.parametrize("make", [ConstantSpeed, PID, LQR])
def test_policies_complete_the_paper_road(make):
    env = gym.make(ridegym.ENV_ID)
    terminated, info = run(env, make())
    # The episode ends by reaching the road's end (not the time limit), without error, in
    # less than twice the 7.9 s the paper's road takes at 25 km/h: no crawling.
    assert terminated and not info["error"]
    assert 0.0 < info["traverse_time_s"] < 16.0
    assert len(info["bump_accel_peaks_m_per_s2"]) == 5


def test_batched_predict_matches_single_rows():
    """Row i of a batch has its own state: a batch of two equals two single-row policies."""
    vec = gym.make_vec(ridegym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    obs, _ = vec.reset(seed=0)
    batch, a, b = LQR(), LQR(), LQR()
    for _ in range(40):
        acts, _ = batch.predict(obs)
        ra, _ = a.predict(obs[0])
        rb, _ = b.predict(obs[1])
        assert acts.shape == (2, 1)
        np.testing.assert_array_equal(acts[:, 0], np.array([ra[0], rb[0]]))
        obs, _, _, _, _ = vec.step(acts[:, 0])


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        LQR().predict(np.zeros(5, dtype=np.float32))
    obs = np.zeros(ridegym.OBS_DIM, dtype=np.float32)
    obs[1] = np.nan
    with pytest.raises(ValueError):
        PID().predict(obs)
    with pytest.raises(ValueError):
        LQR(settings={"bump_width_m": -1.0})


def test_episode_start_resets_the_state():
    p = PID()
    obs = np.zeros((1, ridegym.OBS_DIM), dtype=np.float32)
    obs[0, 0] = 7.0
    first, _ = p.predict(obs, episode_start=np.array([True]))
    obs[0, 0] = 5.0
    slower, _ = p.predict(obs)
    assert slower[0, 0] > 0.0  # below the 7 m/s reference: accelerate
    again, _ = p.predict(obs, episode_start=np.array([True]))
    assert again[0, 0] == first[0, 0]  # new reference 5 m/s, fresh state
