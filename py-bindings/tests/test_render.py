"""render_mode="rgb_array": frames of the documented shape, deterministic, moving with the
chassis over a bump, never changing the trajectory; gymnasium's RecordVideo and the vector
API's tuple of frames."""

import os

import gymnasium as gym
import numpy as np
import pytest
from conftest import SHORT, action_stream

import ridegym

BODY = np.array([52, 101, 164], np.uint8)
"""The body's colour in a frame (render/src/frame.rs)."""


def body_mask(frame):
    return np.all(frame == BODY, axis=-1)


@pytest.mark.parametrize("env_id", [ridegym.ENV_ID, ridegym.ENV_ID_V1])
def test_frame_shape_dtype_and_metadata(env_id):
    env = gym.make(env_id, render_mode="rgb_array", **SHORT)
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (*ridegym.envs.RENDER_SIZE, 3) == (384, 640, 3)
    assert frame.dtype == np.uint8
    assert body_mask(frame).sum() > 1000, "the chassis is drawn"
    assert env.metadata["render_modes"] == ["rgb_array"]
    # One frame per control step: 1 / control_period_s.
    assert env.metadata["render_fps"] == 10.0
    fast = gym.make(env_id, render_mode="rgb_array", control_period_s=0.05)
    assert fast.metadata["render_fps"] == 20.0
    small = ridegym.SpeedBumpsEnv(render_mode="rgb_array", render_width=320, render_height=240)
    small.reset(seed=0)
    assert small.render().shape == (240, 320, 3)
    # Each call returns a new array (RecordVideo keeps them all).
    assert env.render() is not env.render()


def test_without_render_mode_render_returns_none():
    env = ridegym.SpeedBumpsEnv()
    env.reset(seed=0)
    assert env.render() is None


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        (dict(render_mode="human"), "render_mode"),
        (dict(render_mode="rgb_array", render_width=10), "render_width"),
        (dict(render_mode="rgb_array", render_height=5000), "render_height"),
        (dict(render_mode="rgb_array", render_width=320.5), "render_width"),
    ],
)
def test_bad_render_arguments_are_refused_naming_them(kwargs, key):
    with pytest.raises(ridegym.InvalidSettingError, match=key):
        ridegym.SpeedBumpsEnv(**kwargs)
    with pytest.raises(ridegym.InvalidSettingError, match=key):
        ridegym.SpeedBumpsVectorEnv(2, **kwargs)


def run_frames(seed, actions, **kw):
    env = ridegym.SpeedBumpsEnv(render_mode="rgb_array", **SHORT, **kw)
    env.reset(seed=seed)
    frames = [env.render()]
    for a in actions:
        *_, te, tr, _ = env.step(np.array([a], np.float32))
        frames.append(env.render())
        if te or tr:
            break
    return frames


def test_the_same_seed_gives_the_same_pixels():
    acts = action_stream(15, 1)[:, 0]
    a, b = run_frames(3, acts), run_frames(3, acts)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)


def test_the_chassis_moves_over_a_bump_and_not_on_flat_road():
    # 25 km/h is 0.69 m per step: the front axle meets the first bump (4 m ahead) at step 6
    # and the rear one (4.1 m behind it) at step 12. The camera follows the CG, so on flat
    # road the body stays on the same pixels; over the bump it pitches and heaves.
    frames = run_frames(0, [0.0] * 16, env_version="v1", bump_height_range_m=[0.08, 0.08])
    masks = [body_mask(f) for f in frames]
    still = (masks[0] ^ masks[1]).sum(), (masks[1] ^ masks[2]).sum()
    moving = max((masks[0] ^ m).sum() for m in masks[6:16])
    # A body outline ~90 x 370 px: a pitch of 0.5 degree moves its ends by ~1.6 px, so
    # hundreds of pixels change; on flat road at steady state none should.
    assert max(still) == 0, still
    assert moving > 300, moving


@pytest.mark.parametrize("version", ["v0", "v1"])
def test_rendering_does_not_change_the_trajectory(version):
    acts = action_stream(60, 1)[:, 0]

    def trace(render_mode):
        env = ridegym.SpeedBumpsEnv(render_mode=render_mode, env_version=version, **SHORT)
        obs, _ = env.reset(seed=9)
        out = [obs]
        for a in acts:
            obs, r, te, tr, _ = env.step(np.array([a], np.float32))
            if render_mode:
                env.render()
            out.append(np.append(obs, np.float32(r)))
            if te or tr:
                obs, _ = env.reset()
                out.append(obs)
        return out

    plain, rendered = trace(None), trace("rgb_array")
    assert len(plain) == len(rendered)
    for x, y in zip(plain, rendered, strict=True):
        assert np.array_equal(x.view(np.uint32), y.view(np.uint32))


def test_record_video_writes_an_mp4(tmp_path):
    # moviepy is pinned in requirements-test.txt (the video extra), so this does not skip.
    env = gym.make(ridegym.DEFAULT_ENV_ID, render_mode="rgb_array", **SHORT)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "v"), episode_trigger=lambda e: e == 0)
    env.reset(seed=0)
    for _ in range(200):
        *_, te, tr, _ = env.step(np.zeros(1, np.float32))
        if te or tr:
            break
    env.close()
    videos = [f for f in os.listdir(tmp_path / "v") if f.endswith(".mp4")]
    assert videos == ["rl-video-episode-0.mp4"]
    with open(tmp_path / "v" / videos[0], "rb") as f:
        head = f.read(12)
    assert head[4:8] == b"ftyp" and os.path.getsize(tmp_path / "v" / videos[0]) > 10_000


def test_render_collection_through_gym_make():
    # gym.make applies RenderCollection for "rgb_array_list" (the entry point's metadata).
    env = gym.make(ridegym.DEFAULT_ENV_ID, render_mode="rgb_array_list", **SHORT)
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(1, np.float32))
    frames = env.render()
    assert isinstance(frames, list) and len(frames) == 4
    assert all(f.shape == (384, 640, 3) for f in frames)


def test_vector_render_gives_one_frame_per_sub_env_like_the_single_envs():
    n = 3
    v = gym.make_vec(ridegym.DEFAULT_ENV_ID, num_envs=n, render_mode="rgb_array", **SHORT)
    assert v.render_mode == "rgb_array"
    assert v.metadata["render_fps"] == 10.0
    v.reset(seed=4)
    acts = action_stream(5, n)
    for a in acts:
        v.step(a)
    frames = v.render()
    assert isinstance(frames, tuple) and len(frames) == n
    # Sub-env i equals a single env seeded 4 + i, so its frame does too.
    for i in range(n):
        single = gym.make(ridegym.DEFAULT_ENV_ID, render_mode="rgb_array", **SHORT)
        single.reset(seed=4 + i)
        for a in acts:
            single.step(a[i : i + 1])
        assert np.array_equal(frames[i], single.render())
    assert gym.make_vec(ridegym.DEFAULT_ENV_ID, num_envs=2).render() is None


def test_vector_record_video(tmp_path):
    from gymnasium.wrappers.vector import RecordVideo

    v = gym.make_vec(ridegym.DEFAULT_ENV_ID, num_envs=2, render_mode="rgb_array", **SHORT)
    v = RecordVideo(v, str(tmp_path / "v"), episode_trigger=lambda e: e == 0, video_length=10)
    v.reset(seed=0)
    for _ in range(12):
        v.step(np.zeros((2, 1), np.float32))
    v.close()
    assert [f for f in os.listdir(tmp_path / "v") if f.endswith(".mp4")]
