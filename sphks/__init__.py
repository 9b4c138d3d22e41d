"""sphks: GPU-first, differentiable SPH in JAX for boundary roughness in open channels.

The data path: a config (or Python) builds a ``Case``; ``make_simulation`` compiles its
physics into a pure ``step``; ``run``/``simulate`` advance it in chunked scans (``batch``
advances many members of a layout cell at once); ``analyze`` reads a run file's channel
table; ``calibrate`` finds the roughness layout that hits a target Manning n, and
``sweep`` runs grids of layouts, slopes and wall parameters as one batch.

Importing sphks changes one thing in the process: it registers jax-md as a lazy package
(``_jax_md.install``), because sphks's own modules import ``jax_md.dataclasses`` and
jax-md's ``__init__`` would import every one of its submodules, 6-9 s on 2 CPU cores; each
submodule, when used, is still the installed jax-md's own file. The XLA CPU flags and
thread count and JAX's persistent compilation cache are left to ``setup_process``, which
the ``sphks`` command calls and a script may call before its first JAX computation.

The calibration names (``calibrate``, ``Settings``, ``SteadyRunner``, ...) load with
``sphks.calibration`` on first use (PEP 562): it brings optax and the gradient machinery,
which a plain ``sphks run`` does not need (its share of the import time:
docs/performance.md).
"""

from . import _jax_md

_jax_md.install()  # before the imports below: see sphks/_jax_md.py

import importlib  # noqa: E402
import warnings  # noqa: E402

from . import sweep  # noqa: E402
from .analysis.run_file import analyze_run  # noqa: E402
from .batch import BatchRunner, Member  # noqa: E402
from .case import Boundary, Case, Domain, Model, Params, State  # noqa: E402
from .config import ConfigError, build_case  # noqa: E402
from .config import load as load_config  # noqa: E402
from .driver import Guards, SimulationUnstable, run, simulate  # noqa: E402
from .geometry import (PhysicsOptions, RoughnessLayout, RowList, assemble_case,  # noqa: E402
                       channel, dam_break, falling_block, hydrostatic_tank, periodic_box,
                       poiseuille)
from .geometry.cell import LayoutCell, layout_cell, layout_params  # noqa: E402
from .hydraulic_laws import DEPTH  # noqa: E402
from .process import setup_process  # noqa: E402
from .step import make_simulation  # noqa: E402
from .sweep import members_of, read_sweep, sweep_table, write_sweep  # noqa: E402


def analyze(run_file: str, *, window: float | None = None, band=None, tolerance: float = 0.02,
            depth: str = DEPTH) -> dict:
    """The channel table of a run file (see ``sphks analyze``): a dict of H, R, V, q, Fr, u*
    (and whether it was fitted or set to sqrt(g R S)), tau_b, S_f, n, ks (fit, eq. 7,
    eq. 8), d, fit qualities, the profile verdict ("log-law", "parabolic" or "neither",
    with its reasons), intervals, steadiness, plus the ``profile`` and the fits
    themselves. ks, d and the ks-n numbers are None unless the verdict is "log-law"
    (``ks_absent_reason`` says why). The table's ``warnings`` are also issued as Python
    warnings (UserWarning), as ``sphks analyze`` prints them. ``depth``: "volume"
    (default: the calibration's, so that its n is the calibration's) or "surface", the
    depth of R, n, u*, Fr and the ks-n relations; ``manning_n_volume`` and
    ``manning_n_surface`` hold n with each (``analysis.run_file.analyze_run``)."""
    table = analyze_run(run_file, window, band, tolerance, depth)[2]
    for warning in filter(None, table["warnings"].split(" | ")):
        warnings.warn(f"{run_file}: {warning}", UserWarning, stacklevel=2)
    return table


_CALIBRATION = ("Iterate", "Measured", "Result", "Settings", "SteadyFlow", "SteadyRunner",
                "TargetUnreachable", "calibrate", "check_settings", "optimise",
                "GradientEstimator")


def __getattr__(name: str):
    if name in _CALIBRATION:
        value = getattr(importlib.import_module(".calibration", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))


__version__ = "0.1.0"

__all__ = sorted([
    "BatchRunner", "Boundary", "Case", "ConfigError", "Domain", "Guards", "LayoutCell",
    "Member", "Model", "Params", "PhysicsOptions", "RoughnessLayout", "RowList",
    "SimulationUnstable", "State", "analyze", "assemble_case", "build_case", "channel",
    "dam_break", "falling_block", "hydrostatic_tank", "layout_cell", "layout_params",
    "load_config",
    "make_simulation", "members_of", "periodic_box", "poiseuille", "read_sweep", "run",
    "setup_process", "simulate", "sweep", "sweep_table", "write_sweep", *_CALIBRATION,
])
