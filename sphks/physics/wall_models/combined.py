"""Wall models acting together: a shear law on top of a repulsive wall, for example."""

from __future__ import annotations

import dataclasses

from .base import WallModel, WallState


@dataclasses.dataclass(frozen=True)
class Combined(WallModel):
    """The sum of ``parts``: their pair accelerations added in order, their reach the
    largest, their particles SPH particles (and their rows kept) if any part's are.

    The walls' density is the first part's; each part's data travels under its own index,
    and each part's hooks see only its own (``pairs.theirs`` as it returned them). The
    relative velocity passes through the parts in order.
    """

    parts: tuple[WallModel, ...]

    @property
    def walls_are_sph(self):
        return any(part.walls_are_sph for part in self.parts)

    @property
    def keeps_wall_rows(self):
        return any(part.keeps_wall_rows for part in self.parts)

    @property
    def shear_law(self):
        return any(part.shear_law for part in self.parts)

    def prepared(self, case) -> WallModel:
        return Combined(tuple(part.prepared(case) for part in self.parts))

    def reach(self, wall_range: float) -> float:
        return max(part.reach(wall_range) for part in self.parts)

    def wall_state(self, flow, nbrs, passes, params) -> WallState:
        states = [part.wall_state(flow, nbrs, passes, params) for part in self.parts]
        return WallState(states[0].density, tuple(state.data for state in states))

    def relative_velocity(self, pairs):
        v_ij = pairs.v_ij
        for k, part in enumerate(self.parts):
            v_ij = part.relative_velocity(pairs._replace(v_ij=v_ij, theirs=pairs.theirs[k]))
        return v_ij

    def pair_acceleration(self, pairs, params):
        return self._sum("pair_acceleration", pairs, params)

    def shear_acceleration(self, pairs, params):
        return self._sum("shear_acceleration", pairs, params)

    def _sum(self, hook, pairs, params):
        total = None
        for k, part in enumerate(self.parts):
            term = getattr(part, hook)(pairs._replace(theirs=pairs.theirs[k]), params)
            if term is not None:
                total = term if total is None else total + term
        return total


def combined(*parts: WallModel) -> Combined:
    """The wall models ``parts`` acting together (see ``Combined``)."""
    return Combined(tuple(parts))
