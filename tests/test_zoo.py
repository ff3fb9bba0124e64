"""qntrpo zoo: rl-baselines3-zoo's own train, enjoy and Optuna tuning with QNTRPO registered."""

import pandas as pd
import pytest
import yaml

from test_cli import qntrpo

pytest.importorskip("rl_zoo3")


class _ZooConfig(yaml.SafeLoader):
    """The zoo writes config.yml as a pickled OrderedDict; read it as the list of pairs it is."""


_ZooConfig.add_constructor(
    "tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
    lambda loader, node: dict(loader.construct_sequence(node, deep=True)[0]),
)


@pytest.mark.slow
def test_a_zoo_training_run_writes_the_zoos_log_folder_and_enjoy_replays_it(tmp_path):
    logs = tmp_path / "logs"
    res = qntrpo("zoo", "train", "--algo", "qntrpo", "--env", "CartPole-v1", "-n", 2048, "-f", logs, "--seed", 0,
                 "--eval-freq", -1)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    run = logs / "qntrpo" / "CartPole-v1_1"
    assert (run / "CartPole-v1.zip").exists() and (run / "0.monitor.csv").exists()
    config = yaml.load((run / "CartPole-v1" / "config.yml").read_text(), Loader=_ZooConfig)
    assert config["final_kl_limit"] == 0.01 and config["n_steps"] == 512  # qntrpo's hyperparams/qntrpo.yml
    assert "| train/" in res.stdout and "bfgs_updates" in res.stdout  # QNTRM's diagnostics in the zoo's log

    enjoy = qntrpo("zoo", "enjoy", "--algo", "qntrpo", "--env", "CartPole-v1", "-f", logs, "-n", 100, "--no-render")
    assert enjoy.returncode == 0, enjoy.stderr[-2000:]


@pytest.mark.slow
def test_a_two_trial_optuna_search_completes(tmp_path):
    logs = tmp_path / "logs"
    res = qntrpo("zoo", "train", "--algo", "qntrpo", "--env", "CartPole-v1", "-n", 512, "-f", logs, "--seed", 0,
                 "-optimize", "--n-trials", 2, "--n-jobs", 1, "--sampler", "random", "--pruner", "none",
                 "--n-evaluations", 1, "--eval-episodes", 2)  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    (report,) = (logs / "qntrpo").glob("report_CartPole-v1_2-trials-*.csv")
    trials = pd.read_csv(report)
    assert list(trials["state"]) == ["COMPLETE", "COMPLETE"]
    assert {"params_max_radius", "params_inner_iterations", "params_final_kl_limit"} <= set(trials.columns)


def test_an_unknown_zoo_script_is_refused_in_one_line():
    res = qntrpo("zoo", "plot")
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0 and "train or enjoy" in res.stderr
