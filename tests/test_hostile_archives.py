"""The attacker's side of archives and specs: what someone else made is data, never code.

A sweep archive (``qntrpo unpack``), a spec and a sweep directory may all come from elsewhere. Each test
here crafts one the way an attacker would — from a real packed sweep of a tiny CartPole run, with real
files — and runs the real command line on it: every refusal is exit status 2 and one line, before anything
is written (no ``--out``, no staging directory, no parent made), and nothing planted is ever imported or
unpickled.
"""

import copy
import gzip
import hashlib
import io
import json
import os
import pickle
import shutil
import subprocess
import sys
import tarfile
import textwrap
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from qntrpo.cli import main
from qntrpo.run import RunDirectory
from test_sweep import QNTRPO_BIN

RUN = "CartPole-v1/trpo/seed-0"
ABSOLUTE = "/tmp/qntrpo-hostile-absolute"
SPEC = """
envs: [CartPole-v1]
algos: [trpo]
seeds: [0]
total_steps: 256
batch_size: 128
n_envs: 2
checkpoint_every: 1
eval_episodes: 1
budgets: [128]
"""


def plant_package(directory: Path, marker: Path) -> None:
    """A ``qntrpo`` package in ``directory`` that, if ever imported, writes ``marker``."""
    (directory / "qntrpo").mkdir(parents=True)
    (directory / "qntrpo" / "__init__.py").write_text(f"open({str(marker)!r}, 'w').close()\n")


@pytest.fixture(scope="module")
def packed(tmp_path_factory):
    """A one-run CartPole sweep made into a directory holding a planted ``qntrpo/`` package, then packed:
    the archive, its manifest and its members, for the tests to craft hostile versions of."""
    root = tmp_path_factory.mktemp("hostile")
    (root / "spec.yaml").write_text(SPEC)
    sweep, marker = root / "sweep", root / "planted-package-was-imported"
    plant_package(sweep, marker)
    swept = subprocess.run(
        [QNTRPO_BIN, "sweep", str(root / "spec.yaml"), "--out", str(sweep)], capture_output=True, text=True, timeout=300
    )
    archive = root / "sweep.tar.gz"
    res = subprocess.run([QNTRPO_BIN, "pack", str(sweep), "--out", str(archive)], capture_output=True, text=True)
    assert res.returncode == 0, swept.stdout + swept.stderr + res.stderr
    with tarfile.open(archive) as tar:
        members = [(m.name, tar.extractfile(m).read()) for m in tar.getmembers()]
    assert members[0][0] == "MANIFEST.json"
    return SimpleNamespace(
        sweep=sweep,
        swept=swept,
        marker=marker,
        archive=archive,
        manifest=json.loads(members[0][1]),
        members=members[1:],
    )


def craft(path: Path, manifest, members) -> Path:
    """Write a .tar.gz of ``manifest`` (an object as JSON, bytes as they are, None for no manifest) first,
    then ``members``: (name, bytes) pairs or TarInfo headers written as they are (links, directories)."""
    entries = [] if manifest is None else [("MANIFEST.json", manifest)]
    with tarfile.open(path, "w:gz") as tar:
        for entry in [*entries, *members]:
            if isinstance(entry, tarfile.TarInfo):
                tar.addfile(entry)
                continue
            name, data = entry
            data = data if isinstance(data, bytes) else json.dumps(data).encode()
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


def listed(manifest: dict, name: str, data: bytes) -> None:
    """Add ``name`` to ``manifest``'s files, with its true size and checksum."""
    manifest["files"][name] = {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def refused_in_one_line(capsys, archive: Path, tmp_path: Path, needle: str) -> str:
    """Unpack ``archive`` into a path whose parents do not exist yet; check it is refused with exit status
    2 in one line holding ``needle``, and that nothing at all was written: ``tmp_path`` holds what it held."""
    out = tmp_path / "new" / "parent" / "out"
    before = sorted(tmp_path.rglob("*"))
    capsys.readouterr()
    assert main(["unpack", str(archive), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
    assert not (tmp_path / "new").exists()  # no out, no staging directory, no parent made
    assert sorted(tmp_path.rglob("*")) == before
    return lines[0]


def test_the_archive_the_crafted_ones_start_from_unpacks_with_its_state_marked_as_from_elsewhere(
    packed, tmp_path, capsys
):
    archive = craft(tmp_path / "same.tar.gz", packed.manifest, packed.members)
    out = tmp_path / "out"
    assert main(["unpack", str(archive), "--out", str(out)]) == 0
    run = out / RUN
    assert (run / "model.pt").read_bytes() == max((run / "checkpoints").glob("iter-*.pt")).read_bytes()
    marked = json.loads((run / ".untrusted").read_text())
    assert marked == sorted(["model.pt", *(f"checkpoints/{p.name}" for p in (run / "checkpoints").iterdir())])
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == 0o777 & ~umask  # not mkdtemp's 0700
    assert not (out / "qntrpo").exists() and not list(tmp_path.glob(".*unpacking*"))


def _with_member(name, in_manifest=True, data=b"open('/tmp/qntrpo-hostile-ran', 'w')\n"):
    def change(manifest, members):
        if in_manifest:
            listed(manifest, name, data)
        return manifest, [*members, (name, data)]

    return change


def _rename_run(path):
    def change(manifest, members):
        manifest["runs"][0]["path"] = path
        manifest["files"] = {n.replace(RUN, path): entry for n, entry in manifest["files"].items()}
        return manifest, [(n.replace(RUN, path), data) for n, data in members]

    return change


def _replace_member(name, make):
    def change(manifest, members):
        return manifest, [make(n, data) if n == f"{RUN}/{name}" else (n, data) for n, data in members]

    return change


def _link(kind):
    def make(name, data):
        info = tarfile.TarInfo(name)
        info.type, info.linkname = kind, "/etc/passwd"
        return info

    return make


def _flipped(name, data):
    return name, bytes([data[0] ^ 1]) + data[1:]


def _longer(name, data):
    return name, data + b"1,2\n"


def _member_now(name, data):
    """``name`` of the run replaced by ``data``, listed with its true size and checksum: a consistent archive
    whose member says something else."""

    def change(manifest, members):
        listed(manifest, f"{RUN}/{name}", data)
        return manifest, [(n, data if n == f"{RUN}/{name}" else d) for n, d in members]

    return change


DEEP = b"[" * 200_000 + b"]" * 200_000  # json.loads recurses once a level: a RecursionError unbounded


def _checkpoint_now(make):
    """The run's checkpoint replaced by ``make(its bytes)``, listed with its true size and checksum."""

    def change(manifest, members):
        name = next(n for n, _ in members if "/checkpoints/" in n)
        data = make(dict(members)[name])
        listed(manifest, name, data)
        return manifest, [(n, data if n == name else d) for n, d in members]

    return change


def _saved(state):
    buffer = io.BytesIO()
    torch.save(state, buffer)
    return buffer.getvalue()


def _with_critic_bytes(data):
    state = torch.load(io.BytesIO(data), weights_only=True)
    return _saved({**state, "critic": {"payload": pickle.dumps(_Payload("/tmp/qntrpo-hostile-ran"))}})


def _spec_now(text):
    """The archive's spec.yaml replaced by ``text``, listed with its true size and checksum."""

    def change(manifest, members):
        data = text.encode()
        listed(manifest, "spec.yaml", data)
        return manifest, [(n, data if n == "spec.yaml" else d) for n, d in members]

    return change


LAUGHS = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{b}: &{b} [{', '.join([f'*{a}'] * 10)}]\n" for a, b in zip("abcdefgh", "bcdefghi")
)  # nine lines, 10**9 values once its aliases are expanded
VALUES = ", ".join(str(0.01 * i) for i in range(1, 21))
GRID = ", ".join(f"{key}: [{VALUES}]" for key in ("max_kl", "gamma", "gae_lambda", "cg_damping"))  # 160,000 labels


def _without_checkpoints(manifest, members):
    manifest["files"] = {n: e for n, e in manifest["files"].items() if "/checkpoints/" not in n}
    return manifest, [(n, data) for n, data in members if "/checkpoints/" not in n]


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        pytest.param(_with_member("../x"), "'../x' is neither spec.yaml nor inside a run", id="dotdot-listed"),
        pytest.param(_with_member("../x", False), "'../x' is not one its MANIFEST.json lists", id="dotdot"),
        pytest.param(_with_member(ABSOLUTE), f"{ABSOLUTE!r} is neither spec.yaml", id="absolute-listed"),
        pytest.param(_with_member(ABSOLUTE, False), f"{ABSOLUTE!r} is not one its MANIFEST.json", id="absolute"),
        pytest.param(_with_member(f"{RUN}/../../../../x"), "is not a file qntrpo pack writes", id="climbing-run-file"),
        pytest.param(_rename_run("../trpo/seed-0"), "has the env '..', not a safe name", id="run-dotdot"),
        pytest.param(
            _rename_run("../../escaped/trpo/seed-0"), "is not of the form <env>/<label>/seed-<s>", id="run-up"
        ),
        pytest.param(_rename_run("/tmp/trpo/seed-0"), "is not of the form <env>/<label>/seed-<s>", id="run-absolute"),
        pytest.param(_rename_run("/trpo/seed-0"), "has the env '', not a safe name (it is empty)", id="run-root"),
        pytest.param(
            _rename_run("CartPole-v1/.x/seed-0"), "label '.x', not a safe name (it starts with '.')", id="hidden"
        ),
        pytest.param(_rename_run("CartPole-v1/trpo/seed-x"), "ends in 'seed-x', not seed-<s>", id="run-seed"),
        pytest.param(
            _with_member("qntrpo/__init__.py", False), "'qntrpo/__init__.py' is not one its MANIFEST", id="package"
        ),
        pytest.param(_with_member("qntrpo/__init__.py"), "'qntrpo/__init__.py' is neither", id="package-listed"),
        pytest.param(_with_member(f"{RUN}/qntrpo/__init__.py"), "is not a file qntrpo pack writes", id="in-run"),
        pytest.param(_with_member(f"{RUN}/.untrusted", data=b"[]"), "is not a file qntrpo pack writes", id="marker"),
        pytest.param(_replace_member("progress.csv", _link(tarfile.SYMTYPE)), "is not a regular file", id="symlink"),
        pytest.param(_replace_member("progress.csv", _link(tarfile.LNKTYPE)), "is not a regular file", id="hardlink"),
        pytest.param(_replace_member("progress.csv", _flipped), "progress.csv does not match its checksum", id="flip"),
        pytest.param(_replace_member("progress.csv", _longer), "progress.csv' holds", id="longer"),
        pytest.param(lambda m, members: (m, [*members, members[-1]]), "appears twice", id="twice"),
        pytest.param(
            _member_now("config.json", b"[]"), "config.json holds a JSON list, not an object", id="config-list"
        ),
        pytest.param(_member_now("config.json", b"{algo"), "config.json is not valid JSON", id="config-not-json"),
        pytest.param(
            _member_now("config.json", b'{"algo": "trpo", "x": ' + DEEP + b"}"),
            f"{RUN}/config.json is nested more than 64 deep",
            id="config-deep",
        ),
        pytest.param(
            _with_member(f"{RUN}/eval.json", data=DEEP), "eval.json is nested more than 64 deep", id="eval-deep"
        ),
        pytest.param(_with_member(f"{RUN}/eval.json", data=b"[1]"), "eval.json holds a JSON list", id="eval-list"),
        pytest.param(
            _checkpoint_now(
                lambda data: _saved({"format": "qntrpo-checkpoint", "x": _Payload("/tmp/qntrpo-hostile-ran")})
            ),
            "iter-000002.pt holds Python objects other than tensors and numbers",
            id="checkpoint-pickle",
        ),
        pytest.param(
            _checkpoint_now(_with_critic_bytes),
            "iter-000002.pt holds raw bytes (['critic']['payload']), which a qntrpo checkpoint holds only as an env",
            id="checkpoint-bytes",
        ),
        pytest.param(_checkpoint_now(lambda data: data[:1000]), "iter-000002.pt is corrupt or truncated", id="torn"),
        pytest.param(_spec_now(LAUGHS), "holds more than 100000 values, its aliases expanded", id="spec-laughs"),
        pytest.param(_spec_now("[" * 10_000 + "]" * 10_000), "is nested more than 32 deep", id="spec-deep"),
        pytest.param(
            _spec_now(SPEC + "colour: red\n"),
            "its spec.yaml is not one qntrpo reads: unknown key 'colour' in spec spec.yaml",
            id="spec-unknown-key",
        ),
        pytest.param(
            _spec_now(SPEC.replace("algos: [trpo]", f"algos: {{trpo: {{grid: {{{GRID}}}}}}}")),
            "spec algos.trpo.grid makes more than 10000 labels",
            id="spec-grid",
        ),
        pytest.param(
            _member_now("config.json", b'{"algo": "sb3-trpo"}'),
            "is an 'sb3-trpo' run but holds the final state of another kind of run",
            id="config-other-kind",
        ),
        pytest.param(
            lambda m, members: (m, [(n, d) for n, d in members if not n.endswith("progress.csv")]),
            "1 of the files its MANIFEST.json lists are missing",
            id="missing",
        ),
    ],
)
def test_a_member_that_could_land_anywhere_but_its_place_is_refused_and_nothing_is_written(
    packed, tmp_path, capsys, change, needle
):
    manifest, members = change(copy.deepcopy(packed.manifest), list(packed.members))
    refused_in_one_line(capsys, craft(tmp_path / "crafted.tar.gz", manifest, members), tmp_path, needle)
    assert not Path(ABSOLUTE).exists() and not (tmp_path / "x").exists()


def _manifest_set(*path_and_value):
    *path, value = path_and_value

    def change(manifest, members):
        target = manifest
        for key in path[:-1]:
            target = target[key]
        if value is KeyError:
            del target[path[-1]]
        else:
            target[path[-1]] = value
        return manifest, members

    return change


def _some_file(manifest):
    return next(name for name in manifest["files"] if name.endswith("progress.csv"))


def _file_entry(key, value):
    def change(manifest, members):
        manifest["files"][_some_file(manifest)][key] = value
        return manifest, members

    return change


MALFORMED = [  # (how the manifest is changed, what the refusal says, the case's name)
    (lambda m, members: ([m], members), "holds a JSON list, not an object", "a-list"),
    (lambda m, members: (b"{not json", members), "is not valid JSON", "not-json"),
    (lambda m, members: (DEEP, members), "its MANIFEST.json is nested more than 64 deep", "deep"),
    (lambda m, members: (b'{"format": "\xff"}', members), "its MANIFEST.json is not UTF-8 text", "not-utf8"),
    (
        lambda m, members: (
            {**m, "files": {**m["files"], f"{RUN}/config.json": {"size": 2**21, "sha256": "0" * 64}}},
            members,
        ),
        f"lists '{RUN}/config.json' with 2097152 bytes, more than a config.json may be (1048576)",
        "config-huge",
    ),
    (lambda m, members: (b'{"format": 1, "format": 2}', members), "'format' is given twice", "json-twice"),
    (_manifest_set("format", "zip"), "names the format 'zip'", "format"),
    (_manifest_set("version", "1"), "gives the version '1', not a positive integer", "version-text"),
    (_manifest_set("version", True), "gives the version True", "version-bool"),
    (_manifest_set("version", 99), "has format version 99, newer than this qntrpo reads (1)", "version-newer"),
    (_manifest_set("files", KeyError), "has no 'files'", "no-files"),
    (_manifest_set("runs", KeyError), "has no 'runs'", "no-runs"),
    (_manifest_set("extra", 1), "has the unknown key 'extra'", "extra-key"),
    (_manifest_set("files", []), "files is not an object", "files-list"),
    (_manifest_set("runs", {}), "runs is not a non-empty list", "runs-object"),
    (_manifest_set("runs", []), "runs is not a non-empty list", "runs-empty"),
    (_manifest_set("runs", 0, "complete", KeyError), "not an object of path and complete", "run-no-complete"),
    (_manifest_set("runs", 0, "complete", "yes"), "and complete 'yes'", "run-complete-text"),
    (_manifest_set("runs", 0, "path", 7), "with path 7", "run-path-number"),
    (_manifest_set("runs", 0, RUN), f"lists the run {RUN!r}, not an object", "run-text"),
    (lambda m, members: ({**m, "runs": m["runs"] * 2}, members), f"lists the run {RUN!r} twice", "run-twice"),
    (_file_entry("size", "12"), "the size '12', not a non-negative integer", "size-text"),
    (_file_entry("size", -1), "the size -1", "size-negative"),
    (_file_entry("size", 5 * 2**30), "lists 5.0 GiB of files, more than qntrpo unpacks (ARCHIVE_LIMIT, 4 GiB)", "huge"),
    (_file_entry("sha256", "abc"), "the sha256 'abc', not 64 hexadecimal digits", "sha256"),
    (_file_entry("md5", "abc"), "not an object of size and sha256", "extra-file-key"),
    (_without_checkpoints, "is listed as complete but holds no final state", "complete-without-checkpoint"),
    (
        lambda m, members: ({**m, "files": {n: e for n, e in m["files"].items() if "config" not in n}}, members),
        f"its run {RUN!r} has no config.json",
        "no-config",
    ),
    (lambda m, members: (None, [members[0], ("MANIFEST.json", m), *members[1:]]), "its first member is", "second"),
]


@pytest.mark.parametrize(("change", "needle"), [pytest.param(c, n, id=case) for c, n, case in MALFORMED])
def test_a_malformed_manifest_is_refused_in_one_line_before_anything_is_written(
    packed, tmp_path, capsys, change, needle
):
    manifest, members = change(copy.deepcopy(packed.manifest), list(packed.members))
    refused_in_one_line(capsys, craft(tmp_path / "crafted.tar.gz", manifest, members), tmp_path, needle)


def test_an_out_that_is_a_symlink_a_file_or_a_full_directory_is_refused_before_the_archive_is_read(
    packed, tmp_path, capsys
):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "link").symlink_to(elsewhere)
    (tmp_path / "file").write_text("mine")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine").write_text("mine")
    missing = tmp_path / "no-such-archive.tar.gz"  # never opened: the out is refused first
    for out, needle in [("link", "is a symbolic link"), ("file", "not an empty directory"), ("full", "not an empty")]:
        assert main(["unpack", str(missing), "--out", str(tmp_path / out)]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], lines
    assert not list(elsewhere.iterdir()) and (tmp_path / "file").read_text() == "mine"
    assert sorted(p.name for p in (tmp_path / "full").iterdir()) == ["mine"]


def test_a_member_larger_than_its_manifest_says_is_refused_unread_and_a_large_one_is_never_held_in_memory(
    packed, tmp_path
):
    """50 MB of zeros in an archive of some 50 kB: once under a manifest that lists 10 bytes (refused from
    its header), once under one that lists its size but a wrong checksum (copied in chunks, then refused).
    The unpacking process's peak memory grows by far less than the member either way."""
    big = 50 * 2**20
    name = f"{RUN}/progress.csv"
    for case, size in [("lying", 10), ("honest", big)]:
        manifest = copy.deepcopy(packed.manifest)
        manifest["files"][name] = {"size": size, "sha256": "0" * 64}
        header = tarfile.TarInfo(name)
        header.size = big
        with tarfile.open(tmp_path / f"{case}.tar.gz", "w:gz") as tar, open("/dev/zero", "rb") as zeros:
            data = json.dumps(manifest).encode()
            info = tarfile.TarInfo("MANIFEST.json")
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
            tar.addfile(header, zeros)
            for member, data in packed.members:
                if member != name:
                    info = tarfile.TarInfo(member)
                    info.size = len(data)
                    tar.addfile(info, io.BytesIO(data))
        assert (tmp_path / f"{case}.tar.gz").stat().st_size < 2**20
    script = textwrap.dedent(
        """
        import contextlib, io, json, resource, sys
        import qntrpo.sweeps.archive
        from qntrpo.cli import main

        results = []
        for case in ("lying", "honest"):
            before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
            err = io.StringIO()
            with contextlib.redirect_stderr(err):
                code = main(["unpack", case + ".tar.gz", "--out", "new/" + case])
            grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - before
            results.append({"code": code, "err": err.getvalue(), "grown": grown})
        print(json.dumps(results))
        """
    )
    res = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    lying, honest = json.loads(res.stdout)
    assert lying["code"] == 2 and lying["err"].count("\n") == 1, lying
    assert f"holds {big} bytes, its MANIFEST.json lists 10" in lying["err"]
    assert honest["code"] == 2 and honest["err"].count("\n") == 1 and "does not match its checksum" in honest["err"]
    for result in (lying, honest):
        assert result["grown"] < 16 * 2**20, result  # the member is 50 MB
    assert not (tmp_path / "new").exists()


def test_a_planted_package_in_a_sweep_directory_is_never_imported_by_the_sweeps_runs(packed):
    assert packed.swept.returncode == 0, packed.swept.stdout + packed.swept.stderr
    assert (packed.sweep / RUN / "model.pt").exists()
    assert not packed.marker.exists()  # the runs started there, with -P: their cwd is not on sys.path
    with tarfile.open(packed.archive) as tar:
        assert not [name for name in tar.getnames() if "qntrpo/" in name]  # and pack did not take it along
    # The plant is live: a Python that does put its working directory on sys.path imports it.
    subprocess.run([sys.executable, "-c", "import qntrpo"], cwd=packed.sweep, check=True)
    assert packed.marker.exists()
    packed.marker.unlink()


class _Payload:
    """A pickle that, unpickled, creates ``path``: what a hostile model.zip or VecNormalize file can do."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_an_unpacked_peer_run_is_reported_from_its_json_but_never_unpickled(tmp_path, capsys):
    pytest.importorskip("sb3_contrib")
    control, marker = tmp_path / "control", tmp_path / "unpickled"
    pickle.loads(pickle.dumps(_Payload(control)))
    assert control.exists()  # the payload works where it is unpickled
    run = tmp_path / "theirs" / "CartPole-v1" / "sb3-trpo" / "seed-0"
    run.mkdir(parents=True)
    config = {"algo": "sb3-trpo", "label": "sb3-trpo", "env_id": "CartPole-v1", "seed": 0, "total_steps": 4096}
    (run / "config.json").write_text(json.dumps(config))
    (run / "progress.csv").write_text(
        "iteration,env_steps,episodes,return_mean,time_sampling,time_total\n1,2048,90,22.0,1.0,1.5\n"
        "2,4096,60,35.0,1.0,1.5\n"
    )
    (run / "model.zip").write_bytes(pickle.dumps(_Payload(marker)))
    (run / "model-vecnormalize.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    evaluation = {"episodes": 10, "returns": [30.0] * 10, "mean_return": 30.0, "std_return": 0.0}
    (run / "eval.json").write_text(json.dumps({**evaluation, "model_sha256": "0" * 64}))  # for another model
    assert main(["pack", str(tmp_path / "theirs"), "--out", str(tmp_path / "theirs.tar.gz")]) == 0
    assert main(["unpack", str(tmp_path / "theirs.tar.gz"), "--out", str(tmp_path / "ours")]) == 0
    unpacked = tmp_path / "ours" / "CartPole-v1" / "sb3-trpo" / "seed-0"
    assert (unpacked / "checkpoints" / "latest.zip").exists()  # a finished peer run resumes from its final state
    assert not list((tmp_path / "ours").rglob("*.pkl"))  # its VecNormalize statistics, a pickle, are not written
    capsys.readouterr()
    # Its eval.json is not for its model: the report would have to evaluate it, and refuses.
    assert main(["report", str(tmp_path / "ours"), "--out", str(tmp_path / "report")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "came from an archive" in lines[0] and "pickles" in lines[0], lines
    # Resuming it (a sweep with a larger budget runs exactly this) is refused the same way, before any work.
    cmd = [sys.executable, "-m", "qntrpo.integrations.peer", "--algo", "sb3-trpo", "--env", "CartPole-v1"]
    cmd += ["--total-steps", "8192", "--out", str(unpacked), "--resume"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "cannot resume" in lines[0] and "archive" in lines[0], lines
    # With an eval.json for its model, the report reads the JSON and loads nothing.
    digest = hashlib.sha256((unpacked / "model.zip").read_bytes()).hexdigest()
    (unpacked / "eval.json").write_text(json.dumps({**evaluation, "model_sha256": digest}))
    assert main(["report", str(tmp_path / "ours"), "--out", str(tmp_path / "report")]) == 0
    assert "| sb3-trpo | 1/1 |" in (tmp_path / "report" / "report.md").read_text()
    assert not marker.exists()


def test_an_unfinished_peer_run_unpacks_unfinished_with_its_checkpoint_where_it_was(tmp_path, capsys):
    """pack stores an unfinished peer run's latest checkpoint as its model.zip and statistics; unpacked, the
    model goes back to checkpoints/, marked, so that the run neither looks finished nor is resumed from it,
    and the statistics, a pickle, are checked against the manifest and not written."""
    run = tmp_path / "theirs" / "CartPole-v1" / "sb3-trpo" / "seed-0"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"algo": "sb3-trpo", "env_id": "CartPole-v1", "seed": 0}))
    (run / "progress.csv").write_text("iteration,env_steps,return_mean\n1,2048,22.0\n")
    (run / "checkpoints" / "latest.zip").write_bytes(b"a zip")
    (run / "checkpoints" / "latest-vecnormalize.pkl").write_bytes(b"a pickle")
    assert main(["pack", str(tmp_path / "theirs"), "--out", str(tmp_path / "theirs.tar.gz")]) == 0
    assert main(["unpack", str(tmp_path / "theirs.tar.gz"), "--out", str(tmp_path / "ours")]) == 0
    unpacked = RunDirectory(tmp_path / "ours" / "CartPole-v1" / "sb3-trpo" / "seed-0")
    assert not unpacked.is_complete() and (unpacked.checkpoint_dir / "latest.zip").read_bytes() == b"a zip"
    assert json.loads(unpacked.untrusted_path.read_text()) == ["checkpoints/latest.zip"]
    assert not list((tmp_path / "ours").rglob("*.pkl"))


def _spec(tmp_path, text):
    path = tmp_path / "spec.yaml"
    path.write_text(textwrap.dedent(text))
    return path


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            "envs: [CartPole-v1]\nalgos: {../evil: {algo: trpo}}\nseeds: [0]\ntotal_steps: 256\n",
            "the label under algos '../evil' is not a safe name (it holds '/')",
        ),
        (
            "envs: [CartPole-v1]\nalgos: {/tmp/evil: {algo: trpo}}\nseeds: [0]\ntotal_steps: 256\n",
            "the label under algos '/tmp/evil' is not a safe name",
        ),
        (
            "envs: [CartPole-v1]\nalgos: {'..': {algo: trpo}}\nseeds: [0]\ntotal_steps: 256\n",
            "'..' is not a safe name (it holds '..')",
        ),
        (
            f"envs: [CartPole-v1]\nalgos: {{{'a' * 101}: {{algo: trpo}}}}\nseeds: [0]\ntotal_steps: 256\n",
            "is not a safe name (it is 101 characters long)",
        ),
        (
            'envs: [CartPole-v1]\nalgos: {"a\\nb": {algo: trpo}}\nseeds: [0]\ntotal_steps: 256\n',
            "'a\\nb' is not a safe name (it holds '\\n')",
        ),
        (
            "envs: [/tmp/CartPole-v1]\nalgos: [trpo]\nseeds: [0]\ntotal_steps: 256\n",
            "the env id under envs '/tmp/CartPole-v1' is not a safe name",
        ),
        (
            "envs: [.CartPole-v1]\nalgos: [trpo]\nseeds: [0]\ntotal_steps: 256\n",
            "is not a safe name (it starts with '.')",
        ),
        (
            "envs: [CartPole-v1]\nalgos: {qntrpo: {grid: {curvature_test: [a/b]}}}\nseeds: [0]\ntotal_steps: 256\n",
            "the grid label of algos.qntrpo 'qntrpo--curvature_test=a/b' is not a safe name",
        ),
        (
            "envs: [CartPole-v1]\nalgos: [trpo]\nseeds: [0]\ntotal_steps: 256\nbatch_size: 128\nbatch_size: 256\n",
            "gives the key 'batch_size' twice in one mapping (lines 5 and 6): keep one",
        ),
        (
            "envs: [CartPole-v1]\nalgos:\n  trpo:\n    max_kl: 0.01\n    max_kl: 0.02\nseeds: [0]\ntotal_steps: 256\n",
            "gives the key 'max_kl' twice in one mapping (lines 4 and 5)",
        ),
    ],
)
def test_a_spec_whose_names_are_paths_or_whose_keys_are_given_twice_is_refused_in_one_line(
    tmp_path, capsys, text, needle
):
    out = tmp_path / "out"
    assert main(["sweep", str(_spec(tmp_path, text)), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
    assert not out.exists() and not (tmp_path / "evil").exists()


def test_a_key_merged_from_an_anchor_and_overridden_next_to_it_is_no_duplicate(tmp_path):
    from qntrpo.sweeps.spec import load_spec

    spec = load_spec(
        _spec(
            tmp_path,
            """
            envs: [CartPole-v1]
            algos:
              trpo: &base {algo: trpo, batch_size: 128, max_kl: 0.01}
              trpo-big: {<<: *base, batch_size: 256}
              qntrpo--max_radius=0.1--batch_size=2048: {algo: qntrpo}
            seeds: [0]
            total_steps: 256
            """,
        )
    )
    sizes = {c.label: (c.hyperparameters["batch_size"], c.hyperparameters.get("max_kl")) for c in spec.cells}
    assert sizes["trpo"] == (128, 0.01) and sizes["trpo-big"] == (256, 0.01)


def test_a_report_never_imports_the_env_module_a_sweep_directorys_spec_names(packed, tmp_path, capsys, monkeypatch):
    """The spec.yaml of an unpacked sweep is someone else's: ``qntrpo report`` reads its budgets, and never
    imports the module a ``module:EnvId`` id names (training on such an id would, by Gymnasium's rule)."""
    out = tmp_path / "out"
    assert main(["unpack", str(craft(tmp_path / "a.tar.gz", packed.manifest, packed.members)), "--out", str(out)]) == 0
    modules, marker = tmp_path / "modules", tmp_path / "module-was-imported"
    modules.mkdir()
    (modules / "planted_envs.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(modules))
    (out / "spec.yaml").write_text(SPEC.replace("envs: [CartPole-v1]", "envs: ['planted_envs:CartPole-v1']"))
    assert main(["report", str(out), "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "report.md").exists() and not marker.exists()
    # The control: a sweep of that spec (the user's own act) does import it, before any run starts.
    spec = tmp_path / "spec.yaml"
    spec.write_text((out / "spec.yaml").read_text())
    main(["sweep", str(spec), "--out", str(tmp_path / "swept"), "--until", "1"])
    assert marker.exists()


@pytest.mark.parametrize("label", ["../evil", "/tmp/evil", ".hidden", "a/b"])
def test_a_train_label_that_is_a_path_is_refused_before_any_work(tmp_path, capsys, label):
    out = tmp_path / "run"
    args = ["train", "--env", "CartPole-v1", "--algo", "trpo", "--total-steps", "64", "--out", str(out)]
    assert main([*args, "--label", label, "--tensorboard", str(tmp_path / "board")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--label" in lines[0] and "not a safe name" in lines[0], lines
    assert not out.exists() and not (tmp_path / "board").exists() and not (tmp_path / "evil").exists()


def _header(name, kind, size):
    """One 512-byte tar header block, as tarfile writes it."""
    info = tarfile.TarInfo(name)
    info.type, info.size = kind, size
    return info.tobuf(format=tarfile.USTAR_FORMAT)


def _blocks(data):
    return data + b"\0" * (-len(data) % tarfile.BLOCKSIZE)


def _members(entries):
    """The tar blocks of ``entries``, (name, bytes) pairs, each a regular file."""
    return b"".join(_header(name, tarfile.REGTYPE, len(data)) + _blocks(data) for name, data in entries)


def _raw_archive(path, *parts):
    """A .tar.gz of the tar blocks ``parts`` as they are, then the end-of-archive blocks."""
    path.write_bytes(gzip.compress(b"".join(parts) + b"\0" * 2 * tarfile.BLOCKSIZE, compresslevel=1))
    return path


PAX = "././@PaxHeader"


@pytest.mark.parametrize(
    ("where", "header", "needle"),
    [
        pytest.param(  # tarfile reads it whole and searches it in quadratic time (minutes unbounded, 3.11.7)
            "before",
            _header(PAX, tarfile.XHDTYPE, 2**20) + b"1" * 2**20,
            "it holds a tar extended header of 1048576 bytes, more than qntrpo pack writes (2048)",
            id="pax-digits-before-the-manifest",
        ),
        pytest.param(  # only the header is there: it is refused before tarfile would read 1 GiB into memory
            "after",
            _header(PAX, tarfile.XHDTYPE, 2**30) + b"1" * 2**16,
            "it holds a tar extended header of 1073741824 bytes, more than qntrpo pack writes (2048)",
            id="pax-of-a-gigabyte-after-the-manifest",
        ),
        pytest.param(
            "after",
            _header("././@LongLink", tarfile.GNUTYPE_LONGNAME, 2**20) + b"a" * 2**20,
            "it holds a tar extended header of 1048576 bytes",
            id="gnu-long-name",
        ),
        pytest.param(  # tarfile recurses once a chained header: a RecursionError unbounded
            "before",
            (_header(PAX, tarfile.XHDTYPE, 12) + _blocks(b"12 path=abc\n")) * 3000,
            "it holds a tar extended header after another, which qntrpo pack never writes",
            id="pax-chain",
        ),
        pytest.param(
            "before",
            _header(PAX, tarfile.XGLTYPE, 13) + _blocks(b"13 comment=x\n"),
            "it holds a global PAX header, which qntrpo pack never writes",
            id="global-pax",
        ),
    ],
)
def test_an_extended_tar_header_is_refused_by_its_size_before_tarfile_reads_it_and_nothing_is_left(
    packed, tmp_path, capsys, where, header, needle
):
    """The refusal names the header's size (or kind), read from its 512-byte block: tarfile never reads
    the payload (without the check, each of these is another message, a RecursionError, or minutes of
    CPU). After the manifest, the staging directory exists when it is refused: it is removed."""
    manifest = _members([("MANIFEST.json", json.dumps(packed.manifest).encode())])
    members = _members(packed.members)
    parts = (header, manifest, members) if where == "before" else (manifest, header, members)
    refused_in_one_line(capsys, _raw_archive(tmp_path / "crafted.tar.gz", *parts), tmp_path, needle)


def test_the_longest_names_pack_writes_have_an_extended_header_within_the_limit(packed, tmp_path):
    """An env and a label of 100 characters each (the longest a spec allows): tarfile writes each name in
    a PAX header, which unpack reads."""
    path = f"{'E' * 100}/{'l' * 100}/seed-4294967295"
    manifest = copy.deepcopy(packed.manifest)
    manifest["runs"][0]["path"] = path
    manifest["files"] = {n.replace(RUN, path): entry for n, entry in manifest["files"].items()}
    members = [(n.replace(RUN, path), data) for n, data in packed.members]
    archive = craft(tmp_path / "long.tar.gz", manifest, members)
    with tarfile.open(archive) as tar:
        assert any(len(name) > 100 for name in tar.getnames())  # past ustar's 100: a PAX "path" record
    assert main(["unpack", str(archive), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / path / "model.pt").exists()


def test_a_checkpoint_whose_env_states_are_pickles_unpacks_without_them_so_that_a_copy_resumes_fresh(
    packed, tmp_path, capsys
):
    """The archive's checkpoint carries, as its envs' states, pickles that create a file when unpickled (a
    CartPole env's state is carried pickled). unpack writes every checkpoint again without them, so that
    a copy of the run's visible files (``cp -r RUN/* mine/``, which leaves the hidden ``.untrusted`` marker
    behind) resumes with fresh episodes, and the payload never runs. The control: sealed with this user's
    key, in one's own run directory, the same checkpoint does run it."""
    from qntrpo.io import load_checkpoint
    from test_reliability import _Payload as Touching

    marker = tmp_path / "payload-ran"
    name = next(n for n, _ in packed.members if "/checkpoints/" in n)
    state = torch.load(io.BytesIO(dict(packed.members)[name]), weights_only=True)
    assert len(state["sampler"]) == 2 and all("pickle" in env["env"] for env in state["sampler"])
    for env in state["sampler"]:
        env["env"]["pickle"] = pickle.dumps(Touching(marker))
    hostile = _saved(state)
    manifest = copy.deepcopy(packed.manifest)
    listed(manifest, name, hostile)
    archive = craft(
        tmp_path / "hostile.tar.gz", manifest, [(n, hostile if n == name else d) for n, d in packed.members]
    )
    theirs, mine = tmp_path / "theirs", tmp_path / "mine"
    assert main(["unpack", str(archive), "--out", str(theirs)]) == 0
    assert not [p for p in theirs.rglob("*") if p.is_file() and b"payload-ran" in p.read_bytes()]  # not written
    mine.mkdir()
    for path in (theirs / RUN).iterdir():  # the shell's * leaves hidden files out
        if not path.name.startswith("."):
            (shutil.copytree if path.is_dir() else shutil.copyfile)(path, mine / path.name)
    assert (theirs / RUN / ".untrusted").exists() and not (mine / ".untrusted").exists()
    for checkpoint in [mine / "model.pt", *(mine / "checkpoints").iterdir()]:
        assert load_checkpoint(checkpoint)["sampler"] is None  # the rest of the state is there
    config = json.loads((mine / "config.json").read_text())
    at = config["command"].index("train")
    command = [*config["command"][at:], "--resume"]
    command[command.index("--total-steps") + 1] = "512"
    command[command.index("--out") + 1] = str(mine)
    capsys.readouterr()
    assert main(command) == 0, capsys.readouterr().err
    assert not marker.exists()
    assert list(RunDirectory(mine).read_progress()["iteration"]) == [1, 2, 3, 4]  # the run went on
    # The control: the same checkpoint sealed with this user's key (as only this user's own runs are),
    # newest in one's own run directory, is unpickled on resume.
    from qntrpo.io import seal

    for env in state["sampler"]:
        env["env"]["seal"] = seal(env["env"]["pickle"])
    own = tmp_path / "own"
    shutil.copytree(packed.sweep / RUN, own)
    (own / name.removeprefix(f"{RUN}/")).write_bytes(_saved(state))
    command[command.index("--out") + 1] = str(own)
    subprocess.run([QNTRPO_BIN, *command], capture_output=True, timeout=300)
    assert marker.exists()


SPEC_PATHS = [
    pytest.param(SPEC + "tensorboard: ../../x  # where the events go\n", "tensorboard: null  # where", id="relative"),
    pytest.param(
        "{envs: [CartPole-v1], algos: [trpo], seeds: [0], total_steps: 256, batch_size: 128, n_envs: 2, "
        "checkpoint_every: 1, eval_episodes: 1, tensorboard: /tmp/x, budgets: [128]}",
        "eval_episodes: 1, tensorboard: null, budgets",
        id="flow",
    ),
    pytest.param(SPEC + "tensorboard: |\n  ../../x\n", "tensorboard: null", id="block-scalar"),
    pytest.param(SPEC + "<<: {tensorboard: ../../x}\n", "tensorboard: null\n", id="merged"),  # written again
]


@pytest.mark.parametrize(("text", "written"), SPEC_PATHS)
def test_a_path_in_an_archived_spec_is_set_to_null_so_that_its_sweep_writes_only_inside_its_out(
    packed, tmp_path, capsys, monkeypatch, text, written
):
    """A spec's ``tensorboard`` is resolved from wherever the sweep starts, so the archive's could put event
    files anywhere: unpack sets it to null (the rest of the spec as it was), and a sweep of the unpacked
    spec, started two levels down, writes nothing outside its out."""
    from qntrpo.sweeps.spec import load_spec

    manifest, members = _spec_now(text)(copy.deepcopy(packed.manifest), list(packed.members))
    out = tmp_path / "out"
    assert main(["unpack", str(craft(tmp_path / "spec.tar.gz", manifest, members)), "--out", str(out)]) == 0
    unpacked = (out / "spec.yaml").read_text()
    assert written in unpacked and "../../x" not in unpacked and "/tmp/x" not in unpacked
    spec = load_spec(out / "spec.yaml")
    assert [c.tensorboard for c in spec.cells] == [None] and spec.budgets == [128]
    started = tmp_path / "a" / "b"
    started.mkdir(parents=True)
    monkeypatch.chdir(started)
    before = sorted(p for p in tmp_path.rglob("*") if out not in p.parents)
    capsys.readouterr()
    assert main(["sweep", str(out / "spec.yaml"), "--out", str(out)]) == 0, capsys.readouterr().err
    assert "skipped CartPole-v1/trpo/seed-0" in capsys.readouterr().out  # finished: nothing to train
    assert sorted(p for p in tmp_path.rglob("*") if out not in p.parents) == before
