"""qntrpo record: a video of the episodes evaluate scores, its frames counted back from the file, and the
refusals (no GL backend, a wrong suffix) before anything is written."""

import json
import os
import subprocess

import pytest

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
