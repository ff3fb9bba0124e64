"""The engine options shared by TRPO and QNTRPO: reward normalisation, the Adam critic, presets, workers."""

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from qntrpo import QNTRPO, TRPO, QNTRPOConfig
from qntrpo.cli import main
from qntrpo.engine.critic import AdamFit
from qntrpo.errors import ConfigError
from qntrpo.io import load_checkpoint, save_checkpoint
from qntrpo.policy.normalizers import ReturnNormalizer
from qntrpo.run import changed_hyperparameters
from qntrpo.settings.presets import PRESETS, resolve

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")


def test_reward_normalisation_is_vecnormalize_step_by_step():
    """The same reward and done stream through SB3's VecNormalize and ours: the same normalised rewards."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    rng = np.random.default_rng(0)
    T, E = 300, 3
    rewards = rng.normal(2.0, 3.0, size=(T, E))
    done = rng.random((T, E)) < 0.02
    vec = VecNormalize(DummyVecEnv([lambda: gym.make("CartPole-v1")] * E), norm_obs=False, gamma=0.99)
    expected = np.empty_like(rewards)
    for t in range(T):  # VecNormalize.step_wait's reward path, with our stream in place of the env's
        vec._update_reward(rewards[t])
        expected[t] = vec.normalize_reward(rewards[t])
        vec.returns[done[t]] = 0
    ours = ReturnNormalizer(E, gamma=0.99, clip=10.0)
    first, second = ours(rewards[:120], done[:120]), ours(rewards[120:], done[120:])  # state carries over
    # VecNormalize returns float32 rewards; the statistics behind them agree to float64 precision.
    np.testing.assert_allclose(np.concatenate([first, second]), expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ours.var, vec.ret_rms.var, rtol=1e-12)


def test_adam_critic_fits_and_its_state_round_trips():
    torch.manual_seed(0)
    obs = torch.randn(300, 4, dtype=torch.float64)
    targets = obs @ torch.tensor([1.0, -2.0, 0.5, 0.0], dtype=torch.float64)

    def critic():
        torch.manual_seed(1)
        net = torch.nn.Sequential(torch.nn.Linear(4, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1)).double()
        return AdamFit(_Squeeze(net), lr=1e-2, epochs=5, minibatch=64, seed=3)

    a = critic()
    fit = a.fit(obs, targets)
    assert fit.loss_after < 0.5 * fit.loss_before
    b = critic()
    b.fit(obs, targets)
    b.load_state_dict(copy.deepcopy(a.state_dict()))  # as a checkpoint would: no tensor shared with a
    b.value.load_state_dict(a.value.state_dict())
    assert a.fit(obs, targets) == b.fit(obs, targets)  # the same moments, step counts and shuffles


def test_the_fused_adam_critic_is_sb3s_update_and_a_run_resumes_with_the_kernel_it_started_with():
    torch.manual_seed(0)
    obs = torch.randn(300, 4, dtype=torch.float64)
    targets = obs @ torch.tensor([1.0, -2.0, 0.5, 0.0], dtype=torch.float64)

    def critic(**kernel):
        torch.manual_seed(1)
        net = torch.nn.Sequential(torch.nn.Linear(4, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1)).double()
        return AdamFit(_Squeeze(net), lr=1e-2, epochs=5, minibatch=64, seed=3, **kernel)

    def weights(fit):
        return torch.cat([p.detach().flatten() for p in fit.value.parameters()])

    fused, per_tensor = critic(), critic(fused=False)
    fused.fit(obs, targets), per_tensor.fit(obs, targets)
    torch.testing.assert_close(weights(fused), weights(per_tensor), rtol=0, atol=1e-12)

    # A checkpoint made with the per-tensor kernel (runs before the fused one) resumes with it, bit for bit.
    resumed = critic()
    resumed.load_state_dict(copy.deepcopy(per_tensor.state_dict()))
    resumed.value.load_state_dict(per_tensor.value.state_dict())
    assert fused.optimizer.param_groups[0]["fused"] and not resumed.optimizer.param_groups[0]["fused"]
    assert resumed.fit(obs, targets) == per_tensor.fit(obs, targets)
    assert torch.equal(weights(resumed), weights(per_tensor))


class _Squeeze(torch.nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x):
        return self.net(x).squeeze(-1)


def test_presets_resolve_defaults_then_preset_then_explicit_values():
    agent = TRPO("HalfCheetah-v5", preset="zoo", n_envs=4)
    cfg = agent.config
    assert (cfg.n_envs, cfg.batch_size, cfg.gae_lambda, cfg.value_fit) == (4, 2048, 0.95, "adam")  # flag wins
    assert cfg.max_kl == 0.04 and cfg.normalize_reward and cfg.cg_iterations == 25  # the per-task exception
    q = QNTRPO("Hopper-v5", preset="zoo")
    assert q.config.value_fit == "adam" and not hasattr(q.config, "max_kl")  # TRPO-only values are left out
    assert (q.config.max_radius, q.config.ratio_limit, q.config.guard_stop) == (0.1, None, False)  # the paper's step
    assert (q.config.curvature_test, q.config.scale_initial_hessian) == ("absolute", False)  # and BFGS model
    paper = QNTRPO("Hopper-v5", preset="paper")
    assert (paper.config.batch_size, paper.config.fisher_fraction, paper.config.final_kl_limit) == (15000, 1.0, None)
    assert (paper.config.n_envs, paper.config.value_fit, paper.config.kl_per_action_dim) == (8, "lbfgs", False)
    assert (paper.config.inner_kl_limit, paper.config.ratio_limit, paper.config.guard_stop) == (None, None, False)
    assert (paper.config.curvature_test, paper.config.scale_initial_hessian) == ("absolute", False)
    best = QNTRPO("Hopper-v5").config  # the default preset is the config's defaults: the zoo engine, guarded
    assert (best.batch_size, best.value_fit, best.ratio_limit, best.guard_stop, best.inner_kl_limit) == (
        2048,
        "adam",
        20.0,
        True,
        0.01,
    )
    assert (best.curvature_test, best.scale_initial_hessian) == ("powell", True)  # a BFGS model that learns
    assert resolve("default", "qntrpo", "Hopper-v5", {}) == {}
    with pytest.raises(ConfigError, match=r"unknown preset 'zo'.*default, paper, zoo"):
        QNTRPO("Hopper-v5", preset="zo")
    for made in (agent, q, paper):
        made.close()


def test_a_run_saved_before_a_setting_existed_reads_it_as_it_ran(tmp_path):
    """The defaults moved from the paper's to the guarded configuration; a checkpoint or config.json that
    predates the guards ran without them and must load, resume and compare as it ran, not with the new
    defaults."""
    agent = QNTRPO("Pendulum-v1", seed=0, preset="zoo", batch_size=64, n_envs=2, inner_iterations=2)
    agent.learn(64)
    path = tmp_path / "m.pt"
    agent.save(path)
    agent.close()
    state = load_checkpoint(path)
    added_since = (
        "guard_stop",
        "ratio_limit",
        "inner_kl_limit",
        "kl_per_action_dim",
        "curvature_test",
        "scale_initial_hessian",
    )
    for key in added_since:
        del state["config"][key]
    save_checkpoint(path, state)
    loaded = QNTRPO.load(path).config
    assert (loaded.guard_stop, loaded.ratio_limit, loaded.inner_kl_limit, loaded.kl_per_action_dim) == (
        False,
        None,
        None,
        False,
    )
    assert (loaded.curvature_test, loaded.scale_initial_hessian) == ("absolute", False)  # not the new defaults'
    given = resolve("zoo", "qntrpo", "Pendulum-v1", {"batch_size": 64, "n_envs": 2, "inner_iterations": 2})
    assert changed_hyperparameters(QNTRPOConfig.from_dict(given), state["config"]) == ["kl_per_action_dim"]
    unchanged = QNTRPOConfig.from_dict({**given, "kl_per_action_dim": False})
    assert changed_hyperparameters(unchanged, state["config"]) == []


def test_cli_preset_is_stored_resolved_and_an_unknown_one_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--env",
                "CartPole-v1",
                "--algo",
                "trpo",
                "--preset",
                "zoo",
                "--total-steps",
                "64",
                "--batch-size",
                "64",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    config = json.loads((out / "config.json").read_text())
    assert config["preset"] == "zoo"
    hp = config["hyperparameters"]
    assert (hp["batch_size"], hp["n_envs"], hp["value_fit"], hp["line_search_shrink"]) == (64, 2, "adam", 0.8)
    capsys.readouterr()
    never = tmp_path / "never"
    code = main(
        [
            "train",
            "--env",
            "CartPole-v1",
            "--algo",
            "trpo",
            "--preset",
            "fast",
            "--total-steps",
            "64",
            "--out",
            str(never),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "unknown preset 'fast'" in err and "paper, zoo" in err and not never.exists()
    assert len(err.strip().splitlines()) == 1
    listing = subprocess.run([QNTRPO_BIN, "presets"], capture_output=True, text=True, check=True).stdout
    for name, preset in PRESETS.items():
        assert f"{name}: {preset.summary}" in listing
    assert "value_fit = adam" in listing and "on HalfCheetah: max_kl = 0.04" in listing


def test_sampling_workers_default_to_the_usable_cores_and_an_explicit_count_wins():
    import os

    cores = len(os.sched_getaffinity(0))
    auto = TRPO("CartPole-v1", batch_size=64, n_envs=8)
    assert auto.config.n_workers == min(8, cores)
    assert TRPO("CartPole-v1", batch_size=64, n_envs=8, n_workers=1).config.n_workers == 1
    assert TRPO("CartPole-v1", batch_size=64, n_envs=1).config.n_workers == 1
    auto.close()


def test_kl_per_action_dimension_is_what_sb3_contrib_bounds_and_its_step_is_sb3s():
    """sb3-contrib's TRPO averages the KL of a Box policy over action dimensions: our D̄_KL with
    kl_per_action_dim equals its kl_divergence(...).mean(), and the TRPO step equals ours with the joint KL
    bounded by A·max_kl and the damping A·λ."""
    from stable_baselines3.common.distributions import DiagGaussianDistribution, kl_divergence

    from qntrpo.algos.trpo import TRPOStepOptions, trpo_step
    from qntrpo.engine.objective import SurrogateProblem
    from test_rl import gaussian_problem

    joint = gaussian_problem(n=400)
    A = joint.actions.shape[1]
    per_dim = SurrogateProblem(joint.policy, joint.obs, joint.actions, joint.advantages, kl_scale=1.0 / A)
    theta = joint.theta_old + 0.05 * torch.randn(
        joint.theta_old.shape, generator=torch.Generator().manual_seed(0), dtype=joint.theta_old.dtype
    )
    old, new = joint.old_params, joint._dist_params(theta, joint.obs)

    def sb3(params):
        return DiagGaussianDistribution(A).proba_distribution(params[0], params[1])

    with torch.no_grad():
        expected = float(kl_divergence(sb3(old), sb3(new)).mean())
    assert per_dim.kl(theta) == pytest.approx(expected, rel=1e-10)
    assert joint.kl(theta) == pytest.approx(A * expected, rel=1e-10)
    a = trpo_step(per_dim, TRPOStepOptions(max_kl=0.01, cg_damping=0.1, cg_iterations=50))
    b = trpo_step(joint.twin(), TRPOStepOptions(max_kl=0.01 * A, cg_damping=0.1 * A, cg_iterations=50))
    torch.testing.assert_close(a.theta, b.theta, rtol=1e-6, atol=1e-9)
    assert a.kl == pytest.approx(b.kl / A, rel=1e-9)


def test_an_optimizer_takes_one_validated_config_or_keyword_arguments_not_both():
    """The boundary builds the config once (the CLI, prepare_run); the engine takes that object as it is."""
    config = QNTRPOConfig.from_dict({"batch_size": 64, "n_envs": 2, "inner_iterations": 2, "n_workers": 1})
    agent = QNTRPO("Pendulum-v1", seed=0, config=config)
    assert agent.config == config
    agent.close()
    with pytest.raises(ConfigError, match="either config"):
        QNTRPO("Pendulum-v1", config=config, batch_size=128)
    with pytest.raises(ConfigError, match="a QNTRPOConfig"):
        QNTRPO("Pendulum-v1", config=TRPO.config_class())


def test_the_zoo_preset_and_the_sb3_peer_take_rl_zoos_own_per_task_exceptions_for_mujoco():
    import os

    import rl_zoo3
    import yaml

    from qntrpo.settings.presets import PRESETS, zoo_hyperparameters

    with open(os.path.join(os.path.dirname(rl_zoo3.__file__), "hyperparams", "trpo.yml")) as f:
        zoo = yaml.safe_load(f)
    tasks = ("Ant", "HalfCheetah", "Hopper", "Walker2d", "Humanoid", "Swimmer")
    for task in tasks:
        entry = zoo[f"{task}-v4"]
        target_kl, gamma = float(entry.get("target_kl", 0.01)), float(entry["gamma"])
        peer = zoo_hyperparameters(f"{task}-v5")
        assert (peer["target_kl"], peer["gamma"]) == (target_kl, gamma), task
        ours = PRESETS["zoo"].resolve("trpo", f"{task}-v5")
        assert (ours["max_kl"], ours["gamma"]) == (target_kl, gamma), task
        assert PRESETS["zoo"].resolve("qntrpo", f"{task}-v5")["gamma"] == gamma, task
    assert float(zoo["Swimmer-v4"]["gamma"]) == 0.9999  # the exception this test exists for


@pytest.mark.parametrize("algo", ["qntrpo", "trpo"])
def test_the_critic_fit_beside_the_policy_step_gives_the_sequential_orders_numbers_and_resumes_exactly(algo, tmp_path):
    import os

    from qntrpo.algos import ALGORITHMS

    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("the critic thread runs only where this process may use two cores")

    def make(thread):
        return ALGORITHMS[algo]("Hopper-v5", seed=2, batch_size=512, n_envs=2, critic_thread=thread)

    def without_times(row):
        return {k: v for k, v in row.items() if not k.startswith("time_")}

    sequential, side_by_side = make(False), make(True)
    assert not sequential._overlap() and side_by_side._overlap()
    rows = [
        [without_times(agent.train_iteration().row(algo)) for _ in range(3)] for agent in (sequential, side_by_side)
    ]
    assert rows[0] == rows[1]
    for module in ("policy", "value"):
        for a, b in zip(getattr(sequential, module).parameters(), getattr(side_by_side, module).parameters()):
            assert torch.equal(a, b), module
    assert side_by_side._critic_pool is not None  # the fits ran in the second thread

    first = make(True)
    for _ in range(2):
        first.train_iteration()
    first.save(tmp_path / "model.pt")
    first.close()
    resumed = ALGORITHMS[algo].load(tmp_path / "model.pt", trusted=True)
    assert without_times(resumed.train_iteration().row(algo)) == rows[0][2]
    for agent in (sequential, side_by_side, resumed):
        agent.close()
    assert side_by_side._critic_pool is None
