"""A real two-node Ray cluster for the tests (not a test module): a head (``ray start --head``)
and a second node (``ray start --address=...`` with its own resource ``second_node``) as
separate processes on this machine, each with its own temp dir and fixed ports.

Teardown kills the processes the cluster started, by their ids (the ``ray start --block``
processes and their descendants), not with ``ray stop --force``: that kills every Ray process
on the machine, also those of other users of it. Used by test_ray_cluster.py (sweeps) and
test_rllib_cluster.py (RLlib training) through conftest.py's module-scoped ``cluster``
fixture, one cluster per module.
"""

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

# Fixed ports, in a block that Ray's defaults (6379, 8265, 10001, 52365, 10002-19999 for
# workers) and the other test modules do not use.
HEAD_PORT = 46380
# Offsets of a node's ports from its base port; its worker processes take 50 ports from `workers`.
_PORT_OFFSETS = dict(
    node_manager=1,
    object_manager=2,
    dashboard_agent_listen=3,
    dashboard_agent_grpc=4,
    metrics_export=5,
    runtime_env_agent=6,
)


def _port_block(base: int, workers: int) -> dict[str, int]:
    ports = {name: base + off for name, off in _PORT_OFFSETS.items()}
    return dict(ports, min_worker=workers, max_worker=workers + 49)


HEAD_PORTS = _port_block(HEAD_PORT, workers=46400)
WORKER_PORTS = _port_block(46390, workers=46450)
RAY = str(Path(sys.executable).parent / "ray")


def _children() -> dict[int, list[tuple[int, str]]]:
    """Every process's children (pid, name), from /proc."""
    out: dict[int, list[tuple[int, str]]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        ppid = int(stat[stat.rindex(")") + 2 :].split()[1])
        out.setdefault(ppid, []).append((int(d), name))
    return out


def descendants(pid: int) -> list[tuple[int, str]]:
    children = _children()
    found, frontier = [], [pid]
    while frontier:
        for c in children.get(frontier.pop(), []):
            found.append(c)
            frontier.append(c[0])
    return found


def _ports(p: dict[str, int]) -> list[str]:
    return [
        f"--node-manager-port={p['node_manager']}",
        f"--object-manager-port={p['object_manager']}",
        f"--dashboard-agent-listen-port={p['dashboard_agent_listen']}",
        f"--dashboard-agent-grpc-port={p['dashboard_agent_grpc']}",
        f"--metrics-export-port={p['metrics_export']}",
        f"--runtime-env-agent-port={p['runtime_env_agent']}",
        f"--min-worker-port={p['min_worker']}",
        f"--max-worker-port={p['max_worker']}",
    ]


# Every process the cluster's `ray start` processes have started, as last seen: a killed
# raylet's children are re-parented, so they are no longer found under their node.
SEEN: set[int] = set()


def _note(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        SEEN.update(pid for pid, _ in descendants(p.pid))


def _kill_all(procs: list[subprocess.Popen]) -> None:
    _note(procs)
    for pid in SEEN:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    for p in procs:
        p.kill()
        p.wait()
    # Their ids may be reused once they are gone: the next cluster must not kill those.
    SEEN.clear()


@contextlib.contextmanager
def two_node_cluster() -> Iterator[tuple[subprocess.Popen, subprocess.Popen, str, str]]:
    """(head Popen, worker Popen, head node id, worker node id), ray.init'ed to the head; each
    node has one CPU. Skips the test without /proc or the ray command."""
    import ray

    if not Path("/proc").is_dir() or not Path(RAY).exists():
        pytest.skip("needs Linux /proc and the ray command beside this Python")
    # A loopback cluster of this test alone: no token authentication, so that neither a token
    # file in ~/.ray (which a local ray.init writes) nor its absence changes what happens.
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_MODE",)}
    os.environ["RAY_AUTH_MODE"] = "disabled"
    env = dict(
        os.environ,
        RAY_USAGE_STATS_ENABLED="0",
        # A dead node is declared within ~1.5 s instead of Ray's default ~30 s.
        RAY_health_check_initial_delay_ms="0",
        RAY_health_check_period_ms="500",
        RAY_health_check_timeout_ms="1000",
        RAY_health_check_failure_threshold="3",
    )
    dirs = [tempfile.mkdtemp(prefix="rg-ray-", dir="/tmp") for _ in range(2)]
    common = ["--num-cpus=1", "--disable-usage-stats", "--block"]
    for port in (HEAD_PORT, HEAD_PORTS["node_manager"], WORKER_PORTS["node_manager"]):
        with socket.socket() as s, contextlib.suppress(OSError):
            s.settimeout(1)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                pytest.fail(f"port {port} is in use: another Ray on this machine? (see HEAD_PORTS)")
    procs: list[subprocess.Popen] = []
    logs = [open(Path(d) / "ray-start.log", "w") for d in dirs]  # noqa: SIM115

    def log_tail(i: int) -> str:
        logs[i].flush()
        return (Path(dirs[i]) / "ray-start.log").read_text()[-3000:]

    try:
        procs.append(
            subprocess.Popen(
                [
                    RAY,
                    "start",
                    "--head",
                    f"--port={HEAD_PORT}",
                    f"--temp-dir={dirs[0]}",
                    "--include-dashboard=false",
                    "--ray-client-server-port=46387",
                    *_ports(HEAD_PORTS),
                    *common,
                ],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        deadline = time.monotonic() + 120
        while True:
            try:
                socket.create_connection(("127.0.0.1", HEAD_PORT), timeout=1).close()
                break
            except OSError:
                assert procs[0].poll() is None, f"ray start --head exited:\n{log_tail(0)}"
                assert time.monotonic() < deadline, "head did not come up in 120 s"
                time.sleep(0.1)
        procs.append(
            subprocess.Popen(
                [
                    RAY,
                    "start",
                    f"--address=127.0.0.1:{HEAD_PORT}",
                    f"--temp-dir={dirs[1]}",
                    '--resources={"second_node": 1}',
                    *_ports(WORKER_PORTS),
                    *common,
                ],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        ray.init(address=f"127.0.0.1:{HEAD_PORT}", log_to_driver=False)
        while True:
            alive = [n for n in ray.nodes() if n["Alive"]]
            if len(alive) == 2:
                break
            assert procs[1].poll() is None, f"second node exited:\n{log_tail(1)}"
            assert time.monotonic() < deadline, "second node did not join in 120 s"
            time.sleep(0.1)
        _note(procs)
        head = next(n["NodeID"] for n in alive if "node:__internal_head__" in n["Resources"])
        worker = next(n["NodeID"] for n in alive if "second_node" in n["Resources"])
        yield procs[0], procs[1], head, worker
    finally:
        if ray.is_initialized():
            ray.shutdown()
        _kill_all(procs)
        for f in logs:
            f.close()
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
