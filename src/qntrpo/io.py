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
import secrets
import stat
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


# A directory opened to be held: never through a symbolic link, not inherited by a program this process runs.
DIRECTORY_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
# A directory opened only to write in it (``openat``, ``renameat``), which needs no permission to list it.
_PARENT_FLAGS = getattr(os, "O_PATH", os.O_RDONLY) | os.O_DIRECTORY | os.O_CLOEXEC

# The directories this process holds locked (:meth:`qntrpo.run.RunDirectory.lock`), by (st_dev, st_ino): the
# descriptor each is held by. A write into one of them from this process (a run saving its own files, a
# callback's ``save``) goes through that descriptor instead of taking the lock again.
HELD_DIRECTORIES: dict[tuple[int, int], int] = {}


def _close_held_in_child() -> None:
    """In a forked child (a sampling worker): close the held directories' descriptors. An ``flock`` lives
    while any descriptor of it is open, so the parent keeps its lock, and a worker still being reaped after
    its parent was killed does not hold the run for the retry that follows."""
    for fd in HELD_DIRECTORIES.values():
        with contextlib.suppress(OSError):
            os.close(fd)
    HELD_DIRECTORIES.clear()


os.register_at_fork(after_in_child=_close_held_in_child)


def identity(fd: int) -> tuple[int, int]:
    """The file an open descriptor names, whatever path reaches it now."""
    st = os.fstat(fd)
    return st.st_dev, st.st_ino


def kind(mode: int) -> str:
    """What a file of ``st_mode`` is, as a refusal names it."""
    for test, name in (
        (stat.S_ISREG, "a file"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a device"),
        (stat.S_ISBLK, "a device"),
    ):
        if test(mode):
            return name
    return "a special file"


def lstat_at(dir_fd: int, name: str) -> os.stat_result | None:
    """The entry ``name`` of the directory open at ``dir_fd``, itself (a link not followed); None if absent."""
    try:
        return os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
    except FileNotFoundError:
        return None


class NotARegularFile(OSError):
    """A FIFO, socket, device, directory or (relative to a held directory) symbolic link where a file was read."""

    def __init__(self, name: str, mode: int):
        self.kind = kind(mode)
        super().__init__(errno.EINVAL, f"{name} is {self.kind}, not a file")


def read_regular(path: str | Path, dir_fd: int | None = None, limit: int | None = None) -> bytes:
    """The bytes of a regular file (at most ``limit``): ``path`` relative to the directory open at ``dir_fd``
    (a symbolic link not followed), or a path. A FIFO, socket or device is never opened (a FIFO would hold
    the read until someone writes to it): the entry is looked at first, and the file is opened non-blocking
    and looked at again, so one swapped in between is not read either. Raises OSError (NotARegularFile)."""
    st = os.stat(path, dir_fd=dir_fd, follow_symlinks=dir_fd is None)
    if not stat.S_ISREG(st.st_mode):
        raise NotARegularFile(str(path), st.st_mode)
    nofollow = os.O_NOFOLLOW if dir_fd is not None else 0
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | nofollow, dir_fd=dir_fd)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise NotARegularFile(str(path), st.st_mode)
        chunks, left = [], st.st_size if limit is None else limit
        while True:
            chunk = os.read(fd, min(left, 1 << 20) if limit is not None else 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
            if limit is not None:
                left -= len(chunk)
                if left <= 0:
                    break
        return b"".join(chunks)
    finally:
        os.close(fd)


@contextlib.contextmanager
def parent_at(dir_fd: int, relative: str, make: bool = False) -> Iterator[tuple[int, str]]:
    """The directory holding ``relative`` (``checkpoints/iter-000010.pt``) below the one open at ``dir_fd``,
    each step opened without following a symbolic link (and made if missing, with ``make``): yields its
    descriptor and the file's name in it."""
    *folders, name = relative.split("/")
    opened: list[int] = []
    try:
        current = dir_fd
        for folder in folders:
            if make:
                with contextlib.suppress(FileExistsError):
                    os.mkdir(folder, dir_fd=current)
            current = os.open(folder, DIRECTORY_FLAGS, dir_fd=current)
            opened.append(current)
        yield current, name
    finally:
        for fd in opened:
            os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes, *, at: tuple[int, str] | None = None) -> None:
    """Write ``data`` to ``path`` atomically (missing directories made). With ``at`` (a directory's
    descriptor, the file's name relative to it), the file is written there, through no symbolic link, and
    ``path`` only names it in errors: a run that holds its directory keeps writing into that directory
    wherever it is moved."""
    path = Path(path)
    try:
        if at is None:
            path.parent.mkdir(parents=True, exist_ok=True)
            parent = os.open(path.parent, _PARENT_FLAGS)
            try:
                _write_in(parent, path.name, data, path)
            finally:
                os.close(parent)
            return
        with parent_at(at[0], at[1], make=True) as (folder, name):
            _write_in(folder, name, data, path)
    except OSError as exc:
        raise WriteError(str(path), exc) from None


def _write_in(parent: int, name: str, data: bytes, path: Path) -> None:
    """The atomic write of :func:`atomic_write_bytes`, in the directory open at ``parent``: a temporary
    ``.NAME.XXXXXXXX.tmp`` made there, written, fsync'd and renamed over ``name``, or removed on failure."""
    tmp = f".{name}.{secrets.token_hex(4)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600, dir_fd=parent)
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
        os.replace(tmp, name, src_dir_fd=parent, dst_dir_fd=parent)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp, dir_fd=parent)
        raise


def lock_holder(dir_fd: int) -> str:
    """The process a locked directory's ``.lock`` names (its holder writes its pid there), as a refusal
    names it; "another process" where it names none (removed, or not a plain file)."""
    try:
        pid = read_regular(".lock", dir_fd, 32).decode(errors="replace").strip()
    except OSError:
        pid = ""
    return f"process {pid}" if pid.isdigit() else "another process"


def save_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` as :func:`atomic_write_bytes` does, for a model saved from Python
    (``PolicyOptimizer.save``, ``qntrpo.integrations.sb3.QNTRPO.save``), holding the directory it goes into (and for a
    run's ``checkpoints/`` the run directory too) locked for the write: shared with other saves, so that
    saves into one folder never wait for each other, and refused in one line where another process holds
    it, as a live run does (:meth:`qntrpo.run.RunDirectory.lock`). A directory this process holds is
    written through its held descriptor."""
    path = Path(path)
    # Held before anything is made: the run directory of a checkpoints/ folder, the deepest folder there is
    # of those the save makes; then the folder written into.
    first = [path.parent.parent] if path.parent.name == "checkpoints" else []
    if not path.parent.is_dir():
        first.append(next((folder for folder in path.parent.parents if folder.is_dir()), Path(".")))
    opened: list[int] = []
    try:
        for folder in first:
            if folder.is_dir():
                _share(folder, path, opened)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise WriteError(str(path), exc) from None
        held = _share(path.parent, path, opened)
        if held is None:  # a folder this process may write but not read: saved without its lock
            atomic_write_bytes(path, data)
        else:
            atomic_write_bytes(path, data, at=(held, path.name))
    finally:
        for fd in opened:
            os.close(fd)  # closing releases the shared lock


def _share(folder: Path, path: Path, opened: list[int]) -> int | None:
    """``folder`` open and share-locked for the save of ``path`` (its descriptor, appended to ``opened``
    unless this process holds it already); None where it cannot be opened to be locked."""
    import fcntl

    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError:
        return None
    held = HELD_DIRECTORIES.get(identity(fd))
    if held is not None:
        os.close(fd)
        return held
    opened.append(fd)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise ConfigError(
            f"cannot save {path}: {folder} is in use by {lock_holder(fd)}, which is training it: wait for it "
            "to finish or stop it, or save elsewhere"
        ) from None
    except OSError:
        pass  # a file system without flock: saved as before, unlocked
    return fd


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


def checkpoint_bytes(state: dict) -> bytes:
    """A checkpoint file's bytes: ``state`` with the format's name and version."""
    buffer = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, **state}, buffer)
    return buffer.getvalue()


def save_checkpoint(path: str | Path, state: dict) -> None:
    """Write a checkpoint (:func:`save_bytes`: never into a directory a live run holds)."""
    save_bytes(path, checkpoint_bytes(state))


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


# JSON from elsewhere (an archive's MANIFEST.json, an unpacked run's config.json and eval.json) is bounded
# before it is parsed: json.loads recurses once per level of nesting (a file of 200,000 "[" is a
# RecursionError) and holds the whole text and more in memory.
JSON_LIMIT = 16 * 2**20  # bytes; a run's config.json is some 5 kB, an eval.json of 10,000 episodes some 250 kB
JSON_DEPTH = 64  # levels of nesting; what qntrpo writes nests at most 4 deep
_JSON_STRING = rb'"(?:[^"\\]|\\.?)*(?:"|\Z)'  # a string, an unclosed one too: one pass, never rescanned
_NOT_A_BRACKET = bytes(sorted(set(range(256)) - set(b"[]{}")))


class JSONError(ConfigError):
    """JSON that :func:`read_json` refuses; ``problem`` is the phrase (``is nested more than 64 deep``)."""

    def __init__(self, what: str, problem: str, fix: str = ""):
        super().__init__(f"{what} {problem}" + (f": {fix}" if fix else ""))
        self.what, self.problem = what, problem


def json_depth(data: bytes) -> int:
    """The deepest nesting of ``[`` and ``{`` outside strings in the JSON text ``data`` (UTF-8), in one
    linear pass: strings are cut out first (an unclosed one runs to the end), then the brackets counted."""
    import re

    import numpy as np

    brackets = np.frombuffer(
        re.sub(_JSON_STRING, b"", data, flags=re.DOTALL).translate(None, _NOT_A_BRACKET), dtype=np.uint8
    )
    deepest, level = 0, 0
    for start in range(0, len(brackets), 2**20):  # a chunk at a time: a few MB, whatever the text's size
        chunk = brackets[start : start + 2**20]
        levels = level + np.cumsum(np.where((chunk == ord("[")) | (chunk == ord("{")), 1, -1), dtype=np.int64)
        deepest, level = max(deepest, int(levels.max())), int(levels[-1])
    return deepest


def read_json(
    source: str | Path | bytes,
    what: str,
    max_bytes: int = JSON_LIMIT,
    max_depth: int = JSON_DEPTH,
    fix: str = "",
    object_pairs_hook: Any = None,
) -> Any:
    """The JSON value of ``source`` (a file, or its bytes), its size and nesting checked before it is parsed.

    Refused with :class:`JSONError`, in one line ``"<what> <problem>: <fix>"``, if it is larger than
    ``max_bytes`` (a file is read no further), not UTF-8, nested deeper than ``max_depth`` (:func:`json_depth`)
    or not valid JSON (``object_pairs_hook`` may refuse with a ValueError, e.g. a key given twice). A file
    that cannot be read raises the OSError."""
    if isinstance(source, bytes):
        data = source
    else:  # a regular file only: a FIFO would hold the read, a device never end it
        data = read_regular(source, None, max_bytes + 1)
    if len(data) > max_bytes:
        size = f"{len(data)} bytes" if isinstance(source, bytes) else f"larger than {max_bytes} bytes"
        raise JSONError(what, f"is {size}, more than qntrpo reads of such a file ({max_bytes})", fix)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise JSONError(what, f"is not UTF-8 text (byte {exc.start})", fix) from None
    if json_depth(data) > max_depth:
        raise JSONError(what, f"is nested more than {max_depth} deep, deeper than qntrpo reads", fix)
    try:
        return json.loads(text, object_pairs_hook=object_pairs_hook)
    except ValueError as exc:  # a JSONDecodeError, a number of too many digits, the hook's refusal
        raise JSONError(what, f"is not valid JSON: {str(exc).splitlines()[0]}", fix) from None


# Pickled env states are sealed. A checkpoint carries, beside each pickled env, an HMAC-SHA256 of it made
# with a key of this user's (created on first use, readable by them alone), and a pickle is loaded only when
# its seal verifies. A checkpoint made elsewhere, however it arrived (an archive, tar, rsync, a copy without
# any marker), carries no seal this key gives: its env states are never unpickled, and training on starts
# fresh episodes. Where no key can be kept (a read-only home), nothing is sealed and nothing unpickled.
SEAL_KEY_ENV = "QNTRPO_SEAL_KEY"  # a path for the key file instead of $XDG_STATE_HOME/qntrpo/seal.key
_SEAL_KEY_BYTES = 32
_seal_key_cache: list[bytes | None] = []


def seal_key_path() -> Path:
    given = os.environ.get(SEAL_KEY_ENV)
    if given:
        return Path(given)
    state = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(state) / "qntrpo" / "seal.key"


def _read_key(path: Path) -> bytes | None:
    import stat as stat_module

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat_module.S_ISREG(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
            return None  # not a key only this user can read
        key = os.read(fd, _SEAL_KEY_BYTES + 1)
    finally:
        os.close(fd)
    return key if len(key) == _SEAL_KEY_BYTES else None


def seal_key() -> bytes | None:
    """This user's sealing key, made (atomically, mode 0600) on first use; None where it cannot be kept."""
    if _seal_key_cache:
        return _seal_key_cache[0]
    path = seal_key_path()
    key = _read_key(path)
    if key is None and not path.exists():
        try:
            path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".seal.", suffix=".tmp")
            try:
                os.write(fd, os.urandom(_SEAL_KEY_BYTES))
                os.fsync(fd)
            finally:
                os.close(fd)
            try:
                os.link(tmp, path)  # the first process to make it wins; the others read the winner's
            except FileExistsError:
                pass
            finally:
                os.unlink(tmp)
        except OSError:
            pass
        key = _read_key(path)
    _seal_key_cache.append(key)
    return key


def seal(data: bytes) -> str | None:
    """The seal of ``data`` under this user's key (hex), or None where there is no key."""
    import hashlib
    import hmac

    key = seal_key()
    return None if key is None else hmac.new(key, data, hashlib.sha256).hexdigest()


def is_sealed(data: object, given: object) -> bool:
    """Whether ``given`` is this user's seal of the bytes ``data``."""
    import hmac

    if not isinstance(data, bytes) or not isinstance(given, str):
        return False
    expected = seal(data)
    return expected is not None and hmac.compare_digest(expected, given)
