import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)

import qntrpo_test_envs  # noqa: E402, F401  (registers the test environments, after the thread setting)


@pytest.fixture(autouse=True)
def _in_tmp_cwd(tmp_path, monkeypatch):
    """Run every test in its own directory, so MuJoCo's MUJOCO_LOG.TXT and any output stay out of the repo."""
    monkeypatch.chdir(tmp_path)
    os.environ.setdefault("MPLBACKEND", "Agg")


RAY_BIN = str(Path(sys.executable).parent / "ray")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _ray_cluster():
    """A real one-node Ray cluster on loopback with 2 CPUs: (address, the environment its clients need)."""
    pytest.importorskip("ray")
    base = Path(tempfile.mkdtemp(prefix="/tmp/qr"))  # short: Ray's unix sockets have a path limit
    env = dict(os.environ, HOME=str(base), RAY_TMPDIR=str(base), RAY_USAGE_STATS_ENABLED="0")
    port = free_port()
    start = subprocess.run(
        [
            RAY_BIN,
            "start",
            "--head",
            "--node-ip-address=127.0.0.1",
            f"--port={port}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
            f"--temp-dir={base}",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert start.returncode == 0, start.stderr
    try:
        yield f"127.0.0.1:{port}", env
    finally:
        subprocess.run([RAY_BIN, "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture
def ray_cluster():
    """A cluster of the test's own (its workers may be killed)."""
    with _ray_cluster() as cluster:
        yield cluster


@pytest.fixture(scope="module")
def shared_ray_cluster():
    """One cluster for the tests of a module: starting one takes seconds."""
    with _ray_cluster() as cluster:
        yield cluster
