"""The calibration's records: what one measurement of a layout gives the loop."""

from __future__ import annotations

import math
from typing import NamedTuple


class Measured(NamedTuple):
    """What an ``evaluate`` callback returns for a layout (SI units).

    manning_n: the n the optimiser steers by (``Settings.objective``); uniform_n: the
    bed-slope n R^(2/3) S^(1/2) / V of the same window, for the report. accelerating: the
    flow was not steady and far from uniform flow, still speeding up (the walls held less
    than ``1 - RUNAWAY_IMBALANCE`` of the driving weight over the window). n_error and
    half_width: the ensemble's relative standard error and 95 % half-width
    (``ensemble.summarise``); replica_n, replica_regimes (comma-separated) and verdict
    (``ensemble.regime_verdict``): each replica's n and cavity regime, and whether they
    agree."""

    manning_n: float
    bulk_velocity: float = math.nan
    depth: float = math.nan
    energy_slope: float = math.nan
    steady: bool = True
    simulated: float = 0.0
    uniform_n: float = math.nan
    n_error: float = math.nan
    accelerating: bool = False
    cavity_regime: str = ""
    cavity_exchange_rate: float = math.nan
    half_width: float = math.nan
    replica_n: tuple = ()
    replica_regimes: str = ""
    verdict: str = ""
    conditions: tuple = ()   # several conditions: each one's ``Measured`` (``conditions``)

    @property
    def ambiguous(self) -> bool:
        """The replicas settled in different cavity regimes or their n are bimodal."""
        return self.verdict.startswith("ambiguous")
