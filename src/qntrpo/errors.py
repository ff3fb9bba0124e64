"""The errors qntrpo raises for problems the user can fix, shared by the library and the command line.

A :class:`ConfigError` speaks the language of the caller. From Python it names keyword arguments
(``batch_size must be ≥ 1, got 0: e.g. batch_size=15000``); the command line renders the same error with
flags (``--batch-size must be ≥ 1, got 0: e.g. --batch-size 15000``) through :meth:`ConfigError.for_cli`.
"""

from __future__ import annotations

import re


def flag(name: str) -> str:
    """The command-line flag of a keyword argument: ``batch_size`` → ``--batch-size``."""
    return "--" + name.replace("_", "-")


class ConfigError(ValueError):
    """A hyperparameter, environment, spec or path the user gave cannot be used; the message says why and
    how to fix it.

    Args:
        message: the text, naming settings by their keyword names; an example value is written
            ``name=value``.
        names: the settings the message names, which :meth:`for_cli` renders as flags.
    """

    def __init__(self, message: str, names: tuple[str, ...] = ()):
        super().__init__(message)
        self.names = names

    def for_cli(self) -> str:
        """The message with every named setting as its flag (``name=value`` as ``--name value``); a name
        that is part of a path (``/tmp/out/run``, ``out.png``) stays as it is."""
        text = str(self)
        for name in sorted(self.names, key=len, reverse=True):  # longest first: max_kl before kl
            text = re.sub(rf"(?<![\w\-/.]){re.escape(name)}=(\S+)", rf"{flag(name)} \1", text)
            text = re.sub(rf"(?<![\w\-/.]){re.escape(name)}(?![\w=/]|\.\w)", flag(name), text)
        return text


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, of a newer format, or does not match what was asked for."""


class WriteError(RuntimeError):
    """A file could not be written (a full disk, a read-only place, no permission): the message names the
    path and the system's reason. What was written before is intact."""

    def __init__(self, path: str, error: OSError):
        super().__init__(f"cannot write {path}: {error.strerror or error}")
        self.path, self.errno = path, error.errno


class SamplerError(RuntimeError):
    """An environment failed while sampling (in this process or a worker); the message says how."""
