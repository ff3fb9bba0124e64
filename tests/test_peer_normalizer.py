"""The sb3 peers' observation statistics learning once per rollout (``obs_norm_update: rollout``), as the
engine's do: a rollout is normalised by the statistics from before it, which then take the whole rollout."""

import json
import pickle
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

import gymnasium as gym
from stable_baselines3.common.running_mean_std import RunningMeanStd as SB3RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from qntrpo.sb3 import RolloutMeanStd


def _seen(env, steps, rng):
    """Normalised and raw observations of ``steps`` random steps after a reset, as VecNormalize gives them."""
    normalised, raw = [env.reset()], [env.get_original_obs()]
    for _ in range(steps):
        obs, _, _, _ = env.step(rng.uniform(-2, 2, size=(env.num_envs, 1)).astype(np.float32))
        normalised.append(obs)
        raw.append(env.get_original_obs())
    return np.concatenate(normalised), np.concatenate(raw)


def test_a_rollout_is_normalised_by_the_statistics_before_it_and_then_folded_in_as_one_batch():
    env = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2), gamma=0.99)
    env.seed(0)
    env.obs_rms = RolloutMeanStd((3,))
    rng = np.random.default_rng(0)

    normalised, raw = _seen(env, 50, rng)
    # The first rollout passes through unnormalised (mean 0, variance 1), as the engine's first batch does.
    np.testing.assert_allclose(normalised, np.clip(raw / np.sqrt(1 + env.epsilon), -10, 10), rtol=1e-6)
    assert env.obs_rms.count == pytest.approx(1e-4)

    env.obs_rms.end_rollout()
    reference = SB3RunningMeanStd(shape=(3,))  # SB3's own statistics, given the rollout in one update
    reference.update(raw.astype(np.float64))
    np.testing.assert_allclose(env.obs_rms.mean, reference.mean, rtol=1e-12)
    np.testing.assert_allclose(env.obs_rms.var, reference.var, rtol=1e-12)
    assert env.obs_rms.count == pytest.approx(reference.count) and env.obs_rms.pending == []

    # The second rollout is normalised by the first one's statistics throughout, however far it goes.
    mean, var = env.obs_rms.mean.copy(), env.obs_rms.var.copy()
    normalised, raw = [], []
    for _ in range(30):
        obs, _, _, _ = env.step(rng.uniform(-2, 2, size=(2, 1)).astype(np.float32))
        normalised.append(obs)
        raw.append(env.get_original_obs())
    expected = np.clip((np.concatenate(raw) - mean) / np.sqrt(var + env.epsilon), -10, 10)
    np.testing.assert_allclose(np.concatenate(normalised), expected, rtol=1e-5, atol=1e-6)


def test_sb3s_own_statistics_move_within_a_rollout():
    # What the rollout timing changes: VecNormalize's statistics normalise the same steps differently.
    env = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2), gamma=0.99)
    env.seed(0)
    normalised, raw = _seen(env, 50, np.random.default_rng(0))
    assert np.abs(normalised - np.clip(raw / np.sqrt(1 + env.epsilon), -10, 10)).max() > 0.1


def test_a_peer_run_learns_its_statistics_per_rollout_and_refuses_to_resume_with_the_other_timing(tmp_path):
    algo = "sb3-qntrpo"
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "qntrpo.experiments.peer", "--algo", algo, "--env", "Pendulum-v1", "--out", str(out)]
    small = ["--n-envs", "1", "--n-steps", "256", "--n-critic-updates", "2", "--eval-every", "1000"]
    res = subprocess.run(
        [*cmd, "--total-steps", "512", *small, "--checkpoint-every", "1", "--obs-norm-update", "rollout"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "config.json").read_text())["hyperparameters"]["obs_norm_update"] == "rollout"
    stats = pickle.loads((out / "model-vecnormalize.pkl").read_bytes()).obs_rms  # made here, by this test
    assert isinstance(stats, RolloutMeanStd) and stats.pending == [] and stats.count > 512
    res = subprocess.run([*cmd, "--total-steps", "1024", *small, "--resume"], capture_output=True, text=True)
    assert res.returncode == 2, res.stderr
    assert "started with rollout; resume it with --obs-norm-update rollout" in res.stderr, res.stderr
    assert len((out / "progress.csv").read_text().splitlines()) == 1 + 2  # the refused resume wrote nothing
