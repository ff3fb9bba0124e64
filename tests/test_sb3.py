"""qntrpo.sb3.QNTRPO: sb3-contrib's TRPO with QNTRM as its policy step, in Stable-Baselines3's own tools."""

import inspect

import numpy as np
import pytest
import torch

pytest.importorskip("sb3_contrib")

import gymnasium as gym
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from qntrpo.errors import ConfigError
from qntrpo.rl.config import QNTRPO_STEP_SETTINGS, QNTRPOConfig
from qntrpo.rl.presets import PRESETS
from qntrpo.sb3 import QNTRPO


@pytest.mark.slow
def test_learns_inverted_pendulum_with_vecnormalize_and_logs_its_solver():
    env = VecNormalize(DummyVecEnv([lambda: gym.make("InvertedPendulum-v5")] * 2), gamma=0.99, norm_reward=False)
    model = QNTRPO("MlpPolicy", env, n_steps=1024, seed=0, device="cpu", final_kl_limit=0.02)
    model.learn(20_480)  # solved from 16k steps on
    assert {"train/bfgs_updates", "train/steps_dogleg", "train/final_radius", "train/kl_divergence_loss"} <= set(
        model.logger.name_to_value
    )
    env.training = False
    mean, _ = evaluate_policy(model, env, n_eval_episodes=5, deterministic=True)
    assert mean >= 950, mean


@pytest.mark.slow
def test_learns_cartpole_with_discrete_actions():
    model = QNTRPO(
        "MlpPolicy", "CartPole-v1", n_steps=512, gae_lambda=0.98, seed=0, device="cpu", final_kl_limit=0.01,
        inner_iterations=3,
    )  # fmt: skip
    model.learn(20_000)
    mean, _ = evaluate_policy(model, gym.make("CartPole-v1"), n_eval_episodes=10, deterministic=True)
    assert mean >= 475, mean


def test_save_load_gives_the_same_actions_and_a_seed_repeats(tmp_path):
    def trained():
        model = QNTRPO("MlpPolicy", "Pendulum-v1", n_steps=256, seed=3, device="cpu", inner_iterations=3)
        return model.learn(512)

    a, b = trained(), trained()
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters()):
        assert torch.equal(pa, pb)
    a.save(tmp_path / "model.zip")
    loaded = QNTRPO.load(tmp_path / "model.zip", device="cpu")
    obs = np.random.default_rng(0).normal(size=(7, 3)).astype(np.float32)
    np.testing.assert_array_equal(a.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert loaded.qntrm_settings["inner_iterations"] == 3


def test_its_step_defaults_are_the_papers():
    """As sb3-contrib's TRPO keeps the paper's defaults, QNTRPO's step settings default to the paper preset's,
    not to the library's guarded defaults (rl-zoo's hyperparams/qntrpo.yml holds the tuned ones)."""
    paper = QNTRPOConfig.from_dict(PRESETS["paper"].resolve("qntrpo", "Hopper-v5"))
    signature = inspect.signature(QNTRPO.__init__).parameters
    assert {name: signature[name].default for name in QNTRPO_STEP_SETTINGS} == {
        name: getattr(paper, name) for name in QNTRPO_STEP_SETTINGS
    }


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"max_radius": -1.0}, "max_radius"),
        ({"initial_radius": 0.5}, "initial_radius"),
        ({"trust_region": "box"}, "trust_region"),
        ({"cg_damping": -0.1}, "cg_damping"),
        ({"entropy_drop_limit": 0.01}, "Box actions.*remove entropy_drop_limit"),
        ({"log_std_step": "trpo", "inner_kl_limit": 0.01}, "Box actions.*remove log_std_step"),
    ],
)
def test_bad_arguments_are_refused_naming_the_argument(kwargs, name):
    with pytest.raises(ConfigError, match=name) as raised:
        QNTRPO("MlpPolicy", "CartPole-v1", device="cpu", **kwargs)
    assert "--" not in str(raised.value)


def test_the_entropy_bound_holds_each_policy_step_to_its_limit():
    """Four policy steps on Pendulum: unbounded, QNTRM narrows σ fast; bounded, the mean log-std falls by at
    most the limit per step (it starts at 0)."""
    log_std = {}
    for limit in (None, 1e-3):
        model = QNTRPO(
            "MlpPolicy", "Pendulum-v1", n_steps=256, seed=0, device="cpu", max_radius=0.4, entropy_drop_limit=limit
        )
        model.learn(1024)
        log_std[limit] = float(model.policy.log_std.mean())
    assert log_std[None] < -0.05
    assert log_std[1e-3] >= -4e-3 - 1e-9
