"""--tensorboard: progress columns as TensorBoard scalars, the settings once, and a resume that leaves no
duplicate step; read back with TensorBoard's own event reader."""

import subprocess

import pandas as pd
import pytest

from test_cli import QNTRPO_BIN, in_process

pytest.importorskip("tensorboard")

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

TRAIN = ["train", "--env", "CartPole-v1", "--algo", "qntrpo", "--batch-size", 256, "--n-envs", 2, "--no-progress"]


def _events(log_dir):
    events = EventAccumulator(str(log_dir), size_guidance={"scalars": 0, "tensors": 0})
    events.Reload()
    return events


def test_every_progress_column_is_a_scalar_at_its_env_step_and_a_resume_purges_what_it_redoes(tmp_path, capsys):
    out, board = tmp_path / "run", tmp_path / "tb"
    code, err = in_process(
        capsys, *TRAIN, "--total-steps", 768, "--checkpoint-every", 2, "--out", out, "--tensorboard", board
    )
    assert code == 0, err
    # A run killed after iteration 3 was logged but before its checkpoint landed: resume goes back to
    # iteration 2, and TensorBoard must not keep the first try of iteration 3 beside the second.
    (out / "model.pt").unlink()
    (out / "checkpoints" / "iter-000003.pt").unlink()
    code, err = in_process(
        capsys, *TRAIN, "--total-steps", 1024, "--checkpoint-every", 2, "--out", out, "--resume", "--tensorboard", board
    )
    assert code == 0, err

    log_dir = board / "CartPole-v1" / "qntrpo" / "seed-0"
    assert len(list(log_dir.glob("events.out.tfevents.*"))) == 2
    events = _events(log_dir)
    progress = pd.read_csv(out / "progress.csv")
    assert list(progress["env_steps"]) == [256, 512, 768, 1024]
    tags = set(events.Tags()["scalars"])
    assert {"rollout/return_mean", "train/kl", "train/bfgs_updates", "time/iteration_seconds"} <= tags
    for tag, column in [("rollout/return_mean", "return_mean"), ("train/kl", "kl"), ("train/steps_gd", "steps_gd")]:
        scalars = events.Scalars(tag)
        assert [s.step for s in scalars] == [256, 512, 768, 1024], tag
        assert [s.value for s in scalars] == pytest.approx(list(progress[column]), rel=1e-6, nan_ok=True), tag
    assert len(events.Tensors("settings/text_summary")) == 1  # the settings, written once by the first run
    hparams = events.SummaryMetadata("_hparams_/session_start_info").plugin_data
    assert hparams.plugin_name == "hparams" and b"max_radius" in hparams.content


def test_an_unwritable_tensorboard_directory_is_refused_before_any_work(tmp_path, capsys):
    code, err = in_process(capsys, *TRAIN, "--total-steps", 256, "--out", tmp_path / "run", "--tensorboard", "/proc/x")
    assert code == 2
    assert err.strip().count("\n") == 0 and "/proc/x" in err, err
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_sweep_logs_our_runs_and_the_sb3_peer_side_by_side(tmp_path):
    pytest.importorskip("sb3_contrib")
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        "envs: [CartPole-v1]\nalgos:\n  trpo: {}\n  sb3-trpo: {n_steps: 128}\nseeds: [0]\ntotal_steps: 512\n"
        "batch_size: 256\nn_envs: 2\ntensorboard: tb\n"
    )
    res = subprocess.run(
        [QNTRPO_BIN, "sweep", spec, "--out", "sweep", "--workers", "2"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr + res.stdout
    ours, peer = (_events(tmp_path / "tb" / "CartPole-v1" / label / "seed-0") for label in ("trpo", "sb3-trpo"))
    assert [s.step for s in ours.Scalars("rollout/return_mean")] == [256, 512]
    assert {"rollout/ep_rew_mean", "train/kl_divergence_loss"} <= set(peer.Tags()["scalars"])
