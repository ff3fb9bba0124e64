"""Run directories: the on-disk form of one training run, written so that a kill loses nothing.

Layout of ``DIR``::

    config.json            algorithm, env, seed, total steps, every hyperparameter, package versions,
                           the machines it ran on
    progress.csv           one row per iteration (rewritten atomically after each iteration)
    checkpoints/iter-NNNNNN.pt   full training state every ``checkpoint_every`` iterations and at the end
    model.pt               the final model (written when the run completes; model.zip for an sb3-trpo peer run)

A run is resumed from its newest loadable checkpoint: rows of ``progress.csv`` after that checkpoint's
iteration are dropped (they are recomputed), so no iteration is counted twice.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import re
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pandas as pd

from .algos import ALGORITHMS, CONFIGS, PEERS
from .engine.agent import PolicyOptimizer, machine, versions
from .errors import CheckpointError, ConfigError
from .io import (
    DIRECTORY_FLAGS,
    HELD_DIRECTORIES,
    JSONError,
    NotARegularFile,
    atomic_write_bytes,
    check_writable_directory,
    checkpoint_bytes,
    identity,
    kind,
    lock_holder,
    lstat_at,
    parent_at,
    read_json,
    read_regular,
)
from .sampling.backends import backend_for
from .settings.config import CommonConfig, check_total_steps
from .settings.presets import saved_hyperparameters
from .settings.retired import retired_message, retired_settings

CHECKPOINT_RE = re.compile(r"iter-(\d+)\.pt$")
# The files a run writes: what --overwrite may delete (RunDirectory.foreign_entries), each a regular file
# that starts as a run's does (_HEADS). ``.NAME.XXXXXXXX.tmp`` are the atomic writer's temporaries of a killed
# process, NAME one of these files.
_FILES = r"config\.json|progress\.csv|model\.pt|model\.zip|model-vecnormalize\.pkl|eval\.json|\.untrusted"
_CHECKPOINTS = r"iter-\d+\.pt|latest\.zip|latest-vecnormalize\.pkl"
_RUN_FILE = re.compile(rf"{_FILES}|\.(?:{_FILES})\.[a-z0-9_]{{8}}\.tmp")
_RUN_CHECKPOINT = re.compile(rf"{_CHECKPOINTS}|\.(?:{_CHECKPOINTS})\.[a-z0-9_]{{8}}\.tmp")
_TEMPORARY = re.compile(r"\..+\.[a-z0-9_]{8}\.tmp")
_ZIP = b"PK\x03\x04"  # torch.save's format (model.pt, checkpoints) and SB3's (model.zip)
_PICKLE = b"\x80"  # a pickle of protocol 2 or later (VecNormalize's statistics)
_CONFIG_LIMIT = 2**20  # bytes; a run's config.json is some 5 kB


def _written_by_a_run(name: str, head: bytes) -> bool:
    """Whether a file called ``name`` whose first bytes are ``head`` starts as the run's file of that name
    does (a temporary may hold anything: a killed writer left it half-written)."""
    if _TEMPORARY.fullmatch(name):
        return True
    if name == "progress.csv":  # a header naming the columns every run writes first, or no rows yet
        columns = head.split(b"\n", 1)[0].strip().split(b",")
        return not head.strip() or {b"iteration", b"env_steps"} <= set(columns)
    if name.endswith((".pt", ".zip")):
        return head.startswith(_ZIP)
    if name.endswith(".pkl"):
        return head.startswith(_PICKLE)
    if name == "eval.json":
        return head.lstrip().startswith(b"{")
    if name == ".untrusted":
        return head.lstrip().startswith(b"[")
    return name == "config.json"  # read whole and checked by _config_problem


def _not_a_runs_config(config: Any) -> str | None:
    """Why a parsed config.json is not one this library writes (None if it is): every run's names one of
    its algorithms, the env, the seed, the hyperparameters, the versions it ran with (qntrpo's among them)
    and the machines it ran on."""
    if not isinstance(config, dict):
        return f"holds a JSON {type(config).__name__}"
    missing = [k for k in ("algo", "env_id", "seed", "hyperparameters", "versions", "machines") if k not in config]
    if missing:
        return f"has no {', '.join(missing)}"
    versions_, machines = config["versions"], config["machines"]
    if config["algo"] not in (*CONFIGS, *PEERS):
        return f"names no algorithm of qntrpo ({config['algo']!r})"
    if not isinstance(config["env_id"], str) or type(config["seed"]) is not int:
        return "has an env_id or seed of another type than a run writes"
    if not isinstance(config["hyperparameters"], dict):
        return "has hyperparameters that are not an object"
    if not isinstance(versions_, dict) or not isinstance(versions_.get("qntrpo"), str):
        return "has versions that name no qntrpo version"
    if not isinstance(machines, list) or not machines or not all(isinstance(m, str) for m in machines):
        return "has machines that are not a list of machines"
    return None


class RunDirectory:
    """A run directory. While this process trains it, it is held (:meth:`lock`): open by descriptor and
    locked, every file of the run read and written through that descriptor, so that the directory checked
    is the one written, and a run moved meanwhile (``mv run elsewhere``) keeps writing into itself."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fd: int | None = None  # the directory, while held
        self._lock_file: int | None = None  # its .lock, open while held (and locked where flock is not)

    # ------------------------------------------------------------------------------------------- the lock
    def _open(self) -> int | None:
        """The directory, opened once and not through a symbolic link; None where there is none."""
        try:
            return os.open(self.path, DIRECTORY_FLAGS)
        except FileNotFoundError:
            return None
        except OSError as exc:
            if self.path.is_symlink():
                raise ConfigError(
                    f"output directory {self.path} is a symbolic link: give the directory itself "
                    f"({self.path.resolve()})",
                    ("out",),
                ) from None
            if exc.errno == errno.ENOTDIR:
                raise ConfigError(
                    f"output directory {self.path} is a file, not a directory: choose another out", ("out",)
                ) from None
            raise ConfigError(f"cannot open {self.path}: {exc.strerror or exc}; choose another out", ("out",)) from None

    def lock(self, timeout: float = 5.0) -> None:
        """Hold the directory until :meth:`unlock` or the process ends: open it by descriptor and take an
        exclusive ``flock`` on the directory itself.

        The lock belongs to the directory, not to a path or a file in it: deleting ``.lock`` does not free
        it, and a run moved elsewhere stays locked where it went, while a new directory at its old path is
        free. The kernel releases it when the process exits, however it dies; the sampling processes a run
        forks close their copy of the descriptor (:data:`qntrpo.io.HELD_DIRECTORIES`). A second process
        that wants the directory waits up to ``timeout`` seconds (a sweep's retry may start while the
        killed attempt is still being reaped), then is refused. ``.lock`` records the holder's pid for that
        refusal; one that is not a plain file of one name holding a pid (a FIFO, a link to someone's file)
        is refused, never opened or written. Taking it again through this object does nothing."""
        import fcntl
        import time

        if self._fd is not None:
            return
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot lock {self.path}: {exc.strerror or exc}; choose another out", ("out",)) from None
        fd = self._open()
        if fd is None:
            raise ConfigError(f"cannot lock {self.path}: it was removed as it was made; choose another out", ("out",))
        try:
            if identity(fd) in HELD_DIRECTORIES:
                raise self._in_use(f"process {os.getpid()} (this process)")
            deadline = time.monotonic() + timeout
            flocked = True
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        raise self._in_use(lock_holder(fd)) from None
                    time.sleep(0.1)
                except OSError:  # a file system without flock on directories: .lock's record lock instead
                    flocked = False
                    break
            self._lock_file = self._take_lock_file(fd, None if flocked else deadline)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        HELD_DIRECTORIES[identity(fd)] = fd

    def _take_lock_file(self, fd: int, deadline: float | None) -> int:
        """``.lock`` of the directory open at ``fd``, checked, opened and given this process's pid; locked
        (``lockf``) until ``deadline`` where the directory itself could not be."""
        import fcntl
        import time

        self._check_lock_file(fd)
        try:
            lock = os.open(
                ".lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o644, dir_fd=fd
            )
        except OSError as exc:
            raise ConfigError(f"cannot lock {self.path}: {exc.strerror or exc}; choose another out", ("out",)) from None
        try:
            st = os.fstat(lock)  # the file opened, whatever was swapped in after the check
            problem = _lock_file_problem(st, os.pread(lock, 64, 0) if stat.S_ISREG(st.st_mode) else b"")
            if problem is not None:
                raise self._bad_lock_file(problem)
            while deadline is not None:
                try:
                    fcntl.lockf(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise self._in_use(lock_holder(fd)) from None
                    time.sleep(0.1)
            os.ftruncate(lock, 0)
            os.pwrite(lock, f"{os.getpid()}\n".encode(), 0)  # who holds it, for the refusal of another
        except BaseException:
            os.close(lock)
            raise
        return lock

    def _check_lock_file(self, fd: int) -> None:
        """Refuse a ``.lock`` that is not a run's: anything but a regular file of one name (no link to
        another file) holding a pid or nothing. A FIFO, socket or device is not opened to find out."""
        st = lstat_at(fd, ".lock")
        if st is None:
            return
        try:
            head = read_regular(".lock", fd, 64) if stat.S_ISREG(st.st_mode) else b""
        except NotARegularFile as exc:  # swapped in since
            raise self._bad_lock_file(exc.kind) from None
        except OSError as exc:
            raise ConfigError(
                f"cannot read {self.path / '.lock'}: {exc.strerror or exc}; choose another out", ("out",)
            ) from None
        problem = _lock_file_problem(st, head)
        if problem is not None:
            raise self._bad_lock_file(problem)

    def _bad_lock_file(self, what: str) -> ConfigError:
        return ConfigError(
            f"{self.path / '.lock'} is {what}, not the lock file a qntrpo run writes: nothing was touched; "
            "remove it yourself, or choose another out",
            ("out",),
        )

    def _in_use(self, by: str) -> ConfigError:
        return ConfigError(
            f"{self.path} is in use by {by}, which is training it: wait for it to finish or stop it, "
            "or choose another out",
            ("out",),
        )

    def holder(self) -> str | None:
        """Who holds the directory, if another process does ("process PID"), else None."""
        if self._fd is not None:
            return None
        try:
            fd = self._open()
        except ConfigError:
            return None
        if fd is None:
            return None
        try:
            return self._holder_at(fd)
        finally:
            os.close(fd)

    def _holder_at(self, fd: int) -> str | None:
        import fcntl

        if identity(fd) in HELD_DIRECTORIES:
            return None  # this process holds it
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # the probe: shared, released at once
        except BlockingIOError:
            return lock_holder(fd)
        except OSError:  # no flock on directories here: the holder's record lock on .lock
            try:
                read_regular(".lock", fd, 0)
                lock = os.open(".lock", os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=fd)
            except OSError:
                return None
            try:
                fcntl.lockf(lock, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:
                return lock_holder(fd)
            finally:
                os.close(lock)
            return None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None

    def unlock(self) -> None:
        if self._lock_file is not None:
            os.close(self._lock_file)
            self._lock_file = None
        if self._fd is not None:
            HELD_DIRECTORIES.pop(identity(self._fd), None)
            os.close(self._fd)  # closing the descriptor releases the lock
            self._fd = None

    @contextlib.contextmanager
    def _descriptor(self) -> Iterator[int | None]:
        """The directory's descriptor: the held one, else one opened for the block (None: no directory)."""
        if self._fd is not None:
            yield self._fd
            return
        fd = self._open()
        try:
            yield fd
        finally:
            if fd is not None:
                os.close(fd)

    # ---------------------------------------------------------------------------------------- the files
    config_path = property(lambda self: self.path / "config.json")
    progress_path = property(lambda self: self.path / "progress.csv")
    checkpoint_dir = property(lambda self: self.path / "checkpoints")
    model_path = property(lambda self: self.path / "model.pt")
    peer_model_path = property(lambda self: self.path / "model.zip")  # a finished sb3-trpo peer run

    untrusted_path = property(lambda self: self.path / ".untrusted")

    def _read(self, name: str, limit: int | None = None) -> bytes:
        """The run's file ``name`` (a regular file only): through the held directory, else at its path."""
        if self._fd is not None:
            return read_regular(name, self._fd, limit)
        return read_regular(self.path / name, None, limit)

    def _has(self, name: str) -> bool:
        if self._fd is not None:
            return lstat_at(self._fd, name) is not None
        return (self.path / name).exists()

    def write_bytes(self, name: str, data: bytes) -> None:
        """Write the run's file ``name`` (``checkpoints/latest.zip``) atomically: through the held directory
        while this process holds the run, so that a run moved meanwhile keeps its files; else at its path."""
        if self._fd is not None:
            atomic_write_bytes(self.path / name, data, at=(self._fd, name))
        else:
            atomic_write_bytes(self.path / name, data)

    def write_text(self, name: str, text: str) -> None:
        self.write_bytes(name, text.encode())

    def write_json(self, name: str, obj: Any) -> None:
        self.write_text(name, json.dumps(obj, indent=2, sort_keys=True) + "\n")

    def save_model(self, agent: PolicyOptimizer, name: str) -> None:
        """Write ``agent``'s full training state as the run's file ``name`` (:meth:`write_bytes`)."""
        self.write_bytes(name, checkpoint_bytes(agent.state_dict()))

    def remove(self, name: str) -> None:
        """Delete the run's file ``name`` if it is there (while held: through the held directory)."""
        if self._fd is None:
            (self.path / name).unlink(missing_ok=True)
            return
        with parent_at(self._fd, name) as (folder, file), contextlib.suppress(FileNotFoundError):
            os.unlink(file, dir_fd=folder)

    def make_directory(self, name: str) -> None:
        """Make the run's folder ``name`` (``checkpoints``) if it is missing."""
        if self._fd is None:
            (self.path / name).mkdir(parents=True, exist_ok=True)
            return
        with contextlib.suppress(FileExistsError):
            os.mkdir(name, dir_fd=self._fd)

    def remove_temporaries(self) -> None:
        """Delete what the atomic writer of a killed process left (``.NAME.XXXXXXXX.tmp``) in the run and its
        ``checkpoints/``. Only while this process holds the run (no other writes there)."""
        assert self._fd is not None
        checkpoints = _checkpoints_folder(self._fd)
        try:
            for folder in [self._fd, *([checkpoints] if checkpoints is not None else [])]:
                for name in os.listdir(folder):
                    entry = lstat_at(folder, name)
                    if _TEMPORARY.fullmatch(name) and entry is not None and stat.S_ISREG(entry.st_mode):
                        _unlink(name, folder)
        finally:
            if checkpoints is not None:
                os.close(checkpoints)

    def mark_untrusted(self, names: list[str]) -> None:
        """Record that the files ``names`` (relative to the run, e.g. ``checkpoints/iter-000010.pt``) came
        from elsewhere (``qntrpo unpack``): their pickled env states are never unpickled on resume."""
        self.write_json(".untrusted", sorted({*self.untrusted(), *names}))

    def untrusted(self) -> set[str]:
        """The files of the run (relative names) that came from elsewhere (:meth:`mark_untrusted`). A marker
        that cannot be read marks every file as untrusted."""
        try:
            names = read_json(self._read(".untrusted", _CONFIG_LIMIT + 1), str(self.untrusted_path), _CONFIG_LIMIT)
        except FileNotFoundError:
            return set()
        except (OSError, ValueError):
            names = None
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            return {"*"}
        return set(names)

    def is_trusted(self, path: Path) -> bool:
        """Whether ``path`` inside the run was written on this machine, not unpacked from an archive."""
        marked = self.untrusted()
        return "*" not in marked and path.relative_to(self.path).as_posix() not in marked

    def exists(self) -> bool:
        return self._has("config.json")

    def is_complete(self) -> bool:
        return self._has("model.pt") or self._has("model.zip")

    def read_config(self) -> dict[str, Any]:
        try:
            config = read_json(self._read("config.json", _CONFIG_LIMIT + 1), str(self.config_path), _CONFIG_LIMIT)
        except NotARegularFile as exc:
            raise ConfigError(
                f"{self.config_path} is {exc.kind}, not the file a qntrpo run writes: is {self.path} a qntrpo run "
                "directory?"
            ) from None
        except JSONError as exc:
            raise ConfigError(f"{exc}: is {self.path} a qntrpo run directory?") from None
        except (OSError, ValueError) as exc:
            raise ConfigError(
                f"{self.config_path} is missing or unreadable ({type(exc).__name__}): "
                f"is {self.path} a qntrpo run directory?"
            ) from None
        if not isinstance(config, dict):
            raise ConfigError(
                f"{self.config_path} holds a JSON {type(config).__name__}, not the object a qntrpo run writes: "
                f"is {self.path} a qntrpo run directory?"
            )
        missing = [key for key in ("algo", "env_id", "seed") if key not in config]
        hyperparameters = config.get("hyperparameters", {})
        if missing or not isinstance(hyperparameters, dict):
            problem = f"has no {', '.join(missing)}" if missing else "has hyperparameters that are not an object"
            raise ConfigError(
                f"{self.config_path} {problem}, as every qntrpo run's has: is {self.path} a qntrpo run directory?"
            )
        return config

    # --------------------------------------------------------------------------------- what --overwrite clears
    def _examine(self, fd: int) -> tuple[list[str], list[str], str | None]:
        """The directory open at ``fd`` as --overwrite sees it: the run's own entries (what :meth:`clear`
        deletes, a folder after its files), the foreign ones (as a refusal names them), and, where its
        config.json is not one this library wrote, why (then every entry is foreign).

        A run's own file is a regular file with a run file's name that starts as that file does (config.json
        a run's whole, checkpoints and models torch's or SB3's zip, progress.csv a run's header, ...), and
        ``checkpoints/`` a real folder of such checkpoints. Everything is looked at through ``fd`` (no path
        is followed again) and nothing but a regular file is opened."""
        names = sorted(name for name in os.listdir(fd) if name != ".lock")
        if not names:
            return [], [], None
        problem = self._config_problem(fd)
        if problem is not None:
            return [], [_named(lstat_at(fd, name), name) for name in names], problem
        own: list[str] = []
        foreign: list[str] = []
        for name in names:
            st = lstat_at(fd, name)
            if st is None:  # gone since it was listed
                continue
            inner = _checkpoints_folder(fd) if name == "checkpoints" else None
            if inner is not None:
                try:
                    for checkpoint in sorted(os.listdir(inner)):
                        entry = lstat_at(inner, checkpoint)
                        if entry is None:
                            continue
                        if _RUN_CHECKPOINT.fullmatch(checkpoint) and _starts_as_a_runs(inner, checkpoint, entry):
                            own.append(f"checkpoints/{checkpoint}")
                        else:
                            foreign.append(_named(entry, f"checkpoints/{checkpoint}"))
                finally:
                    os.close(inner)
                own.append(name)
            elif _RUN_FILE.fullmatch(name) and _starts_as_a_runs(fd, name, st):
                own.append(name)
            else:
                foreign.append(_named(st, name))
        return own, foreign, None

    def _config_problem(self, fd: int) -> str | None:
        """Why the config.json of the directory open at ``fd`` is not one this library wrote, or None."""
        st = lstat_at(fd, "config.json")
        if st is None:
            return "it has no config.json"
        if not stat.S_ISREG(st.st_mode):
            return f"its config.json is {kind(st.st_mode)}"
        if st.st_size > _CONFIG_LIMIT:
            return "its config.json is larger than any a run writes"
        try:
            config = read_json(read_regular("config.json", fd, _CONFIG_LIMIT + 1), "config.json", _CONFIG_LIMIT)
        except NotARegularFile as exc:
            return f"its config.json is {exc.kind}"
        except (OSError, ValueError):
            return "its config.json is not readable JSON"
        problem = _not_a_runs_config(config)
        return None if problem is None else f"its config.json {problem}, so no qntrpo run wrote it"

    def foreign_entries(self) -> list[str]:
        """What in the directory a qntrpo run did not write (:meth:`_examine`): everything but a run's own
        files (config.json, progress.csv, model.pt, a peer's model.zip and its statistics, eval.json, the
        lock, the archive marker, the atomic writer's temporaries) and ``checkpoints/`` holding checkpoints
        only. A symbolic link or a special file is always foreign, and so is everything in a directory whose
        config.json is not a run's."""
        with self._descriptor() as fd:
            return [] if fd is None else self._examine(fd)[1]

    def clear(self) -> None:
        """Delete the run's own files (:meth:`foreign_entries` must be empty), keeping the directory and its
        lock: the process that holds the lock keeps it while it starts the run anew. What it deletes is what
        it examined, through the same descriptor."""
        with self._descriptor() as fd:
            if fd is None:
                return
            own, _, _ = self._examine(fd)
            checkpoints = _checkpoints_folder(fd) if "checkpoints" in own else None
            if checkpoints is not None:
                try:
                    for name in own:
                        if name.startswith("checkpoints/"):
                            _unlink(name.split("/", 1)[1], checkpoints)
                finally:
                    os.close(checkpoints)
                with contextlib.suppress(FileNotFoundError):
                    os.rmdir("checkpoints", dir_fd=fd)
            for name in own:
                if "/" not in name and name != "checkpoints":
                    _unlink(name, fd)

    def read_progress(self) -> pd.DataFrame:
        try:
            data = self._read("progress.csv")
        except FileNotFoundError:
            return pd.DataFrame()
        if not data:
            return pd.DataFrame()
        return pd.read_csv(io.BytesIO(data))

    def write_progress(self, rows: list[dict[str, Any]]) -> None:
        self.write_text("progress.csv", pd.DataFrame(rows).to_csv(index=False))

    def checkpoints(self) -> list[Path]:
        """Checkpoint files, oldest first."""
        if self._fd is not None:
            folder = _checkpoints_folder(self._fd)
            if folder is None:
                return []
            try:
                paths = [self.checkpoint_dir / name for name in os.listdir(folder)]
            finally:
                os.close(folder)
        elif self.checkpoint_dir.is_dir():
            paths = list(self.checkpoint_dir.iterdir())
        else:
            return []
        found = [(int(m.group(1)), p) for p in paths if (m := CHECKPOINT_RE.search(p.name))]
        return [p for _, p in sorted(found)]

    def checkpoint_path(self, iteration: int) -> Path:
        return self.path / self.checkpoint_name(iteration)

    @staticmethod
    def checkpoint_name(iteration: int) -> str:
        return f"checkpoints/iter-{iteration:06d}.pt"

    def latest_model_path(self) -> Path:
        """model.pt if the run finished, else its newest checkpoint."""
        if self.model_path.exists():
            return self.model_path
        checkpoints = self.checkpoints()
        if not checkpoints:
            raise CheckpointError(
                f"{self.path} holds no model.pt and no checkpoints: train it first (qntrpo train ... --out {self.path})"
            )
        return checkpoints[-1]


def _named(st: os.stat_result | None, name: str) -> str:
    """An entry as a refusal names it: a symbolic link or a special file with what it is."""
    if st is None or stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode):
        return name
    return f"{name} ({kind(st.st_mode)})"


def _checkpoints_folder(fd: int) -> int | None:
    """The ``checkpoints/`` folder of the run directory open at ``fd``, opened (not through a symbolic link),
    or None where there is no such folder."""
    st = lstat_at(fd, "checkpoints")
    if st is None or not stat.S_ISDIR(st.st_mode):
        return None
    return os.open("checkpoints", DIRECTORY_FLAGS, dir_fd=fd)


def _unlink(name: str, fd: int) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(name, dir_fd=fd)


def _starts_as_a_runs(fd: int, name: str, st: os.stat_result) -> bool:
    """Whether the entry ``name`` of the directory open at ``fd`` is a regular file that starts as the run's
    file of that name does (:func:`_written_by_a_run`); nothing else is opened."""
    if not stat.S_ISREG(st.st_mode):
        return False
    try:
        return _written_by_a_run(name, read_regular(name, fd, 4096))
    except OSError:
        return False


def _lock_file_problem(st: os.stat_result, head: bytes) -> str | None:
    """What a ``.lock`` of this status and start is, where it is not a run's lock file: a regular file of
    one name holding a pid (or nothing yet)."""
    if not stat.S_ISREG(st.st_mode):
        return kind(st.st_mode)
    if st.st_nlink != 1:
        return f"a file of {st.st_nlink} names (a hard link to another file)"
    if not re.fullmatch(rb"\d{0,20}\n?", head):
        return "a file holding something other than a process id"
    return None


def prepare_run(
    out: str | Path,
    config: CommonConfig,
    env_id: str,
    seed: int,
    total_steps: int,
    overwrite: bool = False,
    resume: bool = False,
    command: list[str] | None = None,
    label: str | None = None,
    preset: str | None = None,
) -> tuple[PolicyOptimizer, RunDirectory, list[dict[str, Any]]]:
    """Validate everything, then create (or reopen) the run directory and the agent.

    ``config`` is the run's settings, validated once where they were given (a preset's values with the given
    ones on top; ``preset`` is recorded in ``config.json``); its class names the algorithm. Nothing is
    written before the environment and the output directory have been checked.
    Returns the agent (restored from the newest checkpoint when resuming), the run directory and the
    progress rows kept so far.
    """
    algo = config.algo
    check_total_steps(total_steps)
    run = RunDirectory(out)
    if resume and overwrite:
        raise ConfigError("resume and overwrite contradict each other: choose one", ("resume", "overwrite"))
    check_writable_directory(run.path)
    if resume and run.path.exists():
        run.lock()
        try:
            if run.exists():
                return _resume(run, config, env_id, seed, total_steps)
        except BaseException:
            run.unlock()
            raise
    else:
        check_replaceable(run, overwrite)  # refused before anything is built; checked again under the lock
    try:
        agent = ALGORITHMS[algo](env_id, seed=seed, config=config)  # checks the env id and its spaces
    except BaseException:
        run.unlock()  # a --resume of a directory without a run took the lock above
        raise
    try:
        run.lock()  # before the directory is checked, emptied or written: one writer for its whole life
        check_replaceable(run, overwrite)
        run.clear()
    except BaseException:
        agent.close()
        run.unlock()
        raise
    run.write_json(
        "config.json",
        {
            "algo": algo,
            "label": label or algo,
            "preset": preset,
            "env_id": env_id,
            "seed": seed,
            "total_steps": total_steps,
            "hyperparameters": agent.config.to_dict(),
            "versions": versions(),
            "machines": [machine()],
            "command": command or [],
        },
    )
    return agent, run, []


def check_replaceable(run: RunDirectory, overwrite: bool) -> None:
    """Refuse to start a run in ``run.path`` unless it is new, empty, or (with ``overwrite``) a run directory
    this library wrote and nothing else (:meth:`RunDirectory.foreign_entries`): never a symbolic link, the
    working directory or one above it, a directory another process holds, or one holding anything a run does
    not write. The directory is opened once and looked at through that descriptor only (the held one while
    ``run`` is locked, the one :meth:`RunDirectory.clear` then empties)."""
    try:
        with run._descriptor() as fd:
            if fd is not None:
                _check_replaceable_at(run, fd, overwrite)
    except OSError as exc:  # a folder in it that cannot be read
        raise ConfigError(f"cannot read {run.path}: {exc.strerror or exc}; choose another out", ("out",)) from None


def _check_replaceable_at(run: RunDirectory, fd: int, overwrite: bool) -> None:
    path = run.path
    if run._fd is None:
        holder = run._holder_at(fd)
        if holder is not None:
            raise run._in_use(holder)
        run._check_lock_file(fd)  # held, lock() checked it (and reading it again would drop a lockf lock)
    if not [name for name in os.listdir(fd) if name != ".lock"]:
        return
    if not overwrite:
        raise ConfigError(
            f"output directory {path} already exists and is not empty: "
            f"pass overwrite to replace it, resume to continue it, or choose another out",
            ("overwrite", "resume", "out"),
        )
    if identity(fd) in _working_directories():
        raise ConfigError(
            f"overwrite would replace {path}, which holds the working directory: choose another out",
            ("overwrite", "out"),
        )
    _, foreign, problem = run._examine(fd)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        why = f"; {problem}" if problem is not None else ""
        raise ConfigError(
            f"overwrite replaces only a qntrpo run directory, and {path} holds what a run does not write "
            f"({shown}{why}): nothing was touched; choose another out, or move those files away yourself",
            ("overwrite", "out"),
        )


def _working_directories() -> set[tuple[int, int]]:
    """The working directory and every one above it, as files (whatever paths name them)."""
    try:
        here = Path.cwd()
    except OSError:
        return set()
    found = set()
    for folder in (here, *here.parents):
        with contextlib.suppress(OSError):
            st = os.stat(folder)
            found.add((st.st_dev, st.st_ino))
    return found


def changed_hyperparameters(config: CommonConfig, saved: dict[str, Any]) -> list[str]:
    """The settings in which ``config`` (as a run would be started now) and a run's saved hyperparameters
    differ. The saved ones are read through the same config class, a setting added to qntrpo after the run
    started at the value it ran with (:func:`~qntrpo.settings.presets.saved_hyperparameters`); settings that do
    not change what a run computes (``n_workers``) are not compared."""
    return _changed(config, type(config).from_dict(saved_hyperparameters(config.algo, saved)))


def _changed(config: CommonConfig, started: CommonConfig) -> list[str]:
    """The settings that change what a run computes in which two configs of one algorithm differ."""
    given, started_with = config.to_dict(), started.to_dict()
    return sorted(key for key in type(config).outcome_fields() if given[key] != started_with[key])


def _resume(
    run: RunDirectory, config: CommonConfig, env_id: str, seed: int, total_steps: int
) -> tuple[PolicyOptimizer, RunDirectory, list[dict[str, Any]]]:
    algo = config.algo
    saved = run.read_config()
    for key, given in (("algo", algo), ("env_id", env_id), ("seed", seed)):
        if saved.get(key) != given:
            raise ConfigError(f"cannot resume {run.path}: it was started with {key}={saved.get(key)!r}, not {given!r}")
    stored = saved.get("hyperparameters") or {}
    retired = retired_settings(stored)
    if retired:  # a setting this qntrpo no longer has: the run is kept, and the commit named continues it
        raise ConfigError(f"cannot resume {run.path}: {retired_message(retired)}")
    try:
        started = CONFIGS[algo].from_dict(saved_hyperparameters(algo, stored))
    except ConfigError as exc:  # the file's fault, not the command line's: named by its keys, not as flags
        raise ConfigError(
            f"cannot resume {run.path}: its config.json holds settings this qntrpo cannot use ({exc}); "
            "it was edited or written by another version: start the run again with overwrite, or into another out",
            ("overwrite", "out"),
        ) from None
    backend = backend_for(started)
    if not backend.exact_resume:
        raise ConfigError(
            f"cannot resume {run.path}: it sampled with env_backend {started.env_backend} (the {backend.name} "
            "sampler), which cannot save its envs' states, so its episodes cannot continue exactly; start it "
            "again (overwrite), or train with env_backend=gymnasium to be able to resume",
            ("env_backend", "overwrite"),
        )
    changed = _changed(config, started)
    if changed:
        raise ConfigError(
            f"cannot resume {run.path} with different hyperparameters ({', '.join(changed)}): "
            f"give the same flags as the original run"
        )
    run.remove_temporaries()  # half-written files of a killed process; we hold the lock
    agent: PolicyOptimizer | None = None
    for path in reversed(run.checkpoints()):  # newest loadable checkpoint; a damaged newest one is skipped
        try:
            # A checkpoint this machine wrote continues its episodes exactly; one unpacked from an archive
            # is data from elsewhere, whose pickled env states are never unpickled (fresh episodes).
            agent = ALGORITHMS[algo].load(path, trusted=run.is_trusted(path), env=env_id)
            break
        except CheckpointError:
            continue
    if agent is not None and agent.final_only:
        agent.close()
        raise ConfigError(
            f"cannot resume {run.path}: its newest checkpoint holds the final policy only (an archive of "
            "qntrpo pack --final), not the state that training on needs; train it again here to extend it"
        )
    if agent is None:
        agent = ALGORITHMS[algo](env_id, seed=seed, config=config)
    else:  # where to sample is this command's choice, not the checkpoint's
        agent.set_sampling(config)
    progress = run.read_progress()
    # Rows after the checkpoint are dropped: they are recomputed. Missing values stay missing (written
    # back as empty fields, as the original run wrote them), so the file reads the same as before the kill.
    rows = [] if progress.empty else [row for row in progress.to_dict("records") if row["iteration"] <= agent.iteration]
    # Every machine the run's iterations were timed on, for reading its times ("not recorded" for the part
    # run before qntrpo recorded them).
    machines = saved.get("machines", ["not recorded"])
    if machine() not in machines:
        machines = [*machines, machine()]
    if saved.get("total_steps") != total_steps or saved.get("machines") != machines:
        saved.update(total_steps=total_steps, machines=machines)
        run.write_json("config.json", saved)
    run.remove("model.pt")
    return agent, run, rows


def execute_run(
    agent: PolicyOptimizer,
    run: RunDirectory,
    rows: list[dict[str, Any]],
    total_steps: int,
    callback: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Train ``agent`` to ``total_steps``, logging every iteration and checkpointing into ``run``."""
    every = agent.config.checkpoint_every

    def on_iteration(row: dict[str, Any]) -> None:
        rows.append(row)
        run.write_progress(rows)
        if agent.iteration % every == 0 or agent.env_steps >= total_steps:
            run.save_model(agent, run.checkpoint_name(agent.iteration))  # into the held directory
        if callback is not None:
            callback(row)

    try:
        agent.learn(total_steps, callback=on_iteration)
        run.save_model(agent, "model.pt")
    finally:
        agent.close()
        run.unlock()
    return rows
