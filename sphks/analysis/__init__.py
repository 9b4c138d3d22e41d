"""Open-channel analysis: hydraulics (Manning n, ks-n relations, Froude) and profile fits."""

from .hydraulics import (KARMAN, ks_from_n_loglaw, ks_from_n_strickler, manning_n,
                         n_from_ks_loglaw, n_from_ks_strickler, froude_number, flow_regime)
from .loglaw import LogLawFit, ParabolaFit, compare_profiles, fit_log_law, fit_parabola

__all__ = ["KARMAN", "LogLawFit", "ParabolaFit", "compare_profiles", "fit_log_law",
           "fit_parabola", "flow_regime", "froude_number", "ks_from_n_loglaw",
           "ks_from_n_strickler", "manning_n", "n_from_ks_loglaw", "n_from_ks_strickler"]
