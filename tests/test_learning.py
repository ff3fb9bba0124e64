"""Real learning: QNTRPO and TRPO each solve CartPole-v1 and InvertedPendulum-v5 within a small budget."""

import numpy as np
import pytest

from qntrpo import QNTRPO, TRPO

pytestmark = pytest.mark.slow

# What counts as solved: deterministic evaluation ≥ 475 (CartPole-v1, max 500) and ≥ 950
# (InvertedPendulum-v5, max 1000). Batch 2048 instead of the paper's 15000 keeps each run to seconds; the
# Fisher products use a fifth of the batch. At this small batch QNTRPO's paper mode moves the policy by a
# KL of about 0.2 per iteration and a late step can undo a solved policy, so the final KL check is on
# (docs/design.md, "Final KL check").
SMALL_BATCH_QNTRPO = {"final_kl_limit": 0.02}
CASES = [
    ("CartPole-v1", 80_000, 475.0, SMALL_BATCH_QNTRPO),
    ("InvertedPendulum-v5", 50_000, 950.0, SMALL_BATCH_QNTRPO),
]


@pytest.mark.parametrize("algo", [QNTRPO, TRPO], ids=["qntrpo", "trpo"])
@pytest.mark.parametrize("env_id, steps, threshold, qntrpo_extra", CASES, ids=[c[0] for c in CASES])
def test_solves(algo, env_id, steps, threshold, qntrpo_extra):
    extra = qntrpo_extra if algo is QNTRPO else {}
    agent = algo(env_id, seed=0, batch_size=2048, fisher_fraction=0.2, **extra)
    rows = []
    agent.learn(steps, callback=rows.append)
    returns = agent.evaluate(episodes=10)
    agent.close()
    assert np.mean(returns) >= threshold, f"{algo.__name__} on {env_id}: {np.mean(returns):.1f} < {threshold}"
    first = np.nanmean([r["return_mean"] for r in rows[:2]])
    last = np.nanmean([r["return_mean"] for r in rows[-3:]])
    assert last > 3 * first  # it learned; the evaluation is not luck of the initial policy
