"""Case builders: particles and walls for each geometry."""

from .cases import BUILDERS, falling_block, hydrostatic_tank, periodic_box, poiseuille
from .common import PhysicsOptions, assemble_case

__all__ = ["BUILDERS", "PhysicsOptions", "assemble_case", "falling_block", "hydrostatic_tank",
           "periodic_box", "poiseuille"]
