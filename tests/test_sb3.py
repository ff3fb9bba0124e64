"""qntrpo.integrations.sb3.QNTRPO: sb3-contrib's TRPO with QNTRM as its policy step, in Stable-Baselines3's own
tools."""

import dataclasses

import numpy as np
import pytest
import torch

pytest.importorskip("sb3_contrib")

import gymnasium as gym
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from qntrpo.algos.qntrpo import QNTRPO_STEP_SETTINGS, QNTRPOConfig
from qntrpo.errors import ConfigError
from qntrpo.integrations.sb3 import QNTRPO
from qntrpo.settings.presets import PRESETS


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
    # The paper's step with the final KL check, three inner iterations: CartPole within 20k steps.
    model = QNTRPO(
        "MlpPolicy", "CartPole-v1", n_steps=512, gae_lambda=0.98, seed=0, device="cpu", preset="paper",
        final_kl_limit=0.01, inner_iterations=3,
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


def test_its_step_defaults_are_the_librarys_and_the_paper_preset_gives_the_papers():
    """One default everywhere: QNTRPO("MlpPolicy", env) takes QNTRPOConfig()'s step, as qntrpo train and
    qntrpo.QNTRPO do; preset="paper" the paper's, with the arguments given on top."""
    library = QNTRPOConfig()
    model = QNTRPO("MlpPolicy", "Pendulum-v1", device="cpu")
    assert model.qntrm_settings == {name: getattr(library, name) for name in QNTRPO_STEP_SETTINGS}
    paper = QNTRPOConfig.from_dict(PRESETS["paper"].resolve("qntrpo", "Pendulum-v1"))
    model = QNTRPO("MlpPolicy", "Pendulum-v1", device="cpu", preset="paper", inner_iterations=4)
    assert model.qntrm_settings == {
        **{name: getattr(paper, name) for name in QNTRPO_STEP_SETTINGS},
        "inner_iterations": 4,
    }
    assert model.qntrm_settings != {name: getattr(library, name) for name in QNTRPO_STEP_SETTINGS}


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"max_radius": -1.0}, "max_radius"),
        ({"initial_radius": 0.5}, "initial_radius"),
        ({"cg_damping": -0.1}, "cg_damping"),
        ({"preset": "fast"}, "unknown preset 'fast'"),
    ],
)
def test_bad_arguments_are_refused_naming_the_argument(kwargs, name):
    with pytest.raises(ConfigError, match=name) as raised:
        QNTRPO("MlpPolicy", "CartPole-v1", device="cpu", **kwargs)
    assert "--" not in str(raised.value)


@pytest.mark.parametrize(
    ("env_id", "policy"),
    [
        ("CueMultiDiscrete-v0", "MlpPolicy"),
        ("CueMultiBinary-v0", "MlpPolicy"),
        ("CueDict-v0", "MultiInputPolicy"),
        ("CueImage-v0", "CnnPolicy"),
    ],
)
def test_every_space_sb3s_trpo_takes_learns_within_the_kl_bound_and_loads_to_the_same_actions(env_id, policy, tmp_path):
    """MultiDiscrete and MultiBinary actions, Dict observations, images: a cue each step, answered right
    for a reward of 1 (a random answer earns about half)."""
    model = QNTRPO(policy, env_id, n_steps=256, seed=0, device="cpu")
    model.learn(1536)
    assert 0.0 < model.logger.name_to_value["train/kl_divergence_loss"] <= QNTRPOConfig().final_kl_limit
    mean, _ = evaluate_policy(model, gym.make(env_id), n_eval_episodes=10, deterministic=True)
    assert mean >= 0.9 * 8, mean
    model.save(tmp_path / "model.zip")
    loaded = QNTRPO.load(tmp_path / "model.zip", device="cpu")
    env = gym.make(env_id)
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(
            model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
        )


@pytest.mark.parametrize(
    ("env_id", "policy", "kwargs", "analytic"),
    [
        ("Reacher-v5", "MlpPolicy", {}, True),  # SB3's default: tanh layers, a Gaussian (2 actions), a free log σ
        (
            "Pendulum-v1",
            "MlpPolicy",
            {"policy_kwargs": {"activation_fn": torch.nn.ReLU, "net_arch": [32, 16, 8]}},
            True,
        ),
        ("Pendulum-v1", "MlpPolicy", {"policy_kwargs": {"net_arch": {"pi": [], "vf": [16]}}}, True),  # no hidden layer
        ("Pendulum-v1", "MlpPolicy", {"policy_kwargs": {"share_features_extractor": False}}, True),
        ("CartPole-v1", "MlpPolicy", {}, True),  # a softmax
        ("FrozenLake-v1", "MlpPolicy", {}, True),  # a Discrete observation, one-hot before the MLP
        ("CueImageSmall-v0", "MlpPolicy", {}, True),  # an image, scaled to [0, 1] and flattened
        ("Pendulum-v1", "MlpPolicy", {"policy_kwargs": {"activation_fn": torch.nn.ELU}}, False),
        ("Pendulum-v1", "MlpPolicy", {"use_sde": True}, False),  # state-dependent exploration
        ("CueMultiDiscrete-v0", "MlpPolicy", {}, False),  # several softmaxes
        ("CueImage-v0", "CnnPolicy", {}, False),  # an encoder with parameters
        ("CueDict-v0", "MultiInputPolicy", {}, False),
    ],
)
def test_the_fisher_product_of_an_mlp_policy_is_the_analytic_one_and_equals_back_propagation(
    env_id, policy, kwargs, analytic
):
    """The policy step's metric: four matrix products per layer where SB3's policy is an MLP, the same
    Hessian of sb3-contrib's mean KL as double back-propagation gives at any θ; the rest keep the latter."""
    from qntrpo.integrations.sb3 import _mlp_layout, _RolloutProblem

    model = QNTRPO(policy, env_id, n_steps=64, n_critic_updates=1, seed=0, device="cpu", **kwargs)
    names = model._actor_parameters()
    assert (_mlp_layout(model.policy, names) is not None) == analytic
    if not analytic:
        return
    model.learn(64)  # fills the rollout buffer
    rollout = next(iter(model.rollout_buffer.get(batch_size=None)))
    discrete = isinstance(model.action_space, gym.spaces.Discrete)
    actions = rollout.actions.long().flatten() if discrete else rollout.actions
    problem = _RolloutProblem(
        model.policy, names, rollout.observations, actions, rollout.old_log_prob, rollout.advantages
    )
    generator = torch.Generator().manual_seed(0)
    theta = problem.theta_old + 0.05 * torch.randn(problem.theta_old.shape, generator=generator, dtype=torch.float64)
    v = torch.randn(problem.theta_old.shape, generator=generator, dtype=torch.float64)
    exact = problem.autograd_fisher_at(theta)(v)
    problem.n_fvp = 0
    product = problem.fisher_at(theta)(v)
    assert product.dtype == torch.float64 and problem.n_fvp == 1
    torch.testing.assert_close(product, exact, rtol=1e-4, atol=1e-6 * float(exact.abs().max()))


@pytest.mark.parametrize("algorithm", ["sb3-trpo", "sb3-qntrpo"])
def test_the_peers_read_a_small_image_through_the_engines_encoder_and_learn_its_cue(algorithm):
    """SB3's NatureCNN cannot read a 10×10 image: the peers take the engine's encoder, one for the actor and
    one for the critic, and learn the cue task from it."""
    from qntrpo.integrations.peer import peer_class, policy_for

    policy, kwargs, normalized = policy_for("CueImageSmall-v0")
    assert (policy, normalized) == ("CnnPolicy", False)  # pixels scaled, not running-normalised
    model = peer_class(algorithm)(policy, "CueImageSmall-v0", n_steps=256, seed=0, device="cpu", policy_kwargs=kwargs)
    actor, critic = model.policy.pi_features_extractor, model.policy.vf_features_extractor
    assert actor is not critic
    assert [tuple(p.shape) for p in actor.parameters()] == [(16, 4, 3, 3), (16,)]  # the engine's 16 3×3 filters
    assert [tuple(p.shape) for p in model.policy.mlp_extractor.policy_net.parameters()][::2] == [(64, 1024), (64, 64)]
    model.learn(2048)
    mean, _ = evaluate_policy(model, gym.make("CueImageSmall-v0"), n_eval_episodes=10, deterministic=True)
    assert mean >= 0.9 * 8, mean


def test_minatar_ids_take_cnnpolicy_in_the_peers_and_the_class_and_other_spaces_are_refused_in_one_line():
    import subprocess
    import sys

    from qntrpo.integrations.peer import policy_for

    assert policy_for("Hopper-v5")[:1] + policy_for("Hopper-v5")[2:] == ("MlpPolicy", True)
    with pytest.raises(ConfigError, match=r"CueDict-v0 observes Dict.*MultiInputPolicy") as raised:
        policy_for("CueDict-v0")
    assert "\n" not in str(raised.value)
    pytest.importorskip("minatar")
    # In a fresh process, where nothing has registered MinAtar's ids yet: the class does, as the engine does.
    code = (
        "from qntrpo.integrations.sb3 import QNTRPO, image_policy_kwargs\n"
        "model = QNTRPO('CnnPolicy', 'MinAtar/Breakout-v1', policy_kwargs=image_policy_kwargs(), device='cpu')\n"
        "print(model.observation_space.shape, model.policy.pi_features_extractor.cnn[0].in_channels)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.split() == ["(10,", "10,", "4)", "4"], out.stdout + out.stderr
    assert policy_for("MinAtar/Breakout-v1")[0] == "CnnPolicy"  # 10×10×4 bool planes, stored channels last


def test_the_image_encoder_reads_sb3s_transposed_pixels_channels_first():
    """SB3 turns a uint8 image of height × width × channels into channels first before the extractor sees it;
    with 6 channels the engine's own rule (the short axis first means channels first) would misread it."""
    from qntrpo.integrations.sb3 import image_policy_kwargs
    from qntrpo_test_envs import _CueEnv

    env = _CueEnv("image", size=10, channels=6)
    model = QNTRPO("CnnPolicy", env, policy_kwargs=image_policy_kwargs(), device="cpu")
    assert model.observation_space.shape == (6, 10, 10)  # VecTransposeImage's
    assert model.policy.pi_features_extractor.cnn[0].in_channels == 6


def test_the_image_encoder_scales_uint8_pixels_that_sb3_leaves_unscaled():
    """SB3 scales a uint8 image to [0, 1] only where its bounds are 0–255; with other bounds it hands the raw
    values over channels last, and the encoder scales them, so the same pixels give the same features."""
    from stable_baselines3.common.preprocessing import preprocess_obs

    from qntrpo.integrations.sb3 import ImageEncoder

    full = gym.spaces.Box(0, 255, (3, 10, 10), np.uint8)  # as VecTransposeImage hands SB3's own images over
    low = gym.spaces.Box(0, 15, (10, 10, 3), np.uint8)  # not an image to SB3: neither transposed nor scaled
    pixels = torch.as_tensor(np.random.default_rng(0).integers(0, 16, (2, 10, 10, 3), dtype=np.uint8))
    reference, encoder = ImageEncoder(full), ImageEncoder(low)
    encoder.load_state_dict(reference.state_dict())
    expected = reference(preprocess_obs(pixels.permute(0, 3, 1, 2), full))
    torch.testing.assert_close(encoder(preprocess_obs(pixels, low)), expected)


def test_a_model_saved_with_a_retired_setting_loads_and_predicts_but_does_not_train(tmp_path):
    QNTRPO("MlpPolicy", "Pendulum-v1", device="cpu", carry_radius=False)  # at its off value: as if unset
    with pytest.raises(ConfigError, match=r"carry_radius=True \(retired: docs/results/step-screen") as raised:
        QNTRPO("MlpPolicy", "Pendulum-v1", device="cpu", carry_radius=True)
    assert "\n" not in str(raised.value)
    model = QNTRPO("MlpPolicy", "Pendulum-v1", n_steps=256, device="cpu", seed=0)
    # As a model saved before the per-state guard was retired, with it as its only guard.
    model.qntrm_settings.update(state_kl_limit=0.2, ratio_limit=None, inner_kl_limit=None)
    model.save(tmp_path / "old.zip")
    loaded = QNTRPO.load(tmp_path / "old.zip", env=gym.make("Pendulum-v1"), device="cpu")
    assert loaded.retired_settings == {"state_kl_limit": 0.2}
    obs = np.zeros((1, 3), dtype=np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    with pytest.raises(ConfigError, match=r"cannot train this model on: state_kl_limit=0\.2"):
        loaded.learn(256)
    assert loaded.num_timesteps == 0  # refused before its first rollout, not after it


def test_its_policy_step_on_an_sb3_rollout_is_the_engines_step_on_the_same_batch():
    """Given one rollout, the class's problem (SB3's policy, float32, sb3-contrib's mean KL over the action
    dimensions) and the engine's SurrogateProblem (float64, ``kl_per_action_dim``) take the same QNTRM step:
    whatever separates the two front ends in learning lies in the data they collect, not in the step."""
    from qntrpo.algos.qntrpo import qntrpo_step
    from qntrpo.engine.objective import SurrogateProblem
    from qntrpo.integrations.sb3 import _RolloutProblem
    from qntrpo.policy.policies import GaussianPolicy

    model = QNTRPO("MlpPolicy", "Hopper-v5", n_steps=512, seed=0, device="cpu")
    _, callback = model._setup_learn(512, callback=None)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    rollout = next(iter(model.rollout_buffer.get(batch_size=None)))
    advantages = (rollout.advantages - rollout.advantages.mean()) / (rollout.advantages.std() + 1e-8)
    names = model._actor_parameters()
    ours = _RolloutProblem(model.policy, names, rollout.observations, rollout.actions, rollout.old_log_prob, advantages)

    sb3 = dict(model.policy.named_parameters())
    as_engine = {  # the engine's GaussianPolicy parameter for each of SB3's
        "mean.0.weight": "mlp_extractor.policy_net.0.weight",
        "mean.0.bias": "mlp_extractor.policy_net.0.bias",
        "mean.2.weight": "mlp_extractor.policy_net.2.weight",
        "mean.2.bias": "mlp_extractor.policy_net.2.bias",
        "mean.4.weight": "action_net.weight",
        "mean.4.bias": "action_net.bias",
        "log_std": "log_std",
    }
    act_dim = rollout.actions.shape[1]
    engine = GaussianPolicy(rollout.observations.shape[1], act_dim)
    with torch.no_grad():
        for name, param in engine.named_parameters():
            param.copy_(sb3[as_engine[name]])
    theirs = SurrogateProblem(
        engine,
        rollout.observations.double(),
        rollout.actions.double(),
        advantages.double(),
        fisher_dtype=torch.float32,
        kl_scale=1.0 / act_dim,
    )

    config = model.qntrm_config
    step = qntrpo_step(ours, config.qntrm_options(), **config.step_guards())
    reference = qntrpo_step(theirs, config.qntrm_options(), **config.step_guards())
    sizes = [sb3[n].numel() for n in names]
    moved = dict(zip(names, (step.theta - ours.theta_old).split(sizes)))
    engine_order = torch.cat([moved[as_engine[name]].reshape(-1) for name, _ in engine.named_parameters()])
    expected = reference.theta - theirs.theta_old
    assert step.accepted and reference.accepted and step.details.inner_iterations > 1
    assert dataclasses.replace(step.details, model_ratio=0.0) == dataclasses.replace(reference.details, model_ratio=0.0)
    assert step.details.model_ratio == pytest.approx(reference.details.model_ratio, rel=1e-4)  # float32 against 64
    assert float((engine_order - expected).norm()) < 1e-4 * float(expected.norm())
    assert step.kl == pytest.approx(reference.kl, rel=1e-4)
    assert step.surrogate_after == pytest.approx(reference.surrogate_after, rel=1e-4)
