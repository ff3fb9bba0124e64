"""The qntrpo command: a real Hopper-v5 run, evaluate --json, plot, resume, and refusal of bad input."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from qntrpo import QNTRPO

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")


def qntrpo(*args, timeout=600):
    return subprocess.run([QNTRPO_BIN, *map(str, args)], capture_output=True, text=True, timeout=timeout)


def in_process(capsys, *args):
    """``qntrpo ARGS`` run by the CLI's ``main`` in this process: its exit code and standard error."""
    from qntrpo.cli import main

    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


@pytest.mark.slow
def test_hopper_run_directory_evaluate_and_plot(tmp_path):
    out = tmp_path / "hopper"
    res = qntrpo(
        "train",
        "--env",
        "Hopper-v5",
        "--algo",
        "qntrpo",
        "--total-steps",
        6000,
        "--seed",
        1,
        "--batch-size",
        2000,
        "--n-envs",
        2,
        "--checkpoint-every",
        2,
        "--out",
        out,
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    config = json.loads((out / "config.json").read_text())
    assert config["algo"] == "qntrpo" and config["env_id"] == "Hopper-v5" and config["seed"] == 1
    assert config["hyperparameters"]["batch_size"] == 2000 and config["hyperparameters"]["inner_iterations"] == 10
    assert {"torch", "gymnasium", "mujoco", "qntrpo"} <= set(config["versions"])
    progress = pd.read_csv(out / "progress.csv")
    assert list(progress["iteration"]) == [1, 2, 3]
    assert list(progress["env_steps"]) == [2000, 4000, 6000]
    for column in [
        "return_mean",
        "return_median",
        "length_mean",
        "time_sampling",
        "time_advantages",
        "time_value",
        "time_policy",
        "surrogate_before",
        "surrogate_after",
        "kl",
        "entropy",
        "value_loss",
        "inner_accepted",
        "inner_rejected",
        "steps_qn",
        "steps_gd",
        "steps_dogleg",
        "final_radius",
        "bfgs_updates",
    ]:
        assert column in progress, column
    assert (progress["surrogate_after"] >= progress["surrogate_before"]).all()
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["iter-000002.pt", "iter-000003.pt"]
    assert (out / "model.pt").is_file()

    res = qntrpo("evaluate", out, "--episodes", 2, "--json")
    assert res.returncode == 0, res.stderr
    result = json.loads(res.stdout)
    assert result["episodes"] == 2 and len(result["returns"]) == 2
    assert result["mean_return"] == pytest.approx(sum(result["returns"]) / 2)
    assert result["std_return"] >= 0

    res = qntrpo("plot", out, "--out", tmp_path / "curve.png")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_continues_without_counting_an_iteration_twice(tmp_path, capsys):
    out = tmp_path / "run"
    common = [
        "--env",
        "CartPole-v1",
        "--algo",
        "trpo",
        "--batch-size",
        256,
        "--n-envs",
        2,
        "--out",
        out,
        "--checkpoint-every",
        1,
        "--no-progress",
    ]
    assert in_process(capsys, "train", "--total-steps", 512, *common)[0] == 0
    # As a run started before a setting existed: it resumes with the setting at its default.
    config = json.loads((out / "config.json").read_text())
    del config["hyperparameters"]["fisher_precision"]
    # and as one that carries a setting since retired, at the value at which it changed nothing
    config["hyperparameters"]["surrogate_clip"] = None
    (out / "config.json").write_text(json.dumps(config))
    code, err = in_process(capsys, "train", "--total-steps", 1024, "--resume", *common)
    assert code == 0, err
    progress = pd.read_csv(out / "progress.csv")
    assert list(progress["iteration"]) == [1, 2, 3, 4]
    assert list(progress["env_steps"]) == [256, 512, 768, 1024]
    code, err = in_process(capsys, "train", "--total-steps", 1024, "--resume", *common, "--max-kl", 0.05)
    assert code == 2 and "max_kl" in err


def test_a_killed_run_leaves_loadable_checkpoints_and_resumes(tmp_path):
    out = tmp_path / "run"
    args = [
        QNTRPO_BIN,
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "qntrpo",
        "--batch-size",
        "256",
        "--n-envs",
        "2",
        "--total-steps",
        str(256 * 40),
        "--checkpoint-every",
        "1",
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "checkpoints").glob("*.pt"))) < 3:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    checkpoints = sorted((out / "checkpoints").glob("*.pt"))
    assert len(checkpoints) >= 3 and not (out / "model.pt").exists()
    for path in checkpoints[:-1]:
        QNTRPO.load(path).evaluate(episodes=1)
    res = qntrpo("evaluate", checkpoints[-1], "--episodes", 1, "--json")  # the newest, as a user would
    assert res.returncode == 0, res.stderr
    res = subprocess.run([*args, "--resume"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    progress = pd.read_csv(out / "progress.csv")
    assert list(progress["iteration"]) == list(range(1, 41))
    assert progress["env_steps"].is_monotonic_increasing


BAD_TRAIN = [
    (["--env", "Hoper-v5"], "Hopper-v5"),
    (["--env", "Blackjack-v1"], "observation space"),
    (["--accept-ratio", "0.8", "--expand-ratio", "0.75"], "--accept-ratio"),
    (["--expand-factor", "1"], "--expand-factor"),
    (["--max-radius", "0"], "--max-radius"),
    (["--max-radius", "nan"], "--max-radius"),
    (["--inner-iterations", "0"], "--inner-iterations"),
    (["--batch-size", "0"], "--batch-size"),
    (["--batch-size", "ten"], "--batch-size"),
    (["--gamma", "1.5"], "--gamma"),
    (["--gae-lambda", "-0.1"], "--gae-lambda"),
    (["--max-kl", "0.01"], "--max-kl applies to --algo trpo"),
    (["--inner-kl-limit", "none", "--ratio-limit", "none"], "no guard is set: set --inner-kl-limit"),
    (["--total-steps", "-5"], "--total-steps"),
    (["--seed", "x"], "--seed"),
    (["--frobnicate", "1"], "unrecognized arguments"),
]


@pytest.mark.parametrize("extra, needle", BAD_TRAIN, ids=[" ".join(e) for e, _ in BAD_TRAIN])
def test_bad_train_input_is_refused_in_one_line_before_anything_is_written(tmp_path, capsys, extra, needle):
    # In this process, through the command's own entry point: the refusals are the same code either way, and
    # twenty interpreter start-ups would dominate the suite (the binary itself refuses in the next test).
    from qntrpo.cli import main

    out = tmp_path / "never"
    base = {"--env": "CartPole-v1", "--algo": "qntrpo", "--total-steps": "1000", "--out": str(out)}
    for flag_, value in zip(extra[::2], extra[1::2]):
        base[flag_] = value
    argv = [x for kv in base.items() for x in kv]
    assert main(["train", *argv]) == 2
    stderr = capsys.readouterr().err
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    assert needle in lines[0]
    assert not out.exists()


def test_existing_output_directory_needs_overwrite(tmp_path):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    res = qntrpo("train", "--env", "CartPole-v1", "--algo", "trpo", "--total-steps", 100, "--out", out)
    assert res.returncode == 2 and "--overwrite" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert (out / "keep.txt").read_text() == "mine"


def test_missing_and_corrupt_checkpoints_are_refused(tmp_path, capsys):
    code, err = in_process(capsys, "evaluate", tmp_path / "nothing.pt")
    assert code == 2 and "no checkpoint" in err
    empty = tmp_path / "empty-run"
    empty.mkdir()
    code, err = in_process(capsys, "evaluate", empty)
    assert code == 2 and "no model.pt" in err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00" * 100)
    code, err = in_process(capsys, "evaluate", bad)
    assert code == 2 and "corrupt" in err and len(err.strip().splitlines()) == 1


def test_the_usage_guide_lists_the_progress_columns_and_a_run_writes_exactly_them(tmp_path):
    from qntrpo.algos import ALGORITHMS, markdown_table
    from qntrpo.engine.progress import column_names

    assert markdown_table() in (Path(__file__).parents[1] / "docs" / "usage.md").read_text()
    for algo in ("trpo", "qntrpo"):
        out = tmp_path / algo
        res = qntrpo(
            "train",
            "--env",
            "CartPole-v1",
            "--algo",
            algo,
            "--total-steps",
            128,
            "--batch-size",
            64,
            "--n-envs",
            2,
            "--out",
            out,
            "--no-progress",
        )
        assert res.returncode == 0, res.stderr
        assert list(pd.read_csv(out / "progress.csv").columns) == column_names(ALGORITHMS[algo].details_class)


def test_train_without_algo_trains_qntrpo(tmp_path, capsys):
    """A tool named for one algorithm runs it by default: ``qntrpo train --env ...`` is QNTRPO."""
    out = tmp_path / "run"
    args = ["train", "--env", "CartPole-v1", "--total-steps", 512, "--batch-size", 256, "--no-progress"]
    code, err = in_process(capsys, *args, "--out", out)
    assert code == 0, err
    assert json.loads((out / "config.json").read_text())["algo"] == "qntrpo"
