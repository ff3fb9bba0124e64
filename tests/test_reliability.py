"""Reliability, with real faults: determinism, SIGKILL at random moments and resume, numerical trouble."""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from qntrpo import QNTRPO, TRPO

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")
TIME_COLUMNS = {"time_total", "time_sampling", "time_advantages", "time_value", "time_policy", "time_env"}


TEST_ENV_PATH = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}


def train(out, algo="qntrpo", steps=2048, extra=(), env_id="CartPole-v1", check=True, faults=None, **popen):
    """A CLI training run: waited for (``faults`` adds QNTRPO_FAULT_* variables), or started and returned as a
    process if any ``popen`` argument is given."""
    args = [
        QNTRPO_BIN,
        "train",
        "--env",
        env_id,
        "--algo",
        algo,
        "--total-steps",
        str(steps),
        "--batch-size",
        "512",
        "--n-envs",
        "4",
        "--checkpoint-every",
        "1",
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]
    if popen:
        return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **popen)
    res = subprocess.run(args, capture_output=True, text=True, timeout=600, env={**TEST_ENV_PATH, **(faults or {})})
    if check:
        assert res.returncode == 0, res.stderr
    return res


def comparable(run):
    progress = pd.read_csv(run / "progress.csv")
    return progress[[c for c in progress.columns if c not in TIME_COLUMNS]]


def parameters(path):
    state = torch.load(path, weights_only=True)
    return {f"policy.{k}": v for k, v in state["policy"].items()} | {f"value.{k}": v for k, v in state["value"].items()}


def assert_same_run(a, b):
    pd.testing.assert_frame_equal(comparable(a), comparable(b), check_exact=True)
    pa, pb = parameters(a / "model.pt"), parameters(b / "model.pt")
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["qntrpo", "trpo"])
@pytest.mark.parametrize("workers", ["1", "2"])
def test_same_seed_same_run(tmp_path, algo, workers):
    extra = ("--n-workers", workers, "--seed", "3")
    train(tmp_path / "a", algo, extra=extra)
    train(tmp_path / "b", algo, extra=extra)
    assert_same_run(tmp_path / "a", tmp_path / "b")


@pytest.mark.slow
@pytest.mark.parametrize(
    "env_id, algo, extra",
    [
        ("CartPole-v1", "qntrpo", ()),
        # Reward normalisation (its running return per env) and the Adam critic (moments, shuffling) resume too.
        ("Hopper-v5", "qntrpo", ("--preset", "zoo", "--batch-size", "512", "--n-envs", "4")),
    ],
)
def test_resume_from_a_checkpoint_is_identical_to_the_uninterrupted_run(tmp_path, env_id, algo, extra):
    train(tmp_path / "whole", algo, steps=3072, env_id=env_id, extra=extra)
    train(tmp_path / "split", algo, steps=1536, env_id=env_id, extra=extra)
    train(tmp_path / "split", algo, steps=3072, env_id=env_id, extra=(*extra, "--resume"))
    assert_same_run(tmp_path / "whole", tmp_path / "split")


@pytest.mark.release
def test_random_sigkills_lose_nothing_and_the_result_is_the_uninterrupted_one(tmp_path):
    """SIGKILL a run at random moments — some while a checkpoint is being written (writes are slowed down
    by the fault-injection hook) — resume it each time, and compare with a run that was never killed."""
    steps = 512 * 12
    train(tmp_path / "whole", "qntrpo", steps=steps)
    out = tmp_path / "killed"
    rng = random.Random(0)
    env = dict(TEST_ENV_PATH, QNTRPO_FAULT_WRITE_DELAY="0.05")
    kills = 0
    for attempt in range(40):
        proc = train(out, "qntrpo", steps=steps, extra=("--resume",) if (out / "config.json").exists() else (), env=env)
        try:  # the last attempts run to the end, so that a slow machine still finishes
            proc.wait(timeout=rng.uniform(1.0, 4.0) if attempt < 30 else 300)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            kills += 1
            for path in (out / "checkpoints").glob("*.pt"):  # every checkpoint on disk loads
                QNTRPO.load(path)
            if (out / "progress.csv").exists():
                progress = pd.read_csv(out / "progress.csv")
                assert list(progress["iteration"]) == list(range(1, len(progress) + 1))
                assert progress["env_steps"].is_monotonic_increasing
            continue
        assert proc.returncode == 0
        break
    print(f"SIGKILLs injected and survived: {kills}")
    assert kills >= 5, f"only {kills} kills landed; the run finished too fast to test anything"
    assert (out / "model.pt").exists()
    assert not list(out.rglob("*.tmp")), "a temporary file was left behind"
    assert_same_run(tmp_path / "whole", out)


@pytest.mark.slow
def test_an_environment_that_raises_stops_the_run_with_a_clear_error_and_keeps_its_checkpoints(tmp_path):
    res = train(tmp_path / "run", "trpo", steps=2048, env_id="qntrpo_test_envs:RaisingLate-v0", check=False)
    assert res.returncode == 1
    assert "RaisingLate-v0 raised in step: RuntimeError: simulator exploded" in res.stderr
    assert "Traceback" not in res.stderr
    assert sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir()) == ["iter-000001.pt", "iter-000002.pt"]


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["qntrpo_test_envs:NaNReward-v0", "qntrpo_test_envs:NaNObservation-v0"])
def test_non_finite_rewards_or_observations_drop_the_episode_and_training_goes_on(tmp_path, env_id):
    res = train(tmp_path / "run", "qntrpo", steps=2048, env_id=env_id, check=False)
    assert res.returncode == 0, res.stderr
    progress = pd.read_csv(tmp_path / "run" / "progress.csv")
    assert progress["dropped_episodes"].sum() > 0
    assert progress["dropped_reason"].dropna().str.contains("non-finite").all()
    state = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    assert all(torch.isfinite(v).all() for v in state["policy"].values())
    assert all(np.isfinite(np.asarray(v)).all() for v in state["normalizer"].values())


@pytest.mark.parametrize("algo", ["trpo", "qntrpo"])
def test_a_batch_whose_every_episode_is_dropped_is_skipped_and_poisons_nothing(algo):
    """Every episode of the second batch has a NaN reward: that iteration learns nothing (normalisers, critic
    and policy as they were, logged as skipped), and the clean batches after it train as before."""
    agent = QNTRPO if algo == "qntrpo" else TRPO
    model = agent("qntrpo_test_envs:NaNSecondBatch-v0", seed=0, batch_size=512, n_envs=4, n_workers=1)
    states, rows = [], []

    def snapshot(row):
        rows.append(row)
        states.append(
            (
                [v.clone() for v in model.policy.state_dict().values()],
                [v.clone() for v in model.value.state_dict().values()],
                model.normalizer.state_dict(),
            )
        )

    model.learn(4 * 512, callback=snapshot)
    model.close()
    assert [row["episodes"] for row in rows][1] == 0 and rows[1]["dropped_episodes"] > 0
    assert rows[1]["step_reason"].startswith("skipped: 0 usable samples of 512")
    assert "non-finite reward" in rows[1]["step_reason"] and not rows[1]["step_accepted"]
    for before, after in zip(states[0], states[1]):
        if isinstance(before, dict):
            assert all(np.array_equal(before[k], after[k]) for k in before)
        else:
            assert all(torch.equal(a, b) for a, b in zip(before, after))
    for row in rows[2:]:
        assert row["episodes"] > 0 and np.isfinite(row["surrogate_after"]) and np.isfinite(row["kl"])
        assert not row["step_reason"].startswith("skipped") and "non-finite" not in row["step_reason"]
    assert any(row["step_accepted"] for row in rows[2:])
    assert all(np.isfinite(np.asarray(v)).all() for v in model.normalizer.state_dict().values())
    assert rows[-1]["env_steps"] == 4 * 512


def test_a_zero_gradient_leaves_the_policy_unchanged():
    from qntrpo.algos.qntrpo import qntrpo_step
    from qntrpo.algos.trpo import TRPOStepOptions, trpo_step
    from qntrpo.optim import QNTRMOptions
    from test_rl import gaussian_problem

    problem = gaussian_problem()
    problem.advantages = torch.zeros_like(problem.advantages)  # L is constant: ∇f = 0
    step = trpo_step(problem, TRPOStepOptions())
    assert torch.equal(step.theta, problem.theta_old) and not step.accepted
    step = qntrpo_step(problem, QNTRMOptions())
    assert torch.equal(step.theta, problem.theta_old) and step.details.solver_status == "gtol" and not step.accepted


@pytest.mark.slow
def test_sampling_workers_exit_when_the_training_process_is_killed(tmp_path):
    import psutil

    proc = train(
        tmp_path / "run", "trpo", steps=512 * 200, env_id="Hopper-v5", extra=("--n-workers", "2"), env=TEST_ENV_PATH
    )
    deadline = time.time() + 60
    workers = []
    while time.time() < deadline and len(workers) < 2:
        try:
            workers = psutil.Process(proc.pid).children()
        except psutil.NoSuchProcess:
            break
        time.sleep(0.1)
    assert len(workers) == 2
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    _gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, f"workers outlived their parent: {alive}"


class _Payload:
    """Unpickling this creates a file: the stand-in for code a hostile model file would run."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def test_a_model_file_from_elsewhere_never_unpickles_its_env_state(tmp_path, capsys):
    import pickle

    from qntrpo.cli import main

    agent = QNTRPO("CartPole-v1", seed=0, batch_size=64, n_envs=2, n_workers=1)
    agent.learn(64)
    state = agent.state_dict()
    assert all("pickle" in env["env"] for env in state["sampler"])  # CartPole has no MuJoCo state: pickled
    marker = tmp_path / "payload-ran"
    for env in state["sampler"]:
        env["env"]["pickle"] = pickle.dumps(_Payload(marker))
    model = tmp_path / "model.pt"
    from qntrpo.io import save_checkpoint

    save_checkpoint(model, state)
    agent.close()

    loaded = QNTRPO.load(model)  # what a user who fine-tunes a model someone sent them does
    loaded.learn(192)
    assert loaded.env_steps == 192 and not marker.exists()
    loaded.close()
    assert main(["evaluate", str(model), "--episodes", "1"]) == 0
    assert not marker.exists()
    # Exported for sharing: the folder's model.pt carries no env state at all, pickled or not.
    run = tmp_path / "run"
    assert main(["train", "--env", "CartPole-v1", "--algo", "qntrpo", "--total-steps", "64", "--batch-size", "64",
                 "--n-envs", "2", "--out", str(run), "--no-progress"]) == 0  # fmt: skip
    (run / "model.pt").write_bytes(model.read_bytes())
    assert main(["export", str(run), "--out", str(tmp_path / "shared"), "--episodes", "1", "--no-video"]) == 0
    assert not marker.exists()
    from qntrpo.io import load_checkpoint

    assert load_checkpoint(tmp_path / "shared" / "model.pt")["sampler"] is None
    capsys.readouterr()
    # Even loaded as one's own (trusted, as --resume loads), the payload carries no seal of this user's key
    # and is never unpickled; a checkpoint this user saved is sealed, and continues its episodes exactly.
    assert QNTRPO.load(model, trusted=True)._sampler_state is None
    own = tmp_path / "own.pt"
    agent = QNTRPO("CartPole-v1", seed=0, batch_size=64, n_envs=2, n_workers=1)
    agent.learn(64)
    agent.save(own)
    agent.close()
    assert QNTRPO.load(own, trusted=True)._sampler_state is not None
    assert QNTRPO.load(own)._sampler_state is None  # a model file, not a run to resume: fresh episodes


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["progress.csv:3:28", "iter-000002.pt:1:28", "model.pt:1:30", "config.json:1:13"])
def test_a_failed_write_stops_the_run_in_one_line_and_resume_finishes_it_exactly(tmp_path, fault, uninterrupted):
    """ENOSPC (28), EROFS (30), EACCES (13) injected in the atomic writer at each kind of file a run writes:
    exit 1 with one line naming the file, nothing written before is lost, and --resume once the fault is
    gone gives the run that never failed."""
    import errno

    name, _, code = fault.split(":")
    out = tmp_path / "failed"
    res = train(out, "qntrpo", steps=2048, check=False, faults={"QNTRPO_FAULT_WRITE_ERROR": fault})
    lines = [line for line in res.stderr.strip().splitlines() if not line.startswith("iter ")]  # progress lines
    assert res.returncode == 1 and len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert name in lines[0] and os.strerror(int(code)) in lines[0] and "--resume" in lines[0]
    assert not list(out.rglob("*.tmp")) if out.exists() else True
    if name == "config.json":  # nothing to resume: the run had not started
        assert not (out / "config.json").exists()
        assert int(code) == errno.EACCES
        return
    before = pd.read_csv(out / "progress.csv")
    assert list(before["iteration"]) == list(range(1, len(before) + 1))
    for path in (out / "checkpoints").glob("*.pt"):
        QNTRPO.load(path)
    train(out, "qntrpo", steps=2048, extra=("--resume",))
    assert_same_run(uninterrupted, out)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """One CartPole QNTRPO run of 2048 steps that nothing interrupted, shared by the tests that compare."""
    out = tmp_path_factory.mktemp("uninterrupted") / "run"
    train(out, "qntrpo", steps=2048)
    return out


def test_sibling_run_directories_probed_at_the_same_moment_all_pass(tmp_path):
    """The runs of a sweep check their output directories together: one probe's undo of a parent it made
    must not fail another that is creating a sibling in it (each probe makes and removes parents)."""
    import threading

    from qntrpo.io import check_writable_directory

    failures = []
    for attempt in range(100):
        barrier = threading.Barrier(4)

        def probe(i, root=tmp_path / f"sweep-{attempt}", barrier=barrier):
            barrier.wait()
            try:
                check_writable_directory(root / "Hopper-v5" / "qntrpo" / f"seed-{i}")
            except Exception as exc:
                failures.append(repr(exc))

        threads = [threading.Thread(target=probe, args=(i,)) for i in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    assert failures == []


def test_an_output_directory_that_cannot_be_written_is_refused_before_anything_is_built(tmp_path, capsys):
    from qntrpo.cli import main

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for out, reason in [
        ("/proc/qntrpo-run", "No such file or directory"),
        (blocker / "run", "Not a directory"),
        (blocker, "is a file"),
    ]:
        code = main(["train", "--env", "Hopper-v5", "--algo", "qntrpo", "--total-steps", "1000", "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2 and str(out) in err and reason in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


@pytest.mark.release
def test_a_real_full_disk_stops_the_run_and_resume_finishes_it_once_there_is_room(tmp_path):
    """On a tmpfs of 400 kB the run fills the disk at some checkpoint; after growing it, --resume finishes
    the run, identical to one that never failed."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=400k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({mounted.stderr.decode().strip() or 'not permitted'})")
    try:
        out = disk / "run"
        res = train(out, "qntrpo", steps=512 * 12, check=False)
        errors = [line for line in res.stderr.splitlines() if line.startswith("qntrpo: error")]
        assert res.returncode == 1 and len(errors) == 1 and "No space left on device" in errors[0], res.stderr
        kept = pd.read_csv(out / "progress.csv")
        assert list(kept["iteration"]) == list(range(1, len(kept) + 1)) and len(kept) < 12
        subprocess.run(["mount", "-o", "remount,size=20m", str(disk)], check=True)
        train(out, "qntrpo", steps=512 * 12, extra=("--resume",))
        train(tmp_path / "whole", "qntrpo", steps=512 * 12)
        assert_same_run(tmp_path / "whole", out)
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
