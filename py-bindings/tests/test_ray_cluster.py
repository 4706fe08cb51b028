"""ridegym.ray.sweep on a real two-node Ray cluster (``ray_cluster.two_node_cluster``: a head
and a second node started with ``ray start`` as separate processes). The sweep equals the
local ``simulate_batch`` bit for bit and uses both nodes; then the second node's raylet is
killed during a sweep (as soon as the first chunk arrives, no sleeps) and the sweep still
returns every result exactly once, equal to the local run.
"""

import os
import signal
import socket
import time

import pytest

ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'ridegym[ray]')")

from ray_cluster import SEEN, descendants, two_node_cluster  # noqa: E402

import ridegym  # noqa: E402
from ridegym import ray as ridegym_ray  # noqa: E402

# Episodes of ~0.1 s each on one core: chunks of 2 keep each task long enough that the
# second node is running one when it is killed, and the whole module short.
ITEMS = [
    dict(n_bumps=3, first_bump_x_m=3.0, run_out_m=1.0, initial_speed_kmh=15.0 + k)
    for k in range(24)
]
CHUNK = 2


@pytest.fixture(scope="module")
def cluster():
    """(head Popen, worker Popen, head node id, worker node id), ray.init'ed to the head."""
    with two_node_cluster() as c:
        yield c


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
