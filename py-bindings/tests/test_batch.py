"""Tests of ridegym.simulate and ridegym.simulate_batch (ridegym.batch): bit for bit the
CLI's ``ridegym simulate --json`` and ``ridegym evaluate --json``, independent of the thread
count, and the batch's error semantics (bad settings raise before anything runs, naming the
item; failures while running stay in their slot)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ridegym
from ridegym.batch import SCALAR_FIELDS

ROOT = Path(__file__).resolve().parents[2]

# Cheap episodes: one or two bumps close to the start, the 5 ms physics step (stable for the
# default suspension; the env's documented cheap setting).
CHEAP = dict(
    n_bumps=2,
    first_bump_x_m=3.0,
    bump_spacing_m=3.0,
    run_out_m=1.0,
    physics_step_s=0.005,
    control_period_s=0.02,
)


def cli() -> list[str] | None:
    """The `ridegym` binary: $RIDEGYM_BIN, else target/release under $CARGO_TARGET_DIR or the
    repository (scripts/test-python.sh builds it)."""
    if os.environ.get("RIDEGYM_BIN"):
        return [os.environ["RIDEGYM_BIN"]]
    roots = [Path(os.environ["CARGO_TARGET_DIR"])] if os.environ.get("CARGO_TARGET_DIR") else []
    for root in [*roots, ROOT / "target"]:
        exe = root / "release" / "ridegym"
        if exe.exists():
            return [str(exe)]
    return None


def run_cli(*args: str) -> object:
    exe = cli()
    if exe is None:
        pytest.skip("no ridegym binary (cargo build --release --bin ridegym, or set RIDEGYM_BIN)")
    out = subprocess.run([*exe, *args], check=True, capture_output=True, text=True, timeout=300)
    return json.loads(out.stdout)


def test_simulate_equals_cli_simulate_json_bit_for_bit():
    # Every field, parsed from both JSON texts: serde_json writes the shortest round-trip form
    # and Python parses it exactly, so equal floats mean equal bits.
    want = run_cli(
        "simulate",
        "--json",
        "--speed-kmh",
        "45",
        "--cr",
        "5800",
        "--policy",
        "lqr",
        "--set",
        "n_bumps=2",
        "--set",
        "bump_height_m=0.05",
        "--integrator",
        "heun",
    )
    got = ridegym.simulate(
        {
            "initial_speed_kmh": 45.0,
            "c_r": 5800.0,
            "n_bumps": 2,
            "bump_height_m": 0.05,
            "integrator": "heun",
        },
        policy="lqr",
    )
    assert got == want
    assert got["completed"] and len(got["bump_accel_peaks_m_per_s2"]) == 2


def test_methods_equal_cli_evaluate_json_bit_for_bit():
    # RK4 here (the CLI's default is Heun; the simulate test above uses Heun): both integrators
    # go through the same runner.
    args = ("evaluate", "--json", "--speeds-kmh", "25", "--integrator", "rk4")
    table = run_cli(*args)["tables"][0]["runs"]
    batch = ridegym.simulate_batch(
        [{"initial_speed_kmh": 25.0, "integrator": "rk4"}] * 4,
        policy=["A", "B", "C", "D"],
        seed=[0] * 4,
        threads=2,
    )
    batch.raise_errors()
    for k, run in enumerate(table):
        s = batch.summary(k)
        assert s["policy"] == run["method"]
        assert s["bump_accel_peaks_m_per_s2"] == run["peaks_m_per_s2"]
        assert s["mean_bump_accel_peak_m_per_s2"] == run["mean_peak_m_per_s2"]
        assert s["mean_bump_displacement_peak_m"] == run["mean_displacement_peak_m"]
        assert s["traverse_time_s"] == run["traverse_time_s"]
        # The protocol reports km/h: the same product in Python's IEEE doubles.
        assert s["final_speed_m_per_s"] * 3.6 == run["final_speed_kmh"]
        assert s["min_speed_m_per_s"] * 3.6 == run["min_speed_kmh"]
    # The four methods are four different runs.
    assert len(set(batch.column("mean_bump_accel_peak_m_per_s2").tolist())) == 4


def _items():
    # Randomised initial speed, so each seed is another episode.
    return [dict(CHEAP, initial_speed_range_kmh=[15.0, 45.0]) for _ in range(6)]


def _bits(b):
    return [
        a.tobytes() for a in (b.scalars, b.bump_accel_peaks_m_per_s2, b.bump_displacement_peaks_m)
    ] + [b.n_bumps.tobytes(), b.seed.tobytes(), b.completed.tobytes()]


def test_batch_is_bit_identical_whatever_the_thread_count():
    policies = ["constant", "pid", "lqr"] * 2
    one = ridegym.simulate_batch(_items(), policies, threads=1, seed=7)
    two = ridegym.simulate_batch(_items(), policies, threads=2, seed=7)
    every = ridegym.simulate_batch(_items(), policies, threads=0, seed=7)
    assert _bits(one) == _bits(two) == _bits(every)
    assert one.seed.tolist() == list(range(7, 13))
    assert len(set(one.column("initial_speed_kmh").tolist())) == 6
    # Row k is the single episode of item k.
    for k in (0, 4):
        assert one.summary(k) == ridegym.simulate(_items()[k], policies[k], seed=7 + k)


def test_bad_settings_in_item_k_raise_before_running_naming_index_key_and_value():
    items = _items()
    items[3] = dict(items[3], c_f=-5.0)
    with pytest.raises(ridegym.InvalidSettingError, match=r"settings\[3\].*`c_f`.*-5"):
        ridegym.simulate_batch(items)
    items[3] = dict(CHEAP, bump_height_m=float("nan"))
    with pytest.raises(ridegym.InvalidSettingError, match=r"settings\[3\].*bump_height_m.*nan"):
        ridegym.simulate_batch(items)
    items[3] = dict(CHEAP, k_f=4000.0)
    with pytest.raises(ridegym.InvalidSettingError, match=r"settings\[3\].*`k_f`.*policy \"C\""):
        ridegym.simulate_batch(items, policy="C")
    with pytest.raises(ridegym.InvalidSettingError, match=r"policy.*mpc"):
        ridegym.simulate_batch(_items(), policy="mpc")
    with pytest.raises(ridegym.InvalidSettingError, match="env_version"):
        ridegym.simulate({"env_version": "v1"})


def test_failure_while_running_stays_in_its_slot_and_the_rest_is_kept():
    # c_f = 50000 at a 10 ms step passes the range checks but not the RK4 stability check at
    # the env's build: the only way to learn it is to build that item's vehicle.
    stiff = dict(CHEAP, c_f=50000.0, physics_step_s=0.01)
    items = [CHEAP, stiff, dict(CHEAP, initial_speed_kmh=40.0)]
    b = ridegym.simulate_batch(items, seed=[0, 0, 0], threads=2)
    assert b.ok.tolist() == [True, False, True]
    err = b.errors[1]
    assert isinstance(err, ridegym.InvalidSettingError)
    assert "item 1" in str(err) and "physics_step_s" in str(err)
    assert np.isnan(b.scalars[1]).all() and b.n_bumps[1] == 0
    assert b.summary(0) == ridegym.simulate(CHEAP)
    assert b.summary(2) == ridegym.simulate(items[2])
    with pytest.raises(ridegym.InvalidSettingError, match="item 1"):
        b.raise_errors()


def test_columns_follow_scalar_fields():
    b = ridegym.simulate_batch([CHEAP])
    s = b.summary(0)
    assert s["completed"]
    for f in SCALAR_FIELDS:
        assert b.column(f)[0] == s[f], f  # type: ignore[literal-required]
    assert b.bump_accel_peaks_m_per_s2.shape == (1, 2)
    with pytest.raises(KeyError):
        b.column("nope")


def test_default_import_path_never_imports_ray():
    # The ray extra is optional: `import ridegym` and a local batch must work without it.
    code = (
        "import sys, ridegym; ridegym.simulate_batch([dict(n_bumps=1)], threads=1);"
        " assert not any(m == 'ray' or m.startswith('ray.') for m in sys.modules), 'ray imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
