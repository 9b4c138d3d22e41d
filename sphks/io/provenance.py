"""What produced a file: package versions and the device, the code's commit and the command.

A result file records ``origin()`` (JSON key ``provenance``, HDF5 attributes), so that a
number can be traced to the code and the command that made it; files written before
``origin()`` existed lack it.
"""

from __future__ import annotations

import functools
import shlex
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import jax

_PACKAGE = Path(__file__).resolve().parent.parent


@functools.cache
def code_commit() -> str:
    """The checkout's commit, with "+dirty" when it has uncommitted changes to tracked files,
    or "unknown" outside a git checkout (an installed wheel). Asked once per process (the
    command primes it when it starts): the code a long job runs is the code it imported,
    not what the checkout holds when a later batch is saved."""
    try:
        def git(*args):
            return subprocess.run(["git", "-C", str(_PACKAGE), *args], capture_output=True,
                                  text=True, timeout=10, check=True).stdout.strip()
        commit = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("+dirty" if dirty else "")


def origin(command: list[str] | None = None) -> dict:
    """{"commit", "command", "written"}: the code's commit (``code_commit``), the command
    line (``command``, default this process's ``sys.argv``, the program named by its file
    name) and the UTC time written."""
    argv = list(sys.argv if command is None else command)
    if argv and command is None:
        argv[0] = Path(argv[0]).name
    return dict(commit=code_commit(), command=shlex.join(argv),
                written=datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"))


def set_options(overrides) -> str:
    """The ``--set`` options that repeat ``overrides`` on a shell's command line, each quoted
    as the shell needs and followed by a space ("" for none): the part of a resume command
    that gives a file's overrides back."""
    return "".join(f"--set {shlex.quote(o)} " for o in overrides)


def package_version(package: str) -> str:
    """The installed version of ``package`` ("unknown" when it is not installed)."""
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "unknown"


def versions() -> dict:
    """Package versions and the device of this process (for reports)."""
    return {"sphks": package_version("sphks"), "jax": jax.__version__,
            "jax_md": package_version("jax-md"), "optax": package_version("optax"),
            "device": str(jax.devices()[0])}
