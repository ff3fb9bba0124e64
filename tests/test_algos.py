"""The algorithm registry (``qntrpo.algos.REGISTRY``): every algorithm is one module and one entry, and the
command line, specs, progress files and plots take each entry as it is. NPG is the proof that the seam
holds: nothing outside ``qntrpo/algos/npg.py`` and its registry line names it; and an algorithm this file
defines is one ``qntrpo.algos.register`` call."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from qntrpo.algos import ALGORITHMS, REGISTRY, Algorithm, PolicyOptimizer, register
from qntrpo.cli import build_parser, main
from qntrpo.engine.progress import Column, column_names
from qntrpo.engine.steps import PolicyStep
from qntrpo.settings.config import CommonConfig

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")
SRC = Path(__file__).parents[1] / "src" / "qntrpo"


@pytest.mark.parametrize("name", list(REGISTRY))
def test_an_algorithms_columns_are_its_steps_diagnostics(name):
    algorithm = REGISTRY[name]
    details = algorithm.optimizer.details_class
    assert [c.name for c in algorithm.columns] == [f.name for f in dataclasses.fields(details)]
    assert algorithm.config is algorithm.optimizer.config_class and algorithm.config().algo == name
    assert dataclasses.asdict(details.skipped()).keys() == {c.name for c in algorithm.columns}


@pytest.mark.parametrize("name", list(REGISTRY))
def test_every_algorithm_trains_through_the_command_line_and_writes_its_columns(tmp_path, capsys, name):
    out = tmp_path / name
    args = ["train", "--env", "CartPole-v1", "--algo", name, "--total-steps", "256", "--batch-size", "128"]
    assert main([*args, "--n-envs", "2", "--out", str(out), "--no-progress"]) == 0
    assert list(pd.read_csv(out / "progress.csv").columns) == column_names(ALGORITHMS[name].details_class)
    assert main(["evaluate", str(out), "--episodes", "1"]) == 0
    assert main(["plot", str(out), "--out", str(tmp_path / f"{name}.png")]) == 0
    train = next(a for a in build_parser()._subparsers._group_actions[0].choices.values() if a.prog.endswith("train"))
    assert f"--algo {name}" in " ".join(train.format_help().split())  # a group of its own, or its shared flags


def test_npg_sweeps_from_a_spec_and_is_named_nowhere_but_its_module_and_registry_line(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        "envs: [CartPole-v1]\nalgos: {npg: {}, npg-big: {algo: npg, max_kl: 0.05}}\nseeds: [0]\n"
        "total_steps: 256\nbatch_size: 128\nn_envs: 2\neval_episodes: 1\n"
    )
    res = subprocess.run(
        [QNTRPO_BIN, "sweep", str(spec), "--out", str(tmp_path / "sweep"), "--report", str(tmp_path / "report")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert "npg-big" in (tmp_path / "report" / "report.md").read_text()
    naming = sorted(
        p.relative_to(SRC).as_posix()
        for p in SRC.rglob("*.py")
        if "npg" in p.read_text().lower() and p.name not in ("npg.py", "__init__.py")
    )
    assert naming == [], naming
    assert "npg" in (SRC / "algos" / "__init__.py").read_text()


@dataclasses.dataclass(frozen=True)
class GradientConfig(CommonConfig):
    """A toy algorithm of this test's own: the surrogate's gradient step, scaled to a fixed length."""

    step_length: float = dataclasses.field(default=0.05, metadata={"help": "‖Δθ‖ of the step", "positive": True})

    @property
    def algo(self) -> str:
        return "gradient"


@dataclasses.dataclass(frozen=True)
class GradientDetails:
    gradient_norm: float

    @classmethod
    def skipped(cls):
        return cls(0.0)


class Gradient(PolicyOptimizer):
    algo = "gradient"
    config_class = GradientConfig
    details_class = GradientDetails

    def policy_step(self, problem):
        f0, grad = problem.loss_and_grad(problem.theta_old)
        norm = float(grad.norm())
        theta = problem.theta_old - self.config.step_length * grad / norm
        f = problem.loss(theta)
        return PolicyStep(theta, -f0, -f, problem.kl(theta), True, "", 0, GradientDetails(norm))


@pytest.fixture
def gradient_algorithm():
    from qntrpo.algos import CONFIGS

    register(Algorithm("gradient", "Gradient", Gradient, (Column("gradient_norm", "‖∇L‖ at θ_old"),), "tab:gray"))
    yield
    for table in (REGISTRY, CONFIGS, ALGORITHMS):
        table.pop("gradient")


def test_an_algorithm_defined_here_is_one_registry_call_and_trains_saves_and_loads_everywhere(
    tmp_path, gradient_algorithm
):
    out = tmp_path / "run"
    args = ["train", "--env", "CartPole-v1", "--algo", "gradient", "--total-steps", "256", "--batch-size", "128"]
    assert main([*args, "--n-envs", "2", "--step-length", "0.02", "--out", str(out), "--no-progress"]) == 0
    progress = pd.read_csv(out / "progress.csv")
    assert list(progress.columns) == column_names(GradientDetails) and (progress["gradient_norm"] > 0).all()
    agent = PolicyOptimizer.load(out)  # the checkpoint goes to its class through the engine's table
    assert type(agent) is Gradient and agent.config.step_length == 0.02
    agent.close()
    assert main(["evaluate", str(out), "--episodes", "1"]) == 0
    with pytest.raises(ValueError, match="registered already"):
        register(REGISTRY["gradient"])
