"""Atlas settings: plain data, importable without JAX.

Below both the config, which builds ``AtlasSettings`` from the [atlas] section, and
``sphks.atlas``, which runs them (as ``calibration_settings`` is for the calibrator).

An atlas is a grid of row layouts (elevation e x spacing s) at one or more bed slopes and
depths; every grid point runs from each of the starts (uniform initial velocities) with
``calibration.replicas`` seeded replicas each, all as vmapped batches; each member runs
``spin_up`` s, then averages over ``average`` s, extended up to ``max_extensions`` times
while any member of its batch still drifts (the stated limit: spin_up + average x (1 +
max_extensions) s after the rows have risen over ``ramp_time``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .parameters import Rule, integer, list_of_numbers, number_range, parameter, positive

ATLAS = "atlas"   # the config section of the settings


def increasing(lo: float, hi: float, what: str) -> Rule:
    """A non-empty list of numbers in (lo, hi), strictly increasing."""
    return Rule(list, lambda v: list_of_numbers(v, lo, hi) and all(
        a < b for a, b in zip(v, v[1:])), f"a non-empty, increasing list of {what}")


def _starts_rule() -> Rule:
    return Rule(list, lambda v: list_of_numbers(v, 0.0, 1.0) and len(v) >= 2
                and len(set(v)) == len(v), "a list of at least two distinct Manning n in (0, 1)")


@dataclass(frozen=True)
class AtlasSettings:
    """How an atlas runs (SI units); each field declared once (``sphks.parameters.parameter``),
    the [atlas] section and its rows of docs/config.md generated from them.

    ``elevation`` and ``spacing`` span the layouts (their product); each spacing divides the
    cell's length (geometry.length) into a whole number of rows, so every layout of a depth
    runs in one cell: a spacing equal to the length is one row per cell (an isolated row).
    ``slope`` and ``depth`` default to the config's. The starts: ``initial_velocity`` when
    given (the same for every slope and depth), else the uniform-flow (Manning) velocities
    of the ``start_n`` at each point's slope and depth, V = H^(2/3) S^(1/2) / n with
    H the depth (wide channel): one start slower and one faster than any flow in that range of
    n. ``agreement``: the relative difference in n below which two starts count as one
    flow even where their intervals do not overlap (the batch-means intervals of one
    window underestimate a slow wander)."""

    elevation: tuple[float, ...] = parameter(
        doc="row elevations e of the grid (increasing)", unit="m",
        rule=increasing(0.0, 10.0, "numbers > 0"), section=ATLAS)
    spacing: tuple[float, ...] = parameter(
        doc="row spacings s of the grid (increasing; each divides geometry.length into a "
        "whole number of rows)", unit="m", rule=increasing(0.0, 10.0, "numbers > 0"),
        section=ATLAS)
    slope: tuple[float, ...] = parameter(
        doc="bed slopes (increasing; default: geometry.slope)",
        rule=increasing(0.0, 1.0, "numbers in (0, 1)"), section=ATLAS)
    depth: tuple[float, ...] = parameter(
        doc="flow depths, each its own cell (increasing; default: geometry.depth)", unit="m",
        rule=increasing(0.0, 100.0, "numbers > 0"), section=ATLAS)
    initial_velocity: tuple[float, ...] = parameter(
        doc="uniform initial velocities of the starts, at least two (default: the Manning "
        "velocities of atlas.start_n at each slope and depth)", unit="m/s",
        rule=Rule(list, lambda v: len(v) >= 2 and increasing(0.0, 1e3, "").check(v),
                  "an increasing list of at least two numbers > 0"), section=ATLAS)
    start_n: tuple[float, ...] = parameter(
        (0.04, 0.015), doc="Manning n whose uniform-flow velocities at each slope and depth "
        "start the members (a slow and a fast start)", unit="s/m^(1/3)", rule=_starts_rule(),
        section=ATLAS)
    spin_up: float = parameter(10.0, doc="spin-up of every member after its rows have risen",
                               unit="s", rule=positive(), section=ATLAS)
    average: float = parameter(3.0, doc="averaging window (extended while a member drifts)",
                               unit="s", rule=positive(), section=ATLAS)
    max_extensions: int = parameter(2, doc="extensions of the window at most while a member "
                                    "of the batch drifts", rule=integer(0, 100), section=ATLAS)
    ramp_time: float = parameter(0.5, doc="the rows rise from the bed to their elevation over "
                                 "this", unit="s", rule=number_range(0.0, 1e4, lo_open=True),
                                 section=ATLAS)
    agreement: float = parameter(
        0.03, doc="two starts whose n differ by less than this (relative) are one flow",
        rule=number_range(0.0, 1.0), section=ATLAS)
    batch: int = parameter(0, doc="members per batch (0: as many as fit, at most 4 per "
                           "device and 16)", rule=integer(0, 100000), section=ATLAS)

    @property
    def limit(self) -> float:
        """The longest a member runs after its rows have risen, s."""
        return self.spin_up + self.average * (1 + self.max_extensions)

    def starts(self, slope: float, depth: float) -> tuple[float, ...]:
        """The initial velocities (m/s) of a point at bed slope ``slope`` and depth ``depth``
        (m): ``initial_velocity`` or the Manning velocities of ``start_n``."""
        if self.initial_velocity:
            return tuple(float(v) for v in self.initial_velocity)
        return tuple(depth ** (2.0 / 3.0) * math.sqrt(slope) / n for n in self.start_n)


