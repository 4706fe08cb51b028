"""Same seed, same trajectory; the vector env equals N single envs, on 1 and 2 threads."""

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import SHORT, action_stream

import ridegym

RANDOMISED = dict(SHORT, bump_height_range_m=[0.03, 0.08], initial_speed_range_kmh=[15.0, 40.0])


def single_trace(seed, actions):
    env = ridegym.SpeedBumpsEnv(**RANDOMISED)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, te, tr, _ = env.step(np.array([a], np.float32))
        out.append(np.append(obs, [r, te, tr]))
        if te or tr:
            obs, _ = env.reset()
            out.append(obs)
    return out


def test_same_seed_bit_identical_trajectories():
    acts = action_stream(200, 1)[:, 0]
    a, b = single_trace(5, acts), single_trace(5, acts)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(
            x.view(np.uint32) if x.dtype == np.float32 else x,
            y.view(np.uint32) if y.dtype == np.float32 else y,
        )
    c = single_trace(6, acts)
    assert any(x.shape != y.shape or not np.array_equal(x, y) for x, y in zip(a, c, strict=False))


def vector_vs_singles(num_threads):
    n, steps, seed = 4, 150, 11
    acts = action_stream(steps, n)
    v = ridegym.SpeedBumpsVectorEnv(n, num_threads=num_threads, **RANDOMISED)
    singles = [ridegym.SpeedBumpsEnv(**RANDOMISED) for _ in range(n)]
    vobs, _ = v.reset(seed=seed)
    sobs = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(vobs.view(np.uint32), sobs.view(np.uint32))
    ended = [False] * n
    ends = 0
    for t in range(steps):
        vobs, vr, vte, vtr, _ = v.step(acts[t])
        for i, e in enumerate(singles):
            if ended[i]:  # NEXT_STEP autoreset, by hand
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(acts[t, i : i + 1])
            ended[i] = te or tr
            ends += ended[i]
            assert np.array_equal(vobs[i].view(np.uint32), o.view(np.uint32)), (t, i)
            assert np.float32(vr[i]).view(np.uint32) == np.float32(r).view(np.uint32), (t, i)
            assert (vte[i], vtr[i]) == (te, tr), (t, i)
    assert ends >= n, "the trace must cross autoresets"


@pytest.mark.parametrize("num_threads", [1, 2])
def test_vector_env_equals_single_envs_bit_for_bit(num_threads):
    vector_vs_singles(num_threads)


@pytest.mark.parametrize("rayon_threads", ["1", "2"])
def test_global_pool_with_rayon_num_threads(rayon_threads):
    # RAYON_NUM_THREADS is read once per process, so each count runs in its own interpreter.
    code = "import test_determinism as t; t.vector_vs_singles(0); print('ok')"
    env = dict(os.environ, RAYON_NUM_THREADS=rayon_threads)
    here = os.path.dirname(__file__)
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=here, env=env, capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().endswith("ok")


def test_v0_trajectories_match_the_fixture_recorded_before_the_hardening():
    """SpeedBumps-v0 stays bit for bit what it was (fixtures/record_v0.py wrote the file from
    the code before issue 12's fixes and SpeedBumps-v1): observations, rewards, flags, infos."""
    import json
    import math
    from pathlib import Path

    cases = json.loads((Path(__file__).parent / "fixtures" / "v0_trajectories.json").read_text())
    assert len(cases) == 2
    for case in cases:
        env = ridegym.SpeedBumpsEnv(**case["settings"])
        obs, _ = env.reset(seed=case["seed"])
        assert obs.tolist() == case["obs"][0], case["name"]
        for k, a in enumerate(case["actions"]):
            # The recorder's action stream, recomputed (floats compare exactly).
            assert a == float(np.float32(0.2 + 0.8 * math.sin(0.13 * k)))
            obs, r, te, tr, info = env.step(np.array([a], np.float32))
            assert obs.tolist() == case["obs"][k + 1], (case["name"], k)
            assert (float(r), bool(te), bool(tr)) == (
                case["rewards"][k],
                case["terminated"][k],
                case["truncated"][k],
            ), (case["name"], k)
        got = {key: (v.tolist() if isinstance(v, np.ndarray) else v) for key, v in info.items()}
        assert got == case["info"], case["name"]
