"""Sharing a model: qntrpo record (a video of the episodes evaluate scores, its frames counted back from the
file; no GL backend or a wrong suffix refused before anything is written) and qntrpo export (a model folder
that loads, evaluates and records like the run it came from)."""

import json
import os
import subprocess

import numpy as np
import pytest
import yaml

from qntrpo import TRPO
from qntrpo.io import load_checkpoint
from test_cli import QNTRPO_BIN, qntrpo

imageio = pytest.importorskip("imageio.v2")
pytest.importorskip("imageio_ffmpeg")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run = tmp_path_factory.mktemp("record") / "run"
    res = qntrpo(
        "train", "--env", "InvertedPendulum-v5", "--algo", "trpo", "--total-steps", 1024, "--batch-size", 512,
        "--n-envs", 2, "--out", run, "--no-progress",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return run


def test_a_video_has_one_frame_per_state_of_the_evaluated_episodes(trained, tmp_path):
    video = tmp_path / "policy.mp4"
    res = qntrpo("record", trained, "--out", video, "--episodes", 2, "--seed", 5)
    assert res.returncode == 0, res.stderr
    scored = json.loads(qntrpo("evaluate", trained, "--episodes", 2, "--seed", 5, "--json").stdout)
    # InvertedPendulum-v5 pays 1 for every step but the terminating one: an episode of return R has R + 1
    # steps, hence R + 2 frames with the reset's.
    expected = sum(int(r) + 2 for r in scored["returns"])
    reader = imageio.get_reader(video)
    try:
        assert reader.count_frames() == expected
        assert reader.get_meta_data()["size"] == (480, 480)
        assert reader.get_meta_data()["fps"] == 25  # InvertedPendulum-v5's render_fps
    finally:
        reader.close()
    assert f"{expected} frames of 480×480" in res.stdout
    assert [p.name for p in tmp_path.iterdir()] == ["policy.mp4"]  # no temporary left beside it


@pytest.mark.parametrize(
    "environ, out, needle",
    [
        ({"MUJOCO_GL": "glfw", "DISPLAY": ""}, "policy.mp4", "MUJOCO_GL=glfw"),
        ({}, "policy.gif", ".mp4"),
    ],
)
def test_what_cannot_be_recorded_is_refused_in_one_line_with_nothing_written(trained, tmp_path, environ, out, needle):
    env = {**os.environ, **environ}
    res = subprocess.run(
        [QNTRPO_BIN, "record", str(trained), "--out", str(tmp_path / out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().count("\n") == 0 and needle in res.stderr, res.stderr
    assert not list(tmp_path.iterdir())


def test_an_exported_folder_is_the_model_with_its_card_curve_evaluation_and_video(trained, tmp_path):
    shared = tmp_path / "shared"
    res = qntrpo("export", trained, "--out", shared, "--episodes", 4)
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shared"]  # built beside, renamed when complete
    files = {p.name for p in shared.iterdir()}
    assert files == {
        "model.pt",
        "config.json",
        "progress.csv",
        "learning-curve.png",
        "eval.json",
        "video.mp4",
        "README.md",
    }
    assert load_checkpoint(shared / "model.pt")["sampler"] is None

    scored = json.loads((shared / "eval.json").read_text())
    again = json.loads(qntrpo("evaluate", shared, "--episodes", 4, "--json").stdout)
    original = json.loads(qntrpo("evaluate", trained, "--episodes", 4, "--json").stdout)
    assert scored["returns"] == again["returns"] == original["returns"]

    card = (shared / "README.md").read_text()
    metadata = yaml.safe_load(card.split("---")[1])
    assert metadata["library_name"] == "qntrpo" and "InvertedPendulum-v5" in metadata["tags"]
    metric = metadata["model-index"][0]["results"][0]["metrics"][0]
    assert metric["value"] == f"{scored['mean_return']:.2f} +/- {scored['std_return']:.2f}"

    obs = np.random.default_rng(0).normal(size=(5, 4))
    np.testing.assert_array_equal(TRPO.load(shared).predict(obs), TRPO.load(trained / "model.pt").predict(obs))
    assert qntrpo("record", shared, "--out", tmp_path / "again.mp4").returncode == 0

    refused = qntrpo("export", trained, "--out", shared)
    assert refused.returncode == 2 and "not an empty directory" in refused.stderr
