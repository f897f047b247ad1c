import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest


def assert_quaternion_equal(a, b, atol=1e-12):
    """Equal as rotations: q and -q count as the same (pytransform3d's habit)."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.atleast_2d(np.asarray(b, dtype=float))
    assert a.shape == b.shape, (a.shape, b.shape)
    d = np.minimum(np.abs(a - b).max(axis=1), np.abs(a + b).max(axis=1))
    worst = int(np.argmax(d))
    assert d[worst] <= atol, f"row {worst}: {a[worst]} vs {b[worst]} (diff {d[worst]:.3g})"


def random_quats(rng, n):
    q = rng.standard_normal((n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def random_unit_vectors(rng, n):
    v = rng.standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def dask_cluster():
    """The port of a Dask scheduler with one worker process on loopback."""
    pytest.importorskip("distributed")
    port = _free_port()
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    sched = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
         "--no-dashboard", "--no-show"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}", "--nworkers", "1",
         "--nthreads", "2", "--no-dashboard", "--host", "127.0.0.1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        from distributed import Client

        deadline = time.time() + 300  # a guard against a hang, not a speed check
        while True:
            try:
                with Client(f"tcp://127.0.0.1:{port}", timeout="2s") as c:
                    if c.scheduler_info()["workers"]:
                        break
            except OSError:
                pass
            if time.time() > deadline:
                raise RuntimeError("Dask scheduler/worker did not come up on loopback")
            time.sleep(0.5)
        yield port
    finally:
        for p in (worker, sched):
            p.terminate()
        for p in (worker, sched):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
