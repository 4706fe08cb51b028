"""ridegym/SemiActive-v0 through the Python API (check_env: test_checkers.py): gym.make and
make_vec, typed refusals that leave the env usable, the vector env against single
envs, the SB3 VecEnv, and the Rust baselines' predict."""

import gymnasium as gym
import numpy as np
import pytest

import ridegym

SHORT = {"road_length_m": 30.0}  # about 2 s of ISO C at 45 km/h: keeps the tests quick


def test_spaces_follow_the_settings():
    env = gym.make(
        ridegym.SEMI_ACTIVE_ENV_ID,
        damper_action="axle",
        speed_action=True,
        preview_points=3,
        **SHORT,
    )
    assert env.action_space.shape == (3,)
    assert env.observation_space.shape == (23 + 6,)
    assert len(env.unwrapped.observation_fields) == 29
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_nan_damping_command_names_the_component_and_the_env_stays_usable():
    env = gym.make(ridegym.SEMI_ACTIVE_ENV_ID, **SHORT)
    env.reset(seed=1)
    with pytest.raises(ridegym.InvalidActionError, match=r"action\[1\]"):
        env.step(np.array([0.0, np.nan, 0.0, 0.0], np.float32))
    obs, r, *_ = env.step(np.zeros(4, np.float32))
    assert env.observation_space.contains(obs) and np.isfinite(r)


def test_bad_setting_names_its_key_and_the_env_stays_usable():
    with pytest.raises(ridegym.InvalidSettingError, match="damper_action"):
        ridegym.SemiActiveEnv(damper_action="wheel")
    env = ridegym.SemiActiveEnv(**SHORT)
    with pytest.raises(ridegym.InvalidSettingError, match="preview_spacing_m"):
        env.reset(options={"preview_spacing_m": -1.0})
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def _episode(env, policy, seed):
    obs, _ = env.reset(seed=seed)
    total = 0.0
    while True:
        action, _ = policy.predict(obs)
        obs, r, te, tr, info = env.step(action)
        total += r
        if te or tr:
            return total, info


def test_return_is_minus_the_wk_mean_square_times_the_time_and_baselines_predict():
    env = ridegym.SemiActiveEnv(road_seed=4, **SHORT)
    passive = ridegym.DampingBaseline("passive", (4400.0, 7400.0), **SHORT)
    total, info = _episode(env, passive, 0)
    # The module docs' definition (a_ref = 1 m/s^2); float32 rewards: relative 1e-5.
    expected = -(info["weighted_rms_m_per_s2"] ** 2) * info["episode_time_s"]
    assert total == pytest.approx(expected, rel=1e-5)
    assert info["episode_return"] == pytest.approx(expected, rel=1e-9)
    sky = ridegym.DampingBaseline("skyhook", (2000.0, 3000.0), **SHORT)
    total_sky, _ = _episode(env, sky, 0)
    assert total_sky != total
    batch = np.zeros((3, 23), np.float32)
    actions, _ = sky.predict(batch)
    assert actions.shape == (3, 4) and np.all(np.abs(actions) <= 1.0)
    with pytest.raises(ridegym.InvalidSettingError, match="kind"):
        ridegym.DampingBaseline("sky")


def _lqr_episode(env, policy, seed):
    """An episode under a stateful baseline: episode_start at the reset, as SB3 passes it."""
    obs, _ = env.reset(seed=seed)
    start, total = True, 0.0
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        assert action.shape == (4,) and np.all(np.abs(action) <= 1.0)
        obs, r, te, tr, info = env.step(action)
        total += r
        if te or tr:
            return total, info


def test_lqr_baseline_predict_round_trip_repeats_and_refuses_bad_limits():
    env = ridegym.SemiActiveEnv(road_seed=4, **SHORT)
    lqr = ridegym.DampingBaseline("lqr", (2000.0, 0.05, 0.003), **SHORT)
    assert lqr.name.startswith("lqr(")
    first, info = _lqr_episode(env, lqr, 0)
    # episode_start resets the observer: the same road repeats bit for bit, and a fresh
    # baseline gives the same episode.
    again, _ = _lqr_episode(env, lqr, 0)
    fresh, _ = _lqr_episode(env, ridegym.DampingBaseline("lqr", (2000.0, 0.05, 0.003), **SHORT), 0)
    assert first == again == fresh
    expected = -(info["weighted_rms_m_per_s2"] ** 2) * info["episode_time_s"]
    assert info["episode_return"] == pytest.approx(expected, rel=1e-9)
    passive, _ = _episode(env, ridegym.DampingBaseline("passive", (4400.0, 7400.0), **SHORT), 0)
    assert first != passive
    actions, _ = lqr.predict(np.zeros((3, 23), np.float32))
    assert actions.shape == (3, 4) and np.all(np.abs(actions) <= 1.0)
    with pytest.raises(ridegym.InvalidSettingError, match=r"travel_m.*0.*\[0.001, 1\]"):
        ridegym.DampingBaseline("lqr", (2000.0, 0.0, 0.003))
    with pytest.raises(ValueError, match="3 parameters"):
        ridegym.DampingBaseline("lqr", (2000.0,))


def test_make_vec_rows_equal_single_envs():
    v = gym.make_vec(ridegym.SEMI_ACTIVE_ENV_ID, num_envs=2, **SHORT)
    assert isinstance(v.unwrapped, ridegym.SemiActiveVectorEnv)
    obs, _ = v.reset(seed=3)
    single = ridegym.SemiActiveEnv(**SHORT)
    o1, _ = single.reset(seed=4)
    assert np.array_equal(obs[1], o1)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1, 1, (2, 4)).astype(np.float32)
        obs, rew, *_ = v.step(a)
        o1, r1, *_ = single.step(a[1])
        assert np.array_equal(obs[1], o1) and rew[1] == np.float32(r1)
    with pytest.raises(ridegym.InvalidActionError, match=r"action\[3\].*sub-env 1"):
        bad = np.zeros((2, 4), np.float32)
        bad[1, 3] = np.inf
        v.step(bad)


def test_sb3_vec_env_runs_and_reports_episodes():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    from ridegym.sb3 import SemiActiveVecEnv

    sb3_check_env(ridegym.SemiActiveEnv(**SHORT), warn=True)
    venv = SemiActiveVecEnv(2, seed=0, **SHORT)
    obs = venv.reset()
    assert obs.shape == (2, 23)
    ended = 0
    for _ in range(400):
        _obs, _rew, dones, infos = venv.step(np.zeros((2, 4), np.float32))
        for i in np.flatnonzero(dones):
            assert "terminal_observation" in infos[i] and "episode" in infos[i]
            ended += 1
        if ended:
            break
    assert ended
