"""``ridegym-rl damping``: learned damping policies against the tuned semi-active baselines on
held-out ISO roads (issue 11)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

import ridegym
from ridegym.rl.__main__ import main
from ridegym.rl.damping import baselines_of_record, evaluate_policy, interface_settings
from ridegym.rl.policy import load

RECORD = Path(__file__).resolve().parents[2] / "baselines/control/tuning/semi_active.json"


def test_the_python_path_reproduces_the_rust_tuning_records_held_out_figure() -> None:
    """The tuned passive row of `semi_active_tune`'s record (Rust: SemiActiveEnv and
    run_damping_episode) equals the same dampers driven through gymnasium and
    DampingBaseline.predict on the same held-out roads: same episodes, bit for bit up to the
    mean's summation order."""
    record = json.loads(RECORD.read_text())
    rows, seeds, settings = baselines_of_record(record)
    name, law, params = next(r for r in rows if r[0] == "passive (tuned)")
    stored = next(
        row["held_out"]
        for res in record["results"]
        if res["road"] == "iso8608:C, 45 km/h" and res["lag_time_constant_s"] == 0.015
        for row in res["rows"]
        if row["controller"] == name
    )
    got = evaluate_policy(lambda: ridegym.DampingBaseline(law, params, **settings), seeds, settings)
    assert got == pytest.approx(stored, rel=1e-12)


def test_damping_table_lists_baselines_and_learned_seeds(tmp_path: Path, capsys) -> None:
    record = {
        "results": [
            {
                "road": "iso8608:C, 45 km/h",
                "lag_time_constant_s": 0.015,
                "held_out_seeds": [100],
                "settings": {"road_length_m": 15.0},
                "rows": [
                    {
                        "controller": "passive (tuned)",
                        "spec": {"law": "passive", "c_f": 1500.0, "c_r": 1500.0},
                        "held_out": 0.0,
                    },
                    {
                        "controller": "skyhook",
                        "spec": {"law": "skyhook", "c_sky_f": 500.0, "c_sky_r": 500.0},
                        "held_out": 0.0,
                    },
                ],
            }
        ]
    }
    tuning = tmp_path / "tuning.json"
    tuning.write_text(json.dumps(record))
    runs = tmp_path / "runs"
    for seed in (0, 1):
        assert (
            main(
                [
                    "train",
                    "--algo",
                    "sac",
                    "--env-id",
                    "ridegym/SemiActive-v0",
                    "--seed",
                    str(seed),
                    "--steps",
                    "64",
                    "--out",
                    str(runs),
                    "--no-progress",
                    "--set",
                    "road_length_m=15",
                    "--hp",
                    "n_envs=2",
                    "--hp",
                    "learning_starts=32",
                    "--hp",
                    "batch_size=32",
                ]
            )
            == 0
        )
    out = tmp_path / "table.json"
    capsys.readouterr()
    assert main(["damping", "--tuning", str(tuning), "--runs", str(runs), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    table = json.loads(out.read_text())
    names = [r["method"] for r in table["rows"]]
    assert names == ["passive (tuned)", "skyhook", "sac (2 seeds)"]
    sac = table["rows"][2]
    assert len(sac["per_seed"]) == 2 and sac["interval"][0] <= sac["wk_rms"] <= sac["interval"][1]
    assert table["best_classical"] == "skyhook" and "| sac (2 seeds) |" in printed
    assert all(r["wk_rms"] > 0 for r in table["rows"])


def test_interface_settings_keep_what_defines_actions_and_observations_only() -> None:
    meta = {
        "settings": {
            "damper_action": "axle",
            "damper_command_map": "log",
            "preview_points": 3,
            "road_length_m": 200.0,
            "comfort_scale_m_per_s2": 0.1,
        }
    }
    assert interface_settings(meta) == {
        "damper_action": "axle",
        "damper_command_map": "log",
        "preview_points": 3,
    }
    assert interface_settings({}) == {}


def test_a_run_is_judged_under_its_own_command_map_and_action_layout(tmp_path: Path) -> None:
    """Regression: the table drove every learned policy under the record's settings (the
    linear map, per corner), so a policy trained per axle under the log map was judged on
    dampers it never commanded (or failed on its 2-component action)."""
    record = {
        "results": [
            {
                "road": "iso8608:C, 45 km/h",
                "lag_time_constant_s": 0.015,
                "held_out_seeds": [100],
                "settings": {"road_length_m": 15.0},
                "rows": [],
            }
        ]
    }
    tuning = tmp_path / "tuning.json"
    tuning.write_text(json.dumps(record))
    runs = tmp_path / "runs"
    own = ["--set", "damper_action=axle", "--set", "damper_command_map=log"]
    args = ["train", "--algo", "ppo", "--env-id", "ridegym/SemiActive-v0", "--steps", "64"]
    args += ["--out", str(runs), "--no-progress", "--set", "road_length_m=15", *own]
    assert main([*args, "--hp", "n_envs=2", "--hp", "n_steps=32", "--hp", "batch_size=32"]) == 0
    out = tmp_path / "table.json"
    assert main(["damping", "--tuning", str(tuning), "--runs", str(runs), "--out", str(out)]) == 0
    (got,) = json.loads(out.read_text())["rows"][0]["per_seed"]
    policy = load(runs / "ppo-seed0", "ridegym/SemiActive-v0")
    settings = {"road_length_m": 15.0, "damper_action": "axle"}
    log = evaluate_policy(lambda: policy, [100], {**settings, "damper_command_map": "log"})
    linear = evaluate_policy(lambda: policy, [100], {**settings, "damper_command_map": "linear"})
    assert got == log and log != linear
