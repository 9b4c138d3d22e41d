"""Open-channel analysis: hydraulics (Manning n, ks-n relations, Froude), profile fits, the
profile verdict (log law, laminar parabola or neither) and intervals on fitted numbers."""

from ..hydraulic_laws import (KARMAN, ks_from_n_loglaw, ks_from_n_strickler, n_from_ks_loglaw,
                              n_from_ks_strickler)
from .hydraulics import froude_number, flow_regime, manning_n
from .intervals import Interval, block_interval, loglaw_fit_intervals
from .loglaw import LogLawFit, ParabolaFit, fit_log_law, fit_parabola
from .verdict import Verdict, profile_verdict, wall_viscosity

__all__ = ["KARMAN", "Interval", "LogLawFit", "ParabolaFit", "Verdict", "block_interval",
           "fit_log_law", "fit_parabola", "flow_regime", "froude_number", "ks_from_n_loglaw",
           "ks_from_n_strickler", "loglaw_fit_intervals", "manning_n", "n_from_ks_loglaw",
           "n_from_ks_strickler", "profile_verdict", "wall_viscosity"]
