"""This machine's speed on a case: particle-steps per second of its compiled chunks.

``measure_rate`` runs the case as ``sphks run`` does (the driver's chunks, their host
checks included) and divides the particle-steps of the chunks after the first (which
compiles) by the wall time they took, about ``seconds``. ``sphks validate --cost`` prices
a run and a calibration with it (``sphks.advice.cost_line``); without it, validate quotes
``advice.STORED_RATE``.
"""

from __future__ import annotations

import time
from typing import NamedTuple

from .case import Case
from .driver import run


class Rate(NamedTuple):
    """What the probe measured."""

    particle_steps_per_second: float
    compile_seconds: float   # building, compiling and running the first chunk
    steps: int               # steps timed


class _Timed(Exception):
    """Raised from the chunk callback once the probe has timed enough chunks."""


def measure_rate(case: Case, steps_per_chunk: int, seconds: float = 1.5) -> Rate:
    """Particle-steps per second of ``case`` run by the driver in chunks of
    ``steps_per_chunk`` steps, timed from the end of the first chunk (compilation
    included in it) over whole chunks for at least ``seconds`` s of wall time."""
    started = time.perf_counter()
    ends: list[float] = []

    def on_chunk(report):
        ends.append(time.perf_counter())
        if len(ends) > 1 and ends[-1] - ends[0] >= seconds:
            raise _Timed

    try:
        run(case, 10**6, steps_per_chunk, on_chunk=on_chunk)
    except _Timed:
        pass
    steps = (len(ends) - 1) * steps_per_chunk
    rate = steps * (case.n_fluid + case.n_boundary) / (ends[-1] - ends[0])
    return Rate(rate, ends[0] - started, steps)
