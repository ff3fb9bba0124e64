"""Settings retired with the experiments that rejected them (``qntrpo.rl.config.RETIRED``): the runs, models
and specs that carry them still load, evaluate and report; what would train with them is refused in one
line that names the setting and its study."""

import re
from pathlib import Path

import pytest

from qntrpo import QNTRPO, ConfigError, QNTRPOConfig
from qntrpo.cli import main
from qntrpo.experiments.spec import load_spec
from qntrpo.io import load_checkpoint, save_checkpoint
from qntrpo.rl.config import RETIRED

EXPERIMENTS = Path(__file__).parents[1] / "experiments"


def test_no_retired_setting_is_an_option_any_more():
    assert not set(RETIRED) & set(QNTRPOConfig.field_names())
    with pytest.raises(ConfigError, match=re.escape("holdout_fraction=0.2 (retired: docs/results/fair-screen")):
        QNTRPO("CartPole-v1", holdout_fraction=0.2)
    QNTRPO("CartPole-v1", holdout_fraction=0.0, trust_region="norm").close()  # at their off values: as if unset


def test_a_run_trained_with_a_retired_setting_evaluates_and_reports_but_does_not_resume(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["--env", "CartPole-v1", "--algo", "qntrpo", "--batch-size", "128", "--n-envs", "2", "--out", str(out)]
    assert main(["train", *args, "--total-steps", "128", "--no-progress", "--checkpoint-every", "1"]) == 0
    # As the run would read had it been trained before the option was retired, with the option on.
    import json

    config = json.loads((out / "config.json").read_text())
    config["hyperparameters"]["entropy_drop_limit"] = 0.002
    (out / "config.json").write_text(json.dumps(config))
    for model in (out / "model.pt", out / "checkpoints" / "iter-000001.pt"):
        state = load_checkpoint(model)
        state["config"]["entropy_drop_limit"] = 0.002
        save_checkpoint(model, state)
    capsys.readouterr()
    assert main(["evaluate", str(out), "--episodes", "1"]) == 0
    assert main(["train", *args, "--total-steps", "256", "--no-progress", "--resume"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "entropy_drop_limit=0.002" in lines[0] and "entropy-bound-1m" in lines[0], lines
    loaded = QNTRPO.load(out)
    assert loaded.retired_settings == {"entropy_drop_limit": 0.002}
    loaded.evaluate(1)
    with pytest.raises(ConfigError, match="cannot train this model on: entropy_drop_limit"):
        loaded.learn(256)
    loaded.close()


def test_a_spec_of_a_retired_study_reports_but_does_not_sweep(tmp_path, capsys):
    spec = EXPERIMENTS / "entropy-bound-1m.yaml"
    assert any("entropy_drop_limit" in line for line in spec.read_text().splitlines() if not line.startswith("#"))
    assert load_spec(spec, to_run=False).cells  # its report reads it
    retired = re.escape("entropy_drop_limit=0.002 (retired: docs/results/entropy-bound-1m")
    with pytest.raises(ConfigError, match=retired):
        load_spec(spec)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "sweep")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1 and not (tmp_path / "sweep").exists()
