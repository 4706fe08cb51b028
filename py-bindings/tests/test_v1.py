"""SpeedBumps-v1 (V1-SPEC.md) through the Python API."""

import gymnasium as gym
import numpy as np
import pytest

import ridegym
import ridegym.sb3


def _episode(env, policy, seed=0):
    obs, info = env.reset(seed=seed)
    ret, k, infos = 0.0, 0, [info]
    while True:
        obs, r, te, tr, info = env.step(np.array([policy(obs, k)], np.float32))
        assert env.observation_space.contains(obs), obs
        ret += float(r)
        infos.append(info)
        k += 1
        if te or tr:
            return ret, te, tr, infos


def test_v1_is_registered_for_make_make_vec_and_sb3():
    env = gym.make(ridegym.ENV_ID_V1)
    assert (
        env.observation_space.shape
        == (ridegym.OBS_DIM_V1,)
        == (len(ridegym.OBSERVATION_FIELDS_V1),)
    )
    assert env.unwrapped.settings["env_version"] == "v1"
    assert env.unwrapped.observation_fields == ridegym.OBSERVATION_FIELDS_V1
    v = gym.make_vec(ridegym.ENV_ID_V1, num_envs=3)
    obs, info = v.reset(seed=0)
    assert obs.shape == (3, ridegym.OBS_DIM_V1)
    assert set(ridegym.STEP_INFO_FIELDS) <= set(info)
    s = ridegym.sb3.VecEnv(2, seed=0)
    assert s.reset().shape == (2, ridegym.OBS_DIM_V1)
    assert ridegym.sb3.VecEnv(2, env_id=ridegym.ENV_ID).reset().shape == (2, ridegym.OBS_DIM)
    assert ridegym.DEFAULT_ENV_ID == ridegym.ENV_ID_V1
    d = ridegym.default_settings("v1")
    assert (d["a_brake_max_m_per_s2"], d["a_drive_max_m_per_s2"], d["min_speed_kmh"]) == (
        2.0,
        2.0,
        5.0,
    )


@pytest.mark.parametrize(
    "settings", [{}, {"comfort_scale_m_per_s2": 4.0, "time_weight_per_s": 1.0}]
)
def test_v1_reward_sum_is_minus_mean_peak_over_a_ref_minus_time_cost(settings):
    env = gym.make(ridegym.ENV_ID_V1, **settings)
    ret, te, _, infos = _episode(env, lambda o, k: np.sin(0.3 * k))
    end = infos[-1]
    s = env.unwrapped.settings
    want = (
        -end["mean_bump_accel_peak_m_per_s2"] / s["comfort_scale_m_per_s2"]
        - s["time_weight_per_s"] * end["episode_time_s"]
    )
    # float32 rewards summed over a few hundred steps: 1e-5 of the return is far below a real
    # mismatch (one bump's peak of 1 m/s^2 moves it by 0.1 / 5 = 0.02).
    assert te and ret == pytest.approx(want, rel=1e-5, abs=1e-5)
    assert end["episode_return"] == pytest.approx(want, rel=1e-9)


def test_v1_full_braking_does_not_end_in_a_standstill():
    env = gym.make(ridegym.ENV_ID_V1)
    _ret, te, tr, infos = _episode(env, lambda o, k: -1.0)
    speeds = [i["speed_m_per_s"] for i in infos]
    # The floor (5 km/h = 1.39 m/s) fades the brakes out; bump climbs shave a little more.
    assert te and not tr and min(speeds) > 0.7
    assert "traverse_time_s" in infos[-1]


def test_v1_observations_stay_inside_one_space_for_every_sub_env():
    per_env = [
        None,
        {"a_drive_max_m_per_s2": 10.0},
        {"preview_horizon_m": 1000.0, "bump_spacing_m": 100.0},
        {"initial_speed_kmh": 1.0, "min_speed_kmh": 0.0},
    ]
    v = ridegym.SpeedBumpsVectorEnv(
        4, per_env_settings=per_env, env_version="v1", seed=2, time_limit_s=6.0
    )
    obs, _ = v.reset(seed=2)
    space = v.single_observation_space
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    rng = np.random.default_rng(0)
    for _ in range(70):
        for row in obs:
            assert space.contains(row), row
        obs, *_ = v.step(rng.uniform(-1.5, 1.5, 4).astype(np.float32))


def test_v1_road_and_raw_state():
    env = gym.make(ridegym.ENV_ID_V1, n_bumps=3, bump_spacing_m=8.0)
    obs, info = env.reset(seed=0)
    road = env.unwrapped.road()
    assert road["bump_starts_m"] == pytest.approx([10.0, 18.0, 26.0])
    assert (road["bump_height_m"], road["bump_width_m"]) == (0.06, 0.4)
    assert info["time_s"] == 0.0 and info["speed_m_per_s"] == pytest.approx(25 / 3.6, rel=1e-3)
    # The front-axle preview is the distance to the road's first bump over the horizon.
    f = ridegym.OBSERVATION_FIELDS_V1.index("front_next_bump_distance")
    assert obs[f] == pytest.approx((10.0 - info["front_axle_x_m"]) / 50.0, abs=1e-6)


def test_sb3_ppo_default_hyperparameters_on_v1_does_not_end_in_a_standstill():
    """Issue 9's failure on v0 (PPO brakes to rest and waits out the clock) is gone on v1:
    after a short default-hyperparameter run the deterministic policy finishes the road."""
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    venv = ridegym.sb3.VecEnv(8, seed=0)
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=20_000)
    env = ridegym.SpeedBumpsEnv(env_version="v1")
    _, te, tr, infos = _episode(
        env, lambda o, k: float(model.predict(o, deterministic=True)[0][0]), seed=123
    )
    assert te and not tr, infos[-1]
    assert min(i["speed_m_per_s"] for i in infos) > 0.7
