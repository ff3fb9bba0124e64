"""The training iteration every algorithm shares: its loop and base class (:mod:`qntrpo.engine.agent`),
the critic, advantages, the surrogate problem, the policy step's result and the progress columns."""
