"""The attacker's side of archives and specs: what someone else made is data, never code.

A sweep archive (``qntrpo unpack``), a spec and a sweep directory may all come from elsewhere. Each test
here crafts one the way an attacker would — from a real packed sweep of a tiny CartPole run, with real
files — and runs the real command line on it: every refusal is exit status 2 and one line, before anything
is written (no ``--out``, no staging directory, no parent made), and nothing planted is ever imported or
unpickled.
"""

import copy
import hashlib
import io
import json
import os
import pickle
import subprocess
import sys
import tarfile
import textwrap
from pathlib import Path
from types import SimpleNamespace

import pytest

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
    2 in one line holding ``needle``, and that nothing at all was written."""
    out = tmp_path / "new" / "parent" / "out"
    capsys.readouterr()
    assert main(["unpack", str(archive), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines
    assert not (tmp_path / "new").exists()  # no out, no staging directory, no parent made
    assert not list(tmp_path.glob(".*unpacking*"))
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
        pytest.param(_member_now("config.json", b"[]"), "config.json names no algorithm", id="config-list"),
        pytest.param(_member_now("config.json", b"{algo"), "config.json is not valid JSON", id="config-not-json"),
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
        import qntrpo.experiments.archive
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
    capsys.readouterr()
    # Its eval.json is not for its model: the report would have to evaluate it, and refuses.
    assert main(["report", str(tmp_path / "ours"), "--out", str(tmp_path / "report")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "came from an archive" in lines[0] and "pickles" in lines[0], lines
    # Resuming it (a sweep with a larger budget runs exactly this) is refused the same way, before any work.
    cmd = [sys.executable, "-m", "qntrpo.experiments.peer", "--algo", "sb3-trpo", "--env", "CartPole-v1"]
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
    """pack stores an unfinished peer run's latest checkpoint as its model.zip and statistics; unpacked,
    they go back to checkpoints/, marked, so that the run neither looks finished nor is resumed from them."""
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
    assert json.loads(unpacked.untrusted_path.read_text()) == [
        "checkpoints/latest-vecnormalize.pkl",
        "checkpoints/latest.zip",
    ]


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
    from qntrpo.experiments.spec import load_spec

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
