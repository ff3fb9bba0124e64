"""Settings retired with the experiments that rejected them (``qntrpo.settings.retired.RETIRED``): the runs, models
and specs that carry them still load, evaluate and report; what would train with them is refused in one
line that names the setting and its study."""

import dataclasses
import re
from pathlib import Path

import pytest

from qntrpo import QNTRPO, ConfigError, QNTRPOConfig
from qntrpo.cli import main
from qntrpo.io import load_checkpoint, save_checkpoint
from qntrpo.settings.retired import RETIRED
from qntrpo.sweeps.spec import load_spec

EXPERIMENTS = Path(__file__).parents[1] / "experiments"


def test_no_retired_setting_is_an_option_any_more():
    gone = {key for key, retired in RETIRED.items() if not retired.values}
    assert not gone & set(QNTRPOConfig.field_names())
    # A setting that stays with some of its values retired: those are no choice any more.
    fields = {f.name: f for f in dataclasses.fields(QNTRPOConfig)}
    for key, retired in RETIRED.items():
        if retired.values:
            assert key in fields and not set(retired.values) & set(fields[key].metadata["choices"])
    with pytest.raises(ConfigError, match=r"curvature_test='cosine' \(retired: docs/results/fair-screen.* 2d34c5c"):
        QNTRPO("CartPole-v1", curvature_test="cosine")
    with pytest.raises(ConfigError, match=r"initial_hessian='fisher' \(retired: docs/results/bfgs-1m"):
        QNTRPO("CartPole-v1", initial_hessian="fisher")
    # At their off values: as if unset (and the kept values of curvature_test train as before).
    off = {"entropy_coef": 0.0, "value_precision": "float64", "cg_tol": 1e-10, "initial_hessian": "identity"}
    QNTRPO("CartPole-v1", **off, bfgs_cg_iterations=50, curvature_test="absolute").close()
    with pytest.raises(ConfigError, match=re.escape("holdout_fraction=0.2 (retired: docs/results/fair-screen")):
        QNTRPO("CartPole-v1", holdout_fraction=0.2)
    QNTRPO("CartPole-v1", holdout_fraction=0.0, trust_region="norm").close()  # at their off values: as if unset
    with pytest.raises(ConfigError, match=r"ratio_quantile=0\.99 \(retired: .*step-confirm-1m.* commit 6f196ce"):
        QNTRPO("CartPole-v1", ratio_quantile=0.99)
    QNTRPO("CartPole-v1", ratio_quantile=1.0, state_kl_limit=None, carry_radius=False).close()


@pytest.mark.parametrize(
    "retired",
    [
        {"entropy_drop_limit": 0.002},
        # the per-state guard was this run's only guard: without it, guard_stop would have none to stop at
        {"state_kl_limit": 0.2, "ratio_limit": None, "inner_kl_limit": None},
        {"quadratic_model": "structured", "ratio_limit": None},  # the curvature screen's structured line
        {"entropy_coef": 0.01},
        {"value_precision": "float32"},
        {"cg_tol": 0.03},
        {"initial_hessian": "fisher"},
        {"curvature_test": "cosine", "scale_initial_hessian": True},  # a retired value of a setting that stays
    ],
    ids=[
        "entropy-bound",
        "per-state-guard",
        "structured-model",
        "entropy-bonus",
        "float32-critic",
        "cg-tol",
        "fisher-b0",
        "cosine-test",
    ],
)
def test_a_run_trained_with_a_retired_setting_evaluates_and_reports_but_does_not_resume(tmp_path, capsys, retired):
    out = tmp_path / "run"
    args = ["--env", "CartPole-v1", "--algo", "qntrpo", "--batch-size", "128", "--n-envs", "2", "--out", str(out)]
    assert main(["train", *args, "--total-steps", "128", "--no-progress", "--checkpoint-every", "1"]) == 0
    # As the run would read had it been trained before the option was retired, with the option on.
    import json

    config = json.loads((out / "config.json").read_text())
    config["hyperparameters"].update(retired)
    (out / "config.json").write_text(json.dumps(config))
    for model in (out / "model.pt", out / "checkpoints" / "iter-000001.pt"):
        state = load_checkpoint(model)
        state["config"].update(retired)
        save_checkpoint(model, state)
    capsys.readouterr()
    assert main(["evaluate", str(out), "--episodes", "1"]) == 0
    assert main(["train", *args, "--total-steps", "256", "--no-progress", "--resume"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    (key,) = [key for key in retired if key in RETIRED]
    setting, study = f"{key}={retired[key]!r}", RETIRED[key].study.split()[0]
    assert len(lines) == 1 and setting in lines[0] and study in lines[0], lines
    # The run is kept: the refusal says what still works, and sends nobody to overwrite a finished study's run.
    assert "no longer has" in lines[0] and "overwrite" not in lines[0], lines
    loaded = QNTRPO.load(out)
    assert loaded.retired_settings == {key: retired[key]}
    loaded.evaluate(1)
    with pytest.raises(ConfigError, match=f"cannot train this model on: {key}"):
        loaded.learn(256)
    loaded.close()


@pytest.mark.parametrize(
    "text, setting, study",
    [
        ((EXPERIMENTS / "entropy-bound-1m.yaml").read_text(), "entropy_drop_limit=0.002", "entropy-bound-1m"),
        # a line whose only guard was the per-state one: read without it, its guard_stop has none to stop at
        (
            "envs: [CartPole-v1]\nalgos: {statekl: {algo: qntrpo, state_kl_limit: 0.2, ratio_limit: null, "
            "inner_kl_limit: null}}\nseeds: 1\ntotal_steps: 256\n",
            "state_kl_limit=0.2",
            "step-screen",
        ),
        ((EXPERIMENTS / "ablation-entropy-1m.yaml").read_text(), "entropy_coef=0.01", "ablation-entropy-1m"),
        ((EXPERIMENTS / "value-precision-1m.yaml").read_text(), "value_precision='float32'", "value-precision-1m"),
        ((EXPERIMENTS / "cg-tol-1m.yaml").read_text(), "cg_tol=0.03", "cg-tol-1m"),
        ((EXPERIMENTS / "bfgs-1m.yaml").read_text(), "initial_hessian='fisher'", "bfgs-1m"),
        ((EXPERIMENTS / "fair-screen.yaml").read_text(), "curvature_test='cosine'", "fair-screen"),
        # a retired value of a setting that stays, in a grid beside a kept one
        (
            "envs: [CartPole-v1]\nalgos: {q: {algo: qntrpo, grid: {curvature_test: [powell, model]}}}\nseeds: 1\n"
            "total_steps: 256\n",
            "curvature_test='model'",
            "fair-screen",
        ),
    ],
    ids=[
        "entropy-bound-1m",
        "per-state-guard",
        "ablation-entropy-1m",
        "value-precision-1m",
        "cg-tol-1m",
        "bfgs-1m",
        "fair-screen",
        "model-test-grid",
    ],
)
def test_a_spec_of_a_retired_study_reports_but_does_not_sweep(tmp_path, capsys, text, setting, study):
    spec = tmp_path / "spec.yaml"
    spec.write_text(text)
    key = setting.split("=")[0]
    assert any(key in line for line in text.splitlines() if not line.startswith("#"))
    assert load_spec(spec, to_run=False).cells  # its report reads it
    retired = re.escape(f"{setting} (retired: docs/results/{study}")
    with pytest.raises(ConfigError, match=retired):
        load_spec(spec)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "sweep")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1 and not (tmp_path / "sweep").exists()
