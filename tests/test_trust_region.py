"""The trust-region loop's seams: a model and a subproblem are objects, so a new one is one class.

Each test plugs a class of its own into :func:`qntrpo.optim.minimize_trust_region` and checks what the
loop must do with it: start and move the model with the metric, offer it every pair, ask the subproblem at
every iterate and tell it when the iterate moved; and that QNTRM is exactly that loop with the BFGS model
and the dogleg.
"""

import math
from dataclasses import dataclass, field

import pytest
import torch

from qntrpo.optim import (
    CompactBFGS,
    DoglegSubproblem,
    QNTRMOptions,
    ScaledIdentity,
    SteihaugCG,
    StructuredModel,
    TrustRegionOptions,
    minimize_qntrm,
    minimize_trust_region,
)

pytestmark = pytest.mark.usefixtures("float64")


def spd(n, seed=0):
    gen = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(n, n, generator=gen))
    return q @ torch.diag(torch.logspace(0, 1, n)) @ q.T


def rosenbrock(x):
    a, b = x[:-1], x[1:]
    f = float((100.0 * (b - a * a) ** 2 + (1.0 - a) ** 2).sum())
    g = torch.zeros_like(x)
    g[:-1] = -400.0 * a * (b - a * a) - 2.0 * (1.0 - a)
    g[1:] += 200.0 * (b - a * a)
    return f, g


def rosenbrock_hessian(x):
    n = x.numel()
    h = torch.zeros(n, n)
    a, b = x[:-1], x[1:]
    idx = torch.arange(n - 1)
    h[idx, idx] += 1200.0 * a * a - 400.0 * b + 2.0
    h[idx + 1, idx + 1] += 200.0
    h[idx, idx + 1] = h[idx + 1, idx] = -400.0 * a
    return h


@dataclass
class ExactHessian:
    """A model of the test's own: B_k the true Hessian at the iterate, refreshed on every move (pairs are
    offered and ignored), its solves dense."""

    hessian_at: object
    x: torch.Tensor
    cg_iterations: int = 0
    started: int = 0
    moves: int = 0
    offered: int = 0

    def start(self, metric):
        self.started += 1
        self.b = self.hessian_at(self.x)

    def moved(self, metric):
        self.moves += 1

    def at(self, x):
        self.x = x
        self.b = self.hessian_at(x)

    def matvec(self, v):
        return self.b @ v

    def solve(self, v):
        return torch.linalg.solve(self.b, v)

    def update(self, s, y):
        self.offered += 1
        return False


@dataclass
class CauchyPoint:
    """A subproblem of the test's own: the model's minimiser along −g, cut to the metric's boundary."""

    asked: int = 0
    moves: int = 0
    kinds: list = field(default_factory=list)

    def step(self, grad, model, metric, bound):
        self.asked += 1
        gbg = float(grad @ model.matvec(grad))
        gmg = float(grad @ metric(grad))
        t = float(grad @ grad) / gbg if gbg > 0 else math.inf
        t = min(t, math.sqrt(bound / gmg))
        s = -t * grad
        norm = t * t * gmg
        predicted = float(grad @ s) + 0.5 * float(s @ model.matvec(s))
        return _Step(s, "CAUCHY", norm, abs(norm - bound) <= 1e-9 * bound, predicted, 0)

    def moved(self):
        self.moves += 1


@dataclass(frozen=True)
class _Step:
    step: torch.Tensor
    kind: str
    metric_norm_sq: float
    on_boundary: bool
    predicted_change: float
    cg_iterations: int


def test_qntrm_is_the_loop_with_the_bfgs_model_and_the_dogleg():
    """The same iterates, records and counts, bit for bit, whether QNTRM builds its parts or is given them."""
    x0 = torch.tensor([-1.2, 1.0, -0.5, 0.8])
    opts = QNTRMOptions(max_iter=25, initial_hessian=1.0, damping=0.0, initial_radius=0.1, max_radius=2.0)
    via_qntrm = minimize_qntrm(rosenbrock, x0, lambda x: lambda v: v, opts)
    model = opts.model()
    via_loop = minimize_trust_region(rosenbrock, x0, lambda x: lambda v: v, model, opts.subproblem(), opts)
    assert torch.equal(via_qntrm.x, via_loop.x)
    assert via_qntrm.history == via_loop.history
    assert (via_qntrm.n_metric_products, via_qntrm.n_cg_iterations) == (
        via_loop.n_metric_products,
        via_loop.n_cg_iterations,
    )
    assert via_loop.model is model and model.num_pairs == via_loop.n_bfgs_updates > 0


def test_a_bfgs_model_without_b0_takes_the_damped_metric_at_the_start():
    """B₀ = F(x₀) + λI: before any pair, the first dogleg step is the natural-gradient step, and the metric
    products of B₀ count with the loop's."""
    n = 5
    f_dense, a = spd(n, seed=1), spd(n, seed=2)
    b = torch.linspace(-1.0, 1.0, n)

    def fun(x):
        return float(0.5 * x @ a @ x + b @ x), a @ x + b

    opts = QNTRMOptions(max_iter=1, damping=0.1, initial_radius=1e-3, max_radius=1e-3, cg_max_iter=50)
    res = minimize_qntrm(fun, torch.zeros(n), lambda x: lambda v: f_dense @ v, opts)
    damped = f_dense + 0.1 * torch.eye(n)
    natural = -torch.linalg.solve(damped, b)
    step = res.x  # accepted from zero
    assert res.history[0].accepted
    torch.testing.assert_close(step / step.norm(), natural / natural.norm(), rtol=0, atol=1e-8)
    assert res.model.initial_products > 0 and res.n_metric_products >= res.model.initial_products


def test_a_model_of_ones_own_plugs_in_and_the_loop_starts_moves_and_offers_it_every_pair():
    """An exact-Hessian model with the dogleg is a trust-region Newton method: on Rosenbrock it reaches the
    minimum in far fewer iterations than steepest descent could, the loop starts it once, moves it on every
    accepted step and offers it the pair of every iteration."""
    x0 = torch.tensor([-1.2, 1.0])
    model = ExactHessian(rosenbrock_hessian, x0.clone())
    opts = TrustRegionOptions(max_iter=60, damping=0.0, initial_radius=0.5, max_radius=10.0, gtol=1e-9)

    def metric_at(x):
        model.at(x)  # the test's model follows the iterate the loop evaluates its metric at
        return lambda v: v

    res = minimize_trust_region(rosenbrock, x0, metric_at, model, DoglegSubproblem(cg_max_iter=50), opts)
    assert res.status == "gtol", res.status
    torch.testing.assert_close(res.x, torch.ones(2), rtol=0, atol=1e-6)
    assert res.nit < 40
    assert model.started == 1 and model.moves == res.n_accepted and model.offered == res.nit
    assert res.n_bfgs_updates == 0  # the model declined every pair, and the record says so


def test_a_subproblem_of_ones_own_plugs_in_and_is_told_when_the_iterate_moves():
    """A Cauchy-point subproblem: the loop asks it once an iteration, tells it of every accepted step,
    records its own branch name, keeps every step inside the region, and descends."""
    n = 6
    a, b = spd(n, seed=3), torch.linspace(-1.0, 1.0, n)

    def fun(x):
        return float(0.5 * x @ a @ x + b @ x), a @ x + b

    sub = CauchyPoint()
    opts = QNTRMOptions(max_iter=30, initial_hessian=1.0, damping=0.0, initial_radius=0.1, max_radius=1.0)
    res = minimize_trust_region(fun, torch.zeros(n), lambda x: lambda v: v, opts.model(), sub, opts)
    assert sub.asked == res.nit and sub.moves == res.n_accepted > 0
    assert res.kind_counts() == {"CAUCHY": res.nit}
    assert all(r.step_metric_norm_sq <= opts.bound(r.radius) * (1 + 1e-9) for r in res.history)
    assert res.fun < fun(torch.zeros(n))[0]


MODELS = {
    "bfgs": lambda: CompactBFGS(ScaledIdentity(1.0), curvature_test="powell"),
    "structured": lambda: StructuredModel(scale=1.0),
}
SUBPROBLEMS = {"dogleg": DoglegSubproblem, "steihaug": SteihaugCG}


@pytest.mark.parametrize("subproblem", SUBPROBLEMS)
@pytest.mark.parametrize("model", MODELS)
def test_every_model_with_every_subproblem_minimises_a_convex_quadratic_and_rosenbrock(model, subproblem):
    """Each model of the library with each subproblem, in the one loop: on a convex quadratic the iterates
    reach the minimiser; from Rosenbrock's usual start, where the SR1 model turns indefinite and the dogleg
    takes the boundary point along −M⁻¹g, every accepted step descends and the loop ends far below where it
    began."""
    n = 6
    h, m = spd(n, 8), spd(n, 9)
    b = torch.linspace(-1.0, 1.0, n)
    x_star = torch.linalg.solve(h, b)

    def quadratic(x):
        return float(0.5 * x @ h @ x - b @ x), h @ x - b

    opts = TrustRegionOptions(max_iter=60, damping=0.0, initial_radius=0.1, max_radius=10.0, gtol=1e-10)
    res = minimize_trust_region(
        quadratic, torch.zeros(n), lambda x: lambda v: m @ v, MODELS[model](), SUBPROBLEMS[subproblem](), opts
    )
    assert float(torch.linalg.vector_norm(res.x - x_star)) < 1e-4 * float(torch.linalg.vector_norm(x_star))
    steps = [r for r in res.history if r.accepted]
    assert all(r.actual_change < 0 for r in steps)

    x0 = torch.tensor([-1.2, 1.0, -1.2, 1.0])
    opts = TrustRegionOptions(max_iter=200, damping=0.0, initial_radius=0.5, max_radius=2.0)
    res = minimize_trust_region(rosenbrock, x0, lambda x: lambda v: v, MODELS[model](), SUBPROBLEMS[subproblem](), opts)
    assert all(r.actual_change < 0 for r in res.history if r.accepted)
    assert res.fun < 1e-2 * rosenbrock(x0)[0]
