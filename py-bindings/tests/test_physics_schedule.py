"""The `physics_schedule` setting through the Python API: validated in the core (a bad value,
or "obstacle" with RK4, raises the typed refusal naming the key), and an obstacle-schedule
episode meets the fixed schedule's bump peaks to the accuracy contract's 0.5 %."""

import gymnasium as gym
import numpy as np
import pytest

import ridegym


def _mean_peak(**settings):
    env = gym.make(ridegym.ENV_ID_V1, **settings)
    env.reset(seed=0)
    while True:
        _, _, te, tr, info = env.step(np.array([0.3], np.float32))
        if te or tr:
            return info["mean_bump_accel_peak_m_per_s2"]


def test_defaults_are_fixed_and_obstacle_is_accepted_with_heun():
    assert ridegym.default_settings()["physics_schedule"] == "fixed"
    assert ridegym.default_settings("v1")["physics_schedule"] == "fixed"
    fixed = _mean_peak()
    obstacle = _mean_peak(physics_schedule="obstacle")
    # Both against the reference within the contract's 0.5 % makes them within 1 % of each
    # other; measured 8e-4 (env-core/docs/performance.md, "The obstacle schedule").
    assert abs(obstacle - fixed) / fixed < 0.005, (obstacle, fixed)


@pytest.mark.parametrize(
    "settings, words",
    [
        ({"physics_schedule": "multirate"}, ['"fixed", "obstacle"']),
        ({"physics_schedule": "obstacle", "integrator": "rk4"}, ['integrator = "heun"']),
    ],
)
def test_bad_schedules_are_refused_by_name(settings, words):
    with pytest.raises(ridegym.InvalidSettingError) as e:
        gym.make(ridegym.ENV_ID_V1, **settings)
    msg = str(e.value)
    assert "physics_schedule" in msg and all(w in msg for w in words), msg
