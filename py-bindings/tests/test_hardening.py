"""Regression tests of issue 12's env-facing bugs, through the Python API."""

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
import ridegym
from gymnasium.utils.env_checker import check_env


def test_refused_first_reset_leaves_gym_make_env_usable():
    # With gymnasium's checker on, reset() and step() after a refused first reset raised
    # "TypeError: cannot unpack non-iterable NoneType object".
    env = gym.make(ridegym.ENV_ID)
    with pytest.raises(ridegym.InvalidSettingError, match="k_f"):
        env.reset(options={"k_f": 1.0})
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, r, te, tr, info = env.step(np.array([0.0], np.float32))
    assert env.observation_space.contains(obs) and np.isfinite(r)
    # The checker still runs: it is gymnasium's, and it did check this first good reset.
    assert "EnvChecker" in str(env)
    # And it is the same trajectory as a fresh env's.
    fresh = gym.make(ridegym.ENV_ID)
    o2, _ = fresh.reset(seed=0)
    o2, *_ = fresh.step(np.array([0.0], np.float32))
    assert np.array_equal(obs, o2)


def test_check_env_with_warnings_as_errors_is_clean():
    # It warned that the observation minimum was -infinity.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ridegym.ENV_ID).unwrapped, skip_render_check=True)
        check_env(ridegym.SpeedBumpsEnv(), skip_render_check=True)


def _run_vector(per_env, actions, steps):
    v = ridegym.SpeedBumpsVectorEnv(len(per_env), per_env_settings=per_env, seed=1)
    obs, _ = v.reset(seed=1)
    seen = [obs]
    for _ in range(steps):
        obs, *_ = v.step(actions)
        seen.append(obs)
    space = v.single_observation_space
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    for o in seen:
        for i in range(len(per_env)):
            assert space.contains(o[i]), (i, o[i], space)
    return np.array(seen)


def test_one_space_holds_every_sub_env_with_a_drive_limit_of_10():
    # obs[9] reached 3.19 against the bound 2.0 of sub-env 0's settings.
    seen = _run_vector([None, {"a_drive_max_m_per_s2": 10.0}], np.ones(2, np.float32), 30)
    assert seen[:, 1, 9].max() == 10.0


def test_one_space_holds_bump_distances_with_a_1000_m_horizon():
    # obs[5] and obs[6] exceeded 50 with preview_horizon_m=1000, bump_spacing_m=100.
    seen = _run_vector(
        [None, {"preview_horizon_m": 1000.0, "bump_spacing_m": 100.0}], np.zeros(2, np.float32), 5
    )
    assert seen[:, 1, 6].max() > 50.0


def test_speed_observation_is_never_negative():
    # -0.0012 m/s from 1 km/h; -0.069 m/s braking fully from 5 km/h.
    for settings, action in [({"initial_speed_kmh": 1.0}, 0.0), ({"initial_speed_kmh": 5.0}, -1.0)]:
        env = ridegym.SpeedBumpsEnv(time_limit_s=8.0, **settings)
        obs, _ = env.reset(seed=0)
        speeds = [obs[0]]
        done = False
        while not done:
            obs, _, te, tr, _ = env.step(np.array([action], np.float32))
            speeds.append(obs[0])
            done = te or tr
        assert min(speeds) >= 0.0, settings


@pytest.mark.parametrize(
    "bad, key, value",
    [
        ({"k_f": float("nan")}, "k_f", "nan"),
        ({"c_f": float("inf")}, "c_f", "inf"),
        ({"time_weight": -float("inf")}, "time_weight", "-inf"),
        ({"k_f": "4901"}, "k_f", '"4901"'),
        ({"k_f": b"4901"}, "k_f", "b'4901'"),
        ({"bump_height_m": {0.05}}, "bump_height_m", "{0.05}"),
        ({"bump_width_m": 0.1}, "bump_width_m", "0.1"),
        ({"bump_height_range_m": [0.01, float("nan")]}, "bump_height_range_m", "nan"),
        ({"vehicle": {"chassis.inertia_kg_m2": float("nan")}}, "vehicle.chassis.inertia_kg_m2", "nan"),
    ],
)
def test_refusals_name_the_key_the_value_and_the_allowed_range(bad, key, value):
    # NaN gave "could not parse episode settings: expected value at line 1 column 9", a string
    # "invalid type: string ..., expected f64", bytes "setting value of type bytes is not
    # supported", bump_width_m=0.1 the internal field `series.height_m`.
    for attempt in (lambda: ridegym.SpeedBumpsEnv(**bad), lambda: ridegym.SpeedBumpsEnv().reset(options=bad)):
        with pytest.raises(ridegym.InvalidSettingError) as e:
            attempt()
        msg = str(e.value)
        assert key in msg and value in msg and "allowed" in msg, msg
        assert "series" not in msg and "line 1" not in msg, msg


def _random_bad_setting(rng):
    """One bad settings dict: a known key with a value of the wrong type, out of range,
    non-finite, or a cross-field conflict; or an unknown key."""
    keys = list(ridegym.default_settings())
    key = keys[rng.integers(len(keys))]
    kind = rng.integers(7)
    if kind == 0:
        return {key: [float("nan"), float("inf"), -float("inf")][rng.integers(3)]}
    if kind == 1:
        return {key: [b"x", {1.0}, object(), "text", 1j][rng.integers(5)]}
    if kind == 2:
        return {key: float(rng.choice([-1e9, 1e9, -1.0]))}
    if kind == 3:
        return {key: [1.0, 2.0, 3.0]}
    if kind == 4:
        return {"bump_width_m": float(rng.uniform(0.1, 0.11)), "bump_height_m": float(rng.uniform(0.06, 0.15))}
    if kind == 5:
        return {"vehicle": {"chassis.inertia_kg_m2": [float(rng.uniform(-10, 0.5))] * 3}}
    return {f"no_such_{rng.integers(1000)}": 1.0}


def test_every_refusal_of_random_bad_settings_names_a_given_key():
    # In 128 refused random settings, 100 messages named none of the given keys.
    rng = np.random.default_rng(12)
    env = ridegym.SpeedBumpsEnv()
    env.reset(seed=0)
    refused = 0
    for _ in range(300):
        bad = _random_bad_setting(rng)
        vehicle = bad.get("vehicle")
        given = set(bad) | ({f"vehicle.{p}" for p in vehicle} if isinstance(vehicle, dict) else set())
        try:
            env.reset(options=bad)
        except ridegym.InvalidSettingError as e:
            refused += 1
            named = re.match(r"invalid value for `([^`]+)`", str(e))
            # A vector vehicle field's refusal names the path and the element: `path.i`.
            assert named and re.sub(r"\.\d+$", "", named.group(1)) in given, (bad, str(e))
            assert "allowed" in str(e), str(e)
    # Almost all of them are bad (a few random values are allowed, e.g. vehicle_toml="text" is not).
    assert refused > 250
    obs, *_ = env.step(np.array([0.0], np.float32))
    assert env.observation_space.contains(obs)


def test_vector_vehicle_fields_can_be_overridden():
    # `vehicle={"chassis.inertia_kg_m2": [...]}` was refused with "expected f64".
    inertia = [900.0, 3100.0, 3300.0]
    env = gym.make(ridegym.ENV_ID, vehicle={"chassis.inertia_kg_m2": np.array(inertia)})
    assert env.unwrapped.settings["vehicle"] == {"chassis.inertia_kg_m2": inertia}
    env.reset(seed=0)
    with pytest.raises(ridegym.InvalidSettingError, match=r"vehicle\.chassis\.inertia_kg_m2.*3 numbers"):
        env.reset(options={"vehicle": {"chassis.inertia_kg_m2": [1.0, 2.0]}})


def test_exception_classes_follow_the_core_error_kind():
    env = ridegym.SpeedBumpsEnv(time_limit_s=1.0)
    env.reset(seed=0)
    with pytest.raises(ridegym.InvalidActionError):
        env.step(np.array([np.nan], np.float32))
    done = False
    while not done:
        *_, te, tr, _ = env.step(np.array([0.0], np.float32))
        done = te or tr
    with pytest.raises(ridegym.RideGymError) as e:
        env.step(np.array([0.0], np.float32))
    # A step after the end is a usage error, not a bad setting or action.
    assert not isinstance(e.value, (ridegym.InvalidSettingError, ridegym.InvalidActionError))
    v = ridegym.SpeedBumpsVectorEnv(2)
    v.reset(seed=0)
    with pytest.raises(ridegym.InvalidActionError):
        v._native.step(np.zeros(3, np.float32), v._obs, v._rewards, v._terminated, v._truncated)


def test_in_process_episode_info_has_the_drawn_values():
    env = ridegym.SpeedBumpsEnv(time_limit_s=1.0, bump_height_range_m=[0.03, 0.05])
    env.reset(seed=0)
    info = {}
    done = False
    while not done:
        *_, te, tr, info = env.step(np.array([0.0], np.float32))
        done = te or tr
    assert 0.03 <= info["bump_height_m"] <= 0.05
    assert info["bump_spacing_m"] == 10.0 and info["initial_speed_kmh"] == 25.0
