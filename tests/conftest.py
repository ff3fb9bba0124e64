import os

import pytest
import torch

torch.set_num_threads(1)

import qntrpo_test_envs  # noqa: E402, F401  (registers the test environments, after the thread setting)


@pytest.fixture(autouse=True)
def _in_tmp_cwd(tmp_path, monkeypatch):
    """Run every test in its own directory, so MuJoCo's MUJOCO_LOG.TXT and any output stay out of the repo."""
    monkeypatch.chdir(tmp_path)
    os.environ.setdefault("MPLBACKEND", "Agg")
