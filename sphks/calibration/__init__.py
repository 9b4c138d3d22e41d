"""Calibration: the differentiable layout cell, steady-state measurement, gradients of the
steady-state Manning n, and the optimiser that hits a target n (SPEC section 4)."""

from .calibrator import (Iterate, Measured, Outcome, Result, TargetUnreachable, calibrate,
                         check_settings, optimise)
from .cell import LayoutCell, layout_cell
from .gradient import Controls, GradientEstimator, SteadyGradient, bed_drag_fn
from .settings import PARAMETERS, Settings
from .steady import SteadyFlow, SteadyRunner

__all__ = ["Controls", "GradientEstimator", "Iterate", "LayoutCell", "Measured", "Outcome",
           "PARAMETERS", "Result",
           "Settings", "SteadyFlow", "SteadyGradient", "SteadyRunner", "TargetUnreachable",
           "bed_drag_fn", "calibrate", "check_settings", "layout_cell", "optimise"]
