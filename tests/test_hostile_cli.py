"""Bad values on the command line and crafted files beside it (issue 41): an export into a symbolic link, a
file where TensorBoard's directory would go, a run's config.json of the wrong types, a zoo YAML made to run
code, a figure named in a format it would not be written in, a seed in scientific notation, and sampling
workers by the thousand. Each is refused in one line with exit status 2, before any work, and nothing is
written, executed or left behind."""

import json
import shutil

import pytest

from hostile import TINY, refused, snapshot
from qntrpo.algos.trpo import TRPOConfig
from qntrpo.cli import main
from qntrpo.errors import ConfigError

CODE = '!!python/object/apply:os.system ["touch PWNED"]'  # PyYAML's unsafe loader runs it as it reads


@pytest.fixture
def train(cli):
    def run(out, *extra, steps=512, seed=0):
        return cli("train", *TINY, "--total-steps", steps, "--seed", seed, "--out", out, *extra)

    return run


@pytest.fixture(scope="module")
def made_run(tmp_path_factory):
    """A finished tiny run, made once; tests that change it work on a copy."""
    run = tmp_path_factory.mktemp("made") / "run"
    assert main(["train", *TINY, "--total-steps", "512", "--out", str(run)]) == 0
    return run


def test_an_export_into_a_symbolic_link_is_refused_and_leaves_the_link(tmp_path, cli, made_run):
    target = tmp_path / "shared"
    target.mkdir()
    link = tmp_path / "model"
    link.symlink_to(target)
    before = snapshot(tmp_path)
    refused(cli("export", made_run, "--out", link, "--no-video", "--episodes", 1), "--out", "symbolic link", "shared")
    assert snapshot(tmp_path) == before  # the link, its empty target, and no staging folder beside them
    # The directory it points to, given itself, takes the export.
    res = cli("export", made_run, "--out", target, "--no-video", "--episodes", 1)
    assert res.returncode == 0, res.stderr
    assert (target / "model.pt").is_file() and link.is_symlink()


def test_a_file_where_the_tensorboard_env_directory_would_go_is_refused_before_the_run_is_made(tmp_path, train):
    pytest.importorskip("tensorboard")
    board = tmp_path / "tb"
    board.mkdir()
    (board / "CartPole-v1").write_text("my notes")
    before = snapshot(tmp_path)
    refused(train(tmp_path / "run", "--tensorboard", board), "--tensorboard", "CartPole-v1 is a file", "trpo/seed-0")
    assert snapshot(tmp_path) == before  # no run directory, half-made or otherwise
    # A file in place of the label's directory, deeper down, is refused as well.
    (board / "CartPole-v1").unlink()
    (board / "CartPole-v1").mkdir()
    (board / "CartPole-v1" / "trpo").write_text("mine")
    refused(train(tmp_path / "run", "--tensorboard", board), "CartPole-v1/trpo is a file")
    assert not (tmp_path / "run").exists()


def test_a_run_config_of_the_wrong_types_is_refused_by_plot_and_report_naming_the_file_and_key(tmp_path, cli, made_run):
    sweep = tmp_path / "sweep"
    run = sweep / "CartPole-v1" / "trpo" / "seed-0"
    shutil.copytree(made_run, run)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "algo": 1, "env_id": []}))
    before = snapshot(tmp_path)
    refused(cli("plot", run, "--out", tmp_path / "curves.png"), str(run / "config.json"), "algo 1")
    refused(cli("report", sweep, "--out", tmp_path / "report"), str(run / "config.json"), "algo 1")
    assert snapshot(tmp_path) == before  # no figure, no report, no eval.json in the run
    (run / "config.json").write_text(json.dumps({**config, "env_id": []}))
    refused(cli("plot", run, "--out", tmp_path / "curves.png"), "config.json has env_id []")
    (run / "config.json").write_text(json.dumps({**config, "hyperparameters": {"batch_size": [256]}}))
    refused(cli("report", sweep, "--out", tmp_path / "report"), "hyperparameters.batch_size [256]")
    edited = {"sweep/CartPole-v1/trpo/seed-0/config.json": (run / "config.json").read_bytes()}
    assert snapshot(tmp_path) == {**before, **edited}  # nothing written but the config.json edited here


def test_a_zoo_yaml_with_a_python_tag_is_refused_and_nothing_in_it_runs(tmp_path, cli, monkeypatch):
    pytest.importorskip("rl_zoo3")
    monkeypatch.chdir(tmp_path)  # where the tag's command would write PWNED
    conf = tmp_path / "hyperparams.yml"
    conf.write_text(f"CartPole-v1:\n  policy: MlpPolicy\n  n_timesteps: {CODE}\n")
    logs = tmp_path / "logs"
    res = cli("zoo", "train", "--algo", "qntrpo", "--env", "CartPole-v1", "--conf-file", conf, "-f", logs)
    refused(res, "hyperparams.yml, line 3", "!!python/object/apply:os.system", "reads YAML as data")
    assert not (tmp_path / "PWNED").exists() and not logs.exists()
    # A log folder from elsewhere: enjoy reads its config.yml with PyYAML's unsafe loader.
    run = tmp_path / "downloaded" / "qntrpo" / "CartPole-v1_1"
    (run / "CartPole-v1").mkdir(parents=True)
    (run / "CartPole-v1.zip").write_bytes(b"a model")
    (run / "CartPole-v1" / "config.yml").write_text(f"{CODE}\n")
    res = cli("zoo", "enjoy", "--algo", "qntrpo", "--env", "CartPole-v1", "-f", tmp_path / "downloaded", "--no-render")
    refused(res, "CartPole-v1/config.yml, line 1", "!!python/object/apply:os.system")
    assert not (tmp_path / "PWNED").exists()


def test_a_plot_in_a_format_matplotlib_does_not_write_is_refused_and_a_known_one_is_written_as_it(
    tmp_path, cli, made_run
):
    before = snapshot(tmp_path)
    refused(cli("plot", made_run, "--out", tmp_path / "x.xyz"), "--out", "x.xyz", ".xyz", ".png", ".pdf", ".svg")
    refused(cli("plot", made_run, "--out", tmp_path / "curves"), "no extension")
    assert snapshot(tmp_path) == before
    res = cli("plot", made_run, "--out", tmp_path / "x.pdf")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "x.pdf").read_bytes().startswith(b"%PDF")  # a PDF, not a PNG named x.pdf
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.pdf"]  # and no temporary file beside it


def test_a_seed_or_a_count_written_as_a_float_is_refused(tmp_path, train, cli, made_run):
    out = tmp_path / "run"
    for seed in ("1e3", "1.0", "1e30"):
        refused(train(out, seed=seed), "--seed", "integer written in digits", repr(seed))
        assert not out.exists()
    refused(train(out, steps="512.0"), "--total-steps", "'512.0'")
    refused(cli("evaluate", made_run, "--seed", "1e3"), "--seed", "'1e3'")
    refused(cli("evaluate", made_run, "--episodes", "2.0"), "--episodes", "'2.0'")
    assert not out.exists()
    res = train(out, steps="5.12e2", seed="1_000")  # a count in scientific notation and a seed in digits train
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "config.json").read_text())["seed"] == 1000


def test_sampling_workers_by_the_thousand_are_refused(tmp_path, train):
    out = tmp_path / "run"
    refused(train(out, "--n-workers", "10000"), "--n-workers must be ≤ 1024", "a process of its own", "got 10000")
    assert not out.exists()
    refused(train(out, "--n-workers", "3"), "--n-workers (3) must be ≤ --n-envs (2)")  # and never more than envs
    assert not out.exists()
    # As many envs as workers: still refused, from Python as well (checked here without starting a process:
    # unchecked, the run would fork 10000 workers).
    with pytest.raises(ConfigError, match=r"n_workers must be ≤ 1024 \(each is a process of its own"):
        TRPOConfig(batch_size=10000, n_envs=10000, n_workers=10000).validate()
