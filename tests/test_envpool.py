"""env_backend envpool: EnvPool's C++ envs behind the sampler, with its episode edges, learning, and the
resume it cannot offer refused."""

import numpy as np
import pytest
import torch

from qntrpo import QNTRPO
from qntrpo.errors import ConfigError
from qntrpo.policy.behaviour import BehaviourPolicy
from qntrpo.policy.envs import inspect_env
from qntrpo.policy.normalizers import RunningMeanStd
from qntrpo.policy.policies import GaussianPolicy

pytest.importorskip("envpool")


def sampler_and_policy(env_id, n_envs):
    from qntrpo.sampling.envpool_sampler import EnvPoolSampler

    info = inspect_env(env_id)
    torch.manual_seed(0)
    policy = BehaviourPolicy.from_module(GaussianPolicy(info.obs_dim, info.act_dim, (16,)))
    return EnvPoolSampler(env_id, n_envs, 0, 2, info.action_low, info.action_high), policy, info


def test_a_time_limit_truncates_with_the_final_observation_and_the_next_step_starts_an_episode():
    """Pendulum-v1 always ends by truncation at 200 steps: in 450 steps each env truncates twice, at the
    same step, keeps the observation it ended in, and acts on a fresh episode's first observation next."""
    sampler, policy, info = sampler_and_policy("Pendulum-v1", 3)
    batch = sampler.collect(policy, RunningMeanStd(info.obs_dim), 450)
    sampler.close()
    assert not batch.terminated.any()
    assert sorted(np.flatnonzero(batch.truncated.any(axis=1))) == [199, 399]
    assert batch.truncated[[199, 399]].all() and batch.episode_lengths == [200] * 6
    assert np.abs(batch.final_obs[[199, 399]]).sum(axis=-1).min() > 0
    # A new episode starts from a reset: the angular velocity (third coordinate) is within ±1.
    assert np.abs(batch.raw_obs[[200, 400], :, 2]).max() <= 1.0


def test_terminations_end_episodes_at_the_step_they_happen():
    sampler, policy, info = sampler_and_policy("Hopper-v5", 4)
    batch = sampler.collect(policy, RunningMeanStd(info.obs_dim), 300)
    sampler.close()
    ends = batch.episode_ends
    assert len(ends) > 10 and all(batch.terminated[t, i] for t, i in ends)
    for t, i in ends:
        if t + 1 < 300:  # the next observation is Hopper's reset state, z = 1.25 ± 0.005
            assert abs(batch.raw_obs[t + 1, i, 0] - 1.25) <= 0.006
        assert batch.final_obs[t, i].any()
    assert sum(batch.episode_lengths) <= 4 * 300


def test_envpools_in_sampling_workers_step_the_envs_as_one_pool_does():
    """With two sampling workers, env_backend envpool opens an EnvPool in each worker for its slice of the
    envs, seeded from the slice's first index: two workers of two envs each give one four-env pool's
    transitions, episode ends included."""
    from qntrpo.sampling.base import Placement
    from qntrpo.sampling.envpool_sampler import EnvPoolSampler
    from qntrpo.sampling.gymnasium_sampler import ParallelSampler

    info = inspect_env("Hopper-v5")
    placement = Placement("Hopper-v5", 4, 0, 2, info.action_low, info.action_high, None)
    split = EnvPoolSampler.open(placement)  # forked before this process holds EnvPool threads
    assert isinstance(split, ParallelSampler)
    one, policy, info = sampler_and_policy("Hopper-v5", 4)
    normalizer = RunningMeanStd(info.obs_dim)
    try:
        batches = [sampler.collect(policy, normalizer, 150) for sampler in (one, split) for _ in range(2)]
        with pytest.raises(ValueError, match="cannot be resumed"):  # EnvPools save no env states to resume
            split.set_state(split.get_state())
    finally:
        one.close()
        split.close()
    for whole, parts in ((batches[0], batches[2]), (batches[1], batches[3])):
        for field in ("raw_obs", "actions", "rewards", "terminated", "truncated", "final_obs"):
            np.testing.assert_array_equal(getattr(parts, field), getattr(whole, field), err_msg=field)
        assert parts.episode_returns == whole.episode_returns and parts.terminated.any()
        assert parts.episode_lengths == whole.episode_lengths and parts.episode_ends == whole.episode_ends


@pytest.mark.slow
def test_qntrpo_trained_on_envpool_solves_inverted_pendulum_evaluated_on_gymnasium():
    agent = QNTRPO(
        "InvertedPendulum-v5", seed=0, batch_size=2048, fisher_fraction=0.2, final_kl_limit=0.02, env_backend="envpool"
    )
    agent.learn(30_000)
    returns = agent.evaluate(episodes=10)  # Gymnasium's env, the reference
    agent.close()
    assert np.mean(returns) >= 950.0, np.mean(returns)


def test_a_run_sampled_with_envpool_is_refused_resume_and_unknown_tasks_before_any_work(tmp_path, capsys):
    from test_cli import in_process

    out = tmp_path / "run"
    cmd = ["train", "--algo", "trpo", "--env", "Hopper-v5", "--env-backend", "envpool", "--out", out]
    code, err = in_process(capsys, *cmd, "--total-steps", "1024", "--batch-size", "512")
    assert code == 0, err
    code, err = in_process(capsys, *cmd, "--total-steps", "2048", "--batch-size", "512", "--resume")
    assert code == 2 and "--env-backend envpool" in err and "cannot resume" in err
    assert len((out / "progress.csv").read_text().splitlines()) == 3  # the run as it was: header + 2 iterations
    with pytest.raises(ConfigError, match="EnvPool has no ShortCartPole-v1"):
        QNTRPO("ShortCartPole-v1", env_backend="envpool")  # a Gymnasium id (registered by the tests) only
    with pytest.raises(ConfigError, match="ray_address"):
        QNTRPO("Hopper-v5", env_backend="envpool", ray_address="auto")
