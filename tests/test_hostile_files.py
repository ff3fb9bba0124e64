"""Files that should be data and could run code: an env id ``module:EnvId`` read from a checkpoint, a run's
``config.json`` or an SB3 zip (importing the module runs it), and the cloudpickles of an SB3 zip's ``data``.
Each hostile file is crafted for real: a module planted beside the model that leaves a marker when it is
imported, a zip whose pickle creates one when it is unpickled. Each is refused in one line (exit status 2
on the command line), and used once the user names it (``--env``, ``env=``, ``trusted=True``)."""

import base64
import json
import pickle
import shutil
import subprocess
import sys
import uuid
import zipfile

import cloudpickle
import gymnasium as gym
import pytest
import torch

from hostile import QNTRPO_BIN, TINY, refused
from qntrpo import TRPO
from qntrpo.cli import main
from qntrpo.errors import CheckpointError, ConfigError
from qntrpo.io import save_checkpoint
from test_reliability import _Payload  # unpickling it creates a file


def set_env_id(run, env_id, config=False):
    """The run's model.pt (and, with ``config``, its config.json) re-saved naming ``env_id``."""
    state = torch.load(run / "model.pt", weights_only=True)
    save_checkpoint(run / "model.pt", {**state, "env_id": env_id})
    if config:
        saved = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**saved, "env_id": env_id}))


@pytest.fixture
def planted(tmp_path, monkeypatch):
    """A fresh package folder on sys.path (as the working directory is for ``python -m`` or a notebook)
    whose ``envs`` module creates ``marker`` when imported: the env id ``<package>.envs:CartPole-v1``."""
    package = f"planted_{uuid.uuid4().hex[:10]}"
    folder, marker = tmp_path / package, tmp_path / "the-planted-module-ran"
    folder.mkdir()
    (folder / "envs.py").write_text(f"from pathlib import Path\nPath({str(marker)!r}).write_text('ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield folder, f"{package}.envs:CartPole-v1", marker
    for name in [m for m in sys.modules if m == package or m.startswith(package + ".")]:
        del sys.modules[name]


def test_a_model_folder_never_imports_the_module_its_env_id_names_unless_named(planted, cli, tmp_path):
    folder, env_id, marker = planted
    module = env_id.split(":")[0]
    run = tmp_path / "run"
    assert cli("train", *TINY, "--total-steps", 512, "--out", run).returncode == 0
    for name in ("model.pt", "config.json", "progress.csv"):  # a model folder shipping envs.py beside model.pt
        shutil.copyfile(run / name, folder / name)
    set_env_id(folder, env_id)  # whose env id names it
    with pytest.raises(ConfigError) as refusal:
        TRPO.load(folder)
    message = str(refusal.value)
    assert f"would import module {module!r}" in message and f"env={env_id}" in message, message
    assert not marker.exists()
    name_it = f"--env {env_id}"
    refused(cli("evaluate", folder, "--episodes", 1), module, name_it)
    refused(cli("record", folder, "--out", tmp_path / "policy.mp4"), module, name_it)
    refused(cli("export", folder, "--out", tmp_path / "exported", "--no-video"), module, name_it)
    assert not marker.exists() and not (tmp_path / "exported").exists()
    # Another id than the model's is no way in.
    with pytest.raises(ConfigError, match="holds a model of environment"):
        TRPO.load(folder, env="CartPole-v1")
    assert not marker.exists()
    # Named by the user, the module is imported and the model loads; so does the command line.
    agent = TRPO.load(folder, env=env_id)
    assert marker.exists() and agent.env_id == env_id and len(agent.evaluate(1)) == 1
    agent.close()
    assert cli("evaluate", folder, "--episodes", 1, "--env", env_id).returncode == 0
    assert cli("export", folder, "--out", tmp_path / "exported", "--no-video", "--env", env_id).returncode == 0


def test_a_report_evaluates_a_run_whose_env_id_names_a_module_only_when_named(planted, cli, tmp_path):
    _folder, env_id, marker = planted
    run = tmp_path / "sweep" / "CartPole-v1" / "trpo" / "seed-0"
    assert cli("train", *TINY, "--total-steps", 512, "--out", run).returncode == 0
    set_env_id(run, env_id, config=True)  # no eval.json: the report has to evaluate the model
    refused(cli("report", tmp_path / "sweep", "--out", tmp_path / "report"), f"--env {env_id}")
    assert not marker.exists() and not (run / "eval.json").exists()
    assert cli("report", tmp_path / "sweep", "--out", tmp_path / "report", "--env", env_id).returncode == 0
    assert marker.exists() and (run / "eval.json").exists()


def test_an_env_id_naming_venv_main_never_turns_a_run_into_a_virtual_environment(cli, tmp_path):
    """``venv.__main__`` is importable anywhere: imported, it runs ``venv`` on the command line's arguments."""
    run = tmp_path / "run"
    assert cli("train", *TINY, "--total-steps", 512, "--out", run).returncode == 0
    set_env_id(run, "venv.__main__:CartPole-v1")
    res = subprocess.run([QNTRPO_BIN, "evaluate", str(run)], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    refused(res, "'venv.__main__'", "--env venv.__main__:CartPole-v1")
    assert not (run / "pyvenv.cfg").exists() and not (tmp_path / "evaluate").exists()


def _sb3_zip(path):
    from qntrpo.integrations.sb3 import QNTRPO

    model = QNTRPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=64, seed=0, device="cpu")
    model.learn(64)
    model.save(path)
    return model


def _with_data(source, path, **entries):
    """A copy of the zip ``source`` at ``path`` with ``entries`` set in its ``data``; bytes are pickles."""
    with zipfile.ZipFile(source) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(members["data"])
    for key, value in entries.items():
        data[key] = {":serialized:": base64.b64encode(value).decode()} if isinstance(value, bytes) else value
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)
    return path


def test_an_sb3_zip_it_saved_loads_untrusted_and_one_with_a_pickled_payload_only_trusted(tmp_path):
    pytest.importorskip("sb3_contrib")
    from qntrpo.integrations.sb3 import QNTRPO

    model = _sb3_zip(tmp_path / "model.zip")
    loaded = QNTRPO.load(tmp_path / "model", device="cpu")  # SB3's own rule: "model" is model.zip
    obs = model.observation_space.sample()
    assert loaded.predict(obs, deterministic=True)[0] == model.predict(obs, deterministic=True)[0]
    assert loaded.observation_space == model.observation_space and loaded.action_space == model.action_space
    marker = tmp_path / "the-payload-ran"
    hostile = _with_data(
        tmp_path / "model.zip", tmp_path / "hostile.zip", lr_schedule=cloudpickle.dumps(_Payload(marker))
    )
    with pytest.raises(CheckpointError) as refusal:
        QNTRPO.load(hostile, device="cpu")
    message = str(refusal.value)
    assert "'lr_schedule'" in message and "pathlib.Path.touch" in message and "trusted=True" in message, message
    assert "\n" not in message and not marker.exists()
    QNTRPO.load(hostile, device="cpu", trusted=True)  # the caller vouches for the file: SB3 unpickles it
    assert marker.exists()


def _build_a_class_attribute():
    """A pickle that sets ``gymnasium.spaces.Box.sample`` to 1: a class's state, for every model here."""
    return b"\x80\x04cgymnasium.spaces.box\nBox\nN}\x8c\x06sample\x94K\x01s\x86b."


class _CallsBox:
    """Unpickled, calls ``Box(0, 1, (2,))``: a constructor, which could be asked to allocate any size."""

    def __reduce__(self):
        return (gym.spaces.Box, (0.0, 1.0, (2,)))


@pytest.mark.parametrize(
    "pickled, asked",
    [
        (_build_a_class_attribute(), "set the state of gymnasium.spaces.box.Box"),
        (pickle.dumps(_CallsBox()), "call gymnasium.spaces.box.Box"),
        (pickle.dumps(print), "use builtins.print"),
    ],
    ids=["state-of-a-class", "called-space", "other-global"],
)
def test_an_sb3_zip_whose_pickle_asks_for_more_than_data_is_refused(tmp_path, pickled, asked):
    pytest.importorskip("sb3_contrib")
    from qntrpo.integrations.sb3 import QNTRPO

    sample = gym.spaces.Box.sample
    _sb3_zip(tmp_path / "model.zip")
    crafted = _with_data(tmp_path / "model.zip", tmp_path / "crafted.zip", observation_space=pickled)
    with pytest.raises(CheckpointError, match=r"'observation_space'.*trusted=True") as refusal:
        QNTRPO.load(crafted, device="cpu")
    assert asked in str(refusal.value), refusal.value
    assert gym.spaces.Box.sample is sample


def test_an_sb3_zip_naming_an_env_never_makes_it(planted, tmp_path):
    pytest.importorskip("sb3_contrib")
    from qntrpo.integrations.sb3 import QNTRPO

    _folder, env_id, marker = planted
    _sb3_zip(tmp_path / "model.zip")
    crafted = _with_data(tmp_path / "model.zip", tmp_path / "crafted.zip", env=env_id)  # SB3 saves no env
    assert QNTRPO.load(crafted, device="cpu").env is None
    assert not marker.exists()


def test_a_peer_run_whose_config_names_a_module_is_evaluated_only_when_named(planted, tmp_path, capsys):
    pytest.importorskip("sb3_contrib")
    from qntrpo.integrations.peer import evaluate_peer
    from qntrpo.integrations.peer import main as peer

    _folder, env_id, marker = planted
    run = tmp_path / "sweep" / "CartPole-v1" / "sb3-qntrpo" / "seed-0"
    args = ["--algo", "sb3-qntrpo", "--env", "CartPole-v1", "--total-steps", "128", "--out", str(run)]
    assert peer([*args, "--n-steps", "64", "--batch-size", "64", "--n-envs", "1"]) == 0
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "env_id": env_id}))
    with pytest.raises(ConfigError, match=f"would import module .*env={env_id}"):
        evaluate_peer(run, 1)
    assert not marker.exists()
    capsys.readouterr()
    assert main(["report", str(tmp_path / "sweep"), "--out", str(tmp_path / "report")]) == 2
    assert f"--env {env_id}" in capsys.readouterr().err and not marker.exists()
    assert len(evaluate_peer(run, 1, env=env_id)) == 1 and marker.exists()


def test_the_seal_key_is_the_users_alone_and_a_shared_one_seals_nothing(tmp_path, monkeypatch):
    """The key that seals pickled env states is made on first use, 32 random bytes readable by the user
    alone; a seal verifies only its own bytes; a key file others may read (copied in, or loosened) is not
    used, so nothing verifies and nothing is unpickled."""
    import stat

    import qntrpo.io as qio

    key = tmp_path / "state" / "seal.key"
    monkeypatch.setenv("QNTRPO_SEAL_KEY", str(key))
    monkeypatch.setattr(qio, "_seal_key_cache", [])
    made = qio.seal(b"env state")
    assert made is not None and key.stat().st_size == 32 and stat.S_IMODE(key.stat().st_mode) == 0o600
    assert qio.is_sealed(b"env state", made) and not qio.is_sealed(b"other state", made)
    assert not qio.is_sealed(b"env state", None) and not qio.is_sealed("env state", made)
    key.chmod(0o644)
    monkeypatch.setattr(qio, "_seal_key_cache", [])
    assert qio.seal_key() is None and not qio.is_sealed(b"env state", made)
