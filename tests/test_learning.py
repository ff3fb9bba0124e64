"""Real learning: QNTRPO, TRPO and NPG each solve CartPole-v1 and InvertedPendulum-v5 within a small budget."""

import numpy as np
import pytest

from qntrpo import NPG, QNTRPO, TRPO

pytestmark = pytest.mark.slow

# What counts as solved: deterministic evaluation ≥ 475 (CartPole-v1, max 500) and ≥ 950
# (InvertedPendulum-v5, max 1000), with the defaults a user gets (batch 2048; QNTRPO's guarded step).
CASES = [
    ("CartPole-v1", 30_000, 475.0),
    ("InvertedPendulum-v5", 30_000, 950.0),
]


@pytest.mark.parametrize("algo", [QNTRPO, TRPO, NPG], ids=["qntrpo", "trpo", "npg"])
@pytest.mark.parametrize("env_id, steps, threshold", CASES, ids=[c[0] for c in CASES])
def test_solves_with_the_defaults(algo, env_id, steps, threshold):
    agent = algo(env_id, seed=0)
    rows = []
    agent.learn(steps, callback=rows.append)
    returns = agent.evaluate(episodes=10)
    agent.close()
    assert np.mean(returns) >= threshold, f"{algo.__name__} on {env_id}: {np.mean(returns):.1f} < {threshold}"
    first = np.nanmean([r["return_mean"] for r in rows[:2]])
    last = np.nanmean([r["return_mean"] for r in rows[-3:]])
    assert last > 3 * first  # it learned; the evaluation is not luck of the initial policy
