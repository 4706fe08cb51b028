"""Roads as settings through the Python API: ISO 8608 random roads, obstacles, refusals."""

import gymnasium as gym
import numpy as np
import pytest

import ridegym

# A short random road at 50 km/h after a 3 m run-in: a few seconds of simulation.
ISO = {
    "road": "iso8608:D",
    "road_seed": 4,
    "road_length_m": 12.0,
    "initial_speed_kmh": 50.0,
    "first_bump_x_m": 3.0,
}


def run(env: gym.Env, seed: int) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    while True:
        obs, r, te, tr, info = env.step(np.array([0.0], np.float32))
        assert env.observation_space.contains(obs) and np.isfinite(r)
        trace.append(obs)
        if te or tr:
            assert te and not info.get("error")
            return trace


@pytest.mark.parametrize("env_id", [ridegym.ENV_ID, ridegym.ENV_ID_V1])
def test_iso_road_is_reproducible_from_its_seed(env_id):
    a = run(gym.make(env_id, **ISO).unwrapped, 0)
    b = run(gym.make(env_id, **ISO).unwrapped, 1)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_obstacles_reach_the_env_through_reset_options():
    env = gym.make(ridegym.ENV_ID).unwrapped
    pothole = {
        "type": "pothole",
        "centre_x_m": 6.0,
        "depth_m": 0.04,
        "length_m": 0.5,
        "tracks": "right",
    }
    obs, _ = env.reset(
        seed=0,
        options={
            "road": "flat",
            "obstacles": [pothole],
            "run_out_m": 0.0,
            "initial_speed_kmh": 40.0,
        },
    )
    # The preview sees the pothole (it starts 5.75 m ahead of the front axle).
    assert abs(float(obs[5]) - 5.75) < 1e-5


@pytest.mark.parametrize(
    ("options", "key"),
    [
        ({"road": "iso8608:J"}, "road"),
        ({"road": "iso8608:C", "road_length_m": 1.0}, "road_length_m"),
        (
            {
                "obstacles": [
                    {"type": "pothole", "centre_x_m": 8.0, "depth_m": -0.1, "length_m": 0.3}
                ]
            },
            r"obstacles\[0\]\.depth_m",
        ),
        ({"obstacles": [{"type": "kerb"}]}, "obstacles"),
    ],
)
def test_bad_road_settings_name_the_key_and_leave_env_usable(options, key):
    env = gym.make(ridegym.ENV_ID).unwrapped
    with pytest.raises(ridegym.InvalidSettingError, match=key):
        env.reset(options=options)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
