#!/usr/bin/env python3
"""ridegym's 25 km/h paper run against a simplified 14-DOF MuJoCo vehicle over the same bumps,
in one run (issue 13's reference point: "about 6x faster than that MuJoCo vehicle with RK4, and
faster than it with implicitfast").

    python benchmarks/python/bench_mujoco.py [--repeats 5] [--json out.json]

Needs the `mujoco` package (`pip install mujoco`; it is not a ridegym dependency).

The MuJoCo model is the usual quick vehicle a MuJoCo user would write, not a validated one: a
free-floating chassis (the paper vehicle's mass, inertia and CG height), four hubs on vertical
slide joints (linear spring and damper of the paper's order), four cylinder wheels on hinges
(14 DOF, no kinematic loops), velocity servos on the wheels holding 25 km/h, and the paper's
five 60 mm x 400 mm circular-arc bumps as cylinders sunk into the ground plane. MuJoCo's soft
contacts stand in for the tyre. ridegym's run is the whole semi-recursive model (16 DOF
independent, 22 coordinates, 6 loop constraints, the tyre model) of `ridegym.simulate` at
25 km/h, 1 ms steps. Both are timed per simulated second, stepping only (no model build or
process start), as the median of `--repeats` interleaved rounds; the ratios come from the same
round set.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "py-bindings" / "python"))

import ridegym  # noqa: E402

try:
    import mujoco
except ImportError:  # pragma: no cover - the message is the point
    sys.exit("bench_mujoco needs the mujoco package: pip install mujoco")

#: The paper's road (env-core/data/paper-road.toml): five arcs 60 mm high, 400 mm long, 10 m
#: apart, the first at 15 m.
BUMP_HEIGHT_M = 0.060
BUMP_WIDTH_M = 0.400
BUMP_X_M = [15.0 + 10.0 * k for k in range(5)]
SPEED_M_PER_S = 25.0 / 3.6
WHEEL_RADIUS_M = 0.3495
#: ridegym's 25 km/h run lasts this long (s): the MuJoCo run is timed over the same span.
DEFAULT_SPAN_S = 10.97


def arc_radius(height: float, width: float) -> float:
    """Radius of a circular arc of chord `width` and rise `height` (m)."""
    return (width * width / 4.0 + height * height) / (2.0 * height)


def vehicle_xml(integrator: str) -> str:
    """The MJCF of the simplified vehicle on the paper's road, 1 ms steps."""
    r_arc = arc_radius(BUMP_HEIGHT_M, BUMP_WIDTH_M)
    bumps = "\n".join(
        f'<geom type="cylinder" size="{r_arc:.6f} 2.0" pos="{x} 0 {BUMP_HEIGHT_M - r_arc:.6f}" '
        f'euler="90 0 0"/>'
        for x in BUMP_X_M
    )
    # Corners: (name, x from the CG, y, wheel mass, spring N/m, damper N s/m). Spring rates give
    # ~1.3 Hz heave, dampers are Table 5's initial ones.
    corners = [
        ("fl", 1.767, 0.85, 23.0, 60e3, 4400.0),
        ("fr", 1.767, -0.85, 23.0, 60e3, 4400.0),
        ("rl", -2.333, 0.825, 25.0, 70e3, 7400.0),
        ("rr", -2.333, -0.825, 25.0, 70e3, 7400.0),
    ]
    cg_z = 1.2
    hub_z = WHEEL_RADIUS_M - cg_z  # wheel centre relative to the CG at the design position
    hubs = []
    for name, x, y, m, k, c in corners:
        # springref set so the static load (about a quarter of the weight) sits at design height
        load = 2519.0 * 9.81 * (2.333 if x > 0 else 1.767) / 4.1 / 2.0
        hubs.append(
            f"""
      <body name="hub_{name}" pos="{x} {y} {hub_z}">
        <joint name="susp_{name}" type="slide" axis="0 0 1" stiffness="{k}"
               springref="{load / k:.6f}" damping="{c}" range="-0.2 0.2" limited="true"/>
        <inertial pos="0 0 0" mass="20" diaginertia="0.5 0.5 0.5"/>
        <body name="wheel_{name}">
          <joint name="spin_{name}" type="hinge" axis="0 1 0" damping="1"/>
          <geom type="cylinder" size="{WHEEL_RADIUS_M} 0.1" euler="90 0 0" mass="{m}"
                friction="0.9 0.005 0.0001"/>
        </body>
      </body>"""
        )
    actuators = "\n".join(
        f'<velocity joint="spin_{n}" kv="800" ctrlrange="-100 100"/>' for n, *_ in corners
    )
    return f"""
<mujoco model="ridegym-reference-vehicle">
  <option timestep="0.001" integrator="{integrator}"/>
  <default><geom solref="0.005 1" condim="3"/></default>
  <worldbody>
    <geom type="plane" size="200 5 0.1"/>
    {bumps}
    <body name="chassis" pos="0 0 {cg_z}">
      <freejoint/>
      <inertial pos="0 0 0" mass="2327" diaginertia="900 8300 8800"/>
      {"".join(hubs)}
    </body>
  </worldbody>
  <actuator>{actuators}</actuator>
</mujoco>"""


def mujoco_run(integrator: str, span_s: float) -> tuple[float, str]:
    """(wall s of stepping `span_s` simulated seconds, a note) of one MuJoCo run."""
    model = mujoco.MjModel.from_xml_string(vehicle_xml(integrator))
    data = mujoco.MjData(model)
    # Settle at rest, then launch at 25 km/h with the wheels rolling (not timed).
    for _ in range(1500):
        mujoco.mj_step(model, data)
    data.qvel[0] = SPEED_M_PER_S
    spin = SPEED_M_PER_S / WHEEL_RADIUS_M
    for n in ("fl", "fr", "rl", "rr"):
        data.joint(f"spin_{n}").qvel[0] = spin
    data.ctrl[:] = spin
    steps = round(span_s / model.opt.timestep)
    x0 = float(data.qpos[0])
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, nstep=steps)  # the loop in C: no Python cost per step
    wall = time.perf_counter() - t0
    travelled = float(data.qpos[0]) - x0
    # The run must be the same manoeuvre: it drives over all five bumps.
    assert float(data.qpos[0]) > BUMP_X_M[-1], "the MuJoCo vehicle did not cross the last bump"
    return wall, f"{travelled:.1f} m in {steps} steps"


def ridegym_run(integrator: str) -> tuple[float, float, str]:
    """(wall s, simulated s, a note) of ridegym's 25 km/h paper episode."""
    t0 = time.perf_counter()
    s = ridegym.simulate({"initial_speed_kmh": 25.0, "integrator": integrator})
    wall = time.perf_counter() - t0
    note = (
        f"mean bump peak {s['mean_bump_accel_peak_m_per_s2']:.3f} m/s^2, "
        f"traverse {s['traverse_time_s']:.2f} s"
    )
    return wall, float(s["episode_time_s"]), note


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", type=pathlib.Path, default=None)
    a = p.parse_args()
    if a.repeats < 1:
        sys.exit(f"--repeats must be at least 1, got {a.repeats}")
    _, span_s, _ = ridegym_run("heun")  # warm-up; the MuJoCo runs cover the same span
    per_sim_s: dict[str, list[float]] = {}
    notes: dict[str, str] = {}
    for _ in range(a.repeats):  # interleaved rounds: a load change hits every case alike
        for integrator in ("heun", "rk4"):
            wall, sim_s, notes[f"ridegym {integrator}"] = ridegym_run(integrator)
            per_sim_s.setdefault(f"ridegym {integrator}", []).append(wall / sim_s)
        for integrator in ("RK4", "implicitfast"):
            wall, notes[f"mujoco {integrator}"] = mujoco_run(integrator, span_s)
            per_sim_s.setdefault(f"mujoco {integrator}", []).append(wall / span_s)
    med = {k: statistics.median(v) for k, v in per_sim_s.items()}
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    print(
        f"median of {a.repeats} interleaved rounds over {span_s:.2f} simulated s, "
        f"load average {load}, mujoco {mujoco.__version__}"
    )
    print("| run | wall s per simulated s | real-time factor | time / ridegym heun | note |")
    print("|---|---|---|---|---|")
    base = med["ridegym heun"]
    for k, v in med.items():
        print(f"| {k} | {v:.4f} | {1.0 / v:.0f}x | {v / base:.2f} | {notes[k]} |")
    if a.json:
        out = {"span_s": span_s, "median_wall_per_simulated_s": med, "rounds": per_sim_s}
        a.json.write_text(json.dumps(out | {"notes": notes}, indent=2) + "\n")


if __name__ == "__main__":
    main()
