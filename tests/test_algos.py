"""The algorithm registry (``qntrpo.algos.REGISTRY``): every algorithm is one module and one entry, and the
command line, specs, progress files and plots take each entry as it is. NPG is the proof that the seam
holds: nothing outside ``qntrpo/algos/npg.py`` and its registry line names it."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from qntrpo.algos import ALGORITHMS, REGISTRY
from qntrpo.cli import build_parser, main
from qntrpo.engine.progress import column_names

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
