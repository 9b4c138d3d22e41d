"""Running the atlas's members: one depth's cell, its batches, and each member's record.

Every batch is one vmapped run (``batch.BatchRunner`` under ``calibration.steady``'s
``SteadyRunner``): each member starts from the cell's initial state moving at its start's
velocity (a replica > 0 perturbed, ``calibration.ensemble.perturb``), its rows rise from the
bed over ``ramp_time`` (the fluid was placed for the cell's reference layout), then it spins
up and is measured over a window extended while any member of the batch drifts. A member
keeps a record of scalars (``MEMBER_COLUMNS``); nothing of its particles is kept.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..atlas_settings import AtlasSettings
from ..batch import Member, member_layout, member_state, stack
from ..calibration.ensemble import perturb
from ..calibration.measure import speeding_up
from ..calibration.steady import SteadyFlow, SteadyRunner
from ..calibration_settings import Settings
from ..config import build_case
from ..driver import Guards, SimulationUnstable
from ..geometry.cell import layout_cell
from ..hydraulic_laws import GRAVITY
from .grid import AtlasMember, Point

# a member's record: what it is, then what its window measured (SI units; n in s/m^(1/3))
MEMBER_COLUMNS = (
    "point", "start", "initial_velocity", "replica", "depth_nominal", "slope", "elevation",
    "spacing", "manning_n", "friction_n", "manning_error", "friction_error", "bulk_velocity",
    "depth", "hydraulic_radius", "unit_discharge", "froude", "bed_shear", "energy_slope",
    "velocity_drift", "energy_drift", "steady", "speeding_up", "window", "simulated",
    "cavity_regime", "cavity_exchanges", "profile_shape", "ks_fit", "unstable")
TEXT_COLUMNS = ("cavity_regime", "profile_shape", "unstable")
UNSTABLE = "unstable"   # the profile shape and regime of a member whose run went unstable


def member_record(member: AtlasMember, point: Point, flow: SteadyFlow) -> dict:
    """The record of one member's measured ``flow`` (``MEMBER_COLUMNS``)."""
    cavity = flow.cavity
    return dict(
        point=member.point, start=member.start, initial_velocity=member.velocity,
        replica=member.replica, depth_nominal=point.depth, slope=point.slope,
        elevation=point.elevation, spacing=point.spacing, manning_n=flow.manning_n,
        friction_n=flow.friction_n, manning_error=flow.manning_error,
        friction_error=flow.friction_error, bulk_velocity=flow.bulk_velocity,
        depth=flow.depth, hydraulic_radius=flow.hydraulic_radius,
        unit_discharge=flow.bulk_velocity * flow.depth,
        froude=flow.bulk_velocity / math.sqrt(GRAVITY * flow.depth),
        bed_shear=flow.bed_shear, energy_slope=flow.energy_slope,
        velocity_drift=flow.velocity_drift, energy_drift=flow.energy_drift,
        steady=bool(flow.steady), speeding_up=bool(speeding_up(flow, point.slope)),
        window=flow.window, simulated=flow.simulated,
        cavity_regime=cavity.regime if cavity is not None else "no cavities",
        cavity_exchanges=cavity.exchanges if cavity is not None else math.nan,
        profile_shape=flow.profile_shape or "none", ks_fit=flow.profile_ks, unstable="")


def unstable_record(member: AtlasMember, point: Point, message: str) -> dict:
    """The record of a member whose run went unstable: its measurements NaN, its profile
    shape and regime "unstable", ``unstable`` the guard's message (the point's verdict
    reads it as no uniform flow)."""
    record = {k: math.nan for k in MEMBER_COLUMNS}
    record.update(point=member.point, start=member.start, initial_velocity=member.velocity,
                  replica=member.replica, depth_nominal=point.depth, slope=point.slope,
                  elevation=point.elevation, spacing=point.spacing, steady=False,
                  speeding_up=False, cavity_regime=UNSTABLE, profile_shape=UNSTABLE,
                  unstable=message)
    return record


class DepthCell:
    """One depth's layout cell and its steady runner: runs batches of that depth's members.

    cfg: the validated config of the cell (``grid.cell_config``); calibration: the
    [calibration] settings whose replicas' seed, steady tolerance and chunk length the
    atlas uses; guards: the run guards."""

    def __init__(self, cfg: dict, settings: AtlasSettings, calibration: Settings,
                 guards: Guards):
        self.cell = layout_cell(build_case(cfg, variable_box=True))
        self.settings, self.calibration = settings, calibration
        self.runner = SteadyRunner(self.cell, slope=cfg["geometry"]["slope"],
                                   steps_per_chunk=calibration.steps_per_chunk,
                                   tolerance=calibration.steady_tolerance, n_samples=1,
                                   max_extensions=settings.max_extensions, guards=guards,
                                   depth="volume")
        self.spacing = float(self.cell.case.info.spacing)

    @property
    def particles(self) -> int:
        """Particles of one member (fluid and boundary)."""
        return self.cell.case.n_fluid + self.cell.case.n_boundary

    def _member(self, point: Point) -> Member:
        p = self.cell.case.params
        return Member(point.slope, point.elevation, point.spacing, float(p.wall_strength),
                      float(p.wall_range), wall_roughness=float(p.wall_roughness))

    def _start(self, member: AtlasMember, point: Point):
        state = member_state(self.cell, self._member(point)._replace(
            initial_velocity=member.velocity))
        return perturb(state, member.replica, seed=self.calibration.seed, spacing=self.spacing,
                       length=float(self.cell.reference_length))

    def run(self, members: list[AtlasMember], points: list[Point], size: int,
            on_time: Callable | None = None) -> list[dict]:
        """The records of ``members`` (one batch, padded to ``size`` members with copies of
        its last, whose records are dropped). A member that goes unstable gets the record
        of ``unstable_record`` and the batch is run again without it (its slot taken by a
        copy of another member), so one layout that blows up costs its batch a rerun, not
        the atlas. ``on_time(simulated, planned)``: progress."""
        failed: dict[int, str] = {}
        while True:
            alive = [k for k in range(len(members)) if k not in failed]
            if not alive:
                break
            try:
                flows = self._measured([members[k] for k in alive], points, size, on_time)
                break
            except SimulationUnstable as err:
                if getattr(err, "member", None) is None or err.member >= len(alive):
                    raise
                failed[alive[err.member]] = str(err).split(": ", 1)[-1]
        measured = dict(zip(alive, flows)) if alive else {}
        return [unstable_record(m, points[m.point], failed[k]) if k in failed else
                member_record(m, points[m.point], measured[k]) for k, m in enumerate(members)]

    def _measured(self, members: list[AtlasMember], points: list[Point], size: int,
                  on_time: Callable | None) -> list[SteadyFlow]:
        """The ``SteadyFlow`` of each of ``members`` (one batch of ``size``)."""
        padded = members + [members[-1]] * (size - len(members))
        own = [points[m.point] for m in padded]
        sweep_members = [self._member(p) for p in own]
        states = stack([self._start(m, p) for m, p in zip(padded, own)])
        ramp = self.settings.ramp_time
        chunk = self.runner.dt * self.runner.steps_per_chunk
        ramp_chunks = self.runner.chunks(ramp)
        planned = ramp_chunks * chunk + self.settings.spin_up + self.settings.average
        done = [0]

        def ramped(_chunk, _n):
            done[0] += 1
            if on_time is not None:
                on_time(done[0] * chunk, planned)

        states = self.runner.batch.run(sweep_members, (ramp_chunks - 0.5) * chunk,
                                       ramp_time=ramp, start=states, reinitialise=True,
                                       guards=self.runner.guards, on_chunk=ramped).final
        layouts = [member_layout(self.cell, m) for m in sweep_members]
        timed = None if on_time is None else (
            lambda simulated, planned_now: on_time(done[0] * chunk + simulated,
                                                   done[0] * chunk + planned_now))
        flows = self.runner.measure_batch(
            states, layouts, self.cell.case.params, spin_up=self.settings.spin_up,
            average=self.settings.average, slopes=[p.slope for p in own],
            roughness=[m.wall_roughness for m in sweep_members], on_time=timed)
        return flows[:len(members)]


def records_table(records: list[dict]) -> dict[str, np.ndarray]:
    """The records as columns (``MEMBER_COLUMNS``; text columns as str arrays)."""
    return {k: np.asarray([r[k] for r in records], dtype=str if k in TEXT_COLUMNS else float)
            for k in MEMBER_COLUMNS}


def table_records(table: dict) -> list[dict]:
    """``records_table``'s inverse (integers and flags back to int and bool)."""
    count = len(next(iter(table.values()))) if table else 0
    out = []
    for k in range(count):
        r = {}
        for name in MEMBER_COLUMNS:
            v = table[name][k]
            if name in TEXT_COLUMNS:
                r[name] = str(v.decode() if isinstance(v, bytes) else v)
            elif name in ("point", "start", "replica"):
                r[name] = int(v)
            elif name in ("steady", "speeding_up"):
                r[name] = bool(v)
            else:
                r[name] = float(v)
        out.append(r)
    return out

