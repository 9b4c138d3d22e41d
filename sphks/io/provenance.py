"""Where a result came from: the code's commit and the command that made it.

Every result file written from 2026-12-22 on records this block (JSON key ``provenance``,
HDF5 attributes ``provenance_*``), so a number can be traced to the code and the command.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent.parent


def code_commit() -> str:
    """The checkout's commit, with "+dirty" when it has uncommitted changes to tracked files,
    or "unknown" outside a git checkout (an installed wheel)."""
    try:
        def git(*args):
            return subprocess.run(["git", "-C", str(_PACKAGE), *args], capture_output=True,
                                  text=True, timeout=10, check=True).stdout.strip()
        commit = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("+dirty" if dirty else "")


def provenance(command: list[str] | None = None) -> dict:
    """{"commit", "command", "written"}: the code's commit (``code_commit``), the command
    line (``command``, default this process's ``sys.argv``, the program named by its file
    name) and the UTC time written."""
    argv = list(sys.argv if command is None else command)
    if argv and command is None:
        argv[0] = Path(argv[0]).name
    return dict(commit=code_commit(), command=shlex.join(argv),
                written=datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"))
