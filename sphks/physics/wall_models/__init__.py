"""Wall models: one module each, and the registry that ``Model.wall`` names them in.

A new wall model is one module (a frozen subclass of ``base.WallModel`` with the hooks it
needs) and one line in ``REGISTRY``; ``register`` adds one at run time. See
docs/extending.md.
"""

from __future__ import annotations

from ..registry import Registry
from .base import WallModel, WallState
from .combined import Combined, combined
from .lennard_jones import LennardJones, NormalLennardJones
from .log_law import LogLawShear
from .monaghan_kos import MonaghanKos
from .no_slip import NoSlip

REGISTRY = Registry("wall model", {
    "lennard_jones": LennardJones(),
    "lennard_jones+log_law": combined(NormalLennardJones(), LogLawShear()),
    "monaghan_kos": MonaghanKos(),
    "no_slip": NoSlip(),
})
wall_model = REGISTRY.lookup
register = REGISTRY.register

__all__ = ["Combined", "LennardJones", "LogLawShear", "MonaghanKos", "NoSlip", "NormalLennardJones",
           "REGISTRY", "WallModel", "WallState", "combined", "register", "wall_model"]
