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

# Pickled env states are sealed with a key of the user's (qntrpo.io.seal_key): the tests, and the runs they
# start, keep theirs in a directory of their own, not in the home directory.
os.environ.setdefault("QNTRPO_SEAL_KEY", str(Path(tempfile.mkdtemp(prefix="qntrpo-seal-")) / "seal.key"))

import qntrpo_test_envs  # noqa: E402, F401  (registers the test environments, after the thread setting)


@pytest.fixture(autouse=True)
def _in_tmp_cwd(tmp_path, monkeypatch):
    """Run every test in its own directory, so MuJoCo's MUJOCO_LOG.TXT and any output stay out of the repo."""
    monkeypatch.chdir(tmp_path)
    os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def float64():
    """The default dtype float64 for one test (solver tests build their problems with it)."""
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(previous)


@pytest.fixture
def research():
    """A script of ``research/`` (a one-off study, outside the package, run as ``python research/NAME.py``) as
    a module: ``research("ratios")``."""
    import importlib.util

    def load(name):
        path = Path(__file__).parents[1] / "research" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"research.{name}", path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture
def cli(capsys):
    """``qntrpo ARGS`` in this process: its exit status and its stderr (a :class:`hostile.Result`)."""
    from hostile import Result
    from qntrpo.cli import main

    def run(*args):
        capsys.readouterr()
        code = main([str(a) for a in args])
        return Result(code, capsys.readouterr().err)

    return run


TRACEBACK = "Traceback (most recent call last)"


@pytest.fixture(autouse=True)
def _no_traceback_in_hostile_tests(request, monkeypatch):
    """In tests/test_hostile_*.py a traceback anywhere fails the test: in what a test reads with capsys or
    capfd (collected here as it is read) and in what it leaves captured (checked by the report hook below).
    A hostile input must get one line, never a stack."""
    if not request.node.path.name.startswith("test_hostile_"):
        yield
        return
    from _pytest.capture import CaptureFixture

    read: list[str] = []
    original = CaptureFixture.readouterr

    def recording(self):
        result = original(self)
        read.extend([result.out, result.err])
        return result

    monkeypatch.setattr(CaptureFixture, "readouterr", recording)
    yield
    shown = next((text for text in read if TRACEBACK in text), None)
    assert shown is None, f"a traceback in a hostile test's output:\n{shown}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if item.path.name.startswith("test_hostile_") and report.when == "call" and report.passed:
        left = "".join(text for _, text in report.sections if "Captured std" in _)
        if TRACEBACK in left:
            report.outcome = "failed"
            report.longrepr = f"a traceback in a hostile test's captured output:\n{left}"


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
