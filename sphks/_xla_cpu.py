"""XLA CPU settings chosen for SPH's gather-and-reduce workload, applied before JAX starts.

XLA's CPU backend (jaxlib 0.10) hands small reductions, such as summing a length-2 or 3
vector axis or the cumulative sums in jax-md's neighbour-list rebuild, to YNNPACK
fusions that are several times slower than its own loops for these shapes (measured on
the benchmark's 1,584-particle Poiseuille case: a step took 2.8 ms with them, 1.3 ms
without; a neighbour-list rebuild 16 ms against 7 ms). We turn them off with
``--xla_cpu_experimental_ynn_fusion_type=`` unless the user set that flag, or set
SPHKS_XLA_DEFAULTS=0, or jaxlib is older than the release that knows the flag (XLA aborts
on unknown flags). It only affects the CPU backend, and only if set before JAX
initialises its backends, which is why the ``sphks`` command applies it first
(``sphks.setup_process``; a script calls that before its first JAX computation).

The number of threads of XLA's CPU client is the second setting: ``SPHKS_CPU_THREADS=N``
(or the command's ``--cpu-threads N``) sets it to N by way of XLA's ``PJRT_NPROC``
(which wins if the user set it); unset or 0 leaves XLA's default, all cores. XLA splits
every fused loop bigger than a few kB across the threads, and at a few thousand
particles, where each loop takes tens of microseconds, the fork and join can cost more
than the second core gives (measured on 2 cores: the benchmark's 1,584-particle channel
runs 1.04-1.25x faster on one thread; at 6,000-25,000 particles in 2D the two are level;
the 97,000-particle 3D box is 1.4x slower on one thread). Results are bitwise the same.

The third is the number of XLA host devices: one per core (``cores()``, or ``N`` when the
thread count is set to N), by ``--xla_force_host_platform_device_count`` unless the user
set that flag. A batch (``batch.BatchRunner``: sweep members, calibration sides) is split
over them and XLA runs the devices' shards at once, so independent members run on separate
cores; a single run stays on device 0 with the threads above, as before. The flag only
concerns the CPU platform (a GPU's devices are unchanged).

The fourth is how long a host device may wait for the others at a collective (the
sharded batch's reductions): XLA aborts the whole process, with no message a user can act
on and no checkpoint written, when one device arrives 40 s after the rest, which a loaded
machine produces (a suite run on 2 busy cores with 4 host devices aborted so:
benchmarks/RESULTS.md).
``--xla_cpu_collective_call_terminate_timeout_seconds`` (and its "stuck" warning) are set
to an hour unless the user set them, with the same jaxlib guard as the first setting.
"""

from __future__ import annotations

import os

FLAG = "--xla_cpu_experimental_ynn_fusion_type="
COLLECTIVE_WAIT = ("--xla_cpu_collective_call_terminate_timeout_seconds=3600",
                   "--xla_cpu_collective_call_warn_stuck_timeout_seconds=3600")
DEVICES = "--xla_force_host_platform_device_count"
THREADS = "SPHKS_CPU_THREADS"


def cores() -> int:
    """The CPU cores this process may run on (its affinity mask; else ``os.cpu_count``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _jaxlib_version() -> tuple[int, ...]:
    from importlib import metadata

    try:
        return tuple(int(p) for p in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return (0, 0)


_OWN_NPROC = "_SPHKS_SET_PJRT_NPROC"  # marks a PJRT_NPROC that sphks set, not the user


def thread_count(text: str, most: int | None = None) -> int:
    """The whole number of threads in ``text`` (0: all cores), at most ``most`` (the
    command gives ``cores()``: XLA hangs starting a host device per thread asked for);
    ValueError otherwise."""
    if not text.strip().isdigit():
        raise ValueError(f"{text!r} is not a whole number of threads (0: all cores)")
    count = int(text)
    if most is not None and count > most:
        raise ValueError(f"{text!r}: at most {most}, the cores this machine has (0: all)")
    return count


def set_threads(count: int) -> None:
    """Use ``count`` CPU threads (0: all); effective only before JAX starts its backends.

    A ``PJRT_NPROC`` the user set is left alone."""
    if "PJRT_NPROC" in os.environ and _OWN_NPROC not in os.environ:
        return
    if count > 0:
        os.environ["PJRT_NPROC"] = os.environ[_OWN_NPROC] = str(count)
    else:
        os.environ.pop("PJRT_NPROC", None)
        os.environ.pop(_OWN_NPROC, None)


_OWN_DEVICES = "_SPHKS_SET_DEVICE_COUNT"  # marks a device count that sphks set


def set_devices(count: int) -> None:
    """``count`` XLA host devices (0: one per core); effective only before JAX starts its
    backends. A device count the user put in ``XLA_FLAGS`` is left alone."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    own = os.environ.get(_OWN_DEVICES)
    if any(f.startswith(DEVICES) for f in flags) and own is None:
        return
    flags = [f for f in flags if not f.startswith(DEVICES)]
    value = count if count > 0 else cores()
    os.environ["XLA_FLAGS"] = " ".join(flags + [f"{DEVICES}={value}"])
    os.environ[_OWN_DEVICES] = str(value)


def apply() -> None:
    threads = os.environ.get(THREADS, "").strip()
    count = 0
    if threads:
        try:
            count = thread_count(threads)
            set_threads(count)
        except ValueError as err:
            import warnings

            warnings.warn(f"{THREADS} ignored: {err}", stacklevel=2)
    if os.environ.get("SPHKS_XLA_DEFAULTS", "1") == "0":
        return
    set_devices(count)
    if _jaxlib_version() < (0, 10):
        return
    flags = os.environ.get("XLA_FLAGS", "").split()
    for flag in (FLAG, *COLLECTIVE_WAIT):
        name = flag.split("=")[0]
        if not any(f.split("=")[0] == name for f in flags):
            flags.append(flag)
    os.environ["XLA_FLAGS"] = " ".join(flags)
