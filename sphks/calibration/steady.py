"""Run a layout cell to uniform flow and measure it: V, H, tau_b, S_f and Manning n.

The forward half of the calibrator. ``SteadyRunner`` compiles one vmapped chunk of steps
once per batch size and reuses it for every layout (the layouts enter through traced
``Params``); a measurement is a batch of members (one trajectory: a batch of one). It runs
a spin-up, then averages over a window, extending the window while any member's bulk
velocity or kinetic energy still drift (``analysis.channel_run.steady_state``), and keeps
a few (state, neighbour list) pairs of each member from the window as starting points of
the gradient windows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..analysis.cavity import CavityExchange, cavity_exchange
from ..analysis.bed import effective_bed
from ..analysis.channel_run import analyze_channel, free_surface_level, steady_state, volume_depth
from ..analysis.hydraulics import channel_section, energy_slope, manning_n
from ..analysis.verdict import wall_viscosity
from ..batch import BatchRunner, Member, member_of, member_params
from ..hydraulic_laws import DEPTH, DEPTHS
from ..case import Params, State
from ..driver import Guards
from ..geometry.cell import LayoutCell
from ..geometry.roughness import roughness_layer_top
from ..step import make_simulation


class SteadyFlow(NamedTuple):
    """A measured uniform flow (SI units; 2D quantities per unit width).

    manning_n: n = R^(2/3) S^(1/2) / V with the bed slope S: the uniform-flow n, exact
    once the flow is steady. bulk_velocity: V, m/s, mean over the window.
    depth: H, m: the depth the fluid's mass fills at rest density (``SteadyRunner`` depth
    "volume", the default) or the mean free-surface height above the bed ("surface").
    dilation: the free surface's height over the volume depth (above 1 where particles
    near the surface spread apart while their density stays near rho0, a WCSPH artefact
    that grows with the Froude number and with time). hydraulic_radius: R, m.
    bed_shear: the walls' mean drag per unit wetted area, Pa (from the wall impulse).
    energy_slope: S_f = S F / (M g_x) (``analysis.hydraulics.energy_slope``), the walls'
    mean drag F over the window against the driving weight component M g_x of the fluid
    (exactly S in uniform flow, by the momentum balance; below S while the flow still
    accelerates); ``sphks analyze`` reports the same of a run file.
    friction_n: n = R^(2/3) S_f^(1/2) / V, Manning's law with the energy slope: the
    resistance the layout puts up at the current velocity. It equals ``manning_n`` in
    uniform flow and settles on it while V still creeps (the drag follows the velocity in
    a few bed-layer times, V only over V / (2 g S)), so the calibrator steers by it.
    manning_error, friction_error: relative standard errors of ``manning_n`` and
    ``friction_n`` from the means of 4 consecutive blocks of the window (batch means; an
    underestimate when the flow wanders on times longer than a block).
    velocity_drift, energy_drift: relative drifts over the window; steady: both below the
    tolerance. window: averaging time, s; simulated: simulated time of this call, s.
    state, nbrs: the last state and its list. samples: (state, nbrs) pairs spread over the
    window (the gradient windows start there). cavity: the exchange of fluid between the
    rows over the window (``analysis.cavity.cavity_exchange``, cavities below the roughness
    layer's top); ``summary`` gives its ``cavity_*`` columns. profile_shape,
    profile_verdict_reasons: the profile verdict of the window (``analysis.verdict``, as
    ``sphks analyze`` gives it: "log-law", "parabolic" or "neither"; "" with the reason
    when the window is too short or the cell too shallow for the fits); profile_ks: the
    log-law fit's ks, m, under a log-law verdict only (else NaN).
    """

    manning_n: float
    bulk_velocity: float
    depth: float
    dilation: float
    hydraulic_radius: float
    bed_shear: float
    energy_slope: float
    friction_n: float
    manning_error: float
    friction_error: float
    velocity_drift: float
    energy_drift: float
    steady: bool
    window: float
    simulated: float
    state: State
    nbrs: object
    samples: tuple
    cavity: CavityExchange | None = None
    profile_shape: str = ""
    profile_verdict_reasons: str = ""
    profile_ks: float = math.nan

    def summary(self) -> dict:
        """The scalar fields and the cavity regime's columns, for reports."""
        out = {k: (bool(v) if k == "steady" else float(v)) for k, v in self._asdict().items()
               if k not in ("state", "nbrs", "samples", "cavity", "profile_shape",
                            "profile_verdict_reasons", "profile_ks")}
        out.update(profile_shape=self.profile_shape,
                   profile_verdict_reasons=self.profile_verdict_reasons)
        if self.cavity is not None:
            out.update(self.cavity.columns())
        return out


def bulk_velocity(state: State) -> jax.Array:
    """Mass-weighted mean streamwise velocity, m/s."""
    return jnp.sum(state.mass * state.velocity[:, 0]) / jnp.sum(state.mass)


def kinetic_energy(state: State) -> jax.Array:
    """The fluid's kinetic energy, J (per unit width in 2D)."""
    return 0.5 * jnp.sum(state.mass[:, None] * state.velocity**2)


class SteadyRunner:
    """Runs ``cell`` to steady uniform flow for any layouts, compiling once: every
    measurement is one batch of members (``batch.BatchRunner``), a single trajectory a
    batch of one.

    slope: bed slope S (for n). steps_per_chunk: steps between host samples. depth: which
    depth enters R and n: "volume" (the mass's depth at rest density: V times it is the
    unit discharge) or "surface" (the free surface's mean height).
    tolerance: steady-state drift tolerance. n_samples: (state, nbrs) pairs kept per member.
    max_extensions: how many times the averaging window may be extended while drifting.
    sim: the cell's unbatched ``Simulation`` (the adjoint gradient's windows run on it).
    """

    def __init__(self, cell: LayoutCell, *, slope: float, steps_per_chunk: int = 250,
                 tolerance: float = 0.02, n_samples: int = 4, max_extensions: int = 3,
                 guards: Guards = Guards(), depth: str = DEPTH):
        self.cell, self.slope = cell, slope
        self.sim = make_simulation(cell.case)
        self.steps_per_chunk = steps_per_chunk
        self.tolerance, self.n_samples, self.max_extensions = tolerance, n_samples, max_extensions
        self.guards = guards
        self.dt = float(cell.case.params.dt)
        self.spacing = float(cell.case.info.spacing)
        self.breadth = float(cell.case.info.breadth) or None
        self._batch = None
        if depth not in DEPTHS:
            raise ValueError(f"depth = {depth!r}: one of {list(DEPTHS)}")
        self.depth = depth

    def chunks(self, seconds: float) -> int:
        return max(1, math.ceil(seconds / (self.dt * self.steps_per_chunk)))

    def _profile_verdict(self, times, positions, velocities, impulse, mass, params: Params,
                         slope: float) -> tuple[str, str, float]:
        """(profile_shape, its reasons, the fitted ks in m under a log-law verdict else NaN)
        of a window at bed slope ``slope``, by
        ``analysis.analyze_channel`` over the whole window (the wall model's effective bed
        as the origin, the fits from the roughness layer's top, as ``sphks analyze`` does)."""
        model = self.cell.case.model
        positions = np.asarray(positions) - np.eye(positions.shape[-1])[-1] * self.cell.bed_level
        offset, origin = effective_bed(model, spacing=self.spacing,
                                       wall_range=float(params.wall_range),
                                       wall_strength=float(params.wall_strength), rough=True)
        height = np.asarray(params.boundary.position)[-self.cell.n_row_particles:, -1] \
            - self.cell.bed_level if self.cell.n_row_particles else np.zeros(1)
        top = roughness_layer_top(max(float(height.max()), 0.0), float(params.wall_range),
                                  model.repulsive_wall)
        t = np.asarray(times)
        try:
            table = analyze_channel(
                t, positions, velocities, mass, np.zeros((len(t), positions.shape[-1])),
                slope=slope, length=float(params.box[0]), spacing=self.spacing,
                breadth=self.breadth, window=float(t[-1] - t[0]), tolerance=self.tolerance,
                wall_impulse=np.asarray(impulse), depth=self.depth, fit_from=top,
                kinematic_viscosity=wall_viscosity(
                    model, float(params.kinematic_viscosity), float(params.alpha),
                    float(params.smoothing_length), float(params.sound_speed)),
                bed_offset=offset, bed_origin=origin)
        except ValueError as err:   # too few samples for the fits
            return "", f"no verdict: {err}", math.nan
        ks = float(table["ks_fit"]) if table["profile_shape"] == "log-law" else math.nan
        return table["profile_shape"], table["profile_verdict_reasons"], ks

    def _slopes(self, layouts: list, slopes) -> list[float]:
        """The members' bed slopes: ``slopes`` (one per layout) or the runner's ``slope``."""
        if slopes is None:
            return [self.slope] * len(layouts)
        if len(slopes) != len(layouts):
            raise ValueError(f"{len(slopes)} slopes for {len(layouts)} layouts: one each")
        return [float(s) for s in slopes]

    @property
    def batch(self) -> BatchRunner:
        """The runner of the batched measurements (``batch.BatchRunner``), made on first use
        (its vmapped chunk compiles on its first batch)."""
        if self._batch is None:
            self._batch = BatchRunner(self.cell, self.steps_per_chunk)
        return self._batch

    @property
    def list_capacities(self) -> dict[int, int]:
        """The batch runner's neighbour-list capacities so far (``BatchRunner.capacities``;
        {} before the first batch)."""
        return {} if self._batch is None else self._batch.capacities

    def _members(self, layouts: list, base: Params, slopes=None, roughness=None) -> list:
        # a layout with every row parked (rows = 0: the smooth bed) is the member of
        # spacing 0; the member carries its k_s (the log-law wall's control: ``roughness``,
        # else the base's)
        if roughness is None:
            roughness = [float(base.wall_roughness)] * len(layouts)
        if len(roughness) != len(layouts):
            raise ValueError(f"{len(roughness)} wall roughnesses for {len(layouts)} members")
        return [Member(slope, float(lay.elevation), 0.0 if lay.rows == 0 else float(lay.spacing),
                       float(base.wall_strength), float(base.wall_range),
                       wall_roughness=float(k_s))
                for slope, lay, k_s in zip(self._slopes(layouts, slopes), layouts, roughness)]

    def relax_batch(self, states: State, layouts: list, base: Params, chunks: int = 1,
                    slopes=None) -> State:
        """The members' stacked ``states`` after ``chunks`` chunks as one batch, one layout
        each (derivatives recomputed at the layouts first), no measurement. ``slopes``: each
        member's bed slope (default: the runner's ``slope`` for all)."""
        member = self._members(layouts, base, slopes)
        return self.batch.run(member, chunks * self.dt * self.steps_per_chunk, start=states,
                              guards=self.guards, reinitialise=True).final

    def measure_batch(self, states: State, layouts: list, base: Params, *, spin_up: float,
                      average: float, slopes=None, roughness=None,
                      on_chunk: Callable | None = None,
                      on_time: Callable | None = None) -> list[SteadyFlow]:
        """Spin up for ``spin_up`` s, then average over ``average`` s (extended while any
        member drifts), every member of one vmapped batch (``batch.BatchRunner``; a single
        trajectory is a batch of one).

        states: the members' stacked starting states (one time), already carried to their
        layouts; layouts: their ``RoughnessLayout``s; base: the parameters the layouts go
        into; slopes: each member's bed slope S (its gravity and its n; default: the
        runner's ``slope`` for all); roughness: each member's wall k_s, m (the log-law
        wall's; default: the base's for all). A member's parameters are
        ``batch.member_params``, what its run used. Each member's ``SteadyFlow`` carries its
        own final state and list, its samples (unbatched (state, nbrs) pairs spread over
        the window) and its profile verdict. ``on_chunk(states)``: given the members'
        stacked states at the window's start and at each of its chunk ends.
        ``on_time(simulated, planned)``: after every chunk, the seconds simulated so far of
        this measurement (spin-up and window) and those planned (an extension of the window
        adds its seconds); a progress report, no part of the measurement.
        """
        member = self._members(layouts, base, slopes, roughness)
        chunk = self.dt * self.steps_per_chunk
        started = float(np.asarray(states.time)[0])
        n_spin, n_avg = (self.chunks(spin_up) if spin_up > 0 else 0), self.chunks(average)
        planned, done = [(n_spin + n_avg) * chunk], [0]

        def timed(_chunk, _n_chunks):
            done[0] += 1
            if on_time is not None:
                on_time(done[0] * chunk, planned[0])

        if spin_up > 0:
            states = self.batch.run(member, n_spin * chunk, start=states,
                                    guards=self.guards, reinitialise=True,
                                    on_chunk=timed).final
        pieces = [_Window.of(states)]   # the window starts at the spin-up's last state
        # the window: the last n_avg + 1 entries (the window's start, n_avg chunk ends), the
        # samples its entries at ``picks``; an extension moves it on by n_avg entries, so
        # only the entries at those places of n_avg are kept ((states, nbrs) by entry)
        picks = np.linspace(0, n_avg - 1, self.n_samples).round().astype(int)
        kept, entry = {}, [0]
        last = [None]   # the last entry's (states, nbrs)
        repeated = [False]   # an extension's start: the last run's end, already an entry

        def keep(states, nbrs):
            if repeated[0]:
                repeated[0] = False
                return
            if entry[0] % n_avg in picks:
                kept[entry[0]] = (states, nbrs)
            last[0] = (states, nbrs)
            entry[0] += 1
            if on_chunk is not None:
                on_chunk(states)

        for extension in range(self.max_extensions + 1):
            repeated[0] = extension > 0
            if extension:
                planned[0] += n_avg * chunk
            # n_avg chunks (half a chunk short of their time: whole chunks, rounded up)
            run = self.batch.run(member, (n_avg - 0.5) * chunk, start=states,
                                 guards=self.guards, reinitialise=spin_up <= 0 and extension == 0,
                                 on_states=keep, on_chunk=timed)
            states = run.final
            pieces.append(_Window.of_run(run))
            window = _Window.joined(pieces, n_avg + 1)
            first = entry[0] - (n_avg + 1)   # the window's first entry
            kept = {j: v for j, v in kept.items() if j >= first}
            drifts = [steady_state(window.time, window.bulk_velocity[:, k],
                                   window.kinetic_energy[:, k], self.tolerance)
                      for k in range(len(member))]
            if all(d.steady for d in drifts):
                break
        flows = []
        for k, m in enumerate(member):
            params = member_params(self.cell, m)
            final, nbrs = (member_of(x, k) for x in last[0])
            shape, reasons, ks = self._profile_verdict(
                window.time, window.positions[:, k], window.velocities[:, k],
                window.wall_impulse[:, k], window.masses[k], params, m.slope)
            flows.append(self._flow(
                window.time, window.bulk_velocity[:, k], window.wall_impulse[:, k],
                window.positions[:, k], drifts[k], params, float(np.sum(window.masses[k])),
                slope=m.slope, simulated=float(final.time) - started, state=final, nbrs=nbrs,
                samples=tuple((member_of(kept[first + i][0], k), member_of(kept[first + i][1], k))
                              for i in picks),
                profile_shape=shape, profile_verdict_reasons=reasons, profile_ks=ks))
        return flows

    def _flow(self, times, velocity, impulse, positions, drift, params: Params, mass: float,
              slope: float | None = None, **rest) -> SteadyFlow:
        """The ``SteadyFlow`` of a window: times (T,) s, bulk velocities (T,) m/s, wall
        impulses (T, d) N s and fluid positions (T, N, d) at the window's chunk ends, at bed
        slope ``slope`` (default: the runner's)."""
        slope = self.slope if slope is None else slope
        t = np.asarray(times)
        vel = np.asarray(velocity)
        v = float(np.mean(vel))
        j = np.asarray(impulse)
        length = float(params.box[0])
        positions = np.asarray(positions) - np.eye(positions.shape[-1])[-1] * self.cell.bed_level
        surface = free_surface_level(positions, self.spacing, length)
        volume = volume_depth(mass, length, self.breadth, float(params.rest_density))
        depth = volume if self.depth == "volume" else surface
        radius, wetted = channel_section(depth, self.breadth)

        def mean_drag(part=slice(None)):
            """The walls' mean drag over ``part`` of the window, N (N/m in 2D)."""
            return float(-(j[part][-1, 0] - j[part][0, 0]) / (t[part][-1] - t[part][0]))

        drag = mean_drag()
        shear = drag / (length * wetted)
        driving = mass * float(params.gravity[0])
        friction_slope = energy_slope(drag, driving, slope)
        # 4 consecutive blocks of the window: their spread gives the standard errors
        edges = np.linspace(0, len(t) - 1, 5).round().astype(int)
        blocks = [slice(lo, hi + 1) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo]
        block_v = np.array([vel[b].mean() for b in blocks])
        block_drag = np.array([mean_drag(b) for b in blocks])
        block_n = manning_n(radius, slope, block_v)
        block_nf = manning_n(radius, np.maximum(energy_slope(block_drag, driving, slope), 0.0),
                             block_v)
        return SteadyFlow(
            manning_n=float(manning_n(radius, slope, v)), bulk_velocity=v, depth=depth,
            dilation=surface / volume, hydraulic_radius=radius, bed_shear=shear,
            energy_slope=friction_slope,
            friction_n=float(manning_n(radius, max(friction_slope, 0.0), v)),
            manning_error=_standard_error(block_n), friction_error=_standard_error(block_nf),
            velocity_drift=drift.velocity_drift, energy_drift=drift.energy_drift,
            steady=drift.steady, window=float(t[-1] - t[0]),
            cavity=self._cavity(t, positions, params, length), **rest)

    def _cavity(self, times, positions, params: Params, length: float) -> CavityExchange:
        """The cavity regime of a window (``analysis.cavity``): the rows in use are the row
        slots at or above the bed (parked ones wait below it), positions from the bed."""
        cell = self.cell
        slots = np.asarray(params.boundary.position)[-cell.n_row_particles:] if \
            cell.n_row_particles else np.zeros((0, positions.shape[-1]))
        height = slots[:, -1] - cell.bed_level
        used = height >= -1e-9
        rows = np.unique(np.round(slots[used, 0], 9))
        top = roughness_layer_top(float(height[used].max()) if used.any() else 0.0,
                                  float(params.wall_range), cell.case.model.repulsive_wall)
        return cavity_exchange(times, positions, rows, length=length, top=top)


class _Window(NamedTuple):
    """Chunk-end series of a batch: time (T,) s, bulk_velocity and kinetic_energy (T, B),
    wall_impulse (T, B, d), fluid positions and velocities (T, B, N, d), masses (B, N)."""

    time: np.ndarray
    bulk_velocity: np.ndarray
    kinetic_energy: np.ndarray
    wall_impulse: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    masses: np.ndarray

    @staticmethod
    def of(states: State) -> "_Window":
        """The one-entry window of stacked states."""
        return _Window(np.asarray(states.time, float)[:1],
                       np.asarray(jax.vmap(bulk_velocity)(states))[None],
                       np.asarray(jax.vmap(kinetic_energy)(states))[None],
                       np.asarray(states.wall_impulse)[None], np.asarray(states.position)[None],
                       np.asarray(states.velocity)[None], np.asarray(states.mass))

    @staticmethod
    def of_run(run) -> "_Window":
        """The window of a ``SweepResult`` with a snapshot every chunk."""
        energy = 0.5 * np.einsum("bn,tbnd->tb", run.masses, run.velocities**2)
        return _Window(run.time, run.bulk_velocity, energy, run.wall_impulse, run.positions,
                       run.velocities, run.masses)

    @staticmethod
    def joined(pieces, length: int) -> "_Window":
        """The last ``length`` entries of consecutive windows."""
        return _Window(*(np.concatenate([getattr(p, f) for p in pieces])[-length:]
                         for f in _Window._fields[:-1]), pieces[-1].masses)


def _standard_error(values) -> float:
    """Relative standard error of the mean of ``values`` (NaN for fewer than 2)."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2 or np.mean(values) == 0:
        return math.nan
    return float(np.std(values, ddof=1) / np.sqrt(len(values)) / abs(np.mean(values)))
