"""What the tests of hostile input share (tests/test_hostile_*.py): a tiny run's flags, the one-line refusal
they all expect, and a snapshot of a tree to show that nothing was touched."""

import os
import sys
from dataclasses import dataclass
from pathlib import Path

QNTRPO_BIN = str(Path(sys.executable).parent / "qntrpo")
TINY = ["--env", "CartPole-v1", "--algo", "trpo", "--batch-size", "256", "--n-envs", "2", "--no-progress"]


@dataclass
class Result:
    """A command's exit status and standard error."""

    returncode: int
    stderr: str


def refused(res, *words):
    """Exit status 2 and one line on stderr, holding each of ``words``."""
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    for word in words:
        assert word in lines[0], lines[0]


def snapshot(root):
    """Every path under ``root`` (links not followed) with its bytes, to check nothing was touched."""
    return {
        p.relative_to(root).as_posix(): (os.readlink(p) if p.is_symlink() else p.read_bytes() if p.is_file() else None)
        for p in sorted(root.rglob("*"))
    }
