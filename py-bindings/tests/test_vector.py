"""Vector env semantics: NEXT_STEP autoreset, infos with masks, per-env settings."""

import numpy as np
import pytest
from conftest import SHORT

import ridegym


def test_next_step_autoreset_and_masked_infos():
    v = ridegym.SpeedBumpsVectorEnv(2, per_env_settings=[None, {"time_limit_s": 1.0}], **SHORT)
    v.reset(seed=0)
    # Sub-env 1 truncates at 1 s = 10 steps while sub-env 0 (braking) runs on.
    for _ in range(9):
        _, _, te, tr, info = v.step(np.array([-1.0, -1.0]))
        assert not tr[1] and info == {}
    obs, r, te, tr, info = v.step(np.array([-1.0, -1.0]))
    assert tr[1] and not te[1] and not tr[0]
    assert info["_episode_length"].tolist() == [False, True]
    assert info["episode_length"][1] == 10
    assert info["_bump_accel_peaks_m_per_s2"][1] and len(info["bump_accel_peaks_m_per_s2"][1]) == 2
    assert "traverse_time_s" not in info  # it never reached the road's end
    first = ridegym.SpeedBumpsEnv(**dict(SHORT, time_limit_s=1.0)).reset(seed=1)[0]
    obs, r, te, tr, info = v.step(np.array([1.0, 1.0]))
    # The step after the end: reset observation, reward 0, flags false.
    assert np.array_equal(obs[1], first) and r[1] == 0.0 and not te[1] and not tr[1]


def test_per_env_settings_reach_the_right_sub_env():
    heights = [0.02, 0.05, 0.09]
    v = ridegym.SpeedBumpsVectorEnv(3, per_env_settings=[{"bump_height_m": h} for h in heights])
    obs, _ = v.reset(seed=0)
    # Observation 7 is the next bump's height.
    assert obs[:, 7].tolist() == pytest.approx(heights)
    assert [v.env_settings(i)["bump_height_m"] for i in range(3)] == heights
    # Per-env reset options for one episode.
    obs, _ = v.reset(options=[None, {"bump_height_m": 0.07}, None])
    assert obs[:, 7].tolist() == pytest.approx([0.02, 0.07, 0.09])
    assert v.env_episode_settings(1)["bump_height_m"] == 0.07
    assert v.env_settings(1)["bump_height_m"] == 0.05
    # One dict for all; the vehicle map reaches the vehicle.
    v.reset(options={"k_f": 8000.0, "vehicle": {"rear.damper_n_s_per_m": 6000.0}})
    assert all(v.env_episode_settings(i)["k_f"] == 8000.0 for i in range(3))
    assert v.env_episode_settings(2)["vehicle"] == {"rear.damper_n_s_per_m": 6000.0}


def test_copy_false_returns_the_internal_buffers():
    v = ridegym.SpeedBumpsVectorEnv(2, copy=False)
    o1, _ = v.reset(seed=0)
    o2, *_ = v.step(np.zeros(2))
    assert o1 is o2
