"""ridegym.ray on a Ray that ridegym starts itself (``address=None``, nothing initialised): its
workers run at niceness 0, not Ray's default 15 (regression: on a shared machine, a local sweep
or RLlib run got a fraction of the CPU the in-process path gets), and a local sweep still
equals ``simulate_batch`` bit for bit. In a subprocess: the cluster tests' ``ray.init`` must not
see this one.
"""

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("ray", reason="ray is not installed (pip install 'ridegym[ray]')")

SCRIPT = """
import json, os
import ray
import ridegym
from ridegym import ray as rg_ray

items = [dict(n_bumps=2, first_bump_x_m=3.0, run_out_m=1.0, initial_speed_kmh=20.0 + k)
         for k in range(4)]
started = rg_ray.connect(None, num_cpus=1)
niceness = ray.get(ray.remote(lambda: os.nice(0)).remote())
swept = rg_ray.sweep(items, "pid", chunk=2, progress=False)
local = ridegym.simulate_batch(items, "pid", threads=1)
same = swept.scalars.tobytes() == local.scalars.tobytes()
again = rg_ray.connect(None)
ray.shutdown()
print(json.dumps({"started": started, "niceness": niceness, "same": same, "again": again}))
"""


def test_local_ray_workers_run_at_niceness_zero_not_rays_fifteen():
    env = {k: v for k, v in os.environ.items() if k != "RAY_worker_niceness"}
    env["RAY_AUTH_MODE"] = "disabled"
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
        check=True,
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {"started": True, "niceness": 0, "same": True, "again": False}
