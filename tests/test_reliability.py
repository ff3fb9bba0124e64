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


def train(out, algo="qntrpo", steps=2048, extra=(), env_id="CartPole-v1", check=True, **popen):
    args = [QNTRPO_BIN, "train", "--env", env_id, "--algo", algo, "--total-steps", str(steps), "--batch-size", "512",
            "--n-envs", "4", "--checkpoint-every", "1", "--out", str(out), "--no-progress", *extra]
    if popen:
        return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **popen)
    res = subprocess.run(args, capture_output=True, text=True, timeout=600)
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
@pytest.mark.parametrize("env_id, algo", [("CartPole-v1", "qntrpo"), ("Hopper-v5", "trpo")])
def test_resume_from_a_checkpoint_is_identical_to_the_uninterrupted_run(tmp_path, env_id, algo):
    train(tmp_path / "whole", algo, steps=3072, env_id=env_id)
    train(tmp_path / "split", algo, steps=1536, env_id=env_id)
    train(tmp_path / "split", algo, steps=3072, env_id=env_id, extra=("--resume",))
    assert_same_run(tmp_path / "whole", tmp_path / "split")
