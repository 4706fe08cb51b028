"""ridegym.rl comparison half (issue 9): metrics, held-out episodes, oracle, compare."""

import math

import numpy as np
import pytest

from ridegym.rl import episodes as eps
from ridegym.rl import metrics

# --- metrics -----------------------------------------------------------------------------


def test_matched_time_reduction_on_a_synthetic_curve_with_a_known_answer():
    # A piecewise-linear "constant-speed curve", given unsorted: at 6.5 s it reads 16.0
    # (halfway between 18 at 6 s and 14 at 7 s), so a mean peak of 12.0 there is 25 % below.
    times = [7.0, 5.0, 6.0, 8.0]
    peaks = [14.0, 20.0, 18.0, 12.0]
    assert metrics.curve_peak_at(6.5, times, peaks) == pytest.approx(16.0, abs=1e-12)
    assert metrics.matched_time_reduction(12.0, 6.5, times, peaks) == pytest.approx(0.25, abs=1e-12)
    # On a knot the curve's own point; worse than the curve is a negative reduction.
    assert metrics.matched_time_reduction(18.0, 6.0, times, peaks) == pytest.approx(0.0, abs=1e-12)
    assert metrics.matched_time_reduction(21.0, 5.0, times, peaks) == pytest.approx(
        -0.05, abs=1e-12
    )


def test_matched_time_reduction_refuses_to_extrapolate_the_curve():
    with pytest.raises(metrics.CurveRangeError, match="outside the constant-speed curve"):
        metrics.matched_time_reduction(10.0, 9.0, [5.0, 6.0], [20.0, 18.0])
    with pytest.raises(ValueError, match="distinct"):
        metrics.curve_peak_at(5.5, [5.0, 5.0, 6.0], [1.0, 2.0, 3.0])


def test_iqm_is_rliables_25_percent_trimmed_mean():
    # 8 scores: floor(0.25 * 8) = 2 dropped at each end -> mean of 3, 4, 5, 6.
    assert metrics.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # 10 scores: 2 dropped at each end (floor(2.5)); an outlier does not move it.
    assert metrics.iqm([*range(9), 1e9]) == pytest.approx(np.mean(range(2, 8)))


def test_bootstrap_ci_is_deterministic_and_brackets_the_mean():
    rng = np.random.default_rng(5)
    x = rng.normal(1.0, 0.5, size=40)
    lo, hi = metrics.bootstrap_ci(x, seed=3, n_resamples=4000)
    assert (lo, hi) == metrics.bootstrap_ci(x, seed=3, n_resamples=4000)
    assert lo < x.mean() < hi
    # The percentile interval of a mean of 40 N(., 0.5) draws is about +-1.96 * 0.5 / sqrt(40)
    # = +-0.155 wide; resampling noise at 4000 resamples is a few per cent of that.
    assert (hi - lo) / 2 == pytest.approx(1.96 * x.std() / np.sqrt(40), rel=0.15)
    assert metrics.bootstrap_ci([2.5]) == (2.5, 2.5)


def test_aggregate_over_seeds_and_unfinished_episodes():
    scores = np.array([[0.1, 0.2], [0.3, 0.4], [0.2, 0.2], [0.0, 0.5], [0.25, 0.35]])
    agg = metrics.aggregate(scores, seed=1, n_resamples=2000)
    assert agg.mean == pytest.approx(scores.mean())
    assert agg.iqm == pytest.approx(metrics.iqm(scores.reshape(-1)))
    assert agg.ci_low <= agg.mean <= agg.ci_high
    assert (agg.n_runs, agg.n_episodes) == (5, 2)
    scores[0, 0] = np.nan
    assert np.isnan(metrics.aggregate(scores).mean)


# --- held-out episodes ---------------------------------------------------------------------


def test_held_out_episodes_use_seeds_never_used_in_training_and_valid_settings():
    from ridegym._settings import resolve

    episodes = eps.held_out(("paper", "random"), n_random=8)
    assert len(episodes) == 12
    assert all(e.seed >= eps.HELD_OUT_SEED_BASE for e in episodes)
    assert len({e.seed for e in episodes}) == len(episodes)
    for e in episodes:
        resolve(e.settings)  # the env's own validation accepts every episode
    for e in episodes[4:]:
        s = e.settings
        assert 15.0 <= s["initial_speed_kmh"] <= 45.0
        assert 0.03 <= s["bump_height_m"] <= 0.10
        assert 6.0 <= s["bump_spacing_m"] <= 20.0
        for key, (lo, hi) in eps.SUSPENSION_BOUNDS.items():
            assert lo <= s[key] <= hi
    assert eps.held_out(("random",), n_random=8) == episodes[4:]
    with pytest.raises(ValueError, match="unknown set 'nope'"):
        eps.held_out(("nope",))
    with pytest.raises(ValueError, match="collide"):
        eps.random_episodes(2, seed=5)


# --- oracle --------------------------------------------------------------------------------

# A short road (two bumps, short run-in and run-out) so that one simulation is a few ms.
SHORT_ROAD = dict(
    n_bumps=2, first_bump_x_m=4.0, bump_spacing_m=6.0, run_out_m=1.0, time_limit_s=10.0
)


def test_oracle_returns_a_feasible_profile_matching_the_target_traverse_time(tmp_path):
    from ridegym.rl import methods, oracle

    episode = eps.Episode(
        "short", {"initial_speed_kmh": 25.0, **SHORT_ROAD}, eps.HELD_OUT_SEED_BASE
    )
    curve = methods.constant_speed_curves([episode], ratios=(1.0,))[0]
    target = curve.times[0] * 1.1  # 10 % slower than constant speed: the oracle must brake
    cache = tmp_path / "oracle.json"
    (res,) = oracle.solve(
        [(episode, target)], generations=2, popsize=4, seed=0, cache=cache, log=lambda *_: None
    )
    assert res.feasible
    assert abs(res.traverse_time - target) <= res.tolerance == oracle.TIME_TOLERANCE_S
    # Feasible profile: every command within the planning limits (v0's [-4, 2] m/s^2).
    lo, hi = methods.PLANNING_ACCEL_LIMITS
    assert res.accels and all(lo - 1e-6 <= a <= hi + 1e-6 for a in res.accels)
    # The profile is open-loop: replayed step by step (held over the oracle's control period),
    # it reproduces the episode exactly.
    assert res.control_period_s == pytest.approx(oracle.CONTROL_PERIOD_S)
    (replay,) = methods.rollout(
        methods.OpenLoopPolicy([res.accels]),
        [episode],
        method="replay",
        settings_overrides=[res.replay_overrides()],
    )
    assert replay.finished
    assert replay.traverse_time == pytest.approx(res.traverse_time, abs=1e-9)
    assert replay.mean_peak == pytest.approx(res.mean_peak, abs=1e-9)
    # Never worse than its warm start (the tuned preview controller scaled to the target time),
    # which generation 0 evaluates.
    if abs(res.start_traverse_time - target) <= res.tolerance:
        assert res.mean_peak <= res.start_mean_peak + 1e-12
    # Cached: a second call reads the file instead of simulating.
    (again,) = oracle.solve(
        [(episode, target)], generations=2, popsize=4, seed=0, cache=cache, log=None
    )
    assert again == res
    # A later solve (another budget) warm-starts exactly at this solution (its plan at its
    # stored projection time), so it never ends worse (regression: a re-projected start did).
    assert math.isfinite(res.plan_time_s)
    (more,) = oracle.solve(
        [(episode, target)], generations=1, popsize=4, seed=3, cache=cache, log=None
    )
    assert more.key != res.key and more.feasible
    assert more.mean_peak <= res.mean_peak + 1e-12


def test_oracle_speed_plan_is_feasible_and_projected_exactly_onto_the_target_time():
    """The plan's time projection against closed forms: a flat plan projected onto T* cruises
    the traverse (front axle at the first bump's start to the rear axle past the last bump's
    end: 4 x 10 + 0.4 + 4.1 m on the paper's road) at exactly L / T*, whatever its knot
    speed; any plan keeps v(0) at the initial speed and v dv/dx within the planning limits."""
    from ridegym.rl import methods, oracle

    e = next(x for x in eps.paper_episodes() if x.name == "paper-25kmh-initial")
    layout = oracle._Layout(e.settings)
    length = 4 * 10.0 + 0.4 + methods.PAPER_WHEELBASE_M
    rng = np.random.default_rng(0)
    zs = np.vstack(
        [np.full(layout.dim, 0.3), np.full(layout.dim, 0.8), rng.random((3, layout.dim))]
    )
    for target in (5.5, 7.0, 9.0):
        v, planned = layout.project(zs, target)
        np.testing.assert_allclose(planned, target, atol=1e-5)
        for flat in v[:2]:
            on = (layout.grid >= 10.0 + 1e-9) & (layout.grid <= 10.0 + length - 1e-9)
            np.testing.assert_allclose(flat[on], length / target, rtol=1e-5)
        assert np.all(v[:, 0] == pytest.approx(25.0 / 3.6))
        a = np.diff(v**2, axis=1) / (2.0 * oracle.PLAN_DX_M)  # v dv/dx per grid cell
        lo, hi = methods.PLANNING_ACCEL_LIMITS
        assert a.min() >= lo - 1e-9 and a.max() <= hi + 1e-9


def test_oracle_fine_control_period_contains_every_coarse_profile_bit_for_bit():
    """ORACLE_VERSION 5 simulates at a 10 ms control period: a 0.1 s policy's open-loop profile,
    each command held ten 10 ms steps (resample_profile), drives the very same physics steps, so
    the episode summary is bit-identical and the oracle's set of profiles contains every 0.1 s
    policy's (it stays their lower bound). The period is a whole multiple of the physics step,
    and 0 keeps the episode's own."""
    from ridegym.rl import methods, oracle

    episode = eps.Episode(
        "short", {"initial_speed_kmh": 25.0, **SHORT_ROAD}, eps.HELD_OUT_SEED_BASE
    )
    assert oracle.control_period_of(episode.settings, 0.01) == pytest.approx(0.01)
    assert oracle.control_period_of(episode.settings, 0.0104) == pytest.approx(0.01)
    assert oracle.control_period_of(episode.settings, None) == pytest.approx(0.1)
    rng = np.random.default_rng(1)
    coarse = list(rng.uniform(-1.0, 1.0, 40))  # 4 s of 0.1 s commands, then cruise (0)
    fine = oracle.resample_profile(coarse, 0.1, 0.01)
    assert fine.size == 400 and np.all(fine[:10] == coarse[0])
    a, b = methods.rollout(
        methods.OpenLoopPolicy([coarse, fine]),
        [episode, episode],
        method="replay",
        settings_overrides=[{}, {"control_period_s": 0.01}],
    )
    assert a.finished and b.finished
    assert (a.traverse_time, a.mean_peak, a.peaks) == (b.traverse_time, b.mean_peak, b.peaks)
    with pytest.raises(ValueError, match=r"from_s=0\.1 s is not a whole multiple of to_s=0\.03 s"):
        oracle.resample_profile(coarse, 0.1, 0.03)


def test_oracle_refuses_a_road_too_dense_for_its_speed_plan_naming_the_keys():
    from ridegym.rl import oracle

    with pytest.raises(ValueError, match=r"bump_spacing_m=4\.3.*bump_width_m=0\.4"):
        oracle._Layout({"bump_spacing_m": 4.3, "bump_width_m": 0.4})


def test_oracle_refine_bounds_a_better_method_profile_at_its_own_time(tmp_path):
    """refine() takes a method's realised profile as a candidate start: when that profile is
    better than the plan solution at the same traverse time, the refined oracle is at least as
    good as it (the oracle bounds every compared method at its own time by construction)."""
    from ridegym.rl import methods, oracle
    from ridegym.rl.preview import PreviewController

    episode = eps.Episode(
        "short", {"initial_speed_kmh": 25.0, **SHORT_ROAD}, eps.HELD_OUT_SEED_BASE
    )
    (pv,) = methods.rollout(PreviewController(), [episode], method="preview", trace=True)
    assert pv.finished
    cache = tmp_path / "oracle.json"
    (plan,) = oracle.solve(
        [(episode, pv.traverse_time)],
        generations=1,
        popsize=2,
        seed=0,
        cache=cache,
        log=lambda *_: None,
    )
    assert plan.feasible
    (ref,) = oracle.refine(
        [plan],
        [episode],
        [[("preview", pv.trace["a"])]],
        generations=2,
        popsize=4,
        cache=cache,
        log=lambda *_: None,
    )
    assert ref.feasible and abs(ref.traverse_time - pv.traverse_time) <= ref.tolerance
    assert ref.mean_peak <= min(plan.mean_peak, pv.mean_peak) + 1e-9
    assert ref.refined_from in ("oracle", "preview")
    # Regression: the refined row's start is the start it refined from, both figures (the
    # traverse time used to stay the plan solution's).
    start = pv if ref.refined_from == "preview" else plan
    assert ref.start_mean_peak == pytest.approx(start.mean_peak, abs=1e-9)
    assert ref.start_traverse_time == pytest.approx(start.traverse_time, abs=1e-9)
    # Its profile replays to its own result (open loop, at the oracle's control period).
    (replay,) = methods.rollout(
        methods.OpenLoopPolicy([ref.accels]),
        [episode],
        method="r",
        settings_overrides=[ref.replay_overrides()],
    )
    assert replay.mean_peak == pytest.approx(ref.mean_peak, abs=1e-9)
    # Stored beside the plan solution: a second call reads it back.
    (again,) = oracle.refine(
        [plan],
        [episode],
        [[("preview", pv.trace["a"])]],
        generations=2,
        popsize=4,
        cache=cache,
        log=None,
    )
    assert again == ref


# --- compare -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """One untrained PPO zip (made once: creating models is the slow part of these tests)."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from ridegym.rl import methods

    env_id = methods.default_env_id()
    model = PPO(
        "MlpPolicy", gym.make(env_id, **SHORT_ROAD), n_steps=16, batch_size=16, seed=0, device="cpu"
    )
    path = tmp_path_factory.mktemp("model") / "model.zip"
    model.save(path)
    return path, env_id


def _tiny_run(run_dir, zip_path, env_id, seed):
    """A run laid out as ridegym-rl train does (model, meta, one checkpoint in index.csv)."""
    import json
    import shutil

    (run_dir / "checkpoints").mkdir(parents=True)
    shutil.copy(zip_path, run_dir / "model.zip")
    shutil.copy(zip_path, run_dir / "checkpoints" / "step_16.zip")
    (run_dir / "checkpoints" / "index.csv").write_text(
        "env_steps,wall_s,path\n16,0.5,checkpoints/step_16.zip\n"
    )
    (run_dir / "meta.json").write_text(
        json.dumps({"env_id": env_id, "env_version": env_id[-2:], "algo": "ppo", "seed": seed})
    )


def _tiny_episodes():
    return [
        eps.Episode(
            "short-25",
            {"initial_speed_kmh": 25.0, **SHORT_ROAD},
            eps.HELD_OUT_SEED_BASE,
            {"set": "paper"},
        ),
        eps.Episode(
            "short-35",
            {"initial_speed_kmh": 35.0, "bump_height_m": 0.08, **SHORT_ROAD},
            eps.HELD_OUT_SEED_BASE + 1,
            {"set": "random"},
        ),
    ]


def test_compare_is_deterministic_for_a_seed(tmp_path, tiny_model):
    from ridegym.rl import compare

    zip_path, env_id = tiny_model
    for s in (0, 1):
        _tiny_run(tmp_path / "runs" / f"ppo-seed{s}", zip_path, env_id, s)
    runs = compare.find_runs([tmp_path / "runs"])
    assert list(runs) == ["ppo"] and len(runs["ppo"]) == 2
    docs = []
    for k in (1, 2):
        out = tmp_path / f"out{k}"
        # Plots once (they are slow to draw, and not part of the determinism claim).
        docs.append(
            compare.compare(
                _tiny_episodes(),
                runs=runs,
                out=out,
                seed=3,
                env_id=env_id,
                oracle="off",
                curve_ratios=(0.8, 1.0, 1.25),
                plots=k == 1,
                log=lambda *_: None,
            )
        )
    a = (tmp_path / "out1" / "comparison.json").read_bytes()
    assert a == (tmp_path / "out2" / "comparison.json").read_bytes()
    assert (tmp_path / "out1" / "comparison.md").read_text() == (
        tmp_path / "out2" / "comparison.md"
    ).read_text()
    doc = docs[0]
    assert set(doc["methods"]) == {"constant", "pid", "lqr", "preview"}
    # Method A at its own speed lies on its own curve: reduction 0 (to round-off).
    for r in doc["methods"]["constant"]["episodes"]:
        assert r["matched_time_reduction"] == pytest.approx(0.0, abs=1e-12)
    agg = doc["learned"]["ppo"]["aggregate"]["all"]
    assert agg["n_runs"] == 2 and agg["episodes_x_seeds"] == 4
    assert len(doc["learning_curves"]["ppo"][0]) == 1
    for name in ("pareto.png", "speed_profile.png", "peaks_per_bump.png", "learning_curves.png"):
        assert (tmp_path / "out1" / name).stat().st_size > 1000


def test_compare_refuses_a_model_trained_for_another_env_version(tmp_path, tiny_model):
    from ridegym.rl import compare, methods

    zip_path, _ = tiny_model
    _tiny_run(tmp_path / "runs" / "ppo-seed0", zip_path, methods.V0_ENV_ID, 0)
    runs = compare.find_runs([tmp_path / "runs"])
    with pytest.raises(
        methods.EnvVersionMismatch, match=r"trained for 'ridegym/SpeedBumps-v0'.*SpeedBumps-v9"
    ):
        compare.compare(
            _tiny_episodes(),
            runs=runs,
            out=tmp_path / "out",
            env_id="ridegym/SpeedBumps-v9",
            oracle="off",
            log=None,
        )
    assert not (tmp_path / "out" / "comparison.json").exists()


def test_oracle_targets_include_each_methods_own_time_on_the_paper_episodes() -> None:
    from ridegym.rl.compare import ORACLE_TARGET_SPACING_S, _merge_targets, _method_times
    from ridegym.rl.episodes import paper_episodes
    from ridegym.rl.methods import EpisodeResult

    eps = paper_episodes()[:1]
    name = eps[0].name

    def res(method: str, t: float) -> EpisodeResult:
        return EpisodeResult(
            episode=name,
            method=method,
            finished=True,
            mean_peak=10.0,
            traverse_time=t,
            peaks=[],
            mean_displacement_peak=0.0,
            wk_rms=0.0,
            vdv=0.0,
            episode_time=t,
            final_speed=5.0,
            env_id="x",
            settings={},
        )

    results = {"constant": [res("constant", 6.5)], "preview": [res("preview", 10.3)]}
    learned = {"cmaes": [[res("cmaes", 7.0)], [res("cmaes", 7.75)], [res("cmaes", 7.2)]]}
    times = _method_times(eps, results, learned)
    # The preview's own time, and the learned method's fastest and slowest seed; not the
    # constant-speed point (method A, the curve itself).
    assert sorted(times[name]) == [7.0, 7.75, 10.3]
    merged = _merge_targets([6.5, 7.8, 9.1], times[name])
    # 7.75 lies within the spacing of 7.8 (already solved); the others are new.
    assert ORACLE_TARGET_SPACING_S < 0.2
    assert merged == [6.5, 7.8, 9.1, 7.0, 10.3]


def test_oracle_cache_made_before_the_road_settings_keys_still_matches() -> None:
    """Regression: the settings gained road keys (road, obstacles, road_toml, road_seed,
    road_length_m) after the 2026-12-18 oracle cache was written; the cached solutions then
    matched no episode (their stored settings lack those keys) and their cache keys changed,
    so compare silently lost the oracle and every solve was redone. At their defaults the new
    keys reproduce the old episodes: the stored settings still match and the key is the one
    under which that report stored its paper-25 solution (g 100, popsize 16, sigma0 0.05,
    time penalty 6)."""
    from ridegym._settings import resolve
    from ridegym.rl import oracle

    e = next(x for x in eps.paper_episodes() if x.name == "paper-25kmh-initial")
    now = resolve(dict(e.settings))
    before = {k: v for k, v in now.items() if k not in oracle._KEYS_ADDED_SINCE_V3}
    assert before != now and oracle.same_settings(before, now)
    assert not oracle.same_settings({**before, "bump_height_m": 0.07}, now)
    key = oracle.cache_key(e, 6.547000000001042, 100, 16, 0, 0.05, 0.05, 6.0, version=3)
    assert key == "33506e8ff6a8021f"
    # A road that is not the default one is part of the key.
    other = e.with_settings(
        obstacles=[{"type": "pothole", "centre_x_m": 5.0, "depth_m": 0.05, "length_m": 0.5}]
    )
    assert oracle.cache_key(other, 6.547000000001042, 100, 16, 0, 0.05, 0.05, 6.0, version=3) != key
