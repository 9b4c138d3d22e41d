"""Sweeps: a grid of members of one layout cell, run as one batch (``batch.BatchRunner``),
tabulated (``analysis.analyze_channel`` per member) and written to STEM.h5 and STEM.csv.

A sweep varies the slope, the roughness layout (e, s), the Lennard-Jones D and r0 and the
log-law wall roughness k_s (``SWEEP_KEYS``); ``members_of`` spans their Cartesian product
or a list of layouts. A
sweep file can be read back (``read_sweep``) and continued (``resume_states``).
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from .analysis.bed import effective_bed
from .analysis.cavity import evenly_spaced_rows
from .analysis.channel_run import analyze_channel
from .hydraulic_laws import DEPTH
from .analysis.verdict import wall_viscosity
from .batch import (BatchRunner, Member, SweepResult, member_params, member_state,  # noqa: F401
                    stack)
from .case import State
from .config import build_case, loads
from .geometry.cell import LayoutCell, fits_cell, layout_cell, parked_level  # noqa: F401
from .geometry.common import SWEPT_PHYSICS
from .geometry.roughness import PRESETS, roughness_layer_top
from .io.paths import stem
from .io.sweep_file import MEMBER_FIELDS, read_resume_data, read_sweep_file, write_sweep_file
from .physics.eos import tait_density
from .step import make_simulation

SWEEP_KEYS = ("slope", "elevation", "spacing") + SWEPT_PHYSICS
"""What a sweep varies: the slope, the layout (e, s) and the swept physical parameters."""


def members_of(cell: LayoutCell, base_slope: float, layouts=None, **lists) -> list[Member]:
    """The Cartesian product of the given lists (keys of ``SWEEP_KEYS``); missing keys take
    the cell's value (the reference layout, its D, r0 and k_s, ``base_slope``). ``layouts``: a
    list of (e, s) pairs (or preset names R1-R4, or "smooth") used instead of the product
    of elevation and spacing."""
    unknown = set(lists) - set(SWEEP_KEYS)
    if unknown:
        raise ValueError(f"unknown sweep keys {sorted(unknown)}; allowed: {list(SWEEP_KEYS)}")
    base = dict(slope=base_slope, elevation=float(cell.reference.elevation),
                spacing=float(cell.reference.spacing),
                **{name: float(getattr(cell.case.params, name)) for name in SWEPT_PHYSICS})
    axes = {k: lists.get(k) or [base[k]] for k in SWEEP_KEYS}
    if layouts:
        pairs = [(0.0, 0.0) if item == "smooth" else PRESETS[item] if isinstance(item, str)
                 else tuple(item) for item in layouts]
    else:
        pairs = list(itertools.product(axes["elevation"], axes["spacing"]))
    return [Member(float(slope), float(e), float(sp),
                   **{name: float(v) for name, v in zip(SWEPT_PHYSICS, physics)})
            for slope, (e, sp), *physics in itertools.product(
                axes["slope"], pairs, *(axes[name] for name in SWEPT_PHYSICS))]


def with_initial_velocities(members: list[Member], velocities) -> list[Member]:
    """The members with uniform initial velocities (m/s): one value for all of them or one
    per member, in member order."""
    velocities = [float(v) for v in velocities]
    if len(velocities) == 1:
        velocities = velocities * len(members)
    if len(velocities) != len(members):
        raise ValueError(f"{len(velocities)} initial velocities for {len(members)} members: "
                         f"give one value or one per member")
    return [m._replace(initial_velocity=v) for m, v in zip(members, velocities)]


def sweep_table(cell: LayoutCell, result: SweepResult, *, window: float | None = None,
                tolerance: float = 0.02, depth: str = DEPTH) -> list[dict]:
    """The channel table (``analysis.analyze_channel``) of every member, over the last
    ``window`` s of the snapshots (default: the last half); ``depth``: the depth its
    hydraulic quantities use ("volume", the default as in the calibration, or "surface").
    Each row holds its member's cavity regime (``cavity_*`` columns, ``analysis.cavity``)."""
    info = cell.case.info
    offset = np.asarray(info.origin_offset)
    spacing = float(info.spacing)
    breadth = float(info.breadth) or None
    impulse_at = {float(t): k for k, t in enumerate(result.time)}
    repulsive = cell.case.model.repulsive_wall
    p = cell.case.params
    viscosity = wall_viscosity(cell.case.model, p.kinematic_viscosity, p.alpha,
                               p.smoothing_length, p.sound_speed)
    rows = []
    for k, member in enumerate(result.members):
        index = [impulse_at[float(t)] for t in result.snapshot_time]
        length = (cell.reference_length if fits_cell(cell, member.spacing) else
                  cell.reference_length * member.spacing / float(cell.reference.spacing))
        # a sweep's cell always has rows: the origin stays at the bed surface
        bed_offset, bed_origin = effective_bed(cell.case.model, spacing=spacing,
                                               wall_range=member.wall_range,
                                               wall_strength=member.wall_strength, rough=True)
        table = analyze_channel(
            result.snapshot_time, result.positions[:, k] - offset, result.velocities[:, k],
            result.masses[k], np.zeros((len(index), offset.shape[0])), slope=member.slope,
            length=length, spacing=spacing, breadth=breadth, window=window,
            tolerance=tolerance, wall_impulse=result.wall_impulse[index, k], depth=depth,
            fit_from=roughness_layer_top(member.elevation, member.wall_range, repulsive),
            kinematic_viscosity=viscosity, bed_offset=bed_offset, bed_origin=bed_origin,
            rows=evenly_spaced_rows(member.spacing, length))
        row = dict(member._asdict())
        row.update({key: value for key, value in table.items()
                    if key not in ("profile", "loglaw", "parabola")})
        rows.append(row)
    return rows


def write_sweep(path: str, cell: LayoutCell, result: SweepResult, rows: list[dict],
                config_text: str = "", overrides: tuple[str, ...] = ()) -> list[str]:
    """STEM.h5 and STEM.csv of a sweep (``io.sweep_file``), written atomically."""
    return write_sweep_file(stem(path), dict(cell.case.info), result, rows, config_text,
                            overrides)


def read_sweep(path: str, end: float | None = None) -> tuple[LayoutCell, SweepResult]:
    """A sweep file's cell (rebuilt from its config and overrides) and its series and
    snapshots up to ``end`` s (default: all, see ``until``); ``final`` is None
    (``resume_states`` reads the final states)."""
    data = read_sweep_file(path)
    cfg = loads(data["config"], data["overrides"], source=path)
    members = [Member(**m) for m in data["members"]]
    result = SweepResult(
        members, data["series/time"], data["series/bulk_velocity"],
        data["series/wall_impulse"], data["snapshots/time"], data["snapshots/position"],
        data["snapshots/velocity"], data["mass"], None, 0)
    cell = layout_cell(build_case(cfg, variable_box=True))
    return cell, (result if end is None else until(result, end))


def until(result: SweepResult, end: float) -> SweepResult:
    """``result``'s series and snapshots up to time ``end`` s (without its final states)."""
    keep, keep_snapshots = result.time <= end + 1e-9, result.snapshot_time <= end + 1e-9
    return result._replace(
        time=result.time[keep], bulk_velocity=result.bulk_velocity[keep],
        wall_impulse=result.wall_impulse[keep], snapshot_time=result.snapshot_time[keep_snapshots],
        positions=result.positions[keep_snapshots],
        velocities=result.velocities[keep_snapshots], final=None)


class ResumeError(ValueError):
    """A sweep file cannot continue the members asked for (``key``: what is wrong)."""

    def __init__(self, key: str, message: str):
        super().__init__(message)
        self.key = key


def resume_states(path: str, cell: LayoutCell, members: list[Member]) -> State:
    """The stacked states to continue ``members`` from, read from the sweep file ``path``.

    Each member is matched to the file's member with the same slope, elevation, spacing, D,
    r0 and k_s (its initial velocity does not matter; files without k_s hold 0). Files
    with /final (this version on) give
    the exact final states. Older files kept only the last snapshot's positions and
    velocities: the densities are then rebuilt hydrostatically below each member's top fluid
    layer (z_top: 97th percentile of z), rho = rho0 (1 + rho0 g_n (z_top - z) / B)^(1/7)
    (a small pressure transient follows, of order rho0 g times the surface's roughness
    over B), the derivatives are recomputed, and the wall impulse and time carried over.
    """
    data = read_resume_data(path, lambda count: stack([cell.case.state] * count),
                            cell.case.n_fluid, wall=cell.case.model.wall)
    stored = data["members"]
    if data["n_fluid"] != cell.case.n_fluid:
        raise ResumeError("--resume", f"{path} holds {data['n_fluid']} fluid particles per "
                          f"member, this config's cell {cell.case.n_fluid}")
    index = []
    for m in members:
        hit = np.flatnonzero(np.all(np.isclose(stored, [getattr(m, k) for k in MEMBER_FIELDS],
                                               rtol=1e-6, atol=1e-12), axis=1))
        if hit.size == 0:
            raise ResumeError("--resume", f"{path} has no member with slope {m.slope:g}, "
                              f"elevation {m.elevation:g} m, spacing {m.spacing:g} m, D "
                              f"{m.wall_strength:g}, r0 {m.wall_range:g}, k_s "
                              f"{m.wall_roughness:g} m (it has "
                              f"{stored.tolist()})")
        index.append(int(hit[0]))
    if "final" in data:
        return jax.tree_util.tree_map(lambda x: x[np.asarray(index)], data["final"])
    position, velocity, time = data["position"], data["velocity"], data["time"]
    impulse, mass = data["impulse"], data["mass"]
    params = cell.case.params
    rho0, c0 = float(params.rest_density), float(params.sound_speed)
    dtype = cell.case.dtype
    sim = make_simulation(cell.case)
    init = jax.jit(sim.init)
    states = []
    for m, k in zip(members, index):
        p = member_params(cell, m)
        z = position[k][:, -1]
        gravity_n = -float(np.asarray(p.gravity)[-1])
        head = np.maximum(np.percentile(z, 97) - z, 0.0)  # a splash does not set the level
        density = tait_density(rho0 * gravity_n * head, rho0, c0)   # hydrostatic pressure
        state = cell.case.state.set(
            position=jnp.asarray(position[k], dtype), velocity=jnp.asarray(velocity[k], dtype),
            density=jnp.asarray(density, dtype), mass=jnp.asarray(mass[k], dtype),
            wall_impulse=jnp.asarray(impulse[k], dtype), time=jnp.asarray(time, dtype),
            step=jnp.asarray(round(time / float(params.dt)), jnp.int32))
        states.append(init(state, sim.allocate(state, p), p))
    return stack(states)
