"""The engine on every space it takes: images, Dict observations, MultiDiscrete and MultiBinary actions.

The tasks are the cue bandits of ``qntrpo_test_envs`` (a cue in each observation, a reward of 1 for the
right answer and about half for a random one, 8 steps an episode).
"""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from kl_hessian import kl_hessian_product
from qntrpo import QNTRPO, TRPO
from qntrpo.cli import main
from qntrpo.engine.objective import SurrogateProblem
from qntrpo.policy.behaviour import BehaviourPolicy
from qntrpo.policy.distributions import Bernoulli, MultiCategorical
from qntrpo.policy.normalizers import RunningMeanStd
from qntrpo.policy.policies import CategoricalPolicy, Encoder
from qntrpo.policy.spaces import ObservationLayout
from qntrpo.sampling.gymnasium_sampler import ParallelSampler, Sampler


def test_multicategorical_and_bernoulli_match_torch_and_their_fisher_is_the_kl_hessian():
    torch.manual_seed(0)
    logits = torch.randn(6, 5, dtype=torch.float64)
    multi = MultiCategorical((2, 3))
    actions = torch.tensor([[0, 2], [1, 0], [1, 1], [0, 0], [1, 2], [0, 1]])
    groups = [torch.distributions.Categorical(logits=g) for g in logits.split([2, 3], -1)]
    expected = sum(g.log_prob(actions[:, k]) for k, g in enumerate(groups))
    torch.testing.assert_close(multi.log_prob((logits,), actions), expected)
    torch.testing.assert_close(multi.entropy((logits,)), sum(g.entropy() for g in groups))
    other = logits + 0.3 * torch.randn_like(logits)
    others = [torch.distributions.Categorical(logits=g) for g in other.split([2, 3], -1)]
    kl = sum(torch.distributions.kl_divergence(a, b) for a, b in zip(groups, others))
    torch.testing.assert_close(multi.kl((logits,), (other,)), kl)

    bits = torch.randint(0, 2, (6, 5))
    bernoulli = torch.distributions.Bernoulli(logits=logits)
    torch.testing.assert_close(Bernoulli.log_prob((logits,), bits), bernoulli.log_prob(bits.double()).sum(-1))
    torch.testing.assert_close(Bernoulli.entropy((logits,)), bernoulli.entropy().sum(-1))
    kl = torch.distributions.kl_divergence(bernoulli, torch.distributions.Bernoulli(logits=other)).sum(-1)
    torch.testing.assert_close(Bernoulli.kl((logits,), (other,)), kl)

    obs = torch.randn(40, 4, dtype=torch.float64)
    for distribution, n_logits, acts in (
        (multi, 5, torch.randint(0, 2, (40, 2))),
        (Bernoulli, 5, torch.randint(0, 2, (40, 5))),
    ):
        policy = CategoricalPolicy(4, n_logits, (8,), head_gain=1.0, distribution=distribution)
        problem = SurrogateProblem(policy, obs, acts, torch.randn(40, dtype=torch.float64))
        assert not problem.analytic  # torch.func's products with the distribution's own Fisher weight
        v = torch.randn(problem.theta_old.numel(), dtype=torch.float64)
        by_weight = problem.fisher_at(problem.theta_old)(v)
        by_hessian = kl_hessian_product(problem, problem.theta_old)(v)
        torch.testing.assert_close(by_weight, by_hessian)


def test_an_observation_layout_flattens_images_and_dicts_and_scales_only_the_images():
    space = gym.spaces.Dict(
        {"screen": gym.spaces.Box(0, 255, (6, 6, 3), dtype=np.uint8), "speed": gym.spaces.Box(-1.0, 1.0, (2,))}
    )
    layout = ObservationLayout(space)
    assert layout.dim == 6 * 6 * 3 + 2 and len(layout.images) == 1
    (image,) = layout.images
    assert image.chw == (3, 6, 6) and image.scale == pytest.approx(1 / 255)
    obs = space.sample()
    flat = layout.flatten(obs)
    np.testing.assert_array_equal(flat, gym.spaces.flatten(space, obs).astype(np.float64))
    batch = layout.flatten_many({key: np.stack([obs[key]] * 3) for key in obs})
    assert batch.shape == (3, layout.dim) and layout.is_single(obs)

    normalizer = RunningMeanStd(layout.dim, fixed=layout.scale)
    normalizer.update(np.stack([layout.flatten(space.sample()) for _ in range(20)]))
    out = normalizer.normalize(flat[None])[0]
    pixels = slice(image.offset, image.offset + image.size)
    np.testing.assert_allclose(out[pixels], flat[pixels] / 255)  # pixels scaled to [0, 1], not normalised
    speeds = [i for i in range(layout.dim) if not image.offset <= i < image.offset + image.size]
    np.testing.assert_allclose(out[speeds], normalizer.normalize(flat[None])[0][speeds])
    assert not np.allclose(out[speeds], flat[speeds])  # the rest is normalised by the running statistics

    encoder = Encoder(layout)
    features = encoder(torch.as_tensor(batch))
    assert features.shape == (3, encoder.out_dim) and encoder.out_dim == 16 * 4 * 4 + 2


@pytest.mark.parametrize(
    "env_id, algo, iterations",
    [
        ("CueMultiDiscrete-v0", QNTRPO, 6),
        ("CueMultiBinary-v0", QNTRPO, 6),
        ("CueDict-v0", QNTRPO, 6),
        ("CueImageSmall-v0", TRPO, 10),
    ],
)
def test_every_space_learns_its_cue_task(env_id, algo, iterations):
    agent = algo(env_id, seed=0, batch_size=512 if algo is QNTRPO else 256, n_envs=2)
    for _ in range(iterations):
        agent.train_iteration()
    returns = agent.evaluate(10)
    assert np.mean(returns) >= 0.9 * 8, returns  # a random answer earns about 4
    agent.close()


@pytest.mark.parametrize("env_id", ["CueImageSmall-v0", "CueDict-v0", "CueMultiDiscrete-v0"])
def test_qntrpo_steps_within_its_kl_bound_and_resumes_exactly_on_images_dicts_and_multidiscrete(env_id, tmp_path):
    def agent():
        return QNTRPO(env_id, seed=4, batch_size=128, n_envs=2)

    whole = agent()
    rows = [whole.train_iteration().row("qntrpo") for _ in range(2)]
    assert all(0.0 < row["kl"] <= whole.config.final_kl_limit for row in rows)
    first = agent()
    first.train_iteration()
    first.save(tmp_path / "model.pt")
    first.close()
    resumed = QNTRPO.load(tmp_path / "model.pt", trusted=True)
    row = resumed.train_iteration().row("qntrpo")
    for key in ("return_mean", "kl", "surrogate_after", "entropy"):
        assert row[key] == rows[1][key], key
    for a, b in zip(whole.policy.parameters(), resumed.policy.parameters()):
        assert torch.equal(a, b)
    obs = [gym.make(env_id).observation_space.sample() for _ in range(4)]
    for o in obs:
        np.testing.assert_array_equal(whole.predict(o), resumed.predict(o))
    whole.close()
    resumed.close()


def test_float32_fisher_products_of_a_convolutional_policy_change_its_step_by_less_than_1e_4():
    """--fisher-precision float32 holds for torch.func's products as for the analytic ones: the encoder, its
    observations and the product's arithmetic in float32, the step within 1e-4 of the float64 one."""
    from qntrpo.algos.qntrpo import QNTRPOConfig, qntrpo_step

    layout = ObservationLayout(gym.make("CueImageSmall-v0").observation_space)
    torch.manual_seed(0)
    policy = CategoricalPolicy(layout.dim, 3, (16,), head_gain=1.0, encoder=Encoder(layout))
    obs = (torch.rand(400, layout.dim) < 0.2).double()  # MinAtar's planes: 0 or 1
    with torch.no_grad():
        actions = torch.distributions.Categorical(logits=policy(obs)[0]).sample().double()
    advantages = torch.randn(400, dtype=torch.float64)
    p64, p32 = (
        SurrogateProblem(policy, obs, actions, advantages, fisher_dtype=d) for d in (torch.float64, torch.float32)
    )
    assert not p32.analytic  # an encoder: torch.func's products
    theta = p64.theta_old + 0.01 * torch.randn_like(p64.theta_old)
    v = torch.randn_like(theta)
    f64, f32 = p64.fisher_at(theta)(v), p32.fisher_at(theta)(v)
    assert f32.dtype == torch.float64 and 0 < (f32 - f64).norm() <= 1e-5 * f64.norm()
    config = QNTRPOConfig()
    a, b = (qntrpo_step(p, config.qntrm_options(), **config.step_guards()).theta for p in (p64, p32))
    assert (a - b).norm() <= 1e-4 * (a - p64.theta_old).norm()


def test_worker_processes_give_the_in_process_samplers_transitions_with_a_convolutional_policy():
    layout = ObservationLayout(gym.make("CueImageSmall-v0").observation_space)
    torch.manual_seed(0)
    policy = CategoricalPolicy(layout.dim, 2, (8,), head_gain=1.0, encoder=Encoder(layout))
    behaviour = BehaviourPolicy.from_module(policy)
    assert behaviour.module is not None  # it acts through the module, not the NumPy MLP
    normalizer = RunningMeanStd(layout.dim, fixed=layout.scale)

    def run(workers):
        sampler = Sampler("CueImageSmall-v0", 4, 1) if workers == 1 else ParallelSampler("CueImageSmall-v0", 4, 1, 2)
        batch = sampler.collect(behaviour, normalizer, 20)
        sampler.close()
        return batch

    serial, parallel = run(1), run(2)
    for name in ("raw_obs", "obs", "actions", "rewards", "truncated"):
        np.testing.assert_array_equal(getattr(serial, name), getattr(parallel, name), err_msg=name)
    assert serial.obs.min() >= 0.0 and serial.obs.max() == 1.0  # pixels scaled, not normalised


def test_the_command_line_trains_evaluates_records_and_exports_an_image_policy(tmp_path, capsys):
    out = tmp_path / "run"
    env = "qntrpo_test_envs:CueImageSmall-v0"
    argv = ["train", "--env", env, "--algo", "trpo", "--total-steps", 512, "--batch-size", 256, "--out", out]
    assert main([str(a) for a in [*argv, "--no-progress"]]) == 0
    assert main(["evaluate", str(out), "--episodes", "2"]) == 0
    assert main(["record", str(out), "--episodes", "1", "--out", str(tmp_path / "policy.mp4")]) == 0
    assert (tmp_path / "policy.mp4").stat().st_size > 0
    assert main(["export", str(out), "--out", str(tmp_path / "exported")]) == 0
    capsys.readouterr()
    loaded = TRPO.load(tmp_path / "exported")
    obs = gym.make("CueImageSmall-v0").observation_space.sample()
    assert loaded.predict(obs) in (0, 1)
    assert json.loads((out / "config.json").read_text())["env_id"] == env


def test_a_namespaced_minatar_id_trains_and_its_sweep_directory_holds_no_slash(tmp_path, monkeypatch):
    pytest.importorskip("minatar")
    from qntrpo.errors import ConfigError
    from qntrpo.policy import envs
    from qntrpo.sweeps.report import build_report
    from qntrpo.sweeps.spec import load_spec

    env = "MinAtar/Breakout-v1"  # registered only when minatar.gym.register_envs() is called: qntrpo calls it
    spec = tmp_path / "spec.yaml"
    spec.write_text(f"envs: [{env}]\nalgos: [trpo]\nseeds: 1\ntotal_steps: 256\nthresholds: {{{env}: 0.1}}\n")
    (cell,) = load_spec(spec).cells
    out = cell.path(tmp_path / "sweep")
    assert out.relative_to(tmp_path / "sweep").parts == ("MinAtar-Breakout-v1", "trpo", "seed-0")
    argv = ["train", "--env", env, "--algo", "trpo", "--total-steps", "256", "--batch-size", "128", "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    text = build_report(tmp_path / "sweep", tmp_path / "report", episodes=1, cells=[(env, "trpo", 0)],
                        thresholds={env: 0.1}).read_text()  # fmt: skip
    assert "## MinAtar-Breakout-v1" in text and "steps to 0.1" in text

    spec.write_text(f"envs: [{env}, MinAtar-Breakout-v1]\nalgos: [trpo]\nseeds: 1\ntotal_steps: 256\n")
    with pytest.raises(ConfigError, match="would share the directory 'MinAtar-Breakout-v1'"):
        load_spec(spec, to_run=False)
    monkeypatch.setitem(envs.REGISTRARS, "Elsewhere", ("qntrpo_no_such_package", "register", "elsewhere"))
    with pytest.raises(ConfigError, match=r"needs the elsewhere package, .*pip install 'qntrpo\[elsewhere\]'"):
        envs.check_env_id("Elsewhere/Game-v0")
