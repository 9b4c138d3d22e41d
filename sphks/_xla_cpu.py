"""XLA CPU settings chosen for SPH's gather-and-reduce workload, applied before JAX starts.

XLA's CPU backend (jaxlib 0.10) hands small reductions, such as summing a length-2 or 3
vector axis or the cumulative sums in jax-md's neighbour-list rebuild, to YNNPACK
fusions that are several times slower than its own loops for these shapes (measured on
the benchmark's 1,584-particle Poiseuille case: a step took 2.8 ms with them, 1.3 ms
without; a neighbour-list rebuild 16 ms against 7 ms). We turn them off with
``--xla_cpu_experimental_ynn_fusion_type=`` unless the user set that flag, or set
SPHKS_XLA_DEFAULTS=0, or jaxlib is older than the release that knows the flag (XLA aborts
on unknown flags). It only affects the CPU backend, and only if set before JAX
initialises its backends, which is why ``sphks`` applies it on import.
"""

from __future__ import annotations

import os

FLAG = "--xla_cpu_experimental_ynn_fusion_type="


def _jaxlib_version() -> tuple[int, ...]:
    from importlib import metadata

    try:
        return tuple(int(p) for p in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return (0, 0)


def apply() -> None:
    if os.environ.get("SPHKS_XLA_DEFAULTS", "1") == "0":
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_experimental_ynn_fusion_type" in flags or _jaxlib_version() < (0, 10):
        return
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
