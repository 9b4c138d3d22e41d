"""JAX's persistent compilation cache for the ``sphks`` command.

Every ``sphks`` process compiles the same few programs (the neighbour-list allocation, the
chunk of steps) for a given case; JAX can keep the compiled executables on disk and reuse
them in the next process with the same shapes and options. On the engine benchmark's 2D
case that saves about 4 s of each run (allocation 2.2 -> 0.5 s, first compile 1.3 -> 0.05 s,
init 0.7 -> 0.1 s on 2 CPU cores). Results are bit-identical: only compilation is skipped.

The command line turns it on (``cli.main``); the library leaves JAX's configuration to
its caller. ``SPHKS_COMPILATION_CACHE`` selects the folder: unset, the user's cache folder
(``$XDG_CACHE_HOME/sphks/jax`` or ``~/.cache/sphks/jax``); ``0`` or ``off``, no cache; any
other value, that folder.
"""

from __future__ import annotations

import os


def folder() -> str | None:
    """The cache folder the environment asks for, or None when it is switched off."""
    value = os.environ.get("SPHKS_COMPILATION_CACHE")
    if value is not None:
        return None if value.strip().lower() in ("0", "off", "") else value
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "sphks", "jax")


def enable() -> str | None:
    """Point JAX at the cache folder (created if need be); returns it, or None if off."""
    path = folder()
    if path is None:
        return None
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return None  # an unwritable home: run without the cache rather than fail
    import jax

    jax.config.update("jax_compilation_cache_dir", path)
    # cache every program, however small: jax-md's neighbour-list allocation runs ~60 tiny
    # ones eagerly (~30 ms to compile each, all under JAX's default 1 s threshold and a
    # 0.1 s one too); cached, the allocation takes 0.5 s instead of 2.2 s
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path
