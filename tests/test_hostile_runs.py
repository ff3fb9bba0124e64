"""The attacker's and the careless user's side of run directories: ``--overwrite`` pointed at what is not a
run, two processes on one run, and checkpoints that came from elsewhere. Each is refused in one line with
exit status 2 and nothing touched, or handled without running code from a file."""

import os
import pickle
import signal
import subprocess
import time

import pandas as pd
import pytest
import torch

from hostile import QNTRPO_BIN, TINY, Result, refused, snapshot
from qntrpo.cli import main
from test_reliability import _Payload  # unpickling it creates a file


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


def _plant(run, marker, sealed=False):
    """Replace the pickled env states of the run's newest checkpoint with the payload: as a file from
    elsewhere carries it (no seal), or ``sealed`` with this user's key, as only this user's qntrpo makes."""
    from qntrpo.io import load_checkpoint, save_checkpoint, seal
    from qntrpo.run import RunDirectory

    newest = RunDirectory(run).checkpoints()[-1]
    state = load_checkpoint(newest)
    for env in state["sampler"]:
        env["env"]["pickle"] = pickle.dumps(_Payload(marker))
        env["env"]["seal"] = seal(env["env"]["pickle"]) if sealed else None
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
    # Copied into one's own run directory by any other means (no marker), the payload still carries no seal
    # of this user's key: never unpickled, and the run goes on with fresh episodes.
    copied = tmp_path / "copied"
    assert train(copied).returncode == 0
    _plant(copied, marker)
    res = train(copied, "--resume", steps=1024)
    assert res.returncode == 0, res.stderr
    assert not marker.exists()
    # The control: sealed with this user's key, as only this user's own runs are, it is unpickled on resume
    # (the payload runs, and then the run fails on what it returned): the seal is what is trusted.
    control = tmp_path / "control"
    assert train(control).returncode == 0
    _plant(control, marker, sealed=True)
    train(control, "--resume", steps=1024)
    assert marker.exists()


# ----------------------------------------------------------------------------- --overwrite and the lock (#41)
def _stopped_live_run(train, run, *extra, steps=4096, seed=1):
    """``qntrpo train`` into ``run`` as a process of its own, paused (SIGSTOP) once it holds the run: from
    before it writes config.json, so it holds the lock through whatever the test does meanwhile."""
    proc = train(run, *extra, steps=steps, seed=seed, process=True)
    deadline = time.monotonic() + 120
    while not (run / "config.json").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGSTOP)
    return proc


def _finish(proc):
    os.kill(proc.pid, signal.SIGCONT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0 and "Traceback" not in err, err


def test_overwrite_checks_and_clears_one_directory_and_never_opens_a_fifo(tmp_path, train):
    """The attack: a config.json that is a FIFO holds the check open while the path is swapped for a link to
    another run (holding the user's NOTES.md), then answers with that run's config. The directory is opened
    once, and a FIFO is never opened: refused at once, and nothing is written anywhere."""
    import json
    import stat
    import threading

    other = tmp_path / "other"
    assert train(other).returncode == 0
    (other / ".lock").unlink()  # as in a run unpacked from an archive: a lock written there would show
    (other / "NOTES.md").write_text("the user's notes")
    victim = tmp_path / "victim"
    victim.mkdir()
    os.mkfifo(victim / "config.json")
    before = snapshot(other)
    answer = json.dumps(json.loads((other / "config.json").read_text())).encode()
    stop, swapped = threading.Event(), threading.Event()

    def attacker():
        while not stop.is_set():
            try:  # opens only once a reader waits on the FIFO
                writer = os.open(victim / "config.json", os.O_WRONLY | os.O_NONBLOCK)
            except OSError:
                time.sleep(0.002)
                continue
            victim.rename(tmp_path / "victim-real")
            victim.symlink_to(other, target_is_directory=True)
            os.write(writer, answer)
            os.close(writer)
            swapped.set()
            return

    thread = threading.Thread(target=attacker, daemon=True)
    thread.start()
    try:
        res = train(victim, "--overwrite")
    finally:
        stop.set()
        thread.join(timeout=10)
    assert snapshot(other) == before and (other / "NOTES.md").read_text() == "the user's notes"
    assert not swapped.is_set()
    refused(res, "config.json (a FIFO)", "nothing was touched")
    assert stat.S_ISFIFO(os.lstat(victim / "config.json").st_mode) and sorted(os.listdir(victim)) == ["config.json"]


def test_files_with_run_names_that_no_run_wrote_are_not_replaced(tmp_path, train):
    import json

    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"algo": "trpo", "env_id": "CartPole-v1", "seed": 0}))
    (folder / "progress.csv").write_text("my measurements\n1,2,3\n")
    (folder / "model.pt").write_bytes(b"my own model")
    before = snapshot(folder)
    refused(
        train(folder, "--overwrite"),
        "config.json, model.pt, progress.csv",
        "has no hyperparameters, versions, machines",
        "nothing was touched",
    )
    assert snapshot(folder) == before
    # A run's whole config.json does not make the other files a run's: each starts as a run's file does.
    run = tmp_path / "run"
    assert train(run).returncode == 0
    (folder / "config.json").write_text((run / "config.json").read_text())
    before = snapshot(folder)
    refused(train(folder, "--overwrite"), "(model.pt, progress.csv)", "nothing was touched")
    assert snapshot(folder) == before


def test_a_lock_file_linked_to_a_users_file_is_never_written(tmp_path, train):
    run = tmp_path / "run"
    assert train(run).returncode == 0
    diary = tmp_path / "diary.txt"
    diary.write_text("dear diary")
    (run / ".lock").unlink()
    os.link(diary, run / ".lock")
    before = snapshot(run)
    refused(train(run, "--overwrite"), f"{run / '.lock'} is a file of 2 names", "nothing was touched")
    refused(train(run, "--resume", steps=1024), ".lock", "hard link")
    assert diary.read_text() == "dear diary" and snapshot(run) == before


def test_a_lock_file_that_is_a_fifo_is_refused_in_one_line(tmp_path, train):
    run = tmp_path / "run"
    assert train(run).returncode == 0
    (run / ".lock").unlink()
    os.mkfifo(run / ".lock")
    before = snapshot(run)
    refused(train(run, "--overwrite"), f"{run / '.lock'} is a FIFO", "nothing was touched")
    refused(train(run, "--resume", steps=1024), ".lock", "FIFO")
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    os.mkfifo(fresh / ".lock")
    refused(train(fresh), ".lock", "FIFO")
    assert snapshot(run) == before and os.listdir(fresh) == [".lock"]


def test_deleting_the_lock_file_of_a_live_run_lets_no_second_writer_in(tmp_path, train):
    run = tmp_path / "run"
    first = _stopped_live_run(train, run)
    try:
        (run / ".lock").unlink()  # the lock is the directory's own: it holds without the file
        refused(train(run, "--overwrite", seed=2), "in use by another process")
        refused(train(run, "--resume", steps=4096, seed=1), "in use by")
    finally:
        _finish(first)
    _consistent(run)


def test_a_moved_live_run_keeps_writing_into_itself_not_into_a_new_run_at_its_path(tmp_path, train):
    live, moved = tmp_path / "live", tmp_path / "moved"
    first = _stopped_live_run(train, live, "--checkpoint-every", "1")
    try:
        live.rename(moved)
        res = train(live, steps=512, seed=2)  # a new directory at the old path: free, and a run of its own
        assert res.returncode == 0, res.stderr
        after = snapshot(live)
    finally:
        _finish(first)
    assert snapshot(live) == after  # the first process wrote nothing into the new run
    _consistent(live)
    _consistent(moved)  # ... but every row, checkpoint and its model into its own directory
    assert len(pd.read_csv(moved / "progress.csv")) == 16 and '"seed": 1' in (moved / "config.json").read_text()
    assert sorted(os.listdir(moved / "checkpoints")) == [f"iter-{i:06d}.pt" for i in range(1, 17)]


def test_saving_from_python_into_a_live_run_is_refused(tmp_path, train):
    from qntrpo.engine.agent import PolicyOptimizer
    from qntrpo.errors import ConfigError

    done = tmp_path / "done"
    assert train(done).returncode == 0
    agent = PolicyOptimizer.load(done)
    live = tmp_path / "live"
    first = _stopped_live_run(train, live)
    try:
        before = snapshot(live)
        for target in (live / "model.pt", live / "checkpoints" / "iter-000099.pt"):
            with pytest.raises(ConfigError) as caught:
                agent.save(target)
            line = str(caught.value)
            assert len(line.splitlines()) == 1 and f"{live} is in use by process {first.pid}" in line, line
        try:
            from qntrpo.integrations.sb3 import QNTRPO
        except ImportError:
            QNTRPO = None
        if QNTRPO is not None:  # the SB3 class's save, the same
            model = QNTRPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=64, device="cpu")
            with pytest.raises(ConfigError, match=f"in use by process {first.pid}"):
                model.save(live / "model")
        assert snapshot(live) == before
        agent.save(tmp_path / "elsewhere" / "model.pt")  # a folder no run holds takes the save
    finally:
        agent.close()
        _finish(first)
    _consistent(live)
    assert (tmp_path / "elsewhere" / "model.pt").exists()
