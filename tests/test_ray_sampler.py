"""One run's sampling on the actors of a real Ray cluster on loopback: the serial sampler's transitions,
a SIGKILLed actor replaced mid-segment, and `qntrpo train --ray-address` equal to a local run."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

# With `make test`'s two pytest workers, every test of a Ray cluster runs on one of them: `ray stop --force`
# ends every cluster of the machine.
pytestmark = pytest.mark.xdist_group("ray")

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")

SCRIPT = textwrap.dedent(
    """
    import os, signal, sys, threading

    import numpy as np
    import torch

    from qntrpo.policy.envs import inspect_env
    from qntrpo.policy.normalizers import RunningMeanStd
    from qntrpo.policy.policies import GaussianPolicy
    from qntrpo.sampling.ray_sampler import RaySampler
    from qntrpo.policy.behaviour import BehaviourPolicy
    from qntrpo.sampling.gymnasium_sampler import Sampler

    torch.manual_seed(0)
    info = inspect_env("Hopper-v5")
    policy = BehaviourPolicy.from_module(GaussianPolicy(info.obs_dim, info.act_dim, (16,)))
    normalizer = RunningMeanStd(info.obs_dim)
    serial = Sampler("Hopper-v5", 4, 11, info.action_low, info.action_high)
    remote = RaySampler("Hopper-v5", 4, 11, 2, info.action_low, info.action_high, address=sys.argv[1])
    victim = int(__import__("ray").get(remote.actors[0].pid.remote()))
    for segment, steps in enumerate((300, 4000, 300)):
        if segment == 1:  # kill actor 0 while it collects the long segment
            threading.Timer(0.3, os.kill, (victim, signal.SIGKILL)).start()
        a, b = serial.collect(policy, normalizer, steps), remote.collect(policy, normalizer, steps)
        for name in ("raw_obs", "obs", "actions", "rewards", "terminated", "truncated", "final_obs", "last_obs"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name}, segment {segment}")
        assert a.episode_returns == b.episode_returns and a.episode_lengths == b.episode_lengths
        assert len(a.episode_returns) > 0
    new = int(__import__("ray").get(remote.actors[0].pid.remote()))
    print(f"replacements={remote.replacements} new_actor={new != victim}")
    remote.close()
    """
)


@pytest.mark.slow
def test_a_ray_sampler_gives_the_serial_transitions_and_replaces_a_killed_actor(shared_ray_cluster):
    address, env = shared_ray_cluster
    res = subprocess.run([sys.executable, "-c", SCRIPT, address], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "replacements=1 new_actor=True" in res.stdout, res.stdout + res.stderr


@pytest.mark.slow
def test_train_on_ray_actors_equals_a_local_run(tmp_path, shared_ray_cluster):
    address, env = shared_ray_cluster
    common = ["train", "--algo", "qntrpo", "--env", "Hopper-v5", "--seed", "3", "--batch-size", "512", "--n-envs", "4"]
    common += ["--total-steps", "1024", "--inner-iterations", "3", "--no-progress"]
    runs = {}
    for name, where in (("local", ["--n-workers", "2"]), ("ray", ["--ray-address", address])):
        out = tmp_path / name
        res = subprocess.run(
            [QNTRPO_BIN, *common, *where, "--out", str(out)], env=env, capture_output=True, text=True, timeout=300
        )
        assert res.returncode == 0, res.stdout + res.stderr
        runs[name] = torch.load(out / "model.pt", weights_only=False)
    for key, value in runs["local"]["policy"].items():
        torch.testing.assert_close(runs["ray"]["policy"][key], value, rtol=0, atol=0)


def test_a_ray_address_with_no_cluster_is_refused_before_any_work(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "run"
    cmd = [QNTRPO_BIN, "train", "--algo", "trpo", "--env", "Hopper-v5", "--total-steps", "512"]
    cmd += ["--ray-address", "127.0.0.1:1"]
    res = subprocess.run([*cmd, "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "--ray-address" in res.stderr and "ray start --head" in res.stderr, res.stderr
    assert not (out / "progress.csv").exists()
