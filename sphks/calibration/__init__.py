"""Calibration: steady-state measurement of a layout cell, gradients of the steady-state
Manning n, and the optimiser that hits a target n. The cell itself (``LayoutCell``,
``layout_cell``) is ``sphks.geometry.cell``'s and the settings (``Settings``) are
``sphks.calibration_settings``'; both are named here too.

The names below load with their module on first use (PEP 562): the calibrator brings optax
and the gradient machinery (about 0.2 s of a 3.5 s ``import sphks`` on two shared cores),
which a plain ``sphks run`` does not need. ``job_from_config`` and ``run`` are what
``sphks calibrate`` does (``calibration.job``): a config checked into a ``Job``, and the
job run, its report written.
"""

import importlib

_HOMES = {
    "calibrator": ["TargetUnreachable", "calibrate", "check_settings"],
    "job": ["Job", "job_from_config", "run"],
    "records": ["ConditionConfirmation", "Confirmation", "Iterate", "Measured", "Outcome",
                "Result", "Round", "Verdict"],
    "loop": ["combined", "gauss_newton_step", "optimise"],
    "differences": ["conditions_of"],
    "confirm": ["confirmation_problems", "confirmation_step", "confirmation_summary",
                "judge_confirmation"],
    "lines": ["condition_label", "condition_labels", "iterate_line", "misses"],
    "gradient": ["Controls", "GradientEstimator", "SteadyGradient", "bed_drag_fn"],
    "steady": ["SteadyFlow", "SteadyRunner"],
}
_MODULE_OF = {name: module for module, names in _HOMES.items() for name in names}
_MODULE_OF.update(LayoutCell="..geometry.cell", layout_cell="..geometry.cell",
                  PARAMETERS="..calibration_settings", Settings="..calibration_settings")

__all__ = sorted(_MODULE_OF)


def __getattr__(name: str):
    if name not in _MODULE_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    home = _MODULE_OF[name]
    value = getattr(importlib.import_module(home if home.startswith(".") else f".{home}",
                                            __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
