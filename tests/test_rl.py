"""The RL engine: distributions, Fisher products, GAE, the sampler's episode edges, and the two policy steps."""

import math

import numpy as np
import pytest
import torch

from kl_hessian import kl_hessian_product
from qntrpo import QNTRPO, TRPO
from qntrpo.algos.qntrpo import qntrpo_step
from qntrpo.algos.trpo import TRPOStepOptions, trpo_step
from qntrpo.engine.advantages import compute_gae
from qntrpo.engine.objective import SurrogateProblem
from qntrpo.errors import SamplerError
from qntrpo.optim import QNTRMOptions
from qntrpo.policy.behaviour import BehaviourPolicy
from qntrpo.policy.distributions import Categorical, DiagGaussian
from qntrpo.policy.normalizers import RunningMeanStd
from qntrpo.policy.policies import CategoricalPolicy, GaussianPolicy
from qntrpo.sampling.gymnasium_sampler import ParallelSampler, Sampler

DT = torch.float64


def seeded(make, seed):
    """``make()`` under torch's global generator at ``seed``, which is then restored: a network's
    initialisation that does not depend on which tests ran before."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return make()


def perturbed(policy, scale=0.3, seed=0):
    gen = torch.Generator().manual_seed(seed)
    policy.to(DT)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(scale * torch.randn(p.shape, generator=gen, dtype=DT))
    return policy


def gaussian_problem(n=300, obs_dim=5, act_dim=3, seed=0, **kw):
    gen = torch.Generator().manual_seed(seed)
    policy = perturbed(seeded(lambda: GaussianPolicy(obs_dim, act_dim, (16, 16)), seed), seed=seed)
    obs = torch.randn(n, obs_dim, generator=gen, dtype=DT)
    with torch.no_grad():
        actions = DiagGaussian.sample(policy(obs), torch.randn(n, act_dim, generator=gen, dtype=DT))
    return SurrogateProblem(policy, obs, actions, torch.randn(n, generator=gen, dtype=DT), **kw)


def categorical_problem(n=300, obs_dim=4, n_actions=3, seed=0, **kw):
    gen = torch.Generator().manual_seed(seed)
    policy = perturbed(seeded(lambda: CategoricalPolicy(obs_dim, n_actions, (16, 16)), seed), seed=seed)
    obs = torch.randn(n, obs_dim, generator=gen, dtype=DT)
    actions = torch.randint(0, n_actions, (n,), generator=gen).to(DT)
    return SurrogateProblem(policy, obs, actions, torch.randn(n, generator=gen, dtype=DT), **kw)


def test_distribution_formulas_match_torch_distributions():
    mean, log_std = torch.randn(7, 3, dtype=DT), torch.randn(3, dtype=DT) * 0.3
    mean2, log_std2 = torch.randn(7, 3, dtype=DT), torch.randn(3, dtype=DT) * 0.3
    a = torch.randn(7, 3, dtype=DT)
    ref = torch.distributions.Normal(mean, log_std.exp())
    ref2 = torch.distributions.Normal(mean2, log_std2.exp())
    torch.testing.assert_close(DiagGaussian.log_prob((mean, log_std), a), ref.log_prob(a).sum(-1))
    torch.testing.assert_close(
        DiagGaussian.kl((mean, log_std), (mean2, log_std2)), torch.distributions.kl_divergence(ref, ref2).sum(-1)
    )
    torch.testing.assert_close(DiagGaussian.entropy((mean, log_std)), ref.entropy().sum(-1))
    logits, logits2 = torch.randn(7, 4, dtype=DT), torch.randn(7, 4, dtype=DT)
    c, c2 = torch.distributions.Categorical(logits=logits), torch.distributions.Categorical(logits=logits2)
    acts = torch.tensor([0, 1, 2, 3, 0, 1, 2], dtype=DT)
    torch.testing.assert_close(Categorical.log_prob((logits,), acts), c.log_prob(acts.long()))
    torch.testing.assert_close(Categorical.kl((logits,), (logits2,)), torch.distributions.kl_divergence(c, c2))
    torch.testing.assert_close(Categorical.entropy((logits,)), c.entropy())


@pytest.mark.parametrize("make", [gaussian_problem, categorical_problem])
def test_analytic_fisher_equals_autodiff_and_the_kl_hessian(make):
    problem = make()
    assert problem.analytic
    theta_old = problem.theta_old
    v = torch.randn(theta_old.shape, generator=torch.Generator().manual_seed(3), dtype=DT)
    analytic = problem.fisher_at(theta_old)(v)
    torch.testing.assert_close(analytic, problem.fisher_autodiff(theta_old)(v), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(analytic, kl_hessian_product(problem, theta_old)(v), rtol=1e-9, atol=1e-12)
    # Away from θ_old it is the Fisher *at that point* (not the KL Hessian, which differs there).
    theta = theta_old + 0.1 * v
    torch.testing.assert_close(problem.fisher_at(theta)(v), problem.fisher_autodiff(theta)(v), rtol=1e-10, atol=1e-12)
    # Symmetric positive semi-definite: vᵀFw = wᵀFv, vᵀFv ≥ 0.
    w = torch.randn(theta_old.shape, generator=torch.Generator().manual_seed(4), dtype=DT)
    fisher = problem.fisher_at(theta_old)
    assert float(v @ fisher(w)) == pytest.approx(float(w @ fisher(v)), rel=1e-10)
    assert float(v @ fisher(v)) > 0


def test_subsampled_fisher_is_the_fisher_of_the_subsample():
    full = gaussian_problem(n=400)
    sub = SurrogateProblem(
        full.policy,
        full.obs,
        full.actions,
        full.advantages,
        fisher_fraction=0.25,
        generator=torch.Generator().manual_seed(0),
    )
    assert sub.fisher_obs.shape[0] == 100
    rows = [(full.obs == row).all(1).nonzero().item() for row in sub.fisher_obs]
    reference = SurrogateProblem(full.policy, full.obs[rows], full.actions[rows], full.advantages[rows])
    v = torch.randn(full.theta_old.shape, dtype=DT)
    torch.testing.assert_close(sub.fisher_at(sub.theta_old)(v), reference.fisher_at(reference.theta_old)(v))


def test_kl_and_ratios_after_an_evaluation_are_those_of_a_fresh_forward_pass():
    """The problem keeps the forward pass of the last θ (the guards ask again for the point just evaluated):
    what it answers is bit for bit a fresh problem's, at that θ and at any other."""
    problem = gaussian_problem()
    fresh = problem.twin()  # the same batch and policy, nothing evaluated yet
    gen = torch.Generator().manual_seed(5)
    a, b = (problem.theta_old + 0.05 * torch.randn(problem.theta_old.shape, generator=gen, dtype=DT) for _ in "ab")
    problem.loss_and_grad(a)
    passes = []
    forward = problem._dist_params
    problem._dist_params = lambda theta, obs: passes.append(obs) or forward(theta, obs)  # type: ignore[method-assign]
    assert problem.kl(a) == fresh.kl(a) and torch.equal(problem.log_ratio(a), fresh.log_ratio(a))
    assert passes == []  # the KL and the ratios at the point just evaluated reuse its forward pass
    assert problem.kl(b) == fresh.kl(b) and problem.entropy(b) == fresh.entropy(b)
    a.add_(0.1)  # a caller's tensor changed in place is a new point
    assert problem.kl(a) == fresh.kl(a) and problem.kl(a) != problem.kl(b)


def test_surrogate_gradient_is_fresh_at_each_point():
    problem = gaussian_problem()
    theta = problem.theta_old + 0.05
    f, g = problem.loss_and_grad(theta)
    eps = 1e-6
    e = torch.zeros_like(theta)
    for i in (0, 7, theta.numel() - 1):
        e.zero_()
        e[i] = eps
        numeric = (problem.loss(theta + e) - problem.loss(theta - e)) / (2 * eps)
        assert g[i].item() == pytest.approx(numeric, rel=1e-5, abs=1e-9)
    assert f == pytest.approx(problem.loss(theta))
    assert problem.kl(problem.theta_old) == pytest.approx(0.0, abs=1e-14)


def test_a_twin_is_the_same_problem_with_its_own_counters():
    problem = gaussian_problem(fisher_fraction=0.25, generator=torch.Generator().manual_seed(3))
    problem.loss(problem.theta_old)
    twin = problem.twin()
    assert twin.fisher_obs is problem.fisher_obs and twin.n_fun == twin.n_fvp == 0
    v = torch.randn(problem.theta_old.shape, generator=torch.Generator().manual_seed(4), dtype=DT)
    torch.testing.assert_close(twin.fisher_at(twin.theta_old)(v), problem.fisher_at(problem.theta_old)(v))
    theta = problem.theta_old + 0.3
    assert twin.loss(theta) == problem.loss(theta)


def test_step_statistics_of_a_trpo_step_agree_with_the_problem(research):
    step_statistics = research("ratios").step_statistics

    problem = gaussian_problem()
    theta = trpo_step(problem, TRPOStepOptions(max_kl=0.01)).theta
    stats = step_statistics(problem, theta)
    assert stats["surrogate_gain"] == pytest.approx(problem.loss(problem.theta_old) - problem.loss(theta), rel=1e-10)
    assert stats["kl_mean"] == pytest.approx(problem.kl(theta), rel=1e-10)
    assert stats["kl_mean"] <= stats["kl_p99"] <= stats["kl_max"] and stats["ratio_max"] > 1
    assert stats["entropy_change"] == pytest.approx(
        problem.entropy(theta) - problem.entropy(problem.theta_old), abs=1e-12
    )
    assert 0 < stats["top10_share"] <= 1


def naive_gae(rewards, values, next_values, terminated, done, gamma, lam):
    T, E = rewards.shape
    adv = np.zeros((T, E))
    for e in range(E):
        for t in range(T):
            total, discount = 0.0, 1.0
            for u in range(t, T):
                delta = rewards[u, e] + gamma * (1 - terminated[u, e]) * next_values[u, e] - values[u, e]
                total += discount * delta
                if done[u, e]:
                    break
                discount *= gamma * lam
            adv[t, e] = total
    return adv


def test_gae_matches_the_sum_of_discounted_td_errors_within_each_episode():
    rng = np.random.default_rng(0)
    T, E = 9, 3
    rewards, values, next_values = rng.normal(size=(T, E)), rng.normal(size=(T, E)), rng.normal(size=(T, E))
    terminated = np.zeros((T, E), bool)
    truncated = np.zeros((T, E), bool)
    terminated[3, 0] = True
    truncated[5, 1] = True
    terminated[2, 2] = truncated[6, 2] = True
    done = terminated | truncated
    got = compute_gae(rewards, values, next_values, terminated, done, 0.99, 0.95)
    np.testing.assert_allclose(got, naive_gae(rewards, values, next_values, terminated, done, 0.99, 0.95))
    # A termination's advantage is r − V; a truncation's is r + γ V(final obs) − V.
    assert got[3, 0] == pytest.approx(rewards[3, 0] - values[3, 0])
    assert got[5, 1] == pytest.approx(rewards[5, 1] + 0.99 * next_values[5, 1] - values[5, 1])


class ScriptedPolicy:
    """Env 0 always pushes left (terminates); envs 1 and 2 alternate (reach the time limit)."""

    def __init__(self):
        self.t = 0

    def act(self, obs, rngs):
        self.t += 1
        return np.array([0, self.t % 2, (self.t + 1) % 2])


def test_sampler_same_step_reset_edges_and_final_observations():
    normalizer = RunningMeanStd(4)
    sampler = Sampler("ShortCartPole-v1", n_envs=3, seed=5)
    batch = sampler.collect(ScriptedPolicy(), normalizer, steps_per_env=40)
    sampler.close()
    assert batch.truncated.sum() > 0 and batch.terminated.sum() > 0
    # Every transition is real: the step after an episode end starts a new episode from a reset state,
    # and the final observation of an episode is not the next row's observation.
    for t, e in zip(*np.nonzero(batch.terminated | batch.truncated)):
        if t + 1 < batch.obs.shape[0]:
            assert np.abs(batch.raw_obs[t + 1, e]).max() <= 0.05
            assert not np.allclose(batch.final_obs[t, e], batch.obs[t + 1, e])
    assert batch.terminated[:, 0].any() and not batch.truncated[:, 0].any()
    assert batch.truncated[:, 1:].any()
    for t, e in zip(*np.nonzero(batch.truncated)):  # truncated at the time limit, not terminated
        assert not batch.terminated[t, e]
        assert abs(batch.final_obs[t, e, 2]) < 0.21  # the pole is still up: the bootstrap state is real
    assert 12 in batch.episode_lengths
    assert sum(batch.episode_lengths) <= batch.size


def hopper_policy():
    return BehaviourPolicy.from_module(perturbed(GaussianPolicy(11, 3, (16, 16)), scale=0.5))


@pytest.mark.parametrize(
    "env_id, policy",
    [
        ("Hopper-v5", hopper_policy),
        ("CartPole-v1", lambda: BehaviourPolicy.from_module(perturbed(CategoricalPolicy(4, 2, (16, 16)), scale=2.0))),
    ],
)
def test_parallel_sampler_gives_the_serial_samplers_transitions(env_id, policy):
    behaviour = policy()
    dim = 11 if env_id == "Hopper-v5" else 4
    normalizer = RunningMeanStd(dim)
    normalizer.update(np.random.default_rng(0).normal(size=(50, dim)))
    low, high = (-np.ones(3), np.ones(3)) if env_id == "Hopper-v5" else (None, None)

    def run(seed, workers):
        sampler = (
            Sampler(env_id, 4, seed, low, high)
            if workers == 1
            else ParallelSampler(env_id, 4, seed, workers, low, high)
        )
        batches = [sampler.collect(behaviour, normalizer, 80) for _ in range(2)]  # episodes carry over
        sampler.close()
        return batches

    serial, parallel, other = run(1, 1), run(1, 2), run(2, 1)
    assert sum(len(b.episode_returns) for b in serial) > 0
    for a, b in zip(serial, parallel):
        for name in ("raw_obs", "obs", "actions", "rewards", "terminated", "truncated", "final_obs", "last_obs"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert a.episode_returns == b.episode_returns and a.episode_lengths == b.episode_lengths
    assert not np.array_equal(serial[0].raw_obs, other[0].raw_obs)


@pytest.mark.parametrize("workers", [1, 2])
def test_an_environment_that_raises_in_step_stops_sampling_with_a_clear_error(workers):
    sampler = Sampler("RaisingStep-v0", 2, 0) if workers == 1 else ParallelSampler("RaisingStep-v0", 2, 0, 2)
    policy = BehaviourPolicy.from_module(perturbed(CategoricalPolicy(3, 2, (8,))))
    with pytest.raises(SamplerError, match="RaisingStep-v0 raised in step: RuntimeError: simulator exploded"):
        sampler.collect(policy, RunningMeanStd(3), 10)
    sampler.close()


def test_trpo_step_improves_the_surrogate_within_the_kl_bound():
    problem = gaussian_problem(n=500)
    step = trpo_step(problem, TRPOStepOptions(max_kl=0.01))
    assert step.accepted
    assert problem.kl(step.theta) <= 0.015
    assert problem.loss(step.theta) < problem.loss(problem.theta_old)
    assert step.surrogate_after > step.surrogate_before


@pytest.mark.parametrize("solver", ["trpo", "qntrpo"])
def test_non_finite_surrogate_keeps_the_old_parameters_and_says_why(solver):
    problem = gaussian_problem()
    problem.advantages = problem.advantages.clone()
    problem.advantages[3] = float("nan")
    step = trpo_step(problem, TRPOStepOptions()) if solver == "trpo" else qntrpo_step(problem, QNTRMOptions())
    torch.testing.assert_close(step.theta, problem.theta_old)
    assert not step.accepted and "non-finite" in step.reason


def test_qntrpo_step_improves_the_surrogate_and_respects_the_final_kl_limit():
    problem = gaussian_problem(n=500)
    step = qntrpo_step(problem, QNTRMOptions(initial_radius=0.05, max_radius=0.1))
    assert step.accepted and step.details.inner_accepted >= 1
    assert problem.loss(step.theta) < problem.loss(problem.theta_old)
    assert step.kl == pytest.approx(problem.kl(step.theta))
    limit = 0.5 * step.kl
    limited = qntrpo_step(problem, QNTRMOptions(initial_radius=0.05, max_radius=0.1), final_kl_limit=limit)
    assert problem.kl(limited.theta) <= limit
    assert problem.loss(limited.theta) < problem.loss(problem.theta_old)
    assert "final KL check" in limited.reason


def test_the_ratio_and_inner_kl_guards_bound_the_whole_step_while_qntrm_runs():
    problem = gaussian_problem(n=500)
    opts = QNTRMOptions(initial_radius=0.05, max_radius=0.4)
    free = qntrpo_step(problem, opts)
    largest = float(problem.log_ratio(free.theta).abs().max().exp())
    assert largest > 1.5 and free.kl > 0.01 and free.details.inner_guarded == 0

    by_ratio = qntrpo_step(problem, opts, ratio_limit=1.5)
    assert by_ratio.accepted and by_ratio.details.inner_guarded >= 1 and "inner ratio guard" in by_ratio.reason
    assert float(problem.log_ratio(by_ratio.theta).abs().max()) <= math.log(1.5)
    by_kl = qntrpo_step(problem, opts, inner_kl_limit=0.01)
    assert by_kl.accepted and by_kl.details.inner_guarded >= 1 and "inner KL guard" in by_kl.reason
    assert by_kl.kl <= 0.01
    for step in (by_ratio, by_kl):
        assert problem.loss(step.theta) < problem.loss(problem.theta_old)
        assert step.details.inner_guarded <= step.details.inner_rejected


def test_the_guard_stop_ends_the_inner_loop_on_the_kl_boundary_at_the_first_refusal():
    problem = gaussian_problem(n=500)
    opts = QNTRMOptions(initial_radius=0.05, max_radius=0.4)
    going_on = qntrpo_step(problem, opts, inner_kl_limit=0.01)
    stopped = qntrpo_step(problem, opts, inner_kl_limit=0.01, guard_stop=True)
    assert going_on.details.inner_iterations == 10 and going_on.details.inner_guarded >= 2
    assert stopped.details.inner_guarded == 1 and stopped.details.solver_status == "callback"
    assert stopped.details.inner_iterations == stopped.details.inner_accepted + 1  # grew, then stopped
    assert 0.95 * 0.01 <= stopped.kl <= 0.01  # landed on the boundary, not at the last accepted iterate
    assert "guard stop: the refused step landed" in stopped.reason
    assert problem.loss(stopped.theta) < problem.loss(problem.theta_old)


def test_trpos_candidate_step_is_kept_where_it_gains_more_and_starts_qntrm_otherwise():
    problem = gaussian_problem(n=500)
    opts = QNTRMOptions(initial_radius=0.05, max_radius=0.4)
    trpo_opts = TRPOStepOptions(max_kl=0.01)
    trpo = trpo_step(problem, trpo_opts)
    assert trpo.accepted
    # Held by a tight ratio guard, QNTRM gains less than TRPO's step: "compare" keeps TRPO's, exactly.
    held = qntrpo_step(problem, opts, final_kl_limit=0.01, ratio_limit=1.05, guard_stop=True)
    assert held.surrogate_after < trpo.surrogate_after and held.details.trpo_step_taken == 0
    compared = qntrpo_step(
        problem, opts, final_kl_limit=0.01, ratio_limit=1.05, guard_stop=True, trpo_candidate=("compare", trpo_opts)
    )
    torch.testing.assert_close(compared.theta, trpo.theta, rtol=0, atol=0)
    assert compared.details.trpo_step_taken == 1 and "TRPO's step gained more" in compared.reason
    assert compared.surrogate_after == trpo.surrogate_after and compared.kl == trpo.kl
    assert compared.cg_iterations == held.cg_iterations + trpo.cg_iterations
    # Free within the KL bound, QNTRM gains more: "compare" keeps QNTRM's step.
    free = qntrpo_step(problem, opts, final_kl_limit=0.01, inner_kl_limit=0.01, guard_stop=True)
    assert free.surrogate_after > trpo.surrogate_after
    kept = qntrpo_step(
        problem, opts, final_kl_limit=0.01, inner_kl_limit=0.01, guard_stop=True, trpo_candidate=("compare", trpo_opts)
    )
    torch.testing.assert_close(kept.theta, free.theta, rtol=0, atol=0)
    assert kept.details.trpo_step_taken == 0
    # "start": QNTRM goes on from TRPO's step, its guards still measured from θ_old.
    started = qntrpo_step(
        problem, opts, final_kl_limit=0.01, inner_kl_limit=0.01, guard_stop=True, trpo_candidate=("start", trpo_opts)
    )
    assert started.details.trpo_step_taken == 1 and "guard stop: the refused step landed" in started.reason
    assert started.surrogate_before == trpo.surrogate_before
    assert started.surrogate_after > trpo.surrogate_after and started.kl <= 0.01


def test_trpo_candidate_needs_a_kl_bound_and_takes_the_configs_metric():
    from qntrpo.algos.qntrpo import QNTRPOConfig
    from qntrpo.errors import ConfigError

    mode, options = QNTRPOConfig(
        trpo_candidate="compare", cg_iterations=7, final_kl_limit=0.02
    ).trpo_candidate_options()
    assert mode == "compare" and (options.max_kl, options.cg_iterations, options.cg_damping) == (0.02, 7, 0.1)
    assert QNTRPOConfig().trpo_candidate_options() is None
    with pytest.raises(ConfigError, match="trpo_candidate=start takes TRPO's step to a KL bound"):
        QNTRPOConfig.from_dict(
            {"trpo_candidate": "start", "final_kl_limit": None, "inner_kl_limit": None, "guard_stop": False}
        )


def test_a_cg_tolerance_stops_the_warm_started_inner_solves_early_with_nearly_the_same_step():
    """QNTRM's own cg_tol (the config leaves it at 1e-10, where the budget decides; bench/inner_solve.py
    measures larger ones)."""
    import dataclasses

    from qntrpo.algos.qntrpo import QNTRPOConfig

    problem = gaussian_problem(n=500)
    config = QNTRPOConfig()
    options = config.qntrm_options()
    assert options.cg_tol == 1e-10
    full = qntrpo_step(problem.twin(), options, **config.step_guards())
    early = qntrpo_step(problem.twin(), dataclasses.replace(options, cg_tol=1e-2), **config.step_guards())
    assert early.cg_iterations < 0.7 * full.cg_iterations
    change = torch.linalg.vector_norm(early.theta - full.theta) / torch.linalg.vector_norm(
        full.theta - problem.theta_old
    )
    assert 0 < float(change) < 0.05
    assert early.kl <= config.final_kl_limit and problem.loss(early.theta) < problem.loss(problem.theta_old)


def test_predict_save_load_round_trip(tmp_path):
    agent = QNTRPO("Pendulum-v1", seed=3, batch_size=64, n_envs=2, inner_iterations=2)
    agent.learn(64)
    obs = np.random.default_rng(0).normal(size=(5, 3))
    path = tmp_path / "m.pt"
    agent.save(path)
    loaded = QNTRPO.load(path)
    np.testing.assert_array_equal(agent.predict(obs), loaded.predict(obs))
    assert agent.predict(obs[0]).shape == (1,)
    assert np.all(np.abs(agent.predict(100 * obs, deterministic=False)) <= 2.0)  # clipped to the Box
    assert loaded.env_steps == 64 and loaded.iteration == 1
    with pytest.raises(ValueError, match="qntrpo"):
        TRPO.load(path)
    agent.close()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_float32_fisher_products_change_a_policy_step_by_less_than_1e_4(seed):
    """The stated tolerance of --fisher-precision float32: relative change of the step ≤ 1e-4."""
    p64 = gaussian_problem(n=2000, seed=seed)
    p32 = SurrogateProblem(p64.policy, p64.obs, p64.actions, p64.advantages, fisher_dtype=torch.float32)
    v = torch.randn(p64.theta_old.shape, dtype=DT)
    f64, f32 = p64.fisher_at(p64.theta_old)(v), p32.fisher_at(p32.theta_old)(v)
    assert f32.dtype == torch.float64 and (f32 - f64).norm() <= 1e-5 * f64.norm()
    theta_old = p64.theta_old
    for step in (
        lambda p: qntrpo_step(p, QNTRMOptions(initial_hessian=1.0)),
        lambda p: trpo_step(p, TRPOStepOptions()),
    ):
        a, b = step(p64).theta, step(p32).theta
        assert (a - b).norm() <= 1e-4 * (a - theta_old).norm()


def test_the_sampler_table_chooses_one_backend_and_each_states_its_own_rules():
    from qntrpo.algos.trpo import TRPOConfig
    from qntrpo.sampling.backends import backend_for

    chosen = {
        "in-process": TRPOConfig(n_workers=1),
        "processes": TRPOConfig(n_workers=2, n_envs=2),
        "ray": TRPOConfig(n_workers=2, ray_address="auto"),
        "envpool": TRPOConfig(n_workers=2, env_backend="envpool"),
    }
    for name, config in chosen.items():
        backend = backend_for(config)
        assert backend.name == name and backend.exact_resume == (name != "envpool")
        assert all(callable(getattr(backend, method)) for method in ("open", "check_task", "collect", "get_state"))
