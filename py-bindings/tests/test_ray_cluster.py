"""ridegym.ray.sweep on a real two-node Ray cluster (``ray_cluster.two_node_cluster``: a head
and a second node started with ``ray start`` as separate processes). The sweep equals the
local ``simulate_batch`` bit for bit and uses both nodes; then the second node's raylet is
killed during a sweep (as soon as the first chunk arrives, no sleeps) and the sweep still
returns every result exactly once, equal to the local run. The robust study
(``ridegym.robust.run``) with its simulations as Ray tasks equals ``ridegym optimize --robust
FILE --json`` bit for bit (before the node is killed: tests run in file order).
"""

import json
import os
import signal
import socket
import time

import pytest

ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'ridegym[ray]')")

from ray_cluster import SEEN, descendants  # noqa: E402
from test_batch import run_cli  # noqa: E402

import ridegym  # noqa: E402
import ridegym.robust  # noqa: E402
from ridegym import ray as ridegym_ray  # noqa: E402

# Episodes of ~0.1 s each on one core: chunks of 2 keep each task long enough that the
# second node is running one when it is killed, and the whole module short.
ITEMS = [
    dict(n_bumps=3, first_bump_x_m=3.0, run_out_m=1.0, initial_speed_kmh=15.0 + k)
    for k in range(24)
]
CHUNK = 2


@pytest.fixture(scope="module")
def local():
    return ridegym.simulate_batch(ITEMS, "lqr", threads=1, seed=3)


def _bits(b):
    arrays = (b.scalars, b.bump_accel_peaks_m_per_s2, b.bump_displacement_peaks_m, b.seed)
    return [a.tobytes() for a in arrays] + [b.policy, [e is None for e in b.errors]]


def test_bad_item_is_refused_before_ray_starts():
    assert not ray.is_initialized()
    items = [*ITEMS[:2], dict(ITEMS[2], bump_width_m=99.0)]
    with pytest.raises(ridegym.InvalidSettingError, match=r"settings\[2\].*bump_width_m.*99"):
        ridegym_ray.sweep(items)
    assert not ray.is_initialized()


def test_address_nothing_listens_on_fails_within_seconds():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # The port was free and nothing listens on it now.
    t0 = time.monotonic()
    with pytest.raises(ridegym.RideGymError, match="cannot reach a Ray cluster"):
        ridegym_ray.sweep(ITEMS[:1], address=f"127.0.0.1:{port}", connect_timeout_s=2.0)
    assert time.monotonic() - t0 < 10.0
    assert not ray.is_initialized()


def test_sweep_on_two_nodes_equals_local_batch(cluster, local):
    _, _, head, worker = cluster
    nodes = []
    out = ridegym_ray.sweep(
        ITEMS, "lqr", chunk=CHUNK, seed=3, progress=False, on_chunk=lambda c: nodes.append(c)
    )
    assert _bits(out) == _bits(local)
    assert sorted(c.start for c in nodes) == list(range(0, len(ITEMS), CHUNK))
    assert {c.node_id for c in nodes} == {head, worker}


# A small robust study (11 designs x 3 scenarios, 2 held out, a 2-point front: 71 simulations
# of a one-bump road at the cheap 5 ms step, about a second on one core; run three times).
ROBUST_TOML = """
statistic = "quantile"
quantile = 0.9
z_limit_rel = 0.95
[design]
samples = 11
nlpql_starts = 2
[scenarios]
count = 3
[holdout]
count = 2
[pareto]
points = 2
[bootstrap]
resamples = 100
[simulation]
physics_step_s = 0.005
road = "{road}"
"""
ONE_BUMP = (
    "[series]\ncount = 1\nheight_m = 0.06\nwidth_m = 0.4\nspacing_m = 10.0\nfirst_bump_x_m = 5.0\n"
)


def _deterministic(result):
    """A robust result without its timings and pool size (the only fields that may differ), as
    JSON text: the shortest round-trip form of every float, so equal text is equal bits."""
    kept = {k: v for k, v in result.items() if k not in ("wall_time_s", "threads")}
    return json.dumps(kept, sort_keys=True)


@pytest.fixture(scope="module")
def robust_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("robust")
    (d / "road.toml").write_text(ONE_BUMP)
    path = d / "robust.toml"
    path.write_text(ROBUST_TOML.format(road=d / "road.toml"))
    return path


def test_robust_study_on_two_nodes_equals_the_cli_bit_for_bit(cluster, robust_file):
    want = run_cli("optimize", "--robust", str(robust_file), "--json", "--quiet")
    assert want["simulations"] == ridegym.robust.check(robust_file) == 71
    # In-process (rayon) and as Ray tasks of 8 simulations on the two nodes.
    local = ridegym.robust.run(robust_file, use_ray=False, threads=1)
    assert _deterministic(local) == _deterministic(want)
    chunks = []
    real = ridegym_ray.run_chunks

    def spy(*args, **kwargs):
        kwargs["on_chunk"] = chunks.append
        return real(*args, **kwargs)

    ridegym_ray.run_chunks = spy
    try:
        on_ray = ridegym.robust.run(robust_file, chunk=8, progress=False)
    finally:
        ridegym_ray.run_chunks = real
    assert _deterministic(on_ray) == _deterministic(want)
    _, _, head, worker = cluster
    assert {c.node_id for c in chunks} == {head, worker}
    assert sum(c.count for c in chunks) == 71


def test_robust_bad_key_is_refused_naming_it_before_anything_runs(robust_file):
    bad = robust_file.read_text().replace("samples = 11", "samples = 5")
    with pytest.raises(ridegym.InvalidSettingError, match=r"design.samples.*5.*11..=10000"):
        ridegym.robust.run(text=bad, use_ray=True, address="127.0.0.1:1")


def test_killed_node_mid_sweep_every_result_exactly_once(cluster, local):
    _, worker_proc, head, worker = cluster
    assert ray.get_runtime_context().get_node_id() == head, "the driver must not be on the victim"
    raylets = [pid for pid, name in descendants(worker_proc.pid) if name == "raylet"]
    assert len(raylets) == 1
    seen = []

    def on_chunk(c):
        seen.append(c)
        if len(seen) == 1:
            SEEN.update(pid for pid, _ in descendants(worker_proc.pid))
            os.kill(raylets[0], signal.SIGKILL)

    out = ridegym_ray.sweep(ITEMS, "lqr", chunk=CHUNK, seed=3, progress=False, on_chunk=on_chunk)
    assert _bits(out) == _bits(local)
    assert sorted(c.start for c in seen) == list(range(0, len(ITEMS), CHUNK))
    assert all(c.node_id for c in seen), "no chunk failed for good"
    assert not next(n for n in ray.nodes() if n["NodeID"] == worker)["Alive"]
