"""Child-process hygiene shared by sweeps and sampling workers."""

from __future__ import annotations


def die_with_parent() -> None:
    """In a child process: ask Linux to SIGKILL it when its parent dies, so no orphan keeps running."""
    import ctypes
    import signal

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
