"""Videos of a trained policy: ``qntrpo record RUN --out FILE.mp4``.

The episodes are those ``qntrpo evaluate`` scores (the deterministic policy, the observation normaliser
frozen, the same seeds), rendered by Gymnasium (``render_mode="rgb_array"``) and encoded as H.264 by
ffmpeg through ``imageio`` (the ``video`` extra). MuJoCo renders without a display through EGL: when
neither ``MUJOCO_GL`` nor ``DISPLAY`` is set, ``MUJOCO_GL=egl`` is chosen. Rendering is tried on one
frame before anything is written, so that a machine without a working GL backend gets one line, not a
half-written file. The video is written next to its final name and moved there when complete.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..engine.agent import PolicyOptimizer
from ..errors import ConfigError, WriteError
from ..io import FILE_MODE, check_writable_directory
from ..policy.envs import make_env


@dataclass(frozen=True)
class Recording:
    path: Path
    frames: int
    width: int
    height: int
    fps: float
    returns: list[float]


def choose_gl_backend() -> None:
    """``MUJOCO_GL=egl`` for headless machines, unless the user chose a backend or has a display."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def check_recordable(env_id: str, out: Path) -> float:
    """Refuse, before any work, an output that is not an ``.mp4`` file in a writable place, a missing
    video extra, or an environment that cannot render here; returns the environment's frame rate."""
    if out.suffix.lower() != ".mp4":
        raise ConfigError(f"the video {out} must be an .mp4 file: give --out NAME.mp4", ("out",))
    if out.is_dir():
        raise ConfigError(f"the video {out} is a directory: give --out NAME.mp4", ("out",))
    check_writable_directory(out.parent, "video directory")
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        raise ConfigError("recording needs imageio and ffmpeg: pip install 'qntrpo[video]'") from None
    choose_gl_backend()
    try:
        with warnings.catch_warnings():  # GLFW warns on stderr before it fails; the error below says it all
            warnings.simplefilter("ignore")
            env = make_env(env_id, render_mode="rgb_array")
            try:
                env.reset(seed=0)
                frame = env.render()
            finally:
                env.close()
    except Exception as exc:  # GL and driver errors come in many types; each is the same problem here
        backend = os.environ.get("MUJOCO_GL", "the default")
        message = " ".join(str(exc).split())[:200] or type(exc).__name__
        raise ConfigError(
            f"{env_id} cannot render here with MUJOCO_GL={backend} ({message}): "
            "set MUJOCO_GL to a backend this machine has (egl, osmesa or glfw with a display)",
        ) from None
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        raise ConfigError(f"{env_id} renders no RGB frames (got {type(frame).__name__}): it cannot be recorded")
    return float(env.metadata.get("render_fps") or 30)


def record(
    agent: PolicyOptimizer, out: str | Path, episodes: int = 1, seed: int | None = None, fps: float | None = None
) -> Recording:
    """Film ``episodes`` deterministic episodes of ``agent`` into the ``.mp4`` file ``out``."""
    import imageio.v2 as imageio

    out = Path(out)
    native_fps = check_recordable(agent.env_id, out)
    fps = native_fps if fps is None else fps
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=out.parent, prefix=f".{out.stem}.", suffix=".tmp.mp4")
    os.close(fd)
    tmp, shape, frames = Path(name), (0, 0), 0
    try:
        # macro_block_size 1 keeps the env's own frame size (H.264 wants even sides; MuJoCo's are)
        writer: Any = imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1)
        with writer:  # imageio's ffmpeg writer (its type stubs name only the base class)

            def on_frame(frame: np.ndarray) -> None:
                nonlocal shape, frames
                writer.append_data(frame)
                shape, frames = frame.shape[:2], frames + 1

            returns = agent.evaluate(episodes, seed=seed, on_frame=on_frame)
        tmp.chmod(FILE_MODE)  # mkstemp's 0600 would keep the video from anyone else
        os.replace(tmp, out)
    except OSError as exc:
        raise WriteError(str(out), exc) from None
    finally:
        tmp.unlink(missing_ok=True)
    return Recording(out, frames, int(shape[1]), int(shape[0]), fps, returns)
