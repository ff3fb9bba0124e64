"""Compact archives of sweep directories: what a report and a resumed sweep need, small enough to commit.

``qntrpo pack DIR --out FILE.tar.gz`` keeps, per run, ``config.json``, ``progress.csv``, the report's
cached evaluation (``eval.json``) and the final state: for a qntrpo run its newest checkpoint (when the run
finished that is byte for byte ``model.pt``, stored once), for an ``sb3-trpo`` run ``model.zip`` and its
normalisation statistics (the latest checkpoint while unfinished). Intermediate checkpoints and logs are
left out, and the sweep's ``spec.yaml`` is kept. ``qntrpo unpack FILE --out DIR`` rebuilds a directory
tree that ``qntrpo report`` reads and ``qntrpo sweep`` resumes or extends. ``qntrpo pack --final``, for an
experiment that has ended, keeps each qntrpo run's final policy without its training state
(:func:`~qntrpo.io.final_policy`): such a tree reports and evaluates, and is not extended.

An archive may come from anyone, so unpacking reads it as data and trusts nothing in it:

* Every tar header is checked before the tar reader reads what it announces (:class:`_CheckedTarInfo`):
  an extended header (PAX, GNU long name or link) is refused if it holds more than
  :data:`EXTENDED_HEADER_LIMIT` bytes or follows another, a global PAX header always (pack writes none).
  tarfile would read such a header whole, recursing once per header chained to another, and parse it in
  time quadratic in its size on Pythons before 3.11.10 (CVE-2024-6232).
* ``MANIFEST.json`` must be its first member (at most :data:`MANIFEST_LIMIT` bytes, nested at most
  :data:`~qntrpo.io.JSON_DEPTH` deep: :func:`~qntrpo.io.read_json`), and is checked whole before any other
  member is read: its format and version, its runs (each path ``<env>/<label>/seed-<s>``
  listed once, env and label safe names as in a spec, :func:`~qntrpo.sweeps.spec.name_problem`), its
  files (each with its size and SHA-256; at most :data:`ARCHIVE_LIMIT` bytes together). Only the names a
  pack writes are accepted: ``spec.yaml`` and, inside a listed run, ``config.json``, ``progress.csv``,
  ``eval.json``, ``checkpoints/iter-NNNNNN.pt``, ``model.zip`` and ``model-vecnormalize.pkl``, those read
  as data no larger than :data:`SPEC_LIMIT`, :data:`CONFIG_LIMIT` and :data:`~qntrpo.io.JSON_LIMIT`. Every
  run has its ``config.json``, and a finished one its final state.
* The archive is read as one stream, never further than its manifest accounts for (a tar's own headers
  included): each member must be a regular file its manifest lists, of the size it lists (compared with
  the member's header before its bytes are read), and is copied in chunks, hashed as it goes, into a
  staging directory next to ``DIR``, never held whole in memory.
* Only a complete, checked tree is moved into place, in one rename; any refusal removes the staging
  directory, so a refused archive leaves nothing behind. Every refusal is one line.
* Nothing unpacked holds a pickle that anything would unpickle, whoever copies the files where: every
  checkpoint is loaded as data (:func:`~qntrpo.io.load_checkpoint`) and written again without its pickled
  env states (a run resumed from it starts fresh episodes; MuJoCo states, plain numbers, are kept), and
  its ``eval.json`` moved onto the new bytes; a peer's VecNormalize statistics, a pickle, are checked
  against the manifest and not written at all, so that its ``model.zip`` is evaluated or resumed nowhere
  (its report uses the packed ``eval.json``). The state files are also marked as from elsewhere
  (:meth:`~qntrpo.run.RunDirectory.mark_untrusted`), which a peer run's refusal to resume names.
* The spec is read as data and checked as a report reads it (:func:`~qntrpo.sweeps.spec.load_spec`);
  a path in it (``tensorboard``: :data:`~qntrpo.sweeps.spec.PATH_KEYS`), which a sweep resolves from
  wherever it is started, is set to null (:func:`~qntrpo.sweeps.spec.without_paths`): a sweep of the
  unpacked spec writes nothing outside its ``--out``.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import io
import json
import os
import re
import shutil
import tarfile
import tempfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, BinaryIO, NoReturn, cast

import torch

from ..algos import PEERS
from ..errors import CheckpointError, ConfigError
from ..integrations.peer import CHECKPOINT_FILES
from ..io import (
    DIRECTORY_MODE,
    JSON_LIMIT,
    JSONError,
    atomic_write_bytes,
    check_writable_directory,
    final_policy,
    load_checkpoint,
    read_json,
)
from ..run import RunDirectory
from .spec import SPEC_LIMIT, load_spec, name_problem, without_paths

FORMAT, VERSION = "qntrpo-sweep-archive", 1
PEER_FILES = ("model.zip", "model-vecnormalize.pkl")
PEER_CHECKPOINTS = CHECKPOINT_FILES  # a peer's latest checkpoint, which pack stores as its PEER_FILES
RUN_FILES = ("config.json", "progress.csv", "eval.json", *PEER_FILES)  # and checkpoints/iter-NNNNNN.pt
REPORT_FILES = ("config.json", "progress.csv", "eval.json")  # plain data; a run's other files are its state
CHECKPOINT_MEMBER = re.compile(r"checkpoints/iter-\d{6,9}\.pt")
MANIFEST_LIMIT = 4 * 2**20  # bytes of MANIFEST.json (a pack of a thousand runs writes some 300 kB)
CONFIG_LIMIT = 2**20  # bytes of a run's config.json (a run writes some 5 kB)
DATA_LIMITS = {"spec.yaml": SPEC_LIMIT, "config.json": CONFIG_LIMIT, "eval.json": JSON_LIMIT}  # files read as data
NOT_UNPACKED = ("model-vecnormalize.pkl",)  # a run's files that are checked, never written: pickles
# Bytes of a tar extended header's payload. pack writes one only for a member name over 100 characters: a
# PAX "path" record of at most some 300 bytes (an env and a label of 100 characters each, a seed, a file).
EXTENDED_HEADER_LIMIT = 2048
_EXTENDED_TYPES = (tarfile.XHDTYPE, tarfile.SOLARIS_XHDTYPE, tarfile.GNUTYPE_LONGNAME, tarfile.GNUTYPE_LONGLINK)
_NESTING = 64  # levels of containers in a checkpoint (a qntrpo one nests some 6 deep)
ARCHIVE_LIMIT = 4 * 2**30  # bytes of all the files an archive lists, together
_CHUNK = 2**20  # bytes copied at a time
_HEADER_ALLOWANCE = 4096  # bytes of tar headers per member: its own, and a PAX header for a long name
_SLACK = 2**16  # the end-of-archive blocks and the tar stream's read-ahead
_SHA256 = re.compile(r"[0-9a-f]{64}")
_SEED = re.compile(r"seed-(0|[1-9]\d{0,9})")
_MANIFEST_KEYS = ("format", "version", "runs", "files")


def run_path_problem(path: str) -> str | None:
    """What is wrong with ``path`` as the path of a run inside a sweep directory (a phrase such as ``has the
    label '..', not a safe name (...)``), or None: it must be ``<env>/<label>/seed-<s>``, env and label safe
    names as in a spec (:func:`~qntrpo.sweeps.spec.name_problem`), ``s`` a non-negative integer."""
    parts = path.split("/")
    if len(parts) != 3:
        return "is not of the form <env>/<label>/seed-<s>"
    for what, name in zip(("env", "label"), parts[:2]):
        if (problem := name_problem(name)) is not None:
            return f"has the {what} {_shown(name)}, not a safe name ({problem})"
    if not _SEED.fullmatch(parts[2]):
        return f"ends in {_shown(parts[2])}, not seed-<s> with s a non-negative integer"
    return None


def _shown(name: object) -> str:
    """A name from an archive as a message shows it: quoted and escaped (one line), cut short."""
    text = repr(name)
    return text if len(text) <= 80 else text[:76] + "...'"


def _run_members(run: RunDirectory) -> dict[str, Path]:
    """Archive name (relative to the run) → file, for one run directory."""
    members = {name: run.path / name for name in ("config.json", "progress.csv", "eval.json")}
    if run.read_config().get("algo") in PEERS:
        finished = all((run.path / name).exists() for name in PEER_FILES)
        for name, source in zip(PEER_FILES, PEER_CHECKPOINTS):
            members[name] = run.path / (name if finished else source)
    elif checkpoints := run.checkpoints():
        members[f"checkpoints/{checkpoints[-1].name}"] = checkpoints[-1]
    return {name: path for name, path in members.items() if path.exists()}


def _final_members(run: RunDirectory, members: dict[str, bytes]) -> dict[str, bytes]:
    """The members of a finished qntrpo run with its final checkpoint reduced to the final policy
    (:func:`~qntrpo.io.final_policy`), and its cached evaluation moved onto that file (the same policy and
    normalisers, so the same deterministic returns)."""
    checkpoint = next(name for name in members if CHECKPOINT_MEMBER.fullmatch(name))
    before = hashlib.sha256(members[checkpoint]).hexdigest()
    buffer = io.BytesIO()
    torch.save(final_policy(load_checkpoint(run.path / checkpoint)), buffer)
    members = {**members, checkpoint: buffer.getvalue()}
    if "eval.json" in members:
        cached = read_json(
            members["eval.json"], str(run.path / "eval.json"), fix="remove it, or report the sweep again"
        )
        if isinstance(cached, dict) and cached.get("model_sha256") == before:
            cached["model_sha256"] = hashlib.sha256(members[checkpoint]).hexdigest()
            members["eval.json"] = (json.dumps(cached, indent=2, sort_keys=True) + "\n").encode()
    return members


def pack(sweep_dir: str | Path, out: str | Path, final: bool = False) -> dict[str, Any]:
    """Write the archive of ``sweep_dir`` to ``out``; return what it holds (runs, bytes, bytes per run).

    ``final`` is for an experiment that has ended: each qntrpo run keeps its final policy without the
    training state (:func:`~qntrpo.io.final_policy`), so the archive reports and evaluates but does not
    extend; every run must be finished. An experiment still being extended is packed whole."""
    root = Path(sweep_dir)
    runs = [RunDirectory(p.parent) for p in sorted(root.glob("*/*/seed-*/config.json"))]
    if not runs:
        raise ConfigError(f"no runs under {root}: expected {root}/<env>/<label>/seed-<s>/config.json")
    files: dict[str, bytes] = {}
    if (root / "spec.yaml").exists():
        files["spec.yaml"] = (root / "spec.yaml").read_bytes()
    entries = []
    for run in runs:
        prefix = run.path.relative_to(root).as_posix()
        if (problem := run_path_problem(prefix)) is not None:  # unpack would refuse the archive
            raise ConfigError(f"cannot pack {run.path}: its path {prefix!r} {problem}; rename it or move it away")
        members = {name: path.read_bytes() for name, path in _run_members(run).items()}
        if final:
            if not run.is_complete():
                raise ConfigError(
                    f"{run.path} is not finished, and --final packs an experiment that has ended: finish it, "
                    "or pack without --final to keep what it resumes from"
                )
            if run.read_config().get("algo") not in PEERS:
                members = _final_members(run, members)
        files.update({f"{prefix}/{name}": data for name, data in members.items()})
        entries.append({"path": prefix, "complete": run.is_complete()})
    total = sum(len(data) for data in files.values())
    if total > ARCHIVE_LIMIT:
        raise ConfigError(
            f"the runs of {root} hold {total / 2**30:.1f} GiB, more than an archive may "
            f"(ARCHIVE_LIMIT, {ARCHIVE_LIMIT / 2**30:.0f} GiB): pack fewer runs at a time"
        )
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "runs": entries,
        "files": {
            name: {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()} for name, data in files.items()
        },
    }
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz", compresslevel=9) as tar:
        for name, data in [("MANIFEST.json", json.dumps(manifest, indent=1).encode()), *files.items()]:
            info = tarfile.TarInfo(name)
            info.size, info.mode = len(data), 0o644
            tar.addfile(info, io.BytesIO(data))
    atomic_write_bytes(out, buffer.getvalue())
    size = len(buffer.getvalue())
    return {"runs": len(runs), "bytes": size, "bytes_per_run": size / len(runs)}


class _Refuse:
    """The refusal of one archive as damaged or foreign, in one line naming the problem."""

    def __init__(self, archive: Path):
        self.archive = archive

    def __call__(self, problem: str) -> NoReturn:
        raise ConfigError(
            f"archive {self.archive} is damaged or not a qntrpo sweep archive ({problem}): "
            "make it again with qntrpo pack"
        )


@dataclass
class _Run:
    """A run its manifest lists: whether it finished, and its files (names relative to the run)."""

    complete: bool
    files: set[str] = field(default_factory=set)

    def checkpoints(self) -> list[str]:
        return [name for name in self.files if CHECKPOINT_MEMBER.fullmatch(name)]

    def peer_files(self) -> list[str]:
        return [name for name in PEER_FILES if name in self.files]


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's keys, each once (``json.loads`` would keep the last of a key given twice)."""
    keys = [key for key, _ in pairs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"the key {_shown(next(k for k in keys if keys.count(k) > 1))} is given twice")
    return dict(pairs)


def _check_manifest(manifest: Any, refuse: _Refuse) -> tuple[dict[str, dict[str, Any]], dict[str, _Run]]:
    """Check a manifest whole, before anything is written; return its files (name → size and sha256) and
    its runs (path → :class:`_Run`). What it promises the members themselves are is checked as they come."""
    if not isinstance(manifest, dict):
        refuse(f"its MANIFEST.json holds a JSON {type(manifest).__name__}, not an object")
    if manifest.get("format") != FORMAT:
        refuse(f"its MANIFEST.json names the format {_shown(manifest.get('format'))}, not {FORMAT!r}")
    version = manifest.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        refuse(f"its MANIFEST.json gives the version {_shown(version)}, not a positive integer")
    if version > VERSION:
        raise ConfigError(
            f"archive {refuse.archive} has format version {version}, newer than this qntrpo reads ({VERSION}): "
            "upgrade qntrpo"
        )
    if missing := [key for key in _MANIFEST_KEYS if key not in manifest]:
        refuse(f"its MANIFEST.json has no {missing[0]!r}")
    if unknown := sorted(set(manifest) - set(_MANIFEST_KEYS)):
        refuse(f"its MANIFEST.json has the unknown key {_shown(unknown[0])}")
    if not isinstance(manifest["runs"], list) or not manifest["runs"]:
        refuse("its MANIFEST.json's runs is not a non-empty list")
    runs: dict[str, _Run] = {}
    for entry in manifest["runs"]:
        if not isinstance(entry, dict) or sorted(entry) != ["complete", "path"]:
            refuse(f"its MANIFEST.json lists the run {_shown(entry)}, not an object of path and complete")
        path, complete = entry["path"], entry["complete"]
        if not isinstance(path, str) or not isinstance(complete, bool):
            refuse(f"its MANIFEST.json lists a run with path {_shown(path)} and complete {_shown(complete)}")
        if (problem := run_path_problem(path)) is not None:
            refuse(f"its run path {_shown(path)} {problem}")
        if path in runs:
            refuse(f"its MANIFEST.json lists the run {path!r} twice")
        runs[path] = _Run(complete)
    files = manifest["files"]
    if not isinstance(files, dict):
        refuse("its MANIFEST.json's files is not an object of file name → size and sha256")
    for name, entry in files.items():
        if not isinstance(entry, dict) or sorted(entry) != ["sha256", "size"]:
            refuse(f"its MANIFEST.json lists {_shown(name)} as {_shown(entry)}, not an object of size and sha256")
        size, digest = entry["size"], entry["sha256"]
        if isinstance(size, bool) or not isinstance(size, int) or size < 0:
            refuse(f"its MANIFEST.json gives {_shown(name)} the size {_shown(size)}, not a non-negative integer")
        if not isinstance(digest, str) or not _SHA256.fullmatch(digest):
            refuse(f"its MANIFEST.json gives {_shown(name)} the sha256 {_shown(digest)}, not 64 hexadecimal digits")
        if name == "spec.yaml":
            _check_data_size(name, name, size, refuse)
            continue
        *parts, rest = name.split("/", 3)
        run = runs.get("/".join(parts)) if len(parts) == 3 else None
        if run is None:
            refuse(f"its member {_shown(name)} is neither spec.yaml nor inside a run its MANIFEST.json lists")
        if rest not in RUN_FILES and not CHECKPOINT_MEMBER.fullmatch(rest):
            refuse(
                f"its member {_shown(name)} is not a file qntrpo pack writes (a run's config.json, progress.csv, "
                "eval.json, checkpoints/iter-NNNNNN.pt, model.zip or model-vecnormalize.pkl)"
            )
        _check_data_size(name, rest, size, refuse)
        run.files.add(rest)
    total = sum(entry["size"] for entry in files.values())
    if total > ARCHIVE_LIMIT:
        raise ConfigError(
            f"archive {refuse.archive} lists {total / 2**30:.1f} GiB of files, more than qntrpo unpacks "
            f"(ARCHIVE_LIMIT, {ARCHIVE_LIMIT / 2**30:.0f} GiB): pack the sweep in parts"
        )
    for path, run in runs.items():
        if "config.json" not in run.files:
            refuse(f"its run {path!r} has no config.json")
        if len(run.peer_files()) == 1:
            refuse(f"its run {path!r} has {run.peer_files()[0]} without the other of {' and '.join(PEER_FILES)}")
        if run.peer_files() and run.checkpoints():
            refuse(f"its run {path!r} holds both a peer's model.zip and qntrpo checkpoints")
        if run.complete and not run.peer_files() and not run.checkpoints():
            refuse(
                f"its run {path!r} is listed as complete but holds no final state (a checkpoint, or "
                f"{' and '.join(PEER_FILES)})"
            )
    return files, runs


def _check_data_size(name: str, kind: str, size: int, refuse: _Refuse) -> None:
    """Refuse a file read as data (:data:`DATA_LIMITS`, ``kind`` its name in a run) larger than such a file
    may be, from the size the manifest lists, before a byte of it is read."""
    if kind in DATA_LIMITS and size > DATA_LIMITS[kind]:
        refuse(
            f"its MANIFEST.json lists {_shown(name)} with {size} bytes, more than a {kind} may be ({DATA_LIMITS[kind]})"
        )


class _HeaderProblem(Exception):
    """A tar header refused before the tar reader reads what it announces (:class:`_CheckedTarInfo`)."""


class _CheckedTarInfo(tarfile.TarInfo):
    """A tar header that is checked before tarfile reads what it announces (tarfile's documented hook,
    ``_proc_member``, which it calls on each header it has just parsed from its 512-byte block).

    tarfile reads an extended header's payload whole and parses it with regular expressions (quadratic in
    its size on Pythons before 3.11.10, CVE-2024-6232: 1 MB of digits takes minutes), and reads the header an
    extended one applies to by recursing (a chain of a few thousand is a RecursionError). So an extended
    header (PAX, Solaris, GNU long name or long link) of more than :data:`EXTENDED_HEADER_LIMIT` bytes is
    refused, as is one that follows another and a global PAX header, none of which qntrpo pack writes; a
    header announcing a negative size is refused as damaged."""

    def _proc_member(self, tar: tarfile.TarFile) -> tarfile.TarInfo:
        chained = getattr(tar, "_qntrpo_extended_headers", 0)  # extended headers just before this one
        if self.size < 0:
            raise _HeaderProblem(f"a tar header announces {self.size} bytes")
        if self.type == tarfile.XGLTYPE:
            raise _HeaderProblem("it holds a global PAX header, which qntrpo pack never writes")
        if self.type in _EXTENDED_TYPES:
            if self.size > EXTENDED_HEADER_LIMIT:
                raise _HeaderProblem(
                    f"it holds a tar extended header of {self.size} bytes, more than qntrpo pack writes "
                    f"({EXTENDED_HEADER_LIMIT})"
                )
            if chained:
                raise _HeaderProblem("it holds a tar extended header after another, which qntrpo pack never writes")
        tar._qntrpo_extended_headers = chained + 1 if self.type in _EXTENDED_TYPES else 0  # type: ignore[attr-defined]
        return cast(Any, super())._proc_member(tar)


class _Bounded:
    """A binary stream that refuses to give more than ``limit`` bytes in all: the decompressed archive,
    which the tar reader then never reads further than its manifest accounts for (tarfile reads a PAX or GNU
    long-name header whole, whatever size it claims)."""

    def __init__(self, raw: BinaryIO, limit: int, refuse: _Refuse):
        self.raw, self.limit, self.given, self.refuse = raw, limit, 0, refuse

    def read(self, size: int = -1) -> bytes:
        left = self.limit - self.given + 1  # one byte more than allowed shows there is more
        data = self.raw.read(left if size < 0 else min(size, left))
        self.given += len(data)
        if self.given > self.limit:
            self.refuse("it holds more data than its MANIFEST.json lists")
        return data


@contextlib.contextmanager
def _reading(archive: Path, refuse: _Refuse) -> Iterator[tuple[tarfile.TarFile, _Bounded]]:
    """The archive as a tar stream over its bounded, decompressed bytes; a failure to read it is refused
    in one line (a damaged one as damaged)."""
    try:
        with open(archive, "rb") as raw, gzip.GzipFile(fileobj=raw, mode="rb") as unzipped:
            bounded = _Bounded(cast(BinaryIO, unzipped), MANIFEST_LIMIT + _SLACK, refuse)
            with tarfile.open(fileobj=cast(BinaryIO, bounded), mode="r|", tarinfo=_CheckedTarInfo) as tar:
                yield tar, bounded
    except _HeaderProblem as exc:
        refuse(str(exc))
    except (tarfile.TarError, EOFError, zlib.error, gzip.BadGzipFile) as exc:
        refuse(f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no detail'}")
    except OSError as exc:
        raise ConfigError(f"cannot read archive {archive}: {exc.strerror or exc}") from None


@contextlib.contextmanager
def _writing(path: Path) -> Iterator[None]:
    """Refuse in one line a write that fails (nothing stays behind: the caller removes what it made)."""
    try:
        yield
    except OSError as exc:
        raise ConfigError(
            f"cannot write {path}: {exc.strerror or exc}; nothing was unpacked: free some space or choose another out",
            ("out",),
        ) from None


def _read_manifest(tar: tarfile.TarFile, refuse: _Refuse) -> Any:
    first = tar.next()
    if first is None or first.name != "MANIFEST.json":
        refuse(f"its first member is {_shown(first and first.name)}, not MANIFEST.json")
    if first.type not in (tarfile.REGTYPE, tarfile.AREGTYPE):
        refuse("its MANIFEST.json is not a regular file")
    if first.size > MANIFEST_LIMIT:
        refuse(f"its MANIFEST.json is {first.size} bytes, more than a manifest may be ({MANIFEST_LIMIT})")
    handle = tar.extractfile(first)
    assert handle is not None
    try:  # nested at most JSON_DEPTH deep, each key once
        return read_json(handle.read(), "its MANIFEST.json", MANIFEST_LIMIT, object_pairs_hook=_no_duplicates)
    except JSONError as exc:
        refuse(f"its MANIFEST.json {exc.problem}")


def _copy_members(tar: tarfile.TarFile, files: dict[str, dict[str, Any]], staging: Path, refuse: _Refuse) -> None:
    """Copy every member after the manifest into ``staging``, each checked against the manifest; a pickle
    (:data:`NOT_UNPACKED`) is checked as the others are, and not written."""
    seen: set[str] = set()
    while (member := tar.next()) is not None:
        name = member.name
        if name not in files:
            refuse(f"its member {_shown(name)} is not one its MANIFEST.json lists")
        if name in seen:
            refuse(f"its member {name!r} appears twice")
        seen.add(name)
        if member.type not in (tarfile.REGTYPE, tarfile.AREGTYPE) or member.sparse is not None:
            refuse(f"its member {name!r} is not a regular file")  # a link, a directory, a device, a sparse file
        if member.size != files[name]["size"]:  # from the header, before a byte of it is read
            refuse(f"its member {name!r} holds {member.size} bytes, its MANIFEST.json lists {files[name]['size']}")
        handle = tar.extractfile(member)
        assert handle is not None
        target = None if name.rsplit("/", 1)[-1] in NOT_UNPACKED else staging / name
        if _copy(handle, target) != files[name]["sha256"]:
            refuse(f"{name} does not match its checksum")
    if missing := sorted(set(files) - seen):
        refuse(f"{len(missing)} of the files its MANIFEST.json lists are missing, {missing[0]!r} among them")


def _copy(source: IO[bytes], target: Path | None) -> str:
    """Copy ``source`` to the new file ``target`` (None: nowhere) in chunks; return the SHA-256 of what was
    copied. Only the writes are refused as writes: a read that fails is the archive's failure
    (:func:`_reading`)."""
    digest = hashlib.sha256()
    if target is None:
        while chunk := source.read(_CHUNK):
            digest.update(chunk)
        return digest.hexdigest()
    with _writing(target):
        target.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # as open() makes files
    with os.fdopen(fd, "wb") as out:
        while chunk := source.read(_CHUNK):
            digest.update(chunk)
            with _writing(target):
                out.write(chunk)
        with _writing(target):
            out.flush()
            os.fsync(out.fileno())
    return digest.hexdigest()


def _member_json(path: Path, name: str, limit: int, refuse: _Refuse) -> Any:
    """The JSON object of the unpacked file ``path`` (``name`` in the archive), bounded (:func:`read_json`)."""
    try:
        value = read_json(path, name, limit)
    except JSONError as exc:
        refuse(f"{name} {exc.problem}")
    if not isinstance(value, dict):
        refuse(f"{name} holds a JSON {type(value).__name__}, not an object")
    return value


def _raw_bytes_in(value: Any, where: str) -> str | None:
    """Where in ``value`` (a loaded checkpoint's) raw bytes are, the place written ``where['key'][0]``, or
    None; a value nested more than :data:`_NESTING` deep answers ``"nested too deep"``. Not recursive."""
    stack: list[tuple[Any, str, int]] = [(value, where, 0)]
    while stack:
        item, place, depth = stack.pop()
        if isinstance(item, bytes | bytearray):
            return place
        if depth > _NESTING:
            return "nested too deep"
        if isinstance(item, dict):
            stack += [(v, f"{place}[{_shown(k)}]", depth + 1) for k, v in item.items()]
        elif isinstance(item, list | tuple):
            stack += [(v, f"{place}[{i}]", depth + 1) for i, v in enumerate(item)]
    return None


def _plain_env_states(sampler: Any) -> bool:
    """Whether a checkpoint's ``sampler`` slot holds per-env states with nothing pickled in them (a MuJoCo
    env's physics, its RNG, its observation: numbers and tensors)."""
    return (
        isinstance(sampler, list)
        and all(isinstance(e, dict) and isinstance(e.get("env"), dict) and "pickle" not in e["env"] for e in sampler)
        and _raw_bytes_in(sampler, "sampler") is None
    )


def _rewrite_checkpoint(path: Path, name: str, refuse: _Refuse) -> str:
    """Load the unpacked checkpoint ``path`` (``name`` in the archive) as data, and write it again without
    a pickle: its env states are left out unless they are plain numbers (a run resumed from it starts fresh
    episodes, as one that does not unpickle them did). Return the SHA-256 of the new bytes. A checkpoint
    that is not one qntrpo reads, or that holds raw bytes anywhere else (qntrpo writes none), is refused."""
    try:
        state = load_checkpoint(path)
    except CheckpointError as exc:
        text = str(exc).replace(f"checkpoint {path}", str(path)).replace(str(path), "").strip()
        reason = re.split(r": |; ", text)[0]
        if "newer than this qntrpo" in reason:
            raise ConfigError(f"archive {refuse.archive} holds {name}, which {reason}: upgrade qntrpo") from None
        refuse(f"{name} {reason}")
    if state.get("sampler") is not None and not _plain_env_states(state["sampler"]):
        state = {**state, "sampler": None}
    if (where := _raw_bytes_in(state, "")) is not None:
        refuse(f"{name} holds raw bytes ({where}), which a qntrpo checkpoint holds only as an env state")
    buffer = io.BytesIO()
    torch.save(state, buffer)  # as save_checkpoint writes it: the state holds its format and version
    with _writing(path):
        path.unlink()
    return _copy(io.BytesIO(buffer.getvalue()), path)


def _finish(staging: Path, files: dict[str, dict[str, Any]], runs: dict[str, _Run], refuse: _Refuse) -> None:
    """Make every unpacked run in ``staging`` what a report reads and a sweep resumes, every checkpoint
    written again without a pickle, and mark its state files as from elsewhere; check the spec, with its
    paths set to null."""
    if "spec.yaml" in files:
        _finish_spec(staging / "spec.yaml", refuse)
    for path, listed in runs.items():
        run = RunDirectory(staging / path)
        config = _member_json(run.config_path, f"{path}/config.json", CONFIG_LIMIT, refuse)
        algo = config.get("algo")
        if not isinstance(algo, str):
            refuse(f"{path}/config.json names no algorithm")
        peer = algo in PEERS
        if listed.checkpoints() if peer else listed.peer_files():
            refuse(f"its run {path!r} is an {_shown(algo)} run but holds the final state of another kind of run")
        cached = None  # the report's cached evaluation, which it reads as data
        if "eval.json" in listed.files:
            cached = _member_json(run.path / "eval.json", f"{path}/eval.json", JSON_LIMIT, refuse)
        if peer and listed.peer_files():  # model.zip only: its VecNormalize statistics were not written
            with _writing(run.path):
                run.checkpoint_dir.mkdir(exist_ok=True)
                if listed.complete:  # a finished peer run is extended from its final state
                    shutil.copyfile(run.peer_model_path, run.path / PEER_CHECKPOINTS[0])
                else:  # an unfinished one was packed from its latest checkpoint: back where it was
                    os.rename(run.peer_model_path, run.path / PEER_CHECKPOINTS[0])
        elif not peer and listed.checkpoints():
            digests = {
                name: _rewrite_checkpoint(run.path / name, f"{path}/{name}", refuse) for name in listed.checkpoints()
            }
            newest = run.checkpoints()[-1].relative_to(run.path).as_posix()
            if cached is not None and cached.get("model_sha256") == files[f"{path}/{newest}"]["sha256"]:
                cached["model_sha256"] = digests[newest]  # the same policy, so the same returns
                with _writing(run.path):
                    (run.path / "eval.json").unlink()
                _copy(
                    io.BytesIO((json.dumps(cached, indent=2, sort_keys=True) + "\n").encode()), run.path / "eval.json"
                )
            if listed.complete:  # a finished qntrpo run: model.pt is its newest checkpoint
                with _writing(run.path):
                    shutil.copyfile(run.path / newest, run.model_path)
        state = [p.relative_to(run.path).as_posix() for p in run.path.rglob("*") if p.is_file()]
        run.mark_untrusted([name for name in state if name not in REPORT_FILES])


def _finish_spec(path: Path, refuse: _Refuse) -> None:
    """Check the unpacked spec as a report reads it, its paths set to null first (:func:`without_paths`)."""
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        refuse(f"its spec.yaml is not UTF-8 text (byte {exc.start})")
    try:
        neutral = without_paths(text, "spec.yaml")
        if neutral != text:
            with _writing(path):
                path.write_text(neutral)
        load_spec(path, to_run=False)  # read, never run: no module an env id names is imported
    except ConfigError as exc:
        refuse(f"its spec.yaml is not one qntrpo reads: {str(exc).replace(str(path), 'spec.yaml')}")


def unpack(archive: str | Path, out: str | Path) -> dict[str, Any]:
    """Rebuild the sweep directory tree of ``archive`` in ``out`` (new or empty); return what it held.

    Every check of the module docstring runs before the tree appears at ``out``; a refusal (a
    ``ConfigError`` of one line) leaves nothing behind, neither ``out`` nor a staging directory.
    """
    archive, given = Path(archive), Path(out)
    out = Path(os.path.abspath(given))  # its parent is where the staging directory goes
    if given.is_symlink():
        raise ConfigError(f"{given} is a symbolic link: unpack into a new directory", ("out",))
    if given.exists() and (not given.is_dir() or any(given.iterdir())):
        raise ConfigError(f"{given} exists and is not an empty directory: unpack into a new directory", ("out",))
    check_writable_directory(out, "unpack directory")
    refuse = _Refuse(archive)
    parents: list[Path] = []  # the parents of out this call made, removed again if it fails
    staging: Path | None = None
    try:
        with _reading(archive, refuse) as (tar, bounded):
            files, runs = _check_manifest(_read_manifest(tar, refuse), refuse)
            blocks = sum(-(-entry["size"] // tarfile.BLOCKSIZE) * tarfile.BLOCKSIZE for entry in files.values())
            bounded.limit = bounded.given + blocks + _HEADER_ALLOWANCE * len(files) + _SLACK
            with _writing(out.parent):
                for parent in reversed(out.parents):
                    if not parent.exists():
                        parent.mkdir()
                        parents.append(parent)
                staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".unpacking"))
            _copy_members(tar, files, staging, refuse)
        _finish(staging, files, runs, refuse)
        with _writing(out):
            staging.chmod(DIRECTORY_MODE)  # as a directory made by hand would be, not mkdtemp's 0700
            os.replace(staging, out)  # over an empty directory too, atomically
    except BaseException:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)  # ours, made by mkdtemp: nobody else writes there
        for parent in reversed(parents):
            with contextlib.suppress(OSError):  # not empty: another process put something there meanwhile
                parent.rmdir()
        raise
    return {"runs": len(runs), "bytes": archive.stat().st_size}
