"""Shared helpers of the ridegym Python tests."""

import numpy as np
import pytest

# Short episodes (few bumps, short limit) so the suite stays quick and autoresets happen.
SHORT = dict(n_bumps=2, first_bump_x_m=4.0, bump_spacing_m=3.0, run_out_m=1.0, time_limit_s=3.0)


@pytest.fixture(scope="module")
def cluster():
    """A real two-node Ray cluster for one test module (``ray_cluster.two_node_cluster``):
    (head Popen, worker Popen, head node id, worker node id), ray.init'ed to the head."""
    from ray_cluster import two_node_cluster

    with two_node_cluster() as c:
        yield c


@pytest.fixture
def short():
    return dict(SHORT)


def action_stream(steps, n, seed=123):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(steps, n)).astype(np.float32)
