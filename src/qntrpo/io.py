"""Atomic file writes and the checkpoint format.

Every file is written to a temporary file in the same directory, flushed and fsync'd, then renamed over
its destination (``os.replace`` is atomic on POSIX): a process killed at any moment leaves either the old
file or the new one, never a torn one. A write that fails (a full disk, a read-only file system, no
permission) removes its temporary file, leaves the destination as it was and raises :class:`WriteError`
naming the path.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from .errors import CheckpointError, ConfigError, WriteError

CHECKPOINT_FORMAT = "qntrpo-checkpoint"
CHECKPOINT_VERSION = 1


# Fault injection for tests: seconds to wait between writing a temporary file and renaming it, to widen
# the window in which a kill lands mid-write; and "NAME:N:ERRNO", which fails the N-th write (from 1) of a
# file called NAME with that OSError, as a full disk would.
_WRITE_DELAY = float(os.environ.get("QNTRPO_FAULT_WRITE_DELAY", "0") or 0)
_WRITE_FAULT = os.environ.get("QNTRPO_FAULT_WRITE_ERROR", "")
_writes: dict[str, int] = {}


def _injected_fault(path: Path) -> None:
    name, nth, code = _WRITE_FAULT.rsplit(":", 2)
    if not path.name.startswith(name):
        return
    _writes[name] = _writes.get(name, 0) + 1
    if _writes[name] == int(nth):
        raise OSError(int(code), os.strerror(int(code)), str(path))


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# The modes open() and mkdir() give under this process's umask (mkstemp and mkdtemp give 0600 and 0700),
# read once at import, before any thread could race on the umask.
FILE_MODE = 0o666 & ~_umask()
DIRECTORY_MODE = 0o777 & ~_umask()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise WriteError(str(path), exc) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), FILE_MODE)  # a run's files are as readable as any other file the user makes
            if _WRITE_FAULT:
                _injected_fault(path)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if _WRITE_DELAY:
            import time

            time.sleep(_WRITE_DELAY)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise WriteError(str(path), exc) from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_writable_directory(path: str | Path, what: str = "output directory") -> None:
    """Refuse, as bad input, a directory that cannot be created or written: a file in the way, a parent
    that cannot be made, a read-only or full place. The probe is a file made and removed in the deepest
    directory that exists already, where the missing ones would be made. It creates no directory, so the
    runs of a sweep can check sibling paths at the same moment without undoing each other's parents."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{what} {path} is a file, not a directory: choose another out", ("out",))
    existing = next(parent for parent in [path, *path.parents] if parent.exists())
    try:
        if not existing.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR))
        fd, probe = tempfile.mkstemp(dir=existing, prefix=".qntrpo-probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"cannot write {what} {path}: {exc.strerror or exc}; choose another out", ("out",)) from None


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def remove_stale_temporaries(directory: str | Path) -> None:
    """Delete the temporary files a killed writer left in ``directory`` (not below it). Call it only while no
    other process writes there (holding the directory's lock)."""
    for stale in Path(directory).glob(".*.tmp*"):
        stale.unlink(missing_ok=True)


@contextlib.contextmanager
def exclusive(lock_path: str | Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``lock_path`` (created if missing) for the ``with`` block."""
    import fcntl

    fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def save_checkpoint(path: str | Path, state: dict) -> None:
    buffer = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, **state}, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def final_policy(state: dict) -> dict:
    """A checkpoint's state with what only training on needs left out: the critic's optimizer state and the
    environments' states. What remains (the networks, the normalisers, the counters) evaluates, records and
    reports exactly as the whole checkpoint does, at about half its size; ``final_only`` marks it (a loaded
    model's ``final_only``), and a run whose newest checkpoint is one does not resume
    (:func:`qntrpo.run.prepare_run`)."""
    return {**state, "critic": None, "sampler": None, "final_only": True}


def load_checkpoint(path: str | Path) -> dict:
    """Load and check a checkpoint; raise CheckpointError with the cause and what to do.

    Nothing is unpickled beyond tensors, numbers and containers (``torch.load(weights_only=True)``): a
    file whose pickle would build other Python objects, as one made to run code does, is refused as not
    written by qntrpo, before anything in it is called."""
    import pickle
    import re
    import warnings

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}: give the path of a model.pt or a run directory")
    try:
        path.open("rb").close()  # what the system refuses (no permission) is no fault of the file
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror or exc}") from None
    try:
        with warnings.catch_warnings():  # torch warns of a pickle protocol qntrpo never writes: refused below
            warnings.filterwarnings("ignore", message="Detected pickle protocol")
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        text = str(exc)
        if isinstance(exc, pickle.UnpicklingError) and "Weights only load failed" in text:
            # torch's weights-only unpickler refused the pickle before calling anything in it
            objects = re.search(r"GLOBAL (\S+)|call reduce for|create new object|Can only build", text)
            if objects:
                named = f" ({objects.group(1)})" if objects.group(1) else ""
                what = f"holds Python objects other than tensors and numbers{named}, which qntrpo does not unpickle"
            else:  # an instruction the loader does not take (a pickle protocol torch.save never writes)
                reason = re.search(r"WeightsUnpickler error:\s*([^\n]+)", text)
                what = "holds a pickle that torch's safe loader cannot read" + (
                    f" ({reason.group(1).strip()})" if reason else ""
                )
            raise CheckpointError(
                f"checkpoint {path} {what}: it was not written by qntrpo, or it has been tampered with; "
                f"use a checkpoint qntrpo wrote"
            ) from None
        raise CheckpointError(
            f"checkpoint {path} is corrupt or truncated ({type(exc).__name__}); "
            f"use an earlier checkpoint from the run's checkpoints/ directory"
        ) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not a qntrpo checkpoint")
    version = state.get("format_version")
    if not isinstance(version, int) or version > CHECKPOINT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {version!r}, newer than this qntrpo "
            f"understands ({CHECKPOINT_VERSION}): upgrade qntrpo"
        )
    return state
