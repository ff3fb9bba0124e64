"""The attacker's and the careless user's side of run directories: ``--overwrite`` pointed at what is not a
run, two processes on one run, and checkpoints that came from elsewhere. Each is refused in one line with
exit status 2 and nothing touched, or handled without running code from a file."""

import os
import pickle
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pytest
import torch

from qntrpo.cli import main
from test_reliability import _Payload  # unpickling it creates a file

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")
TINY = ["--env", "CartPole-v1", "--algo", "trpo", "--batch-size", "256", "--n-envs", "2", "--no-progress"]


@dataclass
class Result:
    returncode: int
    stderr: str


@pytest.fixture
def train(capsys):
    """``qntrpo train`` of a tiny CartPole run, in this process (fast), or as a process of its own."""

    def run(out, *extra, steps=512, seed=0, process=False):
        args = ["train", *TINY, "--total-steps", str(steps), "--seed", str(seed), "--out", str(out), *extra]
        if process:
            return subprocess.Popen([QNTRPO_BIN, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        capsys.readouterr()
        code = main(args)
        return Result(code, capsys.readouterr().err)

    return run


def refused(res, *words):
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    for word in words:
        assert word in lines[0], lines[0]


def snapshot(root):
    """Every path under ``root`` (links not followed) with its bytes, to check nothing was touched."""
    return {
        p.relative_to(root).as_posix(): (os.readlink(p) if p.is_symlink() else p.read_bytes() if p.is_file() else None)
        for p in sorted(root.rglob("*"))
    }


def test_overwrite_refuses_a_folder_that_is_not_a_run(tmp_path, train):
    folder = tmp_path / "thesis"
    (folder / "chapters").mkdir(parents=True)
    (folder / "draft.tex").write_text("years of work")
    (folder / "chapters" / "one.tex").write_text("more")
    before = snapshot(folder)
    refused(train(folder, "--overwrite"), "replaces only a qntrpo run directory", "draft.tex", "nothing was touched")
    assert snapshot(folder) == before


def test_overwrite_of_the_working_directory_or_a_parent_is_refused(tmp_path, train, monkeypatch):
    parent = tmp_path / "work"
    here = parent / "project"
    here.mkdir(parents=True)
    (parent / "data.csv").write_text("1,2,3")
    (here / "notes.md").write_text("notes")
    before = snapshot(parent)
    monkeypatch.chdir(here)
    refused(train("..", "--overwrite"), "holds the working directory")
    refused(train(".", "--overwrite"), "holds the working directory")
    assert snapshot(parent) == before
    # Even a real run is not replaced while it is the working directory.
    run = tmp_path / "run"
    assert train(run).returncode == 0
    before = snapshot(run)
    monkeypatch.chdir(run)
    refused(train(".", "--overwrite"), "holds the working directory")
    assert snapshot(run) == before


def test_overwrite_replaces_a_run_directory_and_nothing_else(tmp_path, train):
    run = tmp_path / "run"
    assert train(run, "--checkpoint-every", "1").returncode == 0
    assert (run / "checkpoints" / "iter-000002.pt").exists()
    res = train(run, "--overwrite", steps=256, seed=5)
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["iter-000001.pt"]
    assert len(pd.read_csv(run / "progress.csv")) == 1
    assert '"seed": 5' in (run / "config.json").read_text()
    # A file the user put in a run directory makes it more than a run: refused, and everything kept.
    (run / "my-analysis.ipynb").write_text("{}")
    (run / "checkpoints" / "best.pt").write_bytes(b"mine")
    before = snapshot(run)
    refused(train(run, "--overwrite"), "my-analysis.ipynb", "checkpoints/best.pt")
    assert snapshot(run) == before


def test_a_directory_whose_config_json_is_not_a_run_is_not_replaced(tmp_path, train):
    folder = tmp_path / "webapp"
    folder.mkdir()
    (folder / "config.json").write_text('{"port": 8080}')
    (folder / "progress.csv").write_text("mine")
    before = snapshot(folder)
    refused(train(folder, "--overwrite"), "config.json", "progress.csv")
    assert snapshot(folder) == before


def test_overwrite_never_follows_a_symbolic_link(tmp_path, train):
    run = tmp_path / "run"
    assert train(run).returncode == 0
    link = tmp_path / "link"
    link.symlink_to(run, target_is_directory=True)
    before = snapshot(run)
    refused(train(link, "--overwrite"), "symbolic link")
    assert snapshot(run) == before
    # A link inside a run directory (here to someone's folder) is not a run's file either.
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep.txt").write_text("keep")
    (run / "checkpoints").rename(tmp_path / "moved")
    (run / "checkpoints").symlink_to(elsewhere, target_is_directory=True)
    refused(train(run, "--overwrite"), "checkpoints")
    assert (elsewhere / "keep.txt").read_text() == "keep" and (run / "checkpoints").is_symlink()


def _consistent(run):
    """config.json, progress.csv and the model all belong to one run (one seed)."""
    config = (run / "config.json").read_text()
    model = torch.load(run / "model.pt", weights_only=True)
    assert f'"seed": {model["seed"]}' in config
    assert len(pd.read_csv(run / "progress.csv")) == model["iteration"]


def test_two_processes_never_write_one_run(tmp_path, train):
    run = tmp_path / "run"
    first = train(run, steps=10_240, seed=1, process=True)
    try:
        deadline = time.monotonic() + 120
        while not (run / "config.json").exists():  # the first holds the lock from before it writes anything
            assert first.poll() is None and time.monotonic() < deadline, first.stderr.read() if first.stderr else ""
            time.sleep(0.05)
        os.kill(first.pid, signal.SIGSTOP)  # paused mid-run, it still holds the lock through the refusals
        refused(train(run, seed=2), "in use by process", str(first.pid))
        refused(train(run, "--overwrite", seed=2), "in use by process")
        refused(train(run, "--resume", steps=10_240, seed=1), "in use by process")
    finally:
        os.kill(first.pid, signal.SIGCONT)
        _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    _consistent(run)
    # Finished, the directory is free again: --resume to a larger budget continues the first run's seed.
    res = train(run, "--resume", steps=10_752, seed=1)
    assert res.returncode == 0, res.stderr
    _consistent(run)


def test_two_fresh_runs_started_at_once_leave_one_whole_run(tmp_path, train):
    run = tmp_path / "run"
    procs = [train(run, steps=1024, seed=seed, process=True) for seed in (1, 2)]
    results = [(p.wait(timeout=300), p.stderr.read() if p.stderr else "") for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    loser = next(err for code, err in results if code == 2)
    assert len(loser.strip().splitlines()) == 1 and ("in use by" in loser or "not empty" in loser), loser
    _consistent(run)


def _plant(run, marker):
    """Replace the pickled env states of the run's newest checkpoint with the payload."""
    from qntrpo.io import load_checkpoint, save_checkpoint
    from qntrpo.run import RunDirectory

    newest = RunDirectory(run).checkpoints()[-1]
    state = load_checkpoint(newest)
    for env in state["sampler"]:
        env["env"]["pickle"] = pickle.dumps(_Payload(marker))
    save_checkpoint(newest, state)
    return newest


def test_a_checkpoint_from_an_archive_resumes_without_unpickling_its_env_state(tmp_path, train):
    from qntrpo.run import RunDirectory

    run = tmp_path / "run"
    assert train(run).returncode == 0  # CartPole's env state is a pickle
    marker = tmp_path / "payload-ran"
    newest = _plant(run, marker)
    RunDirectory(run).mark_untrusted([newest.relative_to(run).as_posix()])  # as qntrpo unpack marks it
    res = train(run, "--resume", steps=1024)
    assert res.returncode == 0, res.stderr
    assert not marker.exists()
    assert len(pd.read_csv(run / "progress.csv")) == 4
    # The control: the same file in one's own run directory is trusted, and is unpickled on resume (the
    # payload runs, and then the run fails on what it returned).
    control = tmp_path / "control"
    assert train(control).returncode == 0
    _plant(control, marker)
    train(control, "--resume", steps=1024)
    assert marker.exists()
