"""A resumable calibration: the optimiser's measurements recorded as they happen and
replayed on ``--resume``.

The optimiser is deterministic given what its callbacks answer. ``Replay`` wraps those
callbacks (``evaluate``, ``evaluate_many``, ``adjoint``): every call and its answer go
into ``calls``, which the report saves after each finished iterate with the warm start
(the last iterate's state and neighbour list) and the batch runners' neighbour-list
capacities (``batch.BatchRunner.capacities``: a batch's lists keep the largest capacity
its size has had, and the capacity changes the neighbour sums' float32 round-off). A
resumed calibration replays the saved answers in order, without running anything, until
the last finished iterate; from there it runs on from the saved warm start with the saved
capacities, so it takes the same steps as one that was never interrupted, bit for bit.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import NamedTuple

import numpy as np


class ResumeMismatch(ValueError):
    """The recorded measurements do not follow from these settings (another calibration)."""


class WarmStart(NamedTuple):
    """A restored warm start: what the calibrator reads of a ``SteadyFlow`` between iterates."""

    state: object
    nbrs: object
    samples: tuple = ()


def _plain(value):
    """JSON's view of a value: tuples as lists, NumPy and JAX scalars as Python's."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str):
        return value
    return float(value)


class Replay:
    """Records the calls of the optimiser's callbacks; replays ``recorded`` calls first.

    ``on_caught_up()`` runs once, when the last recorded call has been replayed (the caller
    restores its warm start there).
    """

    def __init__(self, recorded: list | None = None, on_caught_up: Callable[[], None] = lambda: None):
        self.calls: list = []
        self.pending = list(recorded or [])
        self.on_caught_up = on_caught_up

    @property
    def replaying(self) -> bool:
        return bool(self.pending)

    def wrap(self, kind: str, function: Callable, decode: Callable = lambda answer: answer):
        """``function`` recorded (and replayed) under ``kind``; answers pass through JSON's
        view and ``decode`` on both paths, so a replayed answer equals a live one."""

        def call(*args):
            key = [kind, _plain(args)]
            if self.pending:
                entry = self.pending.pop(0)
                if entry[:2] != key:
                    raise ResumeMismatch(f"the calibration asked for {key}, the report recorded "
                                         f"{entry[:2]} at this point")
                self.calls.append(entry)
                if not self.pending:
                    self.on_caught_up()
                return decode(entry[2])
            answer = _plain(function(*args))
            self.calls.append(key + [answer])
            return decode(answer)

        return call

    def text(self) -> str:
        """The calls so far, as JSON (floats round-trip exactly)."""
        return json.dumps(self.calls)
