"""Bad options and actions raise the right exception and leave the env usable."""

import gymnasium as gym
import numpy as np
import pytest

import ridegym


def test_exception_tree():
    assert issubclass(ridegym.InvalidSettingError, ridegym.RideGymError)
    assert issubclass(ridegym.InvalidSettingError, ValueError)
    assert issubclass(ridegym.InvalidActionError, ridegym.RideGymError)
    assert issubclass(ridegym.InvalidActionError, ValueError)
    assert issubclass(ridegym.SimulationError, ridegym.RideGymError)
    assert not issubclass(ridegym.SimulationError, ValueError)


@pytest.mark.parametrize(
    "bad, field",
    [
        ({"k_f": 500.0}, "k_f"),
        ({"c_r": -1.0}, "c_r"),
        ({"initial_speed_kmh": 100.0}, "initial_speed_kmh"),
        ({"n_bumps": 0}, "n_bumps"),
        ({"bump_height_range_m": [0.1, 0.01]}, "bump_height_range_m"),
        ({"no_such_setting": 1.0}, "no_such_setting"),
        ({"vehicle": {"no.such.path": 1.0}}, "no.such.path"),
        ({"control_period_s": 0.1005}, "control_period_s"),
    ],
)
def test_bad_settings_name_the_field(bad, field):
    with pytest.raises(ridegym.InvalidSettingError, match=field.replace(".", r"\.")):
        gym.make(ridegym.ENV_ID, **bad)
    env = ridegym.SpeedBumpsEnv()
    env.reset(seed=0)
    _obs_before, *_ = env.step(np.array([0.5], np.float32))
    twin = ridegym.SpeedBumpsEnv()
    twin.reset(seed=0)
    twin.step(np.array([0.5], np.float32))
    with pytest.raises(ridegym.InvalidSettingError, match=field.replace(".", r"\.")):
        env.reset(options=bad)
    # Still usable, and unchanged: the next step equals the untouched twin's.
    a = env.step(np.array([0.1], np.float32))
    b = twin.step(np.array([0.1], np.float32))
    assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_and_leaves_env_usable(bad):
    env = ridegym.SpeedBumpsEnv()
    env.reset(seed=0)
    with pytest.raises(ridegym.InvalidActionError, match="action"):
        env.step(np.array([bad], np.float32))
    obs, r, _te, _tr, _ = env.step(np.array([0.0], np.float32))
    assert np.isfinite(obs).all() and np.isfinite(r)

    v = ridegym.SpeedBumpsVectorEnv(3)
    v.reset(seed=0)
    with pytest.raises(ridegym.InvalidActionError):
        v.step(np.array([0.0, bad, 0.0]))
    with pytest.raises(ridegym.InvalidActionError):
        v.step(np.zeros(2))
    obs, *_ = v.step(np.zeros(3))
    assert np.isfinite(obs).all()


def test_bad_vector_options_leave_every_sub_env_unchanged():
    v = ridegym.SpeedBumpsVectorEnv(2)
    v.reset(seed=3)
    with pytest.raises(ridegym.InvalidSettingError, match="bump_width_m"):
        v.reset(options=[None, {"bump_width_m": 99.0}])
    assert v.env_episode_settings(1)["bump_width_m"] == 0.4
    obs, r, *_ = v.step(np.zeros(2))
    assert np.isfinite(obs).all() and np.isfinite(r).all()


def test_out_of_range_actions_are_clipped():
    a, b = ridegym.SpeedBumpsEnv(), ridegym.SpeedBumpsEnv()
    a.reset(seed=0)
    b.reset(seed=0)
    assert np.array_equal(
        a.step(np.array([5.0], np.float32))[0], b.step(np.array([1.0], np.float32))[0]
    )
