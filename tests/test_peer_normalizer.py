"""VecNormalize's observation statistics learning once per rollout (``obs_norm_update: rollout``), as the
engine's do: a rollout is normalised by the statistics from before it, which then take the whole rollout. The
default of qntrpo.integrations.sb3.QNTRPO and of the sb3-qntrpo peer; the sb3-trpo peer takes it as a setting."""

import itertools
import json
import pickle
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

import gymnasium as gym
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.running_mean_std import RunningMeanStd as SB3RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from qntrpo.errors import ConfigError
from qntrpo.integrations.sb3 import QNTRPO, RolloutMeanStd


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


class StatisticsSeen(BaseCallback):
    """The observation mean VecNormalize normalised each step by, per rollout."""

    def _on_training_start(self) -> None:
        self.rollouts: list[list[np.ndarray]] = []

    def _on_rollout_start(self) -> None:
        self.rollouts.append([])

    def _on_step(self) -> bool:
        self.rollouts[-1].append(self.training_env.obs_rms.mean.copy())
        return True


def _pendulums(steps_before: int = 0):
    env = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 2), gamma=0.99)
    env.seed(0)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(steps_before):  # statistics learned at every step, before the model sees the env
        env.step(rng.uniform(-2, 2, size=(2, 1)).astype(np.float32))
    return env


def _learn(env, **kwargs):
    model = QNTRPO("MlpPolicy", env, n_steps=64, batch_size=64, n_critic_updates=1, seed=0, device="cpu", **kwargs)
    seen = StatisticsSeen()
    model.learn(3 * 2 * 64, callback=seen)
    return model, [np.array(rollout) for rollout in seen.rollouts]


def test_the_class_learns_the_statistics_once_per_rollout_by_default_from_what_they_had_learned():
    env = _pendulums(steps_before=20)
    learned = (env.obs_rms.mean.copy(), env.obs_rms.count)
    model, rollouts = _learn(env)
    assert model.obs_norm_update == "rollout" and len(rollouts) == 3
    np.testing.assert_array_equal(rollouts[0][0], learned[0])  # what VecNormalize had learned is kept
    for before, rollout in itertools.pairwise(rollouts):
        assert (rollout == rollout[0]).all()  # one set of statistics normalises a whole rollout
        assert not np.allclose(rollout[0], before[0])  # and the rollout before it was then folded in
    # After learn, SB3's own statistics again, holding every observation VecNormalize gave: the reset
    # before learn and 2 per step; so stepping the env outside learn updates them at once, as SB3's do.
    stats = env.obs_rms
    assert type(stats) is SB3RunningMeanStd and stats.count == pytest.approx(learned[1] + 2 + 3 * 2 * 64)
    env.step(np.zeros((2, 1), dtype=np.float32))
    assert env.obs_rms.count == pytest.approx(learned[1] + 2 + 3 * 2 * 64 + 2)


def test_the_class_with_step_learns_as_vecnormalize_does_and_both_load_with_their_timing(tmp_path):
    env = _pendulums()
    env.obs_rms = RolloutMeanStd.holding(env.obs_rms)  # as a per-rollout model leaves it
    model, rollouts = _learn(env, obs_norm_update="step")
    assert type(env.obs_rms) is SB3RunningMeanStd  # SB3's own again: nothing is left pending
    assert not (rollouts[1] == rollouts[1][0]).all()  # the statistics move within a rollout
    model.save(tmp_path / "step.zip")
    assert QNTRPO.load(tmp_path / "step.zip", device="cpu").obs_norm_update == "step"


def test_statistics_pickle_as_sb3s_own_so_a_saved_vecnormalize_loads_without_qntrpo(tmp_path):
    stats = RolloutMeanStd.holding(_pendulums(steps_before=20).obs_rms)
    stats.update(np.ones((2, 3)))  # a rollout under way: its observations are not the statistics yet
    loaded = pickle.loads(pickle.dumps(stats))
    assert type(loaded) is SB3RunningMeanStd and b"qntrpo" not in pickle.dumps(stats)
    np.testing.assert_array_equal(loaded.mean, stats.mean)
    np.testing.assert_array_equal(loaded.var, stats.var)
    assert loaded.count == stats.count


def test_another_timing_is_refused_naming_the_argument_and_a_model_saved_before_it_trains_per_step(tmp_path):
    with pytest.raises(ConfigError, match=r"obs_norm_update must be 'rollout' .* or 'step' .*, not 'batch'"):
        QNTRPO("MlpPolicy", "Pendulum-v1", device="cpu", obs_norm_update="batch")
    model = QNTRPO("MlpPolicy", "Pendulum-v1", device="cpu")
    model.save(tmp_path / "model.zip", exclude=["obs_norm_update"])  # as a model saved before the setting
    assert QNTRPO.load(tmp_path / "model.zip", device="cpu").obs_norm_update == "step"
    assert QNTRPO.load(tmp_path / "model.zip", device="cpu", obs_norm_update="rollout").obs_norm_update == "rollout"
    with pytest.raises(ConfigError, match="not 'batch'"):
        QNTRPO.load(tmp_path / "model.zip", device="cpu", obs_norm_update="batch")


def test_a_peer_run_learns_its_statistics_per_rollout_by_default_and_refuses_to_resume_with_the_other_timing(
    tmp_path,
):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "qntrpo.integrations.peer", "--algo", "sb3-qntrpo", "--env", "Pendulum-v1"]
    cmd += ["--out", str(out), "--n-envs", "1", "--n-steps", "256", "--n-critic-updates", "2", "--eval-every", "1000"]
    res = subprocess.run([*cmd, "--total-steps", "512", "--checkpoint-every", "1"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "config.json").read_text())["hyperparameters"]["obs_norm_update"] == "rollout"
    stats = pickle.loads((out / "model-vecnormalize.pkl").read_bytes()).obs_rms  # made here, by this test
    assert type(stats) is SB3RunningMeanStd and stats.count > 512  # SB3's own: loads without qntrpo
    res = subprocess.run(
        [*cmd, "--total-steps", "1024", "--resume", "--obs-norm-update", "step"], capture_output=True, text=True
    )
    assert res.returncode == 2, res.stderr
    assert "started with rollout; resume it with --obs-norm-update rollout" in res.stderr, res.stderr
    assert len((out / "progress.csv").read_text().splitlines()) == 1 + 2  # the refused resume wrote nothing


def test_a_dict_space_learns_statistics_per_rollout_for_each_key_it_normalises():
    from stable_baselines3.common.env_util import make_vec_env

    env = VecNormalize(make_vec_env("CueDict-v0", n_envs=2, seed=0), norm_obs_keys=["noise"])
    model = QNTRPO("MultiInputPolicy", env, n_steps=64, batch_size=64, n_critic_updates=1, device="cpu")
    seen = []
    model.learn(256, callback=lambda local, _: seen.append(dict(env.obs_rms)) or True)
    assert list(env.obs_rms) == ["noise"] and all(isinstance(stats["noise"], RolloutMeanStd) for stats in seen)
    assert env.obs_rms["noise"].count == pytest.approx(1e-4 + 2 + 2 * 128)
