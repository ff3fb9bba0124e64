"""A self-contained model folder for sharing: ``qntrpo export RUN --out DIR``.

The folder holds what someone else needs to use, judge and cite the model, and nothing that could run
code on their machine:

* ``model.pt`` — the networks, the observation (and reward) normaliser, the config and the counters, in
  the checkpoint format ``QNTRPO.load`` reads with ``torch.load(weights_only=True)``; the environments'
  states of the run are left out (training on from it starts fresh episodes);
* ``config.json`` and ``progress.csv`` of the run, and ``learning-curve.png`` drawn from it;
* ``eval.json`` — a deterministic evaluation of the exported model, in the format of a report's cached
  evaluation (episodes, returns, their mean and standard deviation, the model's SHA-256);
* ``video.mp4`` — one evaluated episode, if this machine can render (``qntrpo record``); else left out;
* ``README.md`` — a model card in the Hugging Face Hub's format (YAML metadata with the evaluation as a
  ``model-index`` result, then what the model is and how to load it).

``QNTRPO.load(DIR)``, ``qntrpo evaluate DIR`` and ``qntrpo record DIR`` accept the folder. It is built in a
temporary folder beside DIR and renamed when complete. Uploading is left to ``huggingface_hub``
(``upload_folder``).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .engine.agent import PolicyOptimizer
from .errors import ConfigError
from .io import DIRECTORY_MODE, atomic_write_text, check_writable_directory, save_checkpoint
from .run import RunDirectory
from .sweeps.report import evaluate_run


@dataclass(frozen=True)
class Export:
    path: Path
    mean_return: float
    std_return: float
    episodes: int
    video: bool


def check_export(run_dir: str | Path, out: str | Path) -> Path:
    """The model file of ``run_dir``; refuses, before any work, a run without one or an ``out`` in the way."""
    run, out = RunDirectory(run_dir), Path(out)
    if not run.config_path.exists():
        raise ConfigError(f"{run.path} is not a qntrpo run directory (no config.json): give a run to export")
    if out.is_symlink():  # the folder is renamed into place: it would replace the link, never fill its target
        raise ConfigError(
            f"out {out} is a symbolic link (to {os.readlink(out)}): export into a new directory, or give the "
            f"directory it points to itself ({out.resolve()})",
            ("out",),
        )
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"{out} exists and is not an empty directory: export into a new directory", ("out",))
    check_writable_directory(out.parent, "export directory")
    return run.latest_model_path()


def export(
    run_dir: str | Path, out: str | Path, episodes: int = 10, video: bool = True, env: str | None = None
) -> Export:
    """Write the model folder of the run in ``run_dir`` to ``out`` (see the module docstring). ``env`` names
    the run's env id where it is ``module:EnvId``, allowing its module to be imported (as for
    :meth:`~qntrpo.engine.agent.PolicyOptimizer.load`)."""
    from .sweeps.plot import plot_runs

    model_path = check_export(run_dir, out)
    run, out = RunDirectory(run_dir), Path(out)
    agent = PolicyOptimizer.load(model_path, env=env)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        state = agent.state_dict()
        state["sampler"] = None  # the run's env states stay with the run
        save_checkpoint(staging / "model.pt", state)
        shutil.copyfile(run.config_path, staging / "config.json")
        shutil.copyfile(run.progress_path, staging / "progress.csv")
        plot_runs([run.path], staging / "learning-curve.png", title=f"{agent.algo} on {agent.env_id}")
        named = () if env is None else (env,)
        result = evaluate_run(RunDirectory(staging), episodes, named)  # the exported file, as a report evaluates it
        filmed = video and _film(agent, staging / "video.mp4")
        atomic_write_text(staging / "README.md", model_card(run.read_config(), result, agent.env_steps, filmed))
        staging.chmod(DIRECTORY_MODE)  # shared as a folder made by hand would be, not mkdtemp's 0700
        if out.exists():
            out.rmdir()  # empty, checked above
        os.replace(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return Export(out, result["mean_return"], result["std_return"], episodes, filmed)


def _film(agent: PolicyOptimizer, path: Path) -> bool:
    """One evaluated episode as a video, if this machine renders; False (and no file) if it cannot."""
    from .integrations.record import record

    try:
        record(agent, path, episodes=1)
    except (ConfigError, OSError):
        return False
    return True


def model_card(config: dict[str, Any], result: dict[str, Any], env_steps: int, video: bool) -> str:
    """The folder's README.md: Hugging Face Hub metadata, then the model, its result and how to use it."""
    algo, env_id = config["algo"], config["env_id"]
    from .algos import REGISTRY

    name = REGISTRY[algo].title if algo in REGISTRY else algo
    score = f"{result['mean_return']:.2f} +/- {result['std_return']:.2f}"
    metadata = "\n".join(
        [
            "---",
            "library_name: qntrpo",
            "tags:",
            f"- {env_id}",
            "- deep-reinforcement-learning",
            "- reinforcement-learning",
            f"- {algo}",
            "model-index:",
            f"- name: {name}",
            "  results:",
            "  - task:",
            "      type: reinforcement-learning",
            "      name: reinforcement-learning",
            "    dataset:",
            f"      name: {env_id}",
            f"      type: {env_id}",
            "    metrics:",
            "    - type: mean_reward",
            f"      value: {score}",
            "      name: mean_reward",
            "      verified: false",
            "---",
        ]
    )
    settings = "\n".join(f"| `{k}` | `{json.dumps(v)}` |" for k, v in config["hyperparameters"].items())
    preset = f", preset {config['preset']}" if config.get("preset") else ""
    filmed = "\nOne evaluated episode: [video.mp4](video.mp4).\n" if video else ""
    body = f"""
# {name} on {env_id}

A policy trained with qntrpo's {name} for {env_steps} environment steps (seed {config["seed"]}{preset}).
Deterministic evaluation (the Gaussian mean, the observation normaliser frozen): **{score}** over
{result["episodes"]} episodes (`eval.json`).

![learning curve](learning-curve.png)
{filmed}
## Use

```python
from qntrpo import {name}

model = {name}.load("path/to/this/folder")
action = model.predict(observation)  # raw observations; the folder's normaliser is applied
```

or `qntrpo evaluate path/to/this/folder --episodes 10`, `qntrpo record path/to/this/folder --out video.mp4`.
Loading never unpickles anything (`torch.load(weights_only=True)`).

## Settings

| setting | value |
|---|---|
{settings}
"""
    return metadata + "\n" + body
