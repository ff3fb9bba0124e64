"""Sweeps: spec validation, resumable local runs, and the Ray backend on a real local cluster with a worker killed."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from qntrpo.errors import ConfigError
from qntrpo.sweeps.spec import load_spec

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")

SPEC = """
envs: [CartPole-v1]
algos:
  trpo: {}
  qntrpo-kl: {algo: qntrpo, inner_kl_limit: 0.02, max_radius: 0.02}
seeds: [0, 1]
total_steps: STEPS
batch_size: 256
n_envs: 2
checkpoint_every: 1
thresholds: {CartPole-v1: 30}
budgets: [512]
eval_episodes: 1
"""


def write_spec(tmp_path, steps=1024):
    path = tmp_path / "spec.yaml"
    path.write_text(SPEC.replace("STEPS", str(steps)))
    return path


def test_spec_builds_the_grid_with_overrides(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    assert len(spec.cells) == 4
    kl = [c for c in spec.cells if c.label == "qntrpo-kl"]
    assert {c.algo for c in kl} == {"qntrpo"} and kl[0].hyperparameters["inner_kl_limit"] == 0.02
    trpo = next(c for c in spec.cells if c.label == "trpo")
    assert "inner_kl_limit" not in trpo.hyperparameters and trpo.hyperparameters["batch_size"] == 256
    assert spec.thresholds == {"CartPole-v1": 30.0} and spec.budgets == [512]


def test_an_envs_seeds_replace_the_top_levels_for_its_cells(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text(
        "envs:\n  CartPole-v1: {seeds: 5}\n  Acrobot-v1: {}\n  Pendulum-v1: {seeds: [7, 9]}\n"
        "algos: [trpo, qntrpo]\nseeds: 3\ntotal_steps: 10\n"
    )
    seeds = {}
    for cell in load_spec(path).cells:
        seeds.setdefault((cell.env, cell.label), []).append(cell.seed)
    assert seeds[("CartPole-v1", "qntrpo")] == [0, 1, 2, 3, 4] and seeds[("Acrobot-v1", "trpo")] == [0, 1, 2]
    assert seeds[("Pendulum-v1", "trpo")] == [7, 9]
    path.write_text("envs:\n  CartPole-v1: {seeds: 0}\nalgos: [trpo]\nseeds: 3\ntotal_steps: 10\n")
    with pytest.raises(ConfigError, match=r"envs\.CartPole-v1\.seeds must be a count"):
        load_spec(path)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("envs: [CartPole-v1]\nalgos: [trpo]\nseeds: [0]\ntotal_steps: 10\nbatch_sise: 5\n", "batch_sise"),
        ("envs: [CartPole-v1]\nalgos: [ppo]\nseeds: [0]\ntotal_steps: 10\n", "ppo"),
        ("envs: [CartPol-v1]\nalgos: [trpo]\nseeds: [0]\ntotal_steps: 10\n", "CartPole-v1"),
        ("envs: [CartPole-v1]\nalgos: [trpo]\nseeds: [-1]\ntotal_steps: 10\n", "seeds"),
        ("envs: [CartPole-v1]\nalgos: [trpo]\nseeds: [0]\n", "total_steps"),
        ("envs: [CartPole-v1]\nalgos: [qntrpo]\nseeds: [0]\ntotal_steps: 10\nmax_radius: -1\n", "max_radius"),
        ("envs: [CartPole-v1\n", "not valid YAML"),
    ],
)
def test_bad_specs_are_refused_naming_the_problem(tmp_path, capsys, text, needle):
    from qntrpo.cli import main

    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        load_spec(path)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and not (tmp_path / "out").exists()


def test_the_sweep_binary_refuses_a_bad_spec_in_one_line_before_any_work(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("envs: [CartPole-v1]\nalgos: [ppo]\nseeds: [0]\ntotal_steps: 10\n")
    res = subprocess.run(
        [QNTRPO_BIN, "sweep", str(path), "--out", str(tmp_path / "out")], capture_output=True, text=True
    )
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [
        "qntrpo: error: algos.ppo: unknown algorithm 'ppo'; choose from trpo, qntrpo, npg, sb3-trpo, sb3-qntrpo "
        "(or set its algo key)"
    ]
    assert not (tmp_path / "out").exists()


def test_a_sweep_runs_one_stage_of_tasks_with_env_and_refuses_an_env_the_spec_lacks(tmp_path):
    path = tmp_path / "two.yaml"
    path.write_text(
        "envs: [CartPole-v1, Pendulum-v1]\nalgos: [trpo]\nseeds: [0]\ntotal_steps: 128\nbatch_size: 128\n"
        "n_envs: 2\nhidden_sizes: [8]\neval_episodes: 1\n"
    )
    res = subprocess.run(
        [QNTRPO_BIN, "sweep", str(path), "--out", str(tmp_path / "out"), "--env", "Hopper-v5"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [
        f"qntrpo: error: --env Hopper-v5: not a task of {path}; it has CartPole-v1, Pendulum-v1"
    ]
    assert not (tmp_path / "out").exists()
    res = _sweep(path, tmp_path / "out", "--env", "Pendulum-v1")
    assert "sweep: 1 runs" in res.stdout
    assert (tmp_path / "out" / "Pendulum-v1" / "trpo" / "seed-0" / "model.pt").exists()
    assert not (tmp_path / "out" / "CartPole-v1").exists()


def check_complete(root, steps=1024, batch=256):
    for env_dir in ("trpo", "qntrpo-kl"):
        for seed in (0, 1):
            run = root / "CartPole-v1" / env_dir / f"seed-{seed}"
            assert (run / "model.pt").exists(), run
            progress = pd.read_csv(run / "progress.csv")
            assert list(progress["iteration"]) == list(range(1, steps // batch + 1))
            assert list(progress["env_steps"]) == list(range(batch, steps + 1, batch))


@pytest.fixture(scope="module")
def finished_sweep(tmp_path_factory):
    """SPEC's 1024-step sweep run straight through once, for the tests that start from or compare with it
    (each copies it before changing anything)."""
    root = tmp_path_factory.mktemp("finished")
    spec, out = write_spec(root), root / "sweep"
    _sweep(spec, out)
    check_complete(out)
    return out


@pytest.mark.slow
def test_local_sweep_is_resumable_and_reports(tmp_path, finished_sweep):
    spec = write_spec(tmp_path)
    out = tmp_path / "sweep"
    shutil.copytree(finished_sweep, out)
    # Half-finished run: remove the final model and the last checkpoint, as a kill would have left it.
    run = out / "CartPole-v1" / "trpo" / "seed-1"
    (run / "model.pt").unlink()
    sorted((run / "checkpoints").glob("*.pt"))[-1].unlink()
    res = subprocess.run(
        [QNTRPO_BIN, "sweep", str(spec), "--out", str(out), "--report", str(tmp_path / "report")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr + res.stdout
    statuses = [line.split()[0] for line in res.stdout.splitlines() if "/seed-" in line and "(attempts" in line]
    assert sorted(statuses) == ["done", "skipped", "skipped", "skipped"]
    check_complete(out)
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| trpo | 2/2 |" in report and "| qntrpo-kl | 2/2 |" in report
    steps = report.split("QN steps")[1].splitlines()
    qn_row = next(line for line in steps if line.startswith("| qntrpo-kl |")).split(" | ")
    shares = [float(cell.split(" ± ")[0]) for cell in qn_row[3:6]]  # QN, dogleg, gradient steps
    assert sum(shares) == pytest.approx(1.0, abs=0.02)
    frames = [pd.read_csv(out / "CartPole-v1" / "qntrpo-kl" / f"seed-{s}" / "progress.csv") for s in (0, 1)]
    updated = [f["bfgs_updates"].sum() / f["inner_iterations"].sum() for f in frames]  # per seed, then the mean
    assert float(qn_row[6].split(" ± ")[0]) == pytest.approx(sum(updated) / 2, abs=0.005)
    assert (tmp_path / "report" / "CartPole-v1.png").exists()
    # The paper's Table 2: seconds per iteration, each label against TRPO's, on the machine that timed them.
    from qntrpo.engine.agent import machine

    times = report.split("## Seconds per iteration")[1]
    assert f"Machines: {machine()}." in times
    rows = [line.strip(" |").split(" | ") for line in times.splitlines() if line.startswith("| ")]
    seconds = {row[0]: row[1] for row in rows}
    trpo_s, qntrpo_s = (float(seconds[label].split(" ± ")[0]) for label in ("trpo", "qntrpo-kl"))
    ratio = float(seconds["qntrpo-kl / trpo"])  # of the unrounded means: within what the rounding allows
    assert (qntrpo_s - 0.005) / (trpo_s + 0.005) - 0.005 <= ratio <= (qntrpo_s + 0.005) / (trpo_s - 0.005) + 0.005
    assert json.loads((run / "config.json").read_text())["machines"] == [machine()]  # resumed here: one entry
    # The spec edited between two invocations: its cells no longer match their finished directories.
    spec.write_text(spec.read_text().replace("max_radius: 0.02", "max_radius: 0.05"))
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    res = subprocess.run(
        [QNTRPO_BIN, "sweep", str(spec), "--out", str(out)], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert (
        "2 run directories" in res.stderr
        and "qntrpo-kl/seed-0 (max_radius)" in res.stderr
        and "new --out" in res.stderr
    )
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before


def ray_task_workers():
    import psutil

    found = []
    for proc in psutil.process_iter(["cmdline"]):
        cmd = " ".join(proc.info["cmdline"] or [])
        if cmd.startswith("ray::remote_cell"):
            found.append(proc)
    return found


def _runs_of(worker):
    """The run directories (``--out``) of the training processes a Ray task worker has started."""
    import psutil

    runs = []
    try:
        for child in worker.children(recursive=True):
            cmd = child.cmdline()
            if "--out" in cmd:
                runs.append(Path(cmd[cmd.index("--out") + 1]))
    except psutil.Error:  # the worker or its child ended meanwhile
        pass
    return runs


@pytest.mark.slow
@pytest.mark.xdist_group("ray")  # as tests/test_ray_sampler.py says
def test_ray_sweep_survives_a_killed_worker(tmp_path, ray_cluster):
    address, env = ray_cluster
    spec = write_spec(tmp_path, steps=256 * 12)
    out = tmp_path / "sweep"
    sweep = subprocess.Popen(
        [QNTRPO_BIN, "sweep", str(spec), "--out", str(out), "--ray", address],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    killed = None
    deadline = time.time() + 240
    while time.time() < deadline and killed is None:
        for worker in ray_task_workers():  # one whose run has a checkpoint, so that its retry must resume
            if any(list((run / "checkpoints").glob("*.pt")) for run in _runs_of(worker)):
                worker.send_signal(signal.SIGKILL)
                killed = worker.pid
                break
        time.sleep(0.1)
    assert killed is not None, "no Ray task worker was seen running"
    output, _ = sweep.communicate(timeout=600)
    assert sweep.returncode == 0, output
    statuses = [line.split()[0] for line in output.splitlines() if "(attempts" in line]
    assert statuses == ["done"] * 4, output
    check_complete(out, steps=256 * 12)
    logs = [p.read_text() for p in (out / "logs").glob("*.log")]
    assert any("--resume" in log for log in logs), "the killed run was not resumed from its checkpoint"


@pytest.mark.slow
def test_the_sb3_peer_runs_in_the_same_sweep_and_report(tmp_path):
    pytest.importorskip("sb3_contrib")
    spec = tmp_path / "peer.yaml"
    spec.write_text(
        "envs: {CartPole-v1: {sb3-qntrpo: {final_kl_limit: 0.02}}}\n"
        "algos: {trpo: {}, sb3-trpo: {}, sb3-qntrpo: {inner_iterations: 3, preset: paper}}\nseeds: [0]\n"
        "total_steps: 4096\n"
        "batch_size: 1024\nn_envs: 2\neval_episodes: 1\nbudgets: [2048]\n"
    )
    out = tmp_path / "sweep"
    res = subprocess.run(
        [QNTRPO_BIN, "sweep", str(spec), "--out", str(out), "--report", str(tmp_path / "report")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    peer = out / "CartPole-v1" / "sb3-trpo" / "seed-0"
    progress = pd.read_csv(peer / "progress.csv")
    assert list(progress["env_steps"]) == [2048, 4096]  # rl-zoo: 2 envs × 1024 steps per iteration
    assert (peer / "model.zip").exists()
    qntrpo_peer = out / "CartPole-v1" / "sb3-qntrpo" / "seed-0"
    assert (qntrpo_peer / "model.zip").exists()  # QNTRM's step inside SB3
    recorded = json.loads((qntrpo_peer / "config.json").read_text())["hyperparameters"]
    assert recorded["inner_iterations"] == 3 and recorded["final_kl_limit"] == 0.02  # the label's, the env's
    assert recorded["max_radius"] == 0.1 and recorded["target_kl"] == 0.01  # the paper preset's, the zoo's
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| sb3-trpo | 1/1 |" in report and "| trpo | 1/1 |" in report and "| sb3-qntrpo | 1/1 |" in report
    # The peers log their steps in the engine's columns: the KL within its bound, the entropy of two actions.
    for path, bound in ((peer, 0.01), (qntrpo_peer, 0.02)):
        steps = pd.read_csv(path / "progress.csv")
        assert ((steps["kl"] > 0) & (steps["kl"] <= bound)).all(), steps["kl"]
        assert ((steps["entropy"] > 0) & (steps["entropy"] <= np.log(2))).all() and set(steps["step_accepted"]) == {1}
    inner = pd.read_csv(qntrpo_peer / "progress.csv")
    kinds = inner[["steps_qn", "steps_dogleg", "steps_gd"]].sum(axis=1)
    assert (kinds == inner["inner_iterations"]).all() and set(inner["inner_iterations"]) <= {1, 2, 3}  # a kind each
    # So the policy-step table lists every line: our TRPO and sb3-contrib's without inner steps, QNTRM's with.
    tables = report.split("## Seconds per iteration")[0]
    assert tables.count("| sb3-trpo |") == 2 and tables.count("| trpo |") == 2 and tables.count("| sb3-qntrpo |") == 2
    times = report.split("## Seconds per iteration")[1]  # every label timed, each against our TRPO
    assert "| sb3-trpo | " in times and "| sb3-qntrpo / trpo | " in times and "| sb3-trpo / trpo | " in times
    assert "| trpo | " + "0.0" in report.split("QN steps")[1] and "| — | — | — | — |" in report
    # A report of one spec out of a directory that holds more: that spec's runs only, under its name.
    only = tmp_path / "only-trpo.yaml"
    only.write_text(
        "envs: [CartPole-v1]\nalgos: [trpo]\nseeds: [0]\ntotal_steps: 4096\n"
        "batch_size: 1024\nn_envs: 2\neval_episodes: 1\nbudgets: [2048]\n"
    )
    cmd = [QNTRPO_BIN, "report", str(out), "--out", str(tmp_path / "only"), "--spec", str(only)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    report = (tmp_path / "only" / "report.md").read_text()
    assert report.startswith("# Results: only-trpo") and "Runs found: 1." in report
    assert "| trpo | 1/1 |" in report and "sb3" not in report.split("Runs found")[1]


def test_a_preset_is_sb3_qntrpos_own_among_the_peers(tmp_path):
    from qntrpo.sweeps.sweep import train_command

    spec = tmp_path / "spec.yaml"
    spec.write_text(
        "envs: [Hopper-v5]\nalgos: {sb3-qntrpo: {preset: paper, obs_norm_update: step}, sb3-trpo: {},\n"
        "  defaults: {algo: sb3-qntrpo}}\n"
        "seeds: 1\ntotal_steps: 2048\n"
    )
    cells = {cell.label: cell for cell in load_spec(spec).cells}
    presets = {label: cell.preset for label, cell in cells.items()}
    assert presets == {"sb3-qntrpo": "paper", "sb3-trpo": None, "defaults": None}
    command = train_command(cells["sb3-qntrpo"], tmp_path)
    assert command[command.index("--preset") + 1] == "paper"
    assert "--preset" not in train_command(cells["defaults"], tmp_path)  # the class's own: the library's defaults
    # A run written before the peer recorded its preset took the paper's step, and before it recorded when its
    # observation statistics learn, it learned them at every step: the same label, another step and timing.
    from qntrpo.settings.presets import zoo_hyperparameters
    from qntrpo.sweeps.sweep import check_existing

    zoo = zoo_hyperparameters("Hopper-v5")
    for label in ("sb3-qntrpo", "defaults", "sb3-trpo"):
        older = {"algo": cells[label].algo, "env_id": "Hopper-v5", "seed": 0, "hyperparameters": zoo}
        cells[label].path(tmp_path).mkdir(parents=True)
        (cells[label].path(tmp_path) / "config.json").write_text(json.dumps(older))
    check_existing([cells["sb3-qntrpo"], cells["sb3-trpo"]], tmp_path)  # as those runs had it
    with pytest.raises(ConfigError, match=r"defaults/seed-0 \(preset, obs_norm_update\)"):
        check_existing([cells["defaults"]], tmp_path)  # the class's: the library's step, statistics per rollout
    spec.write_text("envs: [Hopper-v5]\nalgos: {sb3-trpo: {preset: paper}}\nseeds: 1\ntotal_steps: 2048\n")
    with pytest.raises(ConfigError, match="preset is a setting of sb3-qntrpo, not of sb3-trpo"):
        load_spec(spec)


@pytest.mark.parametrize(
    ("algo", "flags", "named"),
    [
        ("sb3-trpo", ["--max-radius", "0.4"], "--max-radius: settings of --algo sb3-qntrpo"),
        ("sb3-qntrpo", ["--max-radius", "-1"], "--max-radius must be > 0"),
        ("sb3-qntrpo", ["--curvature-test", "sometimes"], "--curvature-test"),
        ("sb3-qntrpo", ["--ratio-limit", "none", "--inner-kl-limit", "none"], "no guard is set"),  # the class's
        ("sb3-qntrpo", ["--preset", "paper", "--guard-stop", "true"], "no guard is set"),  # the paper's guards off
        ("sb3-trpo", ["--preset", "paper"], "--preset: settings of --algo sb3-qntrpo"),
    ],
)
def test_a_peer_refuses_a_step_setting_it_cannot_use_before_any_work(tmp_path, algo, flags, named):
    pytest.importorskip("sb3_contrib")
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "qntrpo.integrations.peer", "--algo", algo, "--env", "Hopper-v5"]
    res = subprocess.run([*cmd, "--total-steps", "2048", "--out", str(out), *flags], capture_output=True, text=True)
    assert res.returncode == 2 and named in res.stderr, res.stderr
    assert not out.exists()


def _comparable_metrics(path):
    """metrics.json without the wall times, which no two sweeps share."""
    metrics = json.loads(path.read_text())
    for env in metrics.values():
        for label in env.values():
            label.pop("time_per_iteration", None)
            label.pop("time_per_million", None)
    return metrics


@pytest.mark.release
def test_a_sweep_killed_at_random_moments_ends_as_one_never_killed(tmp_path):
    """≥ 20 SIGKILLs of a local sweep's whole process group (the sweep and its runs; writes are slowed so
    that some land mid-checkpoint), each followed by the same command: every run finishes, no progress.csv
    repeats an iteration, and the report equals that of a sweep never killed.

    A quarter of the kills come at a random moment after the launch (most land while the processes start);
    the rest shortly after the first new row of progress since the launch, so that they land mid-iteration
    and move the sweep on by about one iteration each whatever the machine's speed: the 80 iterations of
    the sweep leave room for the 20 kills."""
    import random

    steps = 256 * 20
    spec = write_spec(tmp_path, steps=steps)
    _sweep(spec, tmp_path / "calm", "--report", str(tmp_path / "calm-report"))
    out, rng, kills, mid_training = tmp_path / "killed", random.Random(1), 0, 0
    env = dict(os.environ, QNTRPO_FAULT_WRITE_DELAY="0.03")
    command = [QNTRPO_BIN, "sweep", str(spec), "--out", str(out), "--workers", "2"]
    command += ["--report", str(tmp_path / "killed-report")]

    def rows():
        return sum(len(p.read_text().splitlines()) - 1 for p in out.rglob("progress.csv"))

    for attempt in range(100):
        proc = subprocess.Popen(
            command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True
        )
        if kills >= 20:
            assert proc.wait(timeout=600) == 0, f"attempt {attempt} failed"
            break
        before, at_random = rows(), rng.random() < 0.25
        deadline = time.monotonic() + (rng.uniform(0.2, 3.0) if at_random else 120.0)
        while proc.poll() is None and time.monotonic() < deadline:
            if not at_random and rows() > before:
                deadline = min(deadline, time.monotonic() + rng.uniform(0.0, 0.15))
            time.sleep(0.05)
        if proc.poll() is not None:
            assert proc.returncode == 0, f"attempt {attempt} failed"
            break  # finished before its kill: the assertion below says how many kills landed
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        kills, mid_training = kills + 1, mid_training + (rows() > before)
        for progress in out.rglob("progress.csv"):
            frame = pd.read_csv(progress)
            assert list(frame["iteration"]) == list(range(1, len(frame) + 1)), progress
            assert frame["env_steps"].is_monotonic_increasing and frame["env_steps"].is_unique
    assert kills >= 20 and mid_training >= 10, f"{kills} kills landed, {mid_training} of them mid-training"
    check_complete(out, steps=steps)
    assert not list(out.rglob("*.tmp"))
    assert _comparable_metrics(tmp_path / "killed-report" / "metrics.json") == _comparable_metrics(
        tmp_path / "calm-report" / "metrics.json"
    )


def _sweep(spec, out, *extra):
    res = subprocess.run(
        [QNTRPO_BIN, "sweep", str(spec), "--out", str(out), "--workers", "2", *extra],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr + res.stdout
    return res


@pytest.mark.slow
def test_a_report_over_several_tasks_draws_them_side_by_side_against_iterations(tmp_path):
    from qntrpo.cli import main
    from qntrpo.sweeps.report import build_report

    for env in ("CartPole-v1", "Pendulum-v1"):  # episodes that end within the runs' 384 steps per env
        out = tmp_path / "runs" / env / "trpo" / "seed-0"
        args = ["--env", env, "--algo", "trpo", "--total-steps", "768", "--batch-size", "256", "--n-envs", "2"]
        assert main(["train", *args, "--out", str(out), "--no-progress"]) == 0
    text = build_report(tmp_path / "runs", tmp_path / "report", episodes=1).read_text()
    assert "Average batch return against iterations of 256 steps" in text and "![every task](curves.png)" in text
    # One table of every task first, as rl-baselines3-zoo's benchmark has it, with the tasks' own numbers.
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    summary = text.split("## Summary\n", 1)[1].split("\n## ", 1)[0]
    assert text.index("## Summary") < text.index("## CartPole-v1")
    for env in ("CartPole-v1", "Pendulum-v1"):
        (row,) = [line for line in summary.splitlines() if line.startswith(f"| {env} | trpo |")]
        auc = np.mean(metrics[env]["trpo"]["auc"])  # three significant digits or more: -1234, 21.3
        digits = 0 if abs(auc) >= 100 else 1 if abs(auc) >= 10 else 2
        assert f"| {auc:.{digits}f} ± {0:.{digits}f} |" in row and "| 1 | 768 |" in row
        (machine,) = json.loads((tmp_path / "runs" / env / "trpo" / "seed-0" / "config.json").read_text())["machines"]
        assert row.endswith(f"| {machine} |")  # the seconds per 1M steps name the machine they were timed on
    from PIL import Image

    with Image.open(tmp_path / "report" / "curves.png") as figure:  # two panels side by side: wider than tall
        assert figure.width > 1.5 * figure.height


@pytest.mark.slow
def test_a_sweep_extended_in_stages_equals_one_run_straight_through_and_survives_pack_and_unpack(
    tmp_path, finished_sweep
):
    from test_reliability import assert_same_run, comparable

    staged, straight = tmp_path / "staged", finished_sweep
    spec = write_spec(tmp_path, steps=1024)
    _sweep(spec, staged, "--until", "512", "--report", str(tmp_path / "report"))  # the 1024-step spec's 1st stage
    check_complete(staged, steps=512)
    archive = tmp_path / "stage-1.tar.gz"  # the first stage, carried to another machine
    res = subprocess.run([QNTRPO_BIN, "pack", str(staged), "--out", str(archive)], capture_output=True, text=True)
    assert res.returncode == 0 and "4 runs" in res.stdout, res.stderr
    carried = tmp_path / "carried"
    res = subprocess.run([QNTRPO_BIN, "unpack", str(archive), "--out", str(carried)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert not list(carried.rglob("logs")) and len(list(carried.rglob("*.pt"))) == 8  # final checkpoint + model
    # The carried runs give the same report: the same numbers (the evaluations come from the packed
    # eval.json, valid for the same model bytes) and the same text, but for the lines naming how it was made.
    again = tmp_path / "report-again"
    subprocess.run([QNTRPO_BIN, "report", str(carried), "--out", str(again)], check=True, capture_output=True)

    def text(report):
        lines = (report / "report.md").read_text().splitlines()
        return [line for line in lines[1:] if "Produced by" not in line]  # the title names the directory

    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert json.loads((again / "metrics.json").read_text()) == metrics and metrics["CartPole-v1"]["trpo"]
    assert text(again) == text(tmp_path / "report")
    # The stage goes on where it stopped. Resumed from its own checkpoints, it ends as the run straight
    # through. Carried, its checkpoints are data from elsewhere (qntrpo unpack marks them): their pickled
    # CartPole states are never unpickled, so the carried runs go on with the same networks, normalisers
    # and random state but fresh episodes — the run straight through up to the stage, their own after it.
    for directory in (staged, carried):
        res = _sweep(spec, directory)
        assert sorted(line.split()[0] for line in res.stdout.splitlines() if "(attempts" in line) == ["done"] * 4
    for label in ("trpo", "qntrpo-kl"):
        for seed in (0, 1):
            run = Path("CartPole-v1") / label / f"seed-{seed}"
            assert_same_run(straight / run, staged / run)
            ours, theirs = comparable(straight / run), comparable(carried / run)
            assert list(theirs["env_steps"]) == list(ours["env_steps"])
            stage = ours["env_steps"] <= 512
            pd.testing.assert_frame_equal(theirs[stage], ours[stage], check_exact=True)
            assert not theirs[~stage].equals(ours[~stage])  # the episodes in the carried env states were not used
    # A damaged archive is refused in one line, and nothing is unpacked.
    import gzip
    import io
    import tarfile

    data = archive.read_bytes()
    damaged = {"truncated.tar.gz": data[: len(data) // 2], "noise.tar.gz": b"not an archive at all"}
    raw = bytearray(gzip.decompress(data))  # a member's bytes changed, the gzip layer intact
    with tarfile.open(fileobj=io.BytesIO(bytes(raw))) as tar:
        member = next(m for m in tar.getmembers() if m.name.endswith("progress.csv"))
    raw[member.offset_data + 10] ^= 0x01
    damaged["flipped.tar.gz"] = gzip.compress(bytes(raw))
    for name, content in damaged.items():
        (tmp_path / name).write_bytes(content)
        target = tmp_path / f"out-{name}"
        res = subprocess.run(
            [QNTRPO_BIN, "unpack", str(tmp_path / name), "--out", str(target)], capture_output=True, text=True
        )
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 2 and len(lines) == 1 and "damaged" in lines[0], (name, res.stderr)
        assert not target.exists(), name


def test_a_grid_expands_into_one_label_per_point_and_the_report_draws_its_heatmap(tmp_path):
    spec = tmp_path / "grid.yaml"
    spec.write_text(
        "envs: [CartPole-v1]\nalgos:\n  qntrpo: {grid: {max_radius: [0.05, 0.1], inner_iterations: [2, 3]}}\n"
        "seeds: [0]\ntotal_steps: 256\nbatch_size: 128\nn_envs: 2\neval_episodes: 1\nbudgets: [128]\n"
    )
    cells = load_spec(spec).cells
    assert sorted(c.label for c in cells) == [
        "qntrpo--max_radius=0.05--inner_iterations=2",
        "qntrpo--max_radius=0.05--inner_iterations=3",
        "qntrpo--max_radius=0.1--inner_iterations=2",
        "qntrpo--max_radius=0.1--inner_iterations=3",
    ]
    assert {(c.hyperparameters["max_radius"], c.hyperparameters["inner_iterations"]) for c in cells} == {
        (0.05, 2),
        (0.05, 3),
        (0.1, 2),
        (0.1, 3),
    }
    _sweep(spec, tmp_path / "sweep", "--report", str(tmp_path / "report"))
    report = (tmp_path / "report" / "report.md").read_text()
    assert "Grid of `qntrpo` over max_radius, inner_iterations (4 points)" in report
    assert (tmp_path / "report" / "CartPole-v1-qntrpo-grid.png").stat().st_size > 0
    with pytest.raises(ConfigError, match="grid"):
        bad = tmp_path / "bad.yaml"
        bad.write_text("envs: [CartPole-v1]\nalgos:\n  qntrpo: {grid: {max_radius: []}}\nseeds: [0]\ntotal_steps: 64\n")
        load_spec(bad)


def test_the_narrowing_table_counts_every_iteration_of_a_qntrpo_sweep_once(tmp_path, research):
    narrowing = research("narrowing").main

    spec = tmp_path / "spec.yaml"
    spec.write_text(
        "envs: [Pendulum-v1]\nalgos:\n  qntrpo: {}\n  trpo: {}\nseeds: [0, 1]\ntotal_steps: 1024\n"
        "batch_size: 128\nn_envs: 2\nthresholds: {Pendulum-v1: -1000}\nbudgets: [1024]\neval_episodes: 1\n"
    )
    sweep = tmp_path / "sweep"
    res = subprocess.run([QNTRPO_BIN, "sweep", spec, "--out", sweep, "--workers", "2"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr

    out = tmp_path / "narrowing"
    assert narrowing([str(sweep), "--label", "qntrpo", "--compare", "trpo", "--out", str(out)]) == 0
    (table,) = json.loads((out / "narrowing.json").read_text())["tables"]
    assert table["env"] == "Pendulum-v1" and table["seeds"] == 2 and table["act_dim"] == 1
    assert list(table["distributions"]) == ["qntrpo", "trpo"]
    assert all(d["seeds"] == 2 and d["q10"] <= d["mean"] <= d["q90"] for d in table["distributions"].values())
    assert sum(row["n"] for row in table["rows"]) == 2 * (1024 // 128 - 1)  # the first iteration has no change
    runs = sorted((sweep / "Pendulum-v1" / "qntrpo").glob("seed-*/progress.csv"))
    entropy_change = sum(pd.read_csv(p)["entropy"].diff().sum() for p in runs)  # last minus first, per seed
    assert sum(row["n"] * row["entropy_change"] for row in table["rows"]) == pytest.approx(entropy_change)
    assert "| accepted inner steps |" in (out / "narrowing.md").read_text()
    assert narrowing([str(sweep), "--label", "trpo", "--out", str(out)]) == 2  # not a QNTRPO run


def test_a_final_archive_holds_the_final_policies_reports_the_same_and_is_not_extended(
    tmp_path, finished_sweep, capsys
):
    """``pack --final`` for an experiment that has ended: each run's final policy without the critic's
    optimizer and the envs' states. The report of its unpacked tree is the whole archive's (the cached
    evaluations moved onto the smaller files, nothing evaluated again), and a run of it does not resume."""
    from qntrpo.cli import main

    sweep = tmp_path / "sweep"
    shutil.copytree(finished_sweep, sweep)
    whole, final = tmp_path / "whole.tar.gz", tmp_path / "final.tar.gz"
    assert main(["report", str(sweep), "--out", str(tmp_path / "r0")]) == 0  # every run's eval.json cached
    assert main(["pack", str(sweep), "--out", str(whole)]) == 0
    assert main(["pack", str(sweep), "--out", str(final), "--final"]) == 0
    assert final.stat().st_size < 0.8 * whole.stat().st_size
    for archive in (whole, final):
        out = tmp_path / archive.name.split(".")[0]
        assert main(["unpack", str(archive), "--out", str(out)]) == 0
        assert main(["report", str(out), "--out", str(tmp_path / f"report-{out.name}")]) == 0
    run = tmp_path / "final" / "CartPole-v1" / "trpo" / "seed-0"
    cached = json.loads((run / "eval.json").read_text())
    assert cached["model_sha256"] == hashlib.sha256((run / "model.pt").read_bytes()).hexdigest()  # not redone
    assert _comparable_metrics(tmp_path / "report-final" / "metrics.json") == _comparable_metrics(
        tmp_path / "report-whole" / "metrics.json"
    )
    capsys.readouterr()
    assert main(["evaluate", str(run), "--episodes", str(cached["episodes"]), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["returns"] == cached["returns"]  # the final policy, exactly
    args = ["train", "--env", "CartPole-v1", "--algo", "trpo", "--seed", "0", "--batch-size", "256", "--n-envs", "2"]
    assert main([*args, "--total-steps", "2048", "--out", str(run), "--resume", "--checkpoint-every", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "holds the final policy only" in err and len(err.splitlines()) == 1
    # An experiment still being extended keeps its checkpoints: --final refuses an unfinished run.
    (sweep / "CartPole-v1" / "trpo" / "seed-1" / "model.pt").unlink()
    assert main(["pack", str(sweep), "--out", str(tmp_path / "x.tar.gz"), "--final"]) == 2
    assert "is not finished" in capsys.readouterr().err and not (tmp_path / "x.tar.gz").exists()
