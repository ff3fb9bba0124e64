"""The value fit in float64 and float32, side by side in one run, on real batches.

    python -m bench.critic [--envs Hopper-v5,Walker2d-v5] [--repeats 5]

Per env, a TRPO agent with the paper's engine (``preset="paper"``: batch 15000, L-BFGS fit) trains a few
iterations so that its value network and batch are those of a run, not of a fresh start. Then, on its
next batch, the paper's fit (25 L-BFGS iterations on 15000 samples) and the defaults' (20 Adam epochs of
minibatches of 128 on 2048 samples, with PyTorch's fused Adam kernel, with the per-tensor one SB3 uses,
and as one compiled step, :class:`CompiledAdamFit`, timed after its compilation) run from the same
weights in both precisions, alternating,
``--repeats`` times each: the seconds per fit, their ratio, and the mean squared error each fit reaches
(on the same targets), so that a faster fit that fits worse shows as such.

Writes ``bench/results/critic.{json,md}``.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import torch

from qntrpo import TRPO
from qntrpo.engine.advantages import gae
from qntrpo.engine.agent import machine as cpu_machine
from qntrpo.engine.critic import AdamFit, LBFGSFit, ValueFit, _mse
from qntrpo.policy.behaviour import BehaviourPolicy
from qntrpo.policy.policies import DTYPE

RESULTS = Path(__file__).parent / "results"
WARMUP_ITERATIONS = 3


def batch_of(env_id: str) -> tuple[torch.nn.Module, torch.Tensor, torch.Tensor]:
    """A trained-for-a-while value network (float64) and a fresh batch's observations and value targets."""
    agent = TRPO(env_id, seed=0, preset="paper", fisher_fraction=0.2, n_workers=2)
    for _ in range(WARMUP_ITERATIONS):
        agent.train_iteration()
    cfg = agent.config
    batch = agent._ensure_sampler().collect(
        BehaviourPolicy.from_module(agent.policy), agent.normalizer, cfg.batch_size // cfg.n_envs
    )
    _, targets = gae(batch, batch.rewards, agent.value, cfg.gamma, cfg.gae_lambda)
    obs = torch.as_tensor(batch.flat(batch.obs), dtype=DTYPE)
    value = copy.deepcopy(agent.value)
    agent.close()
    return value, obs, torch.as_tensor(batch.flat(targets), dtype=DTYPE)


class CompiledAdamFit:
    """The defaults' Adam fit (:class:`~qntrpo.engine.critic.AdamFit`: the same epochs, minibatches, shuffling and
    update) with its step as one function, ``torch.compile``d: the loss's gradient by ``torch.func`` and
    PyTorch's Adam update (ε = 1e-5) on the parameters as plain tensors, so that the per-minibatch dispatch
    of the module, autograd and the optimiser is compiled away. Its first fit includes the compilation."""

    def __init__(self, value: torch.nn.Module, lr: float, epochs: int, minibatch: int, seed: int):
        from torch.func import functional_call, grad

        self.value, self.lr, self.epochs, self.minibatch = value, lr, epochs, minibatch
        self.generator = torch.Generator().manual_seed(seed)
        self.names = [name for name, _ in value.named_parameters()]
        self.params = [p.detach().clone() for p in value.parameters()]
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]
        self.t = 0

        def loss(params: list[torch.Tensor], x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
            return (functional_call(value, dict(zip(self.names, params)), (x,)) - y).pow(2).mean()

        gradient = grad(loss)

        def step(params, m, v, c1, c2, x, y):  # c1, c2: Adam's bias corrections 1 − β^t, as tensors
            grads = gradient(params, x, y)
            out_p, out_m, out_v = [], [], []
            for p_, m_, v_, g_ in zip(params, m, v, grads):
                m_ = 0.9 * m_ + 0.1 * g_
                v_ = 0.999 * v_ + 0.001 * g_ * g_
                out_p.append(p_ - (self.lr / c1) * m_ / ((v_.sqrt() / c2.sqrt()) + 1e-5))
                out_m.append(m_)
                out_v.append(v_)
            return out_p, out_m, out_v

        self.step = torch.compile(step, dynamic=False, fullgraph=True)

    def fit(self, obs: torch.Tensor, targets: torch.Tensor) -> ValueFit:
        before = _mse(self.value, obs, targets)
        n = obs.shape[0]
        for _ in range(self.epochs):
            order = torch.randperm(n, generator=self.generator)
            for start in range(0, n - self.minibatch + 1, self.minibatch):  # whole minibatches: one shape
                rows = order[start : start + self.minibatch]
                self.t += 1
                c1 = torch.tensor(1 - 0.9**self.t, dtype=obs.dtype)
                c2 = torch.tensor(1 - 0.999**self.t, dtype=obs.dtype)
                self.params, self.m, self.v = self.step(self.params, self.m, self.v, c1, c2, obs[rows], targets[rows])
        with torch.no_grad():
            for p, q in zip(self.value.parameters(), self.params):
                p.copy_(q)
        return ValueFit(before, _mse(self.value, obs, targets))


def measure(env_id: str, repeats: int) -> dict[str, dict[str, float]]:
    value, obs, targets = batch_of(env_id)
    fits = {
        "lbfgs": (lambda v: LBFGSFit(v, iterations=25, l2=1e-3), obs, targets),
        "adam": (lambda v: AdamFit(v, lr=1e-3, epochs=20, minibatch=128, seed=0), obs[:2048], targets[:2048]),
        "adam-sb3": (
            lambda v: AdamFit(v, lr=1e-3, epochs=20, minibatch=128, seed=0, fused=False),
            obs[:2048],
            targets[:2048],
        ),
        "adam-compiled": (
            lambda v: CompiledAdamFit(v, lr=1e-3, epochs=20, minibatch=128, seed=0),
            obs[:2048],
            targets[:2048],
        ),
    }
    seconds = {name: {"float64": 0.0, "float32": 0.0} for name in fits}
    loss: dict[str, dict[str, float]] = {name: {} for name in fits}
    for _ in range(repeats):  # every fit and precision once per round, so that the machine's drift is shared
        for name, (make, x, y) in fits.items():
            for precision in ("float64", "float32"):
                net = copy.deepcopy(value).to(getattr(torch, precision))
                fit = make(net)
                if isinstance(fit, CompiledAdamFit):  # compiled once per process and precision, untimed
                    fit.fit(x, y)
                    fit = make(copy.deepcopy(value).to(getattr(torch, precision)))
                started = time.perf_counter()
                result = fit.fit(x, y)
                seconds[name][precision] += time.perf_counter() - started
                loss[name][precision] = result.loss_after
    out: dict[str, dict[str, float]] = {}
    for name, (_, x, _) in fits.items():
        out[name] = {
            "samples": int(x.shape[0]),
            "float64_s": seconds[name]["float64"] / repeats,
            "float32_s": seconds[name]["float32"] / repeats,
            "float64_loss": loss[name]["float64"],
            "float32_loss": loss[name]["float32"],
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.critic", description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="Hopper-v5,Walker2d-v5")
    parser.add_argument("--repeats", type=int, default=5, help="timed fits per precision, alternating")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # as in a run: the sampling workers have the other core
    results = {env: measure(env, args.repeats) for env in args.envs.split(",")}
    machine = f"{cpu_machine()}, torch {torch.__version__}"
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "critic.json").write_text(json.dumps({"machine": machine, "results": results}, indent=2))
    lines = [
        "# The value fit in float64 and float32",
        "",
        f"`python -m bench.critic --envs {args.envs} --repeats {args.repeats}` on {machine}, one thread: the "
        f"value network and a batch of a TRPO run with the paper preset after {WARMUP_ITERATIONS} iterations; "
        "each fit from the same weights in both precisions, alternating. Loss: the mean squared error "
        "the fit reaches on the same targets.",
        "",
        "| env | fit | samples | float64 (s) | float32 (s) | float32 / float64 | loss float64 | loss float32 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for env, by_fit in results.items():
        for name, r in by_fit.items():
            described = {
                "lbfgs": "L-BFGS, 25 iterations (paper)",
                "adam": "Adam, 20 epochs of 128 (defaults, fused kernel)",
                "adam-sb3": "Adam, 20 epochs of 128 (SB3's kernel)",
                "adam-compiled": "Adam, 20 epochs of 128 (one compiled step: torch.compile, torch.func)",
            }[name]
            lines.append(
                f"| {env} | {described} | {r['samples']} | {r['float64_s']:.3f} | {r['float32_s']:.3f} "
                f"| {r['float32_s'] / r['float64_s']:.2f} | {r['float64_loss']:.4g} | {r['float32_loss']:.4g} |"
            )
    (RESULTS / "critic.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
