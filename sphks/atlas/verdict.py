"""The flow-state verdict of one grid point: one flow, two flows, or no uniform flow.

A point's members are its starts (uniform initial velocities) x replicas. Its verdict:

- "no uniform flow": a member still speeds up at the stated limit (unsteady, the walls'
  drag short of the driving weight by more than ``measure.RUNAWAY_IMBALANCE``);
- "two flows": the starts settle on different steady n (hysteresis: two starts' means
  differ by more than both their combined 95 % interval and ``agreement``, every member of
  both steady), or the steady replicas' n fall into two modes (``ensemble.bimodal``, the
  calibrator's test);
- "no uniform flow" too where starts or modes differ while a member of them still drifts:
  they have not met within the limit, and the limit cannot tell two flows from one slow
  approach (a longer ``atlas.spin_up`` can);
- "one flow" otherwise.

The cavity regimes (confined / flushing) are reported beside it and explain it, but a split
of the labels whose n agree is one flow with mixed regimes (``ensemble.regime_verdict``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..calibration.ensemble import Ensemble, bimodal, regime_verdict, summarise

ONE, TWO, NONE = "one flow", "two flows", "no uniform flow"
STATES = (ONE, TWO, NONE)


class MemberFlow(NamedTuple):
    """What the verdict reads of one member: its start index, n and its relative standard
    error (NaN: unknown), its cavity regime label, whether it was steady, whether it was
    still speeding up at the limit and whether its run went unstable (its n then NaN)."""

    start: int
    n: float
    error: float
    regime: str
    steady: bool
    speeding_up: bool
    unstable: bool = False


class FlowState(NamedTuple):
    """A point's verdict: ``state`` (one of ``STATES``), ``reason`` (one line), ``regimes``
    (``ensemble.regime_verdict`` of all members), ``n`` (the ensemble of all members),
    ``starts`` (each start's ensemble), ``hysteresis`` (the largest relative difference
    between two starts' means)."""

    state: str
    reason: str
    regimes: str
    n: Ensemble
    starts: tuple
    hysteresis: float


def _apart(a: Ensemble, b: Ensemble, agreement: float) -> bool:
    """Whether two starts' n differ beyond their combined interval and ``agreement``."""
    gap = abs(a.mean - b.mean)
    combined = math.hypot(a.half_width, b.half_width) if math.isfinite(
        a.half_width) and math.isfinite(b.half_width) else 0.0
    return gap > combined and gap > agreement * 0.5 * (abs(a.mean) + abs(b.mean))


def flow_state(members: list[MemberFlow], agreement: float) -> FlowState:
    """The verdict of one point from its members (see the module's docstring); members
    whose run went unstable make it "no uniform flow", its n the others'."""
    broken, total = sum(m.unstable for m in members), len(members)
    indices = sorted({m.start for m in members})
    members = [m for m in members if not m.unstable] or members
    values = [m.n for m in members]
    errors = [m.error for m in members]
    regimes = regime_verdict([m.regime for m in members], values, errors)
    everything = summarise(values, errors)
    starts = []
    for j in indices:   # a start whose every member went unstable: its n NaN
        own = [m for m in members if m.start == j and not m.unstable]
        starts.append(summarise([m.n for m in own], [m.error for m in own]) if own else
                      Ensemble(math.nan, math.nan, math.nan, 0, "none", ()))
    means = [s.mean for s in starts if math.isfinite(s.mean)]
    hysteresis = (max(means) - min(means)) / abs(np.mean(means)) if len(means) > 1 else 0.0
    running = [m for m in members if m.speeding_up]
    if broken:
        return FlowState(NONE, f"{broken} of {total} members went unstable", regimes, everything, tuple(starts),
                         hysteresis)
    if running:
        return FlowState(NONE, f"{len(running)} of {len(members)} members still speed up at "
                         f"the limit", regimes, everything, tuple(starts), hysteresis)
    pairs = [(i, j) for i in range(len(starts)) for j in range(i + 1, len(starts))
             if _apart(starts[i], starts[j], agreement)]
    drifting = sum(not m.steady for m in members)
    note = f"; {drifting} of {len(members)} members still drift" if drifting else ""
    if pairs:
        i, j = pairs[0]
        apart = (f"start {i + 1} n = {starts[i].mean:.4g} +- {starts[i].half_width:.2g}, "
                 f"start {j + 1} {starts[j].mean:.4g} +- {starts[j].half_width:.2g} "
                 f"({100 * hysteresis:.1f} % apart)")
        if drifting:
            return FlowState(NONE, f"the starts have not met by the limit: {apart}{note}",
                             regimes, everything, tuple(starts), hysteresis)
        return FlowState(TWO, f"the starts settle apart, steady: {apart}", regimes,
                         everything, tuple(starts), hysteresis)
    if bimodal(values, errors):
        state = NONE if drifting else TWO
        return FlowState(state, f"the members' n fall into two modes ({regimes}){note}",
                         regimes, everything, tuple(starts), hysteresis)
    return FlowState(ONE, f"the starts agree ({100 * hysteresis:.1f} % apart){note}",
                     regimes, everything, tuple(starts), hysteresis)
