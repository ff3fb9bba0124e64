"""The QNTRM solver on plain vectors: CG, compact BFGS, the dogleg branches and the trust-region loop."""

import itertools
import math

import numpy as np
import pytest
import torch

from qntrpo.optim import (
    CompactBFGS,
    DoglegSubproblem,
    OperatorHessian,
    QNTRMOptions,
    ScaledIdentity,
    conjugate_gradient,
    minimize_qntrm,
)


@pytest.fixture(autouse=True)
def _float64():
    """These problems are built with the default dtype; make it float64 here only."""
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(previous)


def spd(n, cond=10.0, seed=0):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = np.geomspace(1.0, cond, n)
    return torch.tensor(q @ np.diag(eig) @ q.T)


def dense_bfgs(b0, pairs):
    """The paper's eq. (BFGS_update), applied literally to dense matrices."""
    b = b0.clone()
    for s, y in pairs:
        bs = b @ s
        b = b - torch.outer(bs, bs) / (s @ bs) + torch.outer(y, y) / (y @ s)
    return b


def random_pairs(n, m, hessian, seed=1):
    gen = torch.Generator().manual_seed(seed)
    pairs = []
    for _ in range(m):
        s = torch.randn(n, generator=gen)
        pairs.append((s, hessian @ s + 0.01 * torch.randn(n, generator=gen)))
    return pairs


def test_cg_solves_spd_system_and_warm_start_costs_nothing_at_the_answer():
    a = spd(20, cond=50.0)
    b = torch.arange(20.0)
    res = conjugate_gradient(lambda v: a @ v, b, max_iter=100, tol=1e-12)
    assert res.converged
    torch.testing.assert_close(a @ res.x, b, rtol=0, atol=1e-8)
    again = conjugate_gradient(lambda v: a @ v, b, max_iter=100, tol=1e-8, x0=res.x)
    assert again.iterations == 0 and again.converged


@pytest.mark.parametrize("initial", ["identity", "operator"])
def test_compact_bfgs_equals_dense_recursion_and_keeps_secant_and_positive_definiteness(initial):
    n, m = 8, 5
    hessian = spd(n, cond=30.0, seed=2)
    b0_dense = 2.0 * torch.eye(n) if initial == "identity" else spd(n, cond=5.0, seed=3)
    b0 = ScaledIdentity(2.0) if initial == "identity" else OperatorHessian(lambda v: b0_dense @ v)
    model = CompactBFGS(b0, cg_max_iter=200, cg_tol=1e-13)
    pairs = random_pairs(n, m, hessian)
    for s, y in pairs:
        assert model.update(s, y, min_curvature=1e-3)
        b = model.dense(n)
        torch.testing.assert_close(b @ s, y, rtol=1e-9, atol=1e-9)  # secant condition B_{k+1}s_k = y_k
        assert torch.linalg.eigvalsh(0.5 * (b + b.T)).min() > 0
    torch.testing.assert_close(model.dense(n), dense_bfgs(b0_dense, pairs), rtol=1e-9, atol=1e-9)
    v = torch.linspace(-1, 1, n)
    torch.testing.assert_close(model.matvec(model.solve(v)), v, rtol=1e-7, atol=1e-7)


def test_bfgs_skips_pairs_below_curvature_threshold_and_limited_memory_keeps_the_newest():
    n = 6
    model = CompactBFGS(ScaledIdentity(1.0))
    s = torch.ones(n)
    assert not model.update(s, -s, min_curvature=1e-3)
    assert not model.update(s, 1e-5 * s, min_curvature=1e-3)
    assert model.num_pairs == 0
    torch.testing.assert_close(model.dense(n), torch.eye(n))

    hessian = spd(n, seed=4)
    pairs = random_pairs(n, 5, hessian, seed=5)
    limited = CompactBFGS(ScaledIdentity(1.0), max_pairs=2)
    for p in pairs:
        limited.update(*p, min_curvature=1e-3)
    torch.testing.assert_close(limited.dense(n), dense_bfgs(torch.eye(n), pairs[-2:]), rtol=1e-9, atol=1e-9)


def model_with(b_dense):
    return CompactBFGS(OperatorHessian(lambda v: b_dense @ v), cg_max_iter=200, cg_tol=1e-14)


def test_dogleg_qn_branch_returns_the_newton_step_inside_the_region():
    n = 5
    b, f = spd(n, 20.0, seed=6), spd(n, 8.0, seed=7)
    g = torch.linspace(0.5, -1.0, n)
    p_qn = -torch.linalg.solve(b, g)
    bound = 2.0 * float(p_qn @ f @ p_qn)
    step, _ = DoglegSubproblem(cg_max_iter=100).solve(g, model_with(b), lambda v: f @ v, bound)
    assert step.kind == "QN" and not step.on_boundary
    torch.testing.assert_close(step.step, p_qn, rtol=1e-8, atol=1e-10)
    assert step.predicted_change == pytest.approx(float(g @ p_qn + 0.5 * p_qn @ b @ p_qn), rel=1e-9)


def test_dogleg_gradient_branch_scales_the_optimal_gradient_step_back_to_the_boundary():
    n = 5
    b, f = spd(n, 20.0, seed=8), spd(n, 8.0, seed=9)
    g = torch.linspace(0.5, -1.0, n)
    u = torch.linalg.solve(f, g)
    beta = float(g @ u) / float(u @ b @ u)  # eq. (defbetak)
    p_gd = -beta * u
    bound = 0.25 * float(p_gd @ f @ p_gd)
    step, _ = DoglegSubproblem(cg_max_iter=100).solve(g, model_with(b), lambda v: f @ v, bound)
    assert step.kind == "GD" and step.on_boundary
    assert step.beta == pytest.approx(beta, rel=1e-9)
    torch.testing.assert_close(step.step, math.sqrt(bound / float(p_gd @ f @ p_gd)) * p_gd, rtol=1e-8, atol=1e-10)
    assert float(step.step @ f @ step.step) == pytest.approx(bound, rel=1e-9)


def test_dogleg_segment_branch_takes_the_largest_root_on_the_boundary():
    n = 6
    b, f = spd(n, 50.0, seed=10), spd(n, 4.0, seed=11)
    g = torch.linspace(1.0, -0.3, n)
    u = torch.linalg.solve(f, g)
    p_gd = -(float(g @ u) / float(u @ b @ u)) * u
    p_qn = -torch.linalg.solve(b, g)
    c_gd, c_qn = float(p_gd @ f @ p_gd), float(p_qn @ f @ p_qn)
    assert c_gd < c_qn
    bound = 0.5 * (c_gd + c_qn)
    d = p_qn - p_gd
    roots = np.roots([float(d @ f @ d), 2 * float(p_gd @ f @ d), c_gd - bound]).real
    tau = max(r for r in roots if 0 <= r <= 1)
    step, _ = DoglegSubproblem(cg_max_iter=100).solve(g, model_with(b), lambda v: f @ v, bound)
    assert step.kind == "DOGLEG" and step.on_boundary
    assert step.tau == pytest.approx(tau, rel=1e-8)
    torch.testing.assert_close(step.step, p_gd + tau * d, rtol=1e-8, atol=1e-10)
    assert float(step.step @ f @ step.step) == pytest.approx(bound, rel=1e-10)


def quadratic(a, b):
    def fun(x):
        return float(0.5 * x @ a @ x + b @ x), a @ x + b

    return fun


def test_qntrm_converges_on_a_convex_quadratic_in_few_iterations():
    n = 10
    a = spd(n, cond=100.0, seed=12)
    b = torch.linspace(-1, 1, n)
    x_star = -torch.linalg.solve(a, b)
    opts = QNTRMOptions(
        max_iter=100,
        max_radius=100.0,
        initial_radius=1.0,
        initial_hessian=1.0,
        damping=0.0,
        min_curvature=1e-12,
        gtol=1e-6,
    )
    res = minimize_qntrm(quadratic(a, b), torch.zeros(n), lambda x: lambda v: v, opts)
    assert res.status == "gtol"
    assert res.nit <= 3 * n  # condition number 100 from B₀ = I: a handful of sweeps, not hundreds
    torch.testing.assert_close(res.x, x_star, rtol=0, atol=1e-6)
    # With the exact Hessian as B₀ the first (full Newton) step solves it.
    exact = minimize_qntrm(
        quadratic(a, b),
        torch.zeros(n),
        lambda x: lambda v: a @ v,
        QNTRMOptions(max_iter=5, max_radius=100.0, initial_radius=100.0, damping=0.0, gtol=1e-9),
    )
    assert exact.history[0].kind == "QN" and exact.history[0].nu == pytest.approx(1.0)
    torch.testing.assert_close(exact.x, x_star, rtol=0, atol=1e-8)


def test_a_guard_keeps_every_iterate_inside_a_ball_around_the_start_by_rejection():
    """A guard that refuses ‖x − x₀‖ > ρ: every accepted iterate stays in the ball, each refused trial is a
    rejection that names the guard and shrinks the radius, and the loop still descends inside the ball;
    unguarded, the same loop leaves the ball."""
    n = 6
    a, b = spd(n, cond=10.0, seed=3), torch.linspace(-1, 1, n)
    opts = QNTRMOptions(max_iter=20, max_radius=1.0, initial_radius=0.2, initial_hessian=1.0, damping=0.0)
    x0, ball = torch.zeros(n), 0.5
    free = minimize_qntrm(quadratic(a, b), x0, lambda x: lambda v: v, opts)
    assert float(free.x.norm()) > ball

    iterates = []
    guarded = minimize_qntrm(
        quadratic(a, b),
        x0,
        lambda x: lambda v: v,
        opts,
        callback=lambda x, r: iterates.append(x.clone()) or False,
        guard=lambda x: "outside the ball" if float(x.norm()) > ball else "",
    )
    assert all(float(x.norm()) <= ball for x in iterates)
    refused = [r for r in guarded.history if r.reason == "outside the ball"]
    assert refused and all(not r.accepted and r.nu == -math.inf for r in refused)
    for before, after in itertools.pairwise(guarded.history):
        if before.reason == "outside the ball":
            assert after.radius == pytest.approx(opts.shrink_factor * before.radius)
    assert guarded.fun < quadratic(a, b)(x0)[0] and guarded.n_accepted >= 1


def rosenbrock(x):
    x = x.detach().requires_grad_(True)
    f = (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2
    (g,) = torch.autograd.grad(f, x)
    return float(f.detach()), g


def test_qntrm_reaches_the_rosenbrock_minimum_with_euclidean_metric():
    opts = QNTRMOptions(
        max_iter=300,
        max_radius=1.0,
        initial_radius=0.1,
        initial_hessian=1.0,
        damping=0.0,
        min_curvature=1e-12,
        gtol=1e-8,
    )
    res = minimize_qntrm(rosenbrock, torch.tensor([-1.2, 1.0]), lambda x: lambda v: v, opts)
    torch.testing.assert_close(res.x, torch.tensor([1.0, 1.0]), rtol=0, atol=1e-5)
    assert res.fun < 1e-10
    assert res.kind_counts()["QN"] > 0 and res.n_accepted < res.nit  # both branches and rejections occurred


class Recorder:
    """Wraps a problem and records where f and the metric were evaluated."""

    def __init__(self, fun, metric_matrix):
        self.fun, self.metric_matrix = fun, metric_matrix
        self.fun_points, self.metric_points = [], []

    def fun_and_grad(self, x):
        self.fun_points.append(x.clone())
        return self.fun(x)

    def metric_at(self, x):
        self.metric_points.append(x.clone())
        return lambda v: self.metric_matrix @ v


def test_every_step_respects_an_ill_conditioned_metric():
    n = 8
    metric = spd(n, cond=1e4, seed=13)
    a, b = spd(n, cond=30.0, seed=14), torch.linspace(-2, 2, n)
    rec = Recorder(quadratic(a, b), metric)
    opts = QNTRMOptions(max_iter=15, damping=0.0, initial_radius=0.01, max_radius=0.1)
    res = minimize_qntrm(rec.fun_and_grad, torch.zeros(n), rec.metric_at, opts)
    accepted_points = [torch.zeros(n)]
    for record, trial in zip(res.history, rec.fun_points[1:]):
        step = trial - accepted_points[-1]
        quad = float(step @ metric @ step)
        assert opts.bound(record.radius) == record.radius**2  # √(ΔᵀMΔ) ≤ δ
        assert quad <= opts.bound(record.radius) * (1 + 1e-8)
        if record.on_boundary:
            assert quad == pytest.approx(opts.bound(record.radius), rel=1e-6)
        if record.accepted:
            accepted_points.append(trial)
    # F_k is evaluated at x₀ and at each accepted iterate, nowhere else.
    assert len(rec.metric_points) == len(accepted_points)
    for p, q in zip(rec.metric_points, accepted_points):
        torch.testing.assert_close(p, q)
    torch.testing.assert_close(res.x, accepted_points[-1])
    assert res.fun < quadratic(a, b)(torch.zeros(n))[0]


def test_secant_pairs_use_fresh_gradients_at_the_trial_points():
    n = 6
    a, b = spd(n, cond=20.0, seed=15), torch.ones(n)
    res = minimize_qntrm(
        quadratic(a, b), torch.zeros(n), lambda x: lambda v: v, QNTRMOptions(damping=0.0, min_curvature=1e-12)
    )
    assert res.model.num_pairs >= 3
    for s, y in zip(res.model.s, res.model.y):  # y = ∇f(x+s) − ∇f(x) = A s for a quadratic
        torch.testing.assert_close(y, a @ s, rtol=1e-10, atol=1e-12)


def test_a_rejected_step_is_never_applied_and_the_last_accepted_iterate_is_returned():
    n = 4
    a, b = torch.eye(n), -torch.ones(n)
    base = quadratic(a, b)
    calls = []

    def fun(x):  # every trial after the second returns a worse value: all later steps are rejected
        calls.append(x.clone())
        f, g = base(x)
        return (f + 1e3, g) if len(calls) > 2 else (f, g)

    res = minimize_qntrm(fun, torch.zeros(n), lambda x: lambda v: v, QNTRMOptions(max_iter=6, damping=0.0))
    assert [r.accepted for r in res.history] == [True] + [False] * 5
    torch.testing.assert_close(res.x, calls[1])
    assert res.fun == pytest.approx(base(calls[1])[0])
    radii = [r.radius for r in res.history]
    for before, after in itertools.pairwise(radii[1:]):
        assert after == pytest.approx(0.3 * before)


def test_radius_grows_only_on_a_good_boundary_step_and_is_capped():
    n = 3
    res = minimize_qntrm(
        quadratic(torch.eye(n), -10 * torch.ones(n)),
        torch.zeros(n),
        lambda x: lambda v: v,
        QNTRMOptions(max_iter=6, damping=0.0, initial_radius=0.01),
    )
    radii = [r.radius for r in res.history]
    assert radii[:4] == pytest.approx([0.01, 0.02, 0.04, 0.08])
    assert radii[4] == pytest.approx(0.1)  # min(δ̄, ω̄·δ)
    assert all(r.on_boundary and r.nu >= 0.75 for r in res.history[:4])


def test_non_finite_trial_values_are_rejected_logged_and_the_solver_goes_on():
    n = 3
    base = quadratic(torch.eye(n), -torch.ones(n))
    calls = [0]

    def fun(x):
        calls[0] += 1
        f, g = base(x)
        if calls[0] == 2:
            return float("nan"), g * float("nan")
        return f, g

    res = minimize_qntrm(fun, torch.zeros(n), lambda x: lambda v: v, QNTRMOptions(max_iter=5, damping=0.0))
    first = res.history[0]
    assert not first.accepted and not first.bfgs_updated and "non-finite" in first.reason
    assert res.n_accepted >= 1 and bool(torch.isfinite(res.x).all())
    assert res.fun < 0


def test_zero_gradient_and_non_finite_start_leave_x0_untouched():
    x0 = torch.ones(3)
    res = minimize_qntrm(lambda x: (0.0, torch.zeros(3)), x0, lambda x: lambda v: v)
    assert res.status == "gtol" and res.nit == 0
    torch.testing.assert_close(res.x, x0)
    res = minimize_qntrm(lambda x: (float("inf"), torch.zeros(3)), x0, lambda x: lambda v: v)
    assert res.status == "nonfinite_start"
    torch.testing.assert_close(res.x, x0)


def test_without_curvature_updates_the_solver_still_descends():
    n = 5
    a = spd(n, cond=10.0, seed=16)
    res = minimize_qntrm(
        quadratic(a, torch.ones(n)),
        torch.zeros(n),
        lambda x: lambda v: a @ v,
        QNTRMOptions(min_curvature=1e9, max_iter=10),
    )
    assert res.n_bfgs_updates == 0
    assert res.n_accepted >= 1 and res.fun < 0


def test_metric_initial_hessian_makes_the_first_step_the_natural_gradient_step():
    n = 6
    f = spd(n, cond=50.0, seed=17)
    a = spd(n, cond=5.0, seed=18)
    g0 = torch.linspace(-1, 1, n)
    max_kl = 0.01  # the radius √(2·max_kl) bounds the second-order KL ½ΔᵀFΔ by max_kl, as TRPO's step
    opts = QNTRMOptions(max_iter=1, damping=0.1, initial_radius=math.sqrt(2 * max_kl), max_radius=1.0, cg_max_iter=100)
    rec = Recorder(quadratic(a, g0), f)
    minimize_qntrm(rec.fun_and_grad, torch.zeros(n), rec.metric_at, opts)
    damped = f + 0.1 * torch.eye(n)
    natural = torch.linalg.solve(damped, g0)
    expected = -math.sqrt(2 * max_kl / float(natural @ damped @ natural)) * natural  # TRPO's full step
    torch.testing.assert_close(rec.fun_points[1], expected, rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"accept_ratio": 0.8, "expand_ratio": 0.75}, "accept_ratio"),
        ({"expand_factor": 1.0}, "expand_factor"),
        ({"max_radius": 0.0}, "max_radius"),
        ({"max_iter": 0}, "max_iter"),
        ({"initial_radius": 0.5}, "initial_radius"),
        ({"curvature_test": "cosine"}, "curvature_test"),
        ({"shrink_factor": float("nan")}, "shrink_factor"),
    ],
)
def test_invalid_options_are_refused_with_the_field_named(kwargs, field):
    with pytest.raises(ValueError, match=field):
        QNTRMOptions(**kwargs)


def test_singular_metric_is_made_definite_by_damping():
    n = 5
    a = spd(n, seed=19)
    res = minimize_qntrm(
        quadratic(a, torch.ones(n)), torch.zeros(n), lambda x: lambda v: torch.zeros_like(v), QNTRMOptions(damping=0.1)
    )
    assert res.n_accepted >= 1 and res.fun < 0 and bool(torch.isfinite(res.x).all())


def test_indefinite_metric_never_yields_a_corrupt_iterate():
    n = 4
    indefinite = torch.diag(torch.tensor([1.0, -2.0, 1.0, -0.5]))
    f0 = quadratic(torch.eye(n), torch.ones(n))
    res = minimize_qntrm(f0, torch.zeros(n), lambda x: lambda v: indefinite @ v, QNTRMOptions(damping=0.0, max_iter=6))
    assert bool(torch.isfinite(res.x).all())
    assert res.fun <= f0(torch.zeros(n))[0]
    assert all(r.accepted or r.reason for r in res.history if r.step_metric_norm_sq == 0.0)


def test_unconverged_cg_still_gives_descent():
    n = 30
    a = spd(n, cond=1e3, seed=20)
    metric = spd(n, cond=1e3, seed=21)
    res = minimize_qntrm(
        quadratic(a, torch.ones(n)),
        torch.zeros(n),
        lambda x: lambda v: metric @ v,
        QNTRMOptions(cg_max_iter=1, max_iter=10),
    )
    assert res.n_accepted >= 1 and res.fun < 0


def test_the_design_notes_name_table_is_the_config_to_solver_mapping():
    from pathlib import Path

    from qntrpo.algos.qntrpo import QNTRM_NAMES, QNTRPOConfig

    text = (Path(__file__).parents[1] / "docs" / "design.md").read_text()
    for name, solver in QNTRM_NAMES.items():
        assert f"| `{name}` (`--{name.replace('_', '-')}`) | `{solver}` |" in text
    options = QNTRPOConfig(inner_iterations=3).qntrm_options()
    assert (options.max_iter, options.initial_hessian) == (3, 1.0)  # B₀ = I, the authors' code


def test_secant_scaling_of_b0_gives_the_hessian_of_an_isotropic_quadratic_after_one_pair():
    c = 37.0
    s, y = torch.tensor([0.3, -0.1, 0.2]), c * torch.tensor([0.3, -0.1, 0.2])
    model = CompactBFGS(ScaledIdentity(1.0), scale_initial=True)
    assert model.update(s, y, 1e-8)
    assert model.initial.sigma == pytest.approx(c)
    torch.testing.assert_close(model.dense(3), c * torch.eye(3))  # B₀ = cI and the pair agrees with it
    metric = spd(3, cond=4.0, seed=31)
    op = CompactBFGS(OperatorHessian(lambda v: metric @ v), scale_initial=True, cg_max_iter=100, cg_tol=1e-14)
    assert op.update(s, y, 1e-8)
    assert op.initial.scale == pytest.approx(float(s @ y) / float(s @ metric @ s))
    torch.testing.assert_close(op.matvec(s), y)  # the secant condition holds with the rescaled B₀


def test_qntrm_with_scaled_b0_takes_quasi_newton_steps_where_the_paper_setting_cannot():
    """f = ½·c‖x − x*‖² with c = 50: B₀ = I never sees the curvature (sᵀy ≥ κ fails for these steps) and the
    steps stay gradient steps; with Powell's damping and a scaled B₀ the model learns c and steps to x*."""
    c, target = 50.0, torch.full((5,), 0.02)

    def fun_and_grad(x):
        return 0.5 * c * float((x - target) @ (x - target)), c * (x - target)

    metric = lambda x: lambda v: v  # noqa: E731  (Euclidean trust region)
    base = dict(max_iter=6, initial_radius=0.05, max_radius=1.0, damping=0.0, initial_hessian=1.0, min_curvature=1.0)
    paper = minimize_qntrm(fun_and_grad, torch.zeros(5), metric, QNTRMOptions(**base))
    scaled = minimize_qntrm(
        fun_and_grad, torch.zeros(5), metric, QNTRMOptions(**base, curvature_test="powell", scale_initial=True)
    )
    assert paper.n_bfgs_updates == 0
    assert scaled.n_bfgs_updates >= 1 and scaled.kind_counts()["QN"] >= 1
    assert scaled.fun < 1e-12 < paper.fun


def test_a_callback_stops_qntrm_and_sees_every_iteration():
    a = spd(4, seed=32)
    seen = []

    def stop_after_two(x, record):
        seen.append((x.clone(), record.k))
        return record.k == 1

    res = minimize_qntrm(
        quadratic(a, torch.ones(4)),
        torch.zeros(4),
        lambda x: lambda v: v,
        QNTRMOptions(max_iter=10),
        callback=stop_after_two,
    )
    assert res.status == "callback" and res.nit == 2 and [k for _, k in seen] == [0, 1]
    torch.testing.assert_close(seen[-1][0], res.x)


def test_powell_damping_takes_a_pair_of_negative_curvature_and_keeps_b_positive_definite():
    """Along a direction where f curves down (sᵀy < 0) no BFGS update exists; the damped pair
    y_θ = θy + (1 − θ)Bs has sᵀy_θ = 0.2·sᵀBs, so B shrinks along s and stays positive definite."""
    n = 5
    b0 = spd(n, cond=3.0, seed=33)
    s = torch.linspace(0.5, -0.5, n) + 0.1
    y = -0.7 * (b0 @ s)  # negative curvature along s
    assert not CompactBFGS(OperatorHessian(lambda v: b0 @ v), curvature_test="absolute").update(s, y, 1e-8)
    model = CompactBFGS(OperatorHessian(lambda v: b0 @ v), curvature_test="powell", cg_max_iter=100, cg_tol=1e-14)
    assert model.update(s, y, 1e-3)
    b = model.dense(n)
    assert float(s @ b @ s) == pytest.approx(0.2 * float(s @ b0 @ s), rel=1e-10)  # the damped secant
    assert torch.linalg.eigvalsh(0.5 * (b + b.T)).min() > 0
    # A pair of enough positive curvature enters undamped: the secant condition holds with y itself.
    y_good = 2.0 * (b0 @ s)
    fresh = CompactBFGS(OperatorHessian(lambda v: b0 @ v), curvature_test="powell")
    assert fresh.update(s, y_good, 1e-3)
    torch.testing.assert_close(fresh.matvec(s), y_good)
