"""Hostile environments, with real Gymnasium envs (tests/qntrpo_test_envs.py) and the real CLI: what an env
returns or does that no run can use stops the run in one line naming the env and the step, and spaces that
could not be held in memory, or read at all, are refused in one line before anything is built."""

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import torch

from qntrpo import TRPO
from qntrpo.cli import main
from qntrpo.errors import ConfigError
from qntrpo.policy.envs import cnn_sizes, footprint, image_chw
from qntrpo.policy.policies import cnn
from qntrpo.policy.spaces import ObservationLayout

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")
TEST_ENV_PATH = {"PYTHONPATH": str(Path(__file__).parent)}


def train_argv(env, out, *extra, steps=256):
    return [
        "train",
        "--env",
        f"qntrpo_test_envs:{env}",
        "--algo",
        "trpo",
        "--total-steps",
        str(steps),
        "--batch-size",
        "64",
        "--n-envs",
        "1",
        "--checkpoint-every",
        "1",
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]


def error_line(err):
    """The one error line of a run's stderr (its other lines are the progress lines), with no traceback."""
    assert "Traceback" not in err, err
    errors = [line for line in err.strip().splitlines() if line.startswith("qntrpo: error")]
    assert len(errors) == 1 and err.strip().splitlines()[-1] == errors[0], err
    return errors[0]


def checkpoints(out):
    return sorted(p.name for p in (out / "checkpoints").iterdir())


# ------------------------------------------------------------------------------ what an env returns or does
@pytest.mark.parametrize("workers", ["1", "2"])
@pytest.mark.parametrize(
    ("env", "needle"),
    [
        ("HugeReward-v0", "returned a reward of 1e+308 (env 0, in step 36 of this batch), beyond the ±1e30"),
        ("HugeObservation-v0", "returned an observation whose entry 1 is 1e+308 (env 0, in step 36 of this batch)"),
        ("ShapeChange-v0", "returned an observation of shape (4,) from step (env 0, in step 36 of this batch)"),
    ],
)
def test_a_value_the_run_cannot_hold_stops_it_naming_the_iteration_env_and_step(tmp_path, capsys, env, needle, workers):
    # The env's 100th step is the 36th of the second batch of 64; the first iteration was checkpointed.
    out = tmp_path / "run"
    argv = train_argv(env, out, "--n-envs", workers, "--n-workers", workers, "--batch-size", str(64 * int(workers)))
    assert main(argv) == 1
    line = error_line(capsys.readouterr().err)
    assert f"iteration 2: environment qntrpo_test_envs:{env} {needle}" in line, line
    assert checkpoints(out) == ["iter-000001.pt"]
    assert TRPO.load(out / "checkpoints" / "iter-000001.pt").iteration == 1


def test_an_env_that_exits_ends_the_run_with_a_failure_and_keeps_its_checkpoints(tmp_path):
    out = tmp_path / "run"
    res = subprocess.run(
        [QNTRPO_BIN, *train_argv("ExitingStep-v0", out)], capture_output=True, text=True, timeout=300,
        env={**os.environ, **TEST_ENV_PATH},
    )  # fmt: skip
    assert res.returncode == 1, res.stderr
    line = error_line(res.stderr)
    assert "iteration 3: environment qntrpo_test_envs:ExitingStep-v0 exited in step (SystemExit(0), env 0" in line
    assert "--resume" in line
    assert checkpoints(out) == ["iter-000001.pt", "iter-000002.pt"]
    assert not (out / "model.pt").exists()


def test_a_run_an_env_exited_resumes_from_its_checkpoint(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(train_argv("ExitingStep-v0", out)) == 1
    error_line(capsys.readouterr().err)
    # Resumed, it continues from iteration 2's checkpoint (the env's state too), so the env exits again in
    # the same iteration: the run is not locked, and nothing was lost.
    assert main([*train_argv("ExitingStep-v0", out), "--resume"]) == 1
    assert "iteration 3: environment qntrpo_test_envs:ExitingStep-v0 exited" in error_line(capsys.readouterr().err)
    assert checkpoints(out) == ["iter-000001.pt", "iter-000002.pt"]


@pytest.mark.parametrize("workers", ["1", "2"])
def test_an_env_raising_another_base_exception_stops_the_run(tmp_path, capsys, workers):
    out = tmp_path / "run"
    argv = train_argv("AbortingStep-v0", out, "--n-envs", workers, "--n-workers", workers)
    assert main(argv) == 1
    line = error_line(capsys.readouterr().err)
    assert "iteration 1: environment qntrpo_test_envs:AbortingStep-v0 raised in step: EnvAbort: gave up" in line


# ---------------------------------------------------------------------------------------- spaces refused
@pytest.mark.parametrize(
    ("env", "needles"),
    [
        ("HugeDiscreteAct-v0", ["would need about", "PiB of memory", "for its parameters", "fewer actions"]),
        ("HugeDiscreteObs-v0", ["would need about", "PiB of memory", "smaller observation"]),
        ("HugeBoxObs-v0", ["would need about", "TiB of memory", "GiB for its parameters", "20000000 observation"]),
        ("HugeBoxAct-v0", ["would need about", "GiB for its parameters", "20000000 action outputs"]),
        ("HugeImageObs-v0", ["would need about", "TiB of memory", "smaller images", "ResizeObservation"]),
        ("TinyImageObs-v0", ["image observation of 2×2 pixels", "3×3 filters", "ResizeObservation"]),
        ("TinyImageInDict-v0", ["image observation at key 'screen' of 40×2 pixels", "3×3 filters"]),
        ("EmptyBoxAct-v0", ["empty action space", "at least one action"]),
        ("EmptyMultiDiscreteAct-v0", ["empty action space", "at least one action"]),
        ("EmptyBoxObs-v0", ["empty observation space", "give the env an observation"]),
    ],
)
def test_spaces_that_could_not_be_held_or_read_are_refused_before_any_work(tmp_path, capsys, env, needles):
    out = tmp_path / "run"
    argv = ["train", "--env", f"qntrpo_test_envs:{env}", "--algo", "trpo", "--total-steps", "100", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    (line,) = err.strip().splitlines()
    assert line.startswith(f"qntrpo: error: environment 'qntrpo_test_envs:{env}'"), line
    for needle in needles:
        assert needle in line, (needle, line)
    assert not out.exists()


def test_the_estimate_follows_the_batch_size_and_suggests_one_that_fits(capsys):
    # 200k observation entries: 0.4 GB of networks, and 6.4 MB a step of the batch, refused at 10⁷ steps
    # (64 TB) with a batch size that fits; built at 64 steps.
    with pytest.raises(ConfigError, match=r"TiB of memory") as caught:
        TRPO("qntrpo_test_envs:WideBoxObs-v0", batch_size=10**7)
    message = str(caught.value)
    assert "for a batch of batch_size=10000000 steps; lower batch_size (e.g. batch_size=" in message, message
    suggested = int(message.split("(e.g. batch_size=")[1].split(")")[0])
    TRPO("qntrpo_test_envs:WideBoxObs-v0", batch_size=min(suggested, 64), n_envs=1).close()
    argv = ["train", "--env", "qntrpo_test_envs:WideBoxObs-v0", "--algo", "trpo", "--total-steps", "100"]
    assert main([*argv, "--batch-size", "1e7", "--out", "run"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "lower --batch-size (e.g. --batch-size " in line, line
    assert not Path("run").exists()
    # A Box of 2e7 observations needs 20M × 64 weights in each network: about 9.5 GiB each in float64.
    need = footprint(gym.spaces.Box(-1, 1, (20_000_000,)), 2, 1, 0, (64, 64), 1)
    assert 2 * 9.5 * 2**30 < need.parameters < 2 * 9.6 * 2**30


@pytest.mark.parametrize("shape", [(3, 3, 1), (10, 10, 4), (4, 10, 10), (36, 36, 1), (84, 84, 4), (50, 37, 3)])
def test_the_encoder_estimate_counts_what_the_encoder_builds(shape):
    (part,) = ObservationLayout(gym.spaces.Box(0, 255, shape, dtype="uint8")).images
    assert image_chw(shape) == part.chw
    net, features = cnn(part)
    params, estimated, _ = cnn_sizes(part.chw)
    assert (params, estimated) == (sum(p.numel() for p in net.parameters()), features)
    assert net(torch.zeros(1, *part.chw, dtype=torch.float64)).shape == (1, features)
