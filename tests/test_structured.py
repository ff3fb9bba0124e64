"""The structured model B = λM + S (an SR1 correction of the scaled metric) and Steihaug–Toint CG in the
metric: the secant condition, TRPO's step when S = 0, negative curvature followed to the boundary, the
model's own step inside, and the loop with both on a function that curves down."""

import math

import pytest
import torch

from qntrpo.optim import (
    SteihaugCG,
    StructuredModel,
    TrustRegionOptions,
    conjugate_gradient,
    minimize_trust_region,
    trpo_scale,
)
from qntrpo.optim.structured import BOUNDARY, GRADIENT, INTERIOR, NEGATIVE

pytestmark = pytest.mark.usefixtures("float64")


def spd(n, seed=0, cond=30.0):
    gen = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(n, n, generator=gen))
    return q @ torch.diag(torch.logspace(0, math.log10(cond), n)) @ q.T


def started(model, m):
    model.start(lambda v: m @ v)
    return model


def test_an_sr1_pair_makes_the_model_meet_the_secant_condition_and_may_curve_down():
    n = 8
    m, h = spd(n, 1), -spd(n, 2)  # the true curvature is negative: no positive definite model can hold it
    model = started(StructuredModel(scale=0.7), m)
    gen = torch.Generator().manual_seed(3)
    for _ in range(3):
        s = torch.randn(n, generator=gen)
        y = h @ s
        assert model.update(s, y)
        torch.testing.assert_close(model.matvec(s), y, rtol=1e-10, atol=1e-10)
    assert model.negative_terms == 3 and float(s @ model.matvec(s)) < 0
    dense = torch.stack([model.matvec(e) for e in torch.eye(n)], 1)
    torch.testing.assert_close(dense, dense.T, rtol=0, atol=1e-10)  # S is symmetric
    assert not model.update(s, model.matvec(s))  # a pair B already satisfies is skipped (rᵀs = 0)


def test_with_no_correction_the_step_is_trpos_natural_gradient_step_on_the_kl_boundary():
    n, max_kl = 30, 0.01
    m = spd(n, 4, cond=1e3)
    g = torch.linspace(-1.0, 2.0, n)
    scale, _ = trpo_scale(g, lambda v: m @ v, max_kl)
    model = started(StructuredModel(scale=scale), m)
    step = SteihaugCG(max_iter=10).step(g, model, lambda v: m @ v, 2.0 * max_kl)
    x = conjugate_gradient(lambda v: m @ v, g, max_iter=10, tol=0.0).x
    trpo = -math.sqrt(2.0 * max_kl / float(x @ m @ x)) * x
    torch.testing.assert_close(step.step, trpo, rtol=1e-8, atol=1e-12)
    assert 0.5 * float(step.step @ m @ step.step) == pytest.approx(max_kl, rel=1e-8)
    assert step.kind in (BOUNDARY, INTERIOR) and step.on_boundary


def test_negative_curvature_is_followed_to_the_boundary_and_predicts_more_than_the_linear_decrease():
    n, bound = 6, 0.5
    m = torch.eye(n)
    model = started(StructuredModel(scale=1e-3), m)
    s = torch.ones(n)
    model.update(s, -2.0 * s)  # f curves down along s
    g = 0.01 * torch.ones(n)
    step = SteihaugCG().step(g, model, lambda v: m @ v, bound)
    assert step.kind == NEGATIVE and step.on_boundary
    assert float(step.step @ m @ step.step) == pytest.approx(bound, rel=1e-10)
    assert step.predicted_change < float(g @ step.step) < 0  # the curvature adds to the linear decrease


def test_a_convex_model_inside_the_region_takes_its_own_minimiser():
    n = 10
    m = spd(n, 5)
    model = started(StructuredModel(scale=2.0), m)
    g = torch.linspace(-0.1, 0.1, n)
    step = SteihaugCG(max_iter=50, tol=1e-12).step(g, model, lambda v: m @ v, 1e6)
    assert step.kind == INTERIOR and not step.on_boundary
    torch.testing.assert_close(step.step, -torch.linalg.solve(2.0 * m, g), rtol=1e-9, atol=1e-12)
    assert step.metric_norm_sq == pytest.approx(float(step.step @ m @ step.step), rel=1e-9)


def test_a_first_direction_that_leaves_the_region_is_the_gradient_step_cut_to_the_boundary():
    n, bound = 4, 1e-4
    m = torch.eye(n)
    model = started(StructuredModel(scale=1.0), m)
    g = torch.tensor([1.0, -2.0, 0.5, 3.0])
    step = SteihaugCG().step(g, model, lambda v: m @ v, bound)
    assert step.kind == GRADIENT and step.cg_iterations == 1
    torch.testing.assert_close(step.step, -math.sqrt(bound) * g / g.norm(), rtol=1e-12, atol=0)


def test_the_loop_with_both_descends_a_function_that_curves_down_and_learns_its_curvature():
    """f(x) = gᵀx − ½xᵀHx with H positive definite (f concave): every good step ends on the boundary, the
    model learns the negative curvature from the pairs, and its predictions become exact."""
    n = 5
    h, m = spd(n, 6), spd(n, 7)
    b = torch.linspace(-1.0, 1.0, n)

    def fun(x):
        return float(b @ x - 0.5 * x @ h @ x), b - h @ x

    g0 = b
    scale, _ = trpo_scale(g0, lambda v: m @ v, 0.01)
    model = StructuredModel(scale=scale)
    # The radius bounds √(ΔᵀMΔ): δ₀ = √0.02 is the region ½ΔᵀMΔ ≤ 0.01 that λ was scaled for, δ̄ = √0.4 twenty times it.
    opts = TrustRegionOptions(
        max_iter=12, damping=0.0, initial_radius=math.sqrt(0.02), max_radius=math.sqrt(0.4), accept_ratio=0.1
    )
    res = minimize_trust_region(fun, torch.zeros(n), lambda x: lambda v: m @ v, model, SteihaugCG(), opts)
    assert res.n_accepted == res.nit and res.fun < -0.1
    assert model.negative_terms >= 1
    later = res.history[n + 1 :]
    assert later and all(abs(r.nu - 1.0) < 1e-6 for r in later)  # n pairs of a quadratic: the model is f
    assert all(r.on_boundary for r in res.history)
