"""Same seed, same trajectory; the vector env equals N single envs, on 1 and 2 threads."""

import math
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


# Tolerances of the v0 fixture comparison (see its docstring).
V0_FLOAT32_ULPS = 4
V0_F64_REL = 1e-9
V0_F64_ABS = 1e-12


def _close_f32(got: float, want: float) -> bool:
    """Within V0_FLOAT32_ULPS float32 spacings of `want` (exact for integers and flags)."""
    return abs(got - want) <= V0_FLOAT32_ULPS * float(np.spacing(np.float32(abs(want))))


def _close_f64(got: object, want: object) -> bool:
    if isinstance(want, (bool, int, str)):
        return bool(got == want)
    if isinstance(want, list):
        return (
            isinstance(got, list)
            and len(got) == len(want)
            and all(_close_f64(g, w) for g, w in zip(got, want, strict=True))
        )
    assert isinstance(got, float) and isinstance(want, float)
    if math.isnan(want):
        return math.isnan(got)
    return abs(got - want) <= max(V0_F64_REL * abs(want), V0_F64_ABS)


def test_v0_trajectories_match_the_fixture_recorded_before_the_hardening_to_round_off():
    """SpeedBumps-v0 stays what it was (fixtures/record_v0.py wrote the file from the code
    before issue 12's fixes and SpeedBumps-v1), to round-off: flags, counts and settings exactly;
    float32 observations and rewards within V0_FLOAT32_ULPS (4) float32 spacings; f64 infos
    (bump peaks, times, comfort metrics) within a relative 1e-9 (absolute 1e-12 near zero).

    Why round-off and not bits: the multibody kernels may reorder additions (issue 13: the
    reduced mass matrix is factored leaves first), which moves f64 results by a few 1e-16
    relative. One such change can flip the last bit of a float32 observation; the difference
    then carries through the next steps at the same tiny size, so a few float32 ulps (about
    2.4e-7 relative) bound it. A real behaviour change (a force law, a step, the peak
    tracking) moves the bump peaks by 1e-4 or more, five orders of magnitude above these
    tolerances, and moves the observations by many thousands of ulps. Measured after the
    leaves-first factorisation: 0 ulps on every observation and reward, f64 infos within
    1.6e-13 relative."""
    import json
    from pathlib import Path

    cases = json.loads((Path(__file__).parent / "fixtures" / "v0_trajectories.json").read_text())
    assert len(cases) == 2
    for case in cases:
        env = ridegym.SpeedBumpsEnv(**case["settings"])
        obs, _ = env.reset(seed=case["seed"])
        assert all(_close_f32(g, w) for g, w in zip(obs.tolist(), case["obs"][0], strict=True)), (
            case["name"]
        )
        for k, a in enumerate(case["actions"]):
            # The recorder's action stream, recomputed (floats compare exactly).
            assert a == float(np.float32(0.2 + 0.8 * math.sin(0.13 * k)))
            obs, r, te, tr, info = env.step(np.array([a], np.float32))
            assert all(
                _close_f32(g, w) for g, w in zip(obs.tolist(), case["obs"][k + 1], strict=True)
            ), (case["name"], k, obs.tolist(), case["obs"][k + 1])
            assert _close_f32(float(r), case["rewards"][k]), (case["name"], k)
            assert (bool(te), bool(tr)) == (
                case["terminated"][k],
                case["truncated"][k],
            ), (case["name"], k)
        got = {key: (v.tolist() if isinstance(v, np.ndarray) else v) for key, v in info.items()}
        # V1-SPEC adds the raw per-step state to every info (v0 too); the rest is unchanged.
        assert set(got) - set(case["info"]) == set(ridegym.STEP_INFO_FIELDS), case["name"]
        for key, want in case["info"].items():
            assert _close_f64(got[key], want), (case["name"], key, got[key], want)
