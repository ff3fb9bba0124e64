"""Compact archives of sweep directories: what a report and a resumed sweep need, small enough to commit.

``qntrpo pack DIR --out FILE.tar.gz`` keeps, per run, ``config.json``, ``progress.csv``, the report's
cached evaluation (``eval.json``) and the final state: for a qntrpo run its newest checkpoint (when the run
finished that is byte for byte ``model.pt``, stored once), for an ``sb3-trpo`` run ``model.zip`` and its
normalisation statistics (the latest checkpoint while unfinished). Intermediate checkpoints and logs are
left out, and the sweep's ``spec.yaml`` is kept. ``qntrpo unpack FILE --out DIR`` rebuilds a directory
tree that ``qntrpo report`` reads and ``qntrpo sweep`` resumes or extends.

``MANIFEST.json`` inside the archive lists every member with its size and SHA-256; unpacking checks each,
writes only the members it lists (relative paths inside the tree, nothing else), and refuses a damaged or
foreign archive with one line before anything is written.
"""

from __future__ import annotations

import hashlib
import io
import json
import tarfile
from pathlib import Path, PurePosixPath
from typing import Any

from ..errors import ConfigError
from ..io import atomic_write_bytes
from ..run import RunDirectory
from .peer import PEERS

FORMAT, VERSION = "qntrpo-sweep-archive", 1
PEER_FILES = ("model.zip", "model-vecnormalize.pkl")
PEER_CHECKPOINTS = ("checkpoints/latest.zip", "checkpoints/latest-vecnormalize.pkl")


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


def pack(sweep_dir: str | Path, out: str | Path) -> dict[str, Any]:
    """Write the archive of ``sweep_dir`` to ``out``; return what it holds (runs, bytes, bytes per run)."""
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
        for name, path in _run_members(run).items():
            files[f"{prefix}/{name}"] = path.read_bytes()
        entries.append({"path": prefix, "complete": run.is_complete()})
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


def _read(archive: Path) -> tuple[dict[str, Any], dict[str, bytes]]:
    damaged = f"archive {archive} is damaged or not a qntrpo sweep archive"
    try:
        with tarfile.open(archive, mode="r:gz") as tar:
            contents = {}
            for member in tar.getmembers():
                if not member.isfile():
                    raise ConfigError(
                        f"{damaged} (member {member.name!r} is not a file): make it again with qntrpo pack"
                    )
                handle = tar.extractfile(member)
                assert handle is not None
                contents[member.name] = handle.read()
    except OSError as exc:
        raise ConfigError(f"cannot read archive {archive}: {exc.strerror or exc}") from None
    except (tarfile.TarError, EOFError) as exc:
        raise ConfigError(f"{damaged} ({type(exc).__name__}: {exc}): make it again with qntrpo pack") from None
    try:
        manifest = json.loads(contents.pop("MANIFEST.json"))
        listed = manifest["files"]
        if manifest.get("format") != FORMAT:
            raise ValueError("not a sweep archive")
    except (KeyError, ValueError, TypeError) as exc:
        raise ConfigError(f"{damaged} (no valid MANIFEST.json: {exc})") from None
    if not isinstance(manifest.get("version"), int) or manifest["version"] > VERSION:
        raise ConfigError(
            f"archive {archive} has format version {manifest.get('version')!r}, newer than this "
            f"qntrpo reads ({VERSION}): upgrade qntrpo"
        )
    if set(listed) != set(contents):
        raise ConfigError(f"{damaged} (its members are not those its manifest lists): make it again with qntrpo pack")
    for name, data in contents.items():
        parts = PurePosixPath(name).parts
        if PurePosixPath(name).is_absolute() or ".." in parts or not parts:
            raise ConfigError(f"{damaged} (member {name!r} would land outside the directory)")
        if hashlib.sha256(data).hexdigest() != listed[name]["sha256"]:
            raise ConfigError(f"{damaged} ({name} does not match its checksum): make it again with qntrpo pack")
    return manifest, contents


def unpack(archive: str | Path, out: str | Path) -> dict[str, Any]:
    """Rebuild the sweep directory tree of ``archive`` in ``out`` (new or empty); return what it held."""
    archive, out = Path(archive), Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"{out} exists and is not an empty directory: unpack into a new directory", ("out",))
    manifest, contents = _read(archive)
    for name, data in contents.items():
        atomic_write_bytes(out / name, data)
    for run in manifest["runs"]:
        path = out / run["path"]
        if not run["complete"]:
            continue
        if (path / "model.zip").exists():  # a finished sb3-trpo run resumes (is extended) from its final state
            for name, source in zip(PEER_CHECKPOINTS, PEER_FILES):
                atomic_write_bytes(path / name, (path / source).read_bytes())
        else:  # a finished qntrpo run: model.pt is its newest checkpoint
            atomic_write_bytes(path / "model.pt", RunDirectory(path).checkpoints()[-1].read_bytes())
    return {"runs": len(manifest["runs"]), "bytes": archive.stat().st_size}
