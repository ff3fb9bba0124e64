"""Bad input, property-based: every invalid CLI argument or spec value is refused with exit status 2 and one
line naming the field, with no traceback and nothing written; damaged or mismatched checkpoints are refused."""

import math
from dataclasses import fields

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qntrpo import QNTRPO, TRPO
from qntrpo.algos.qntrpo import QNTRPOConfig
from qntrpo.algos.trpo import TRPOConfig
from qntrpo.cli import main
from qntrpo.errors import CheckpointError, ConfigError, flag
from qntrpo.settings.config import CommonConfig, parse_int
from qntrpo.sweeps.spec import load_spec
from qntrpo_test_envs import UNSUPPORTED

HYPER = {f.name: (f, cls) for cls in (TRPOConfig, QNTRPOConfig) for f in fields(cls)}
NON_FINITE = st.sampled_from(["nan", "inf", "-inf", "NaN", "1e999"])
TEXT = st.text(alphabet="abcxyz!@#", min_size=1, max_size=6)


def bad_values(f):
    """A strategy of strings that are invalid for field ``f`` according to its type and metadata."""
    meta, default = f.metadata, f.default
    if meta.get("text"):  # a text field with a pattern (ray_address: auto or host:port)
        return TEXT.filter(lambda t: not meta["text"].fullmatch(t.strip()) and t.strip().lower() not in ("none", "off"))
    if isinstance(default, bool):
        return TEXT.filter(lambda t: t.lower() not in {"true", "false", "yes", "no", "on", "off"})
    if isinstance(default, tuple):
        return st.one_of(TEXT, st.sampled_from(["0,64", "-1", "64,,64", "1.5,2"]))
    if isinstance(default, str):
        return TEXT.filter(lambda t: t not in meta["choices"])
    if isinstance(default, int):
        low = meta.get("min", 1)
        above = [st.integers(meta["max"] + 1, 10**15).map(str)] if "max" in meta else []
        return st.one_of(
            TEXT,
            NON_FINITE,
            st.integers(-(10**6), low - 1).map(str),
            st.floats(0.1, 100).filter(lambda x: not x.is_integer()).map(repr),
            *above,
        )
    options = [TEXT, NON_FINITE]
    if meta.get("unit"):
        options.append(st.one_of(st.floats(1.0001, 1e6), st.floats(-1e6, -0.0001)).map(repr))
    if meta.get("open_unit") or meta.get("fraction"):
        options.append(st.one_of(st.floats(1.0001, 1e6), st.floats(-1e6, 0.0)).map(repr))
    if meta.get("positive"):
        options.append(st.floats(-1e6, 0.0).map(repr))
    if meta.get("nonneg"):
        options.append(st.floats(-1e6, -1e-9).map(repr))
    return st.one_of(*options)


@st.composite
def bad_argument(draw):
    name = draw(st.sampled_from(sorted(HYPER)))
    f, cls = HYPER[name]
    algo = "trpo" if cls is TRPOConfig and name not in CommonConfig.field_names() else "qntrpo"
    return algo, name, draw(bad_values(f))


def needles(name):
    """A field may be named as itself or as its flag (argparse names the flag)."""
    return [name, flag(name)] if not name.startswith("-") and " " not in name else [name]


def assert_refused(capsys, argv, needle, out_dir):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, (argv, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert any(n in lines[0] for n in needles(needle)), (needle, lines[0])
    assert not out_dir.exists()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=bad_argument())
def test_invalid_hyperparameter_flags_are_refused_naming_the_field(tmp_path, capsys, case):
    algo, name, value = case
    out = tmp_path / "out"
    argv = [
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        algo,
        "--total-steps",
        "100",
        "--out",
        str(out),
        flag(name),
        value,
    ]
    assert_refused(capsys, argv, name, out)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    flag_name=st.sampled_from(["--total-steps", "--seed", "--torch-threads"]),
    value=st.one_of(TEXT, NON_FINITE, st.integers(-(10**6), -1).map(str), st.just("1.5")),
)
def test_invalid_run_arguments_are_refused(tmp_path, capsys, flag_name, value):
    out = tmp_path / "out"
    args = {"--env": "CartPole-v1", "--algo": "trpo", "--total-steps": "100", "--out": str(out), flag_name: value}
    argv = ["train"] + [f"{k}={v}" for k, v in args.items()]
    assert_refused(capsys, argv, flag_name, out)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(env_id=st.text(alphabet="ABCHopertv-0123456789", min_size=1, max_size=14))
def test_unknown_env_ids_are_refused(tmp_path, capsys, env_id):
    import gymnasium as gym

    if env_id in gym.envs.registry:
        return
    out = tmp_path / "out"
    assert_refused(
        capsys,
        ["train", f"--env={env_id}", "--algo", "qntrpo", "--total-steps", "100", "--out", str(out)],
        "environment id",
        out,
    )


@pytest.mark.parametrize("env_id", sorted(UNSUPPORTED))
def test_unsupported_spaces_are_refused(tmp_path, capsys, env_id):
    out = tmp_path / "out"
    needle = "action space" if "Act-" in env_id else "observation space"
    argv = ["train", "--env", env_id, "--algo", "trpo", "--total-steps", "100", "--out", str(out)]
    assert main(argv) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert needle in line and "wrap it" in line, line  # the space, and what would help
    assert not out.exists()


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=bad_argument())
def test_invalid_spec_values_are_refused_naming_the_field(tmp_path, case):
    import yaml

    algo, name, value = case
    try:
        parsed = yaml.safe_load(value)  # a spec holds YAML values, not strings
    except yaml.YAMLError:
        parsed = value
    if isinstance(parsed, float) and math.isfinite(parsed) and HYPER[name][0].metadata.get("choices"):
        parsed = value
    if parsed is None and HYPER[name][0].metadata.get("optional"):
        parsed = value  # YAML reads "#…" as null, a valid "none" for an optional field: keep the string
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        yaml.safe_dump({"envs": ["CartPole-v1"], "algos": [algo], "seeds": [0], "total_steps": 100, name: parsed})
    )
    with pytest.raises(ConfigError, match=name):
        load_spec(spec)


def test_damaged_and_mismatched_checkpoints_are_refused(tmp_path):
    agent = QNTRPO("CartPole-v1", seed=0, batch_size=64, n_envs=2)
    path = tmp_path / "model.pt"
    agent.save(path)
    data = path.read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        QNTRPO.load(truncated)
    with pytest.raises(CheckpointError, match="holds a 'qntrpo' model"):
        TRPO.load(path)
    state = torch.load(path, weights_only=True)
    state["format_version"] = 99
    newer = tmp_path / "newer.pt"
    torch.save(state, newer)
    with pytest.raises(CheckpointError, match="newer than this qntrpo"):
        QNTRPO.load(newer)
    state["format_version"] = 1
    state["policy"] = {k: v[:1] for k, v in state["policy"].items()}
    wrong_shape = tmp_path / "wrong.pt"
    torch.save(state, wrong_shape)
    with pytest.raises(CheckpointError, match="does not match"):
        QNTRPO.load(wrong_shape)
    agent.close()


def test_resuming_with_another_env_or_algorithm_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "train",
                "--env",
                "CartPole-v1",
                "--algo",
                "trpo",
                "--total-steps",
                "64",
                "--batch-size",
                "64",
                "--n-envs",
                "2",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    capsys.readouterr()
    for env_id, algo, needle in [("Acrobot-v1", "trpo", "env_id"), ("CartPole-v1", "qntrpo", "algo")]:
        code = main(["train", "--env", env_id, "--algo", algo, "--total-steps", "128", "--out", str(out), "--resume"])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1


def test_library_errors_name_keyword_arguments_and_the_cli_names_flags(capsys, tmp_path):
    """One error, two audiences: from Python it names the keyword argument, from the command line the flag."""
    with pytest.raises(ConfigError) as raised:
        QNTRPO("CartPole-v1", initial_radius=0.5)
    assert "initial_radius" in str(raised.value) and "--" not in str(raised.value)
    assert raised.value.for_cli().startswith("--initial-radius must be ≤ --max-radius")
    out = tmp_path / "never"
    code = main(
        [
            "train",
            "--env",
            "CartPole-v1",
            "--algo",
            "qntrpo",
            "--total-steps",
            "100",
            "--out",
            str(out),
            "--initial-radius",
            "0.5",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "--initial-radius" in err and "initial_radius" not in err and not out.exists()


def refusal(capsys, argv):
    """The one line of stderr with which ``qntrpo ARGV`` is refused, exit status 2 and no traceback."""
    code = main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, (argv, err)
    assert len(lines) == 1 and "Traceback" not in err and lines[0].startswith("qntrpo: error: "), err
    return lines[0]


def train_argv(out, *extra):
    return ["train", "--env", "CartPole-v1", "--algo", "trpo", "--total-steps", "2048", "--out", str(out), *extra]


def test_seeds_beyond_64_bits_are_refused(tmp_path, capsys):
    """torch's generators take a seed of at most 2**64 - 1; a larger one is refused before any work, from the
    command line and from Python, and the largest one is read exactly (not through a float) and trains."""
    out = tmp_path / "run"
    for seed in (str(2**70), str(2**64)):  # in digits: 1e30 is no seed at all (tests/test_hostile_cli.py)
        line = refusal(capsys, train_argv(out, "--seed", seed))
        assert "--seed must be ≤ 18446744073709551615" in line and "64-bit" in line, line
        assert not out.exists()
    with pytest.raises(ConfigError, match=r"seed must be ≤ 18446744073709551615 \(2\*\*64 - 1"):
        QNTRPO("CartPole-v1", seed=2**70)
    assert parse_int("seed", "18446744073709551615", 0) == 2**64 - 1
    agent = TRPO("CartPole-v1", seed=2**64 - 1, batch_size=64, n_envs=2, n_workers=1)
    agent.learn(64)
    assert agent.env_steps == 64
    agent.close()


@pytest.mark.parametrize(
    "flags, needle",
    [
        (["--batch-size", "100000000000"], "--batch-size must be ≤ 10000000 (a batch is held in memory"),
        (["--batch-size", "1e11", "--n-envs", "1e11"], "--batch-size must be ≤ 10000000"),
        (["--n-envs", "100000", "--batch-size", "100000"], "--n-envs must be ≤ 10000 (every env is built"),
        (["--hidden-sizes", "100000,100000"], "--hidden-sizes must have at most 10000 units in all"),
        (["--hidden-sizes", "10000000000"], "--hidden-sizes must have at most 10000 units in all"),
        (["--torch-threads", "2147483648"], "--torch-threads must be ≤ 1024"),
    ],
)
def test_sizes_that_could_not_be_allocated_are_refused(tmp_path, capsys, flags, needle):
    """A size that would fail allocating mid-run (the batch's arrays, every env, the networks' weights, torch's
    threads) is refused up front with its documented maximum."""
    out = tmp_path / "run"
    assert needle in refusal(capsys, train_argv(out, *flags))
    assert not out.exists()


def test_sizes_that_could_not_be_allocated_are_refused_from_python():
    with pytest.raises(ConfigError, match="batch_size must be ≤ 10000000"):
        QNTRPO("CartPole-v1", batch_size=10**11)
    with pytest.raises(ConfigError, match="hidden_sizes must have at most 10000 units in all"):
        TRPO("CartPole-v1", hidden_sizes=(100_000, 100_000))


@pytest.mark.parametrize(
    "env_id, needle",
    [
        (":", "has no module before the ':'"),
        (":Foo-v0", "name the module that registers Foo-v0 (module:Foo-v0)"),
        ("mod:", "has no environment after the ':'"),
        ("os:", "has no environment after the ':'"),
        ("a:b:c", "has more than one ':'"),
        (".rel:X-v0", "'.rel', which is not a module name"),
    ],
)
def test_malformed_module_env_ids_are_refused(tmp_path, capsys, env_id, needle):
    out = tmp_path / "run"
    line = refusal(capsys, train_argv(out, f"--env={env_id}"))
    assert f"environment id {env_id!r}" in line and needle in line, line
    assert not out.exists()


@pytest.mark.parametrize(
    "source, needle",
    [
        ("raise RuntimeError('needs a GPU\\nand a display')", "raised RuntimeError: needs a GPU and a display;"),
        ("import sys\nsys.exit(3)", "raised SystemExit: 3;"),
        ("1 / 0", "raised ZeroDivisionError: division by zero;"),
    ],
)
def test_env_modules_that_fail_while_importing_are_refused(tmp_path, capsys, monkeypatch, source, needle):
    """``module:EnvId`` imports the module first; its own error (not an ImportError) is named on one line."""
    modules = tmp_path / "modules"
    modules.mkdir()
    (modules / "qntrpo_failing_envs.py").write_text(source + "\n")
    monkeypatch.syspath_prepend(str(modules))
    out = tmp_path / "run"
    line = refusal(capsys, train_argv(out, "--env", "qntrpo_failing_envs:Failing-v0"))
    assert "importing module 'qntrpo_failing_envs' for environment 'qntrpo_failing_envs:Failing-v0'" in line, line
    assert needle in line, line
    assert not out.exists()


@pytest.fixture
def finished_run(tmp_path, capsys):
    """A finished run of 64 steps inside a sweep directory: SWEEP/CartPole-v1/trpo/seed-0."""
    run = tmp_path / "sweep" / "CartPole-v1" / "trpo" / "seed-0"
    argv = ["train", "--env", "CartPole-v1", "--algo", "trpo", "--total-steps", "64", "--batch-size", "64"]
    assert main([*argv, "--n-envs", "2", "--out", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    return run


def test_a_plot_into_a_directory_and_a_report_into_a_file_are_refused(tmp_path, capsys, finished_run):
    figures = tmp_path / "figures"
    figures.mkdir()
    line = refusal(capsys, ["plot", str(finished_run), "--out", str(figures)])
    assert f"--out {figures} is a directory: give a .png file path" in line, line
    assert not any(figures.iterdir()) and not list(tmp_path.glob(".figures*"))  # no figure, no temporary
    blocker = tmp_path / "report.md"
    blocker.write_text("mine\n")
    sweep = finished_run.parents[2]
    line = refusal(capsys, ["report", str(sweep), "--out", str(blocker)])
    assert f"report directory {blocker} is a file, not a directory: choose another --out" in line, line
    assert blocker.read_text() == "mine\n" and not (finished_run / "eval.json").exists()  # nothing evaluated
    spec = tmp_path / "spec.yaml"
    spec.write_text("envs: [CartPole-v1]\nalgos: [trpo]\nseeds: [0]\ntotal_steps: 64\nbatch_size: 64\n")
    other = tmp_path / "other-sweep"
    line = refusal(capsys, ["sweep", str(spec), "--out", str(other), "--report", str(blocker)])
    assert f"--report {blocker} is a file, not a directory" in line, line
    assert not other.exists()  # refused before the first run, not after the last


class _WritesAFile:
    """A pickle payload: unpickling it calls open(path, "w"), which creates the file."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_checkpoints_holding_python_objects_are_refused_unlike_truncated_ones(tmp_path, capsys):
    """A model.pt whose pickle would run code is refused as not qntrpo's, and nothing in it runs; a
    truncated one is still called corrupt or truncated."""
    touched = tmp_path / "touched"
    hostile = tmp_path / "hostile.pt"
    torch.save({"format": "qntrpo-checkpoint", "format_version": 1, "policy": _WritesAFile(touched)}, hostile)
    line = refusal(capsys, ["evaluate", str(hostile)])
    assert "holds Python objects other than tensors and numbers" in line, line
    assert "qntrpo does not unpickle" in line and "not written by qntrpo" in line, line
    assert "corrupt" not in line and not touched.exists()
    agent = TRPO("CartPole-v1", seed=0, batch_size=64, n_envs=2)
    agent.save(tmp_path / "model.pt")
    agent.close()
    data = (tmp_path / "model.pt").read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(data[: len(data) // 2])
    line = refusal(capsys, ["evaluate", str(truncated)])
    assert f"checkpoint {truncated} is corrupt or truncated" in line and "Python objects" not in line, line


def test_a_config_json_that_is_not_a_runs_or_holds_a_bad_value_is_blamed_on_the_file(tmp_path, capsys):
    """A run directory's config.json is refused in one line naming the file: a JSON list, one without the
    keys every run writes, and, on --resume, a value this qntrpo cannot use (named by its key, not as the
    command line's flag, which the user did not give)."""
    import json

    run = tmp_path / "run"
    args = ["train", "--env", "CartPole-v1", "--algo", "trpo", "--batch-size", "64", "--n-envs", "2", "--out", str(run)]
    assert main([*args, "--total-steps", "64", "--no-progress"]) == 0
    config = json.loads((run / "config.json").read_text())
    for text, needle in (("[1, 2]", "holds a JSON list"), ('{"seed": 0}', "has no algo, env_id")):
        (run / "config.json").write_text(text)
        capsys.readouterr()
        plot, resume = ["plot", str(run), "--out", str(tmp_path / "c.png")], [*args, "--total-steps", "128", "--resume"]
        for command in (plot, resume):
            assert main(command) == 2
            lines = capsys.readouterr().err.strip().splitlines()
            assert len(lines) == 1 and needle in lines[0] and "config.json" in lines[0], lines
    config["hyperparameters"]["gamma"] = 7.0
    (run / "config.json").write_text(json.dumps(config))
    assert main([*args, "--total-steps", "128", "--resume"]) == 2
    line = capsys.readouterr().err.strip()
    assert "its config.json holds settings this qntrpo cannot use" in line and "gamma" in line
    assert "--gamma" not in line and len(line.splitlines()) == 1
