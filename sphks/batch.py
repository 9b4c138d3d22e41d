"""The batched runner: many members of one layout cell in one vmapped, optionally sharded run.

A member varies what the step takes as traced inputs: the slope (gravity), the roughness
layout (e, s) and the Lennard-Jones D and r0. Every member has the cell's particle counts:
its layout maps onto the cell with ``geometry.cell.layout_params`` (a spacing that divides
the cell's length uses as many of the cell's row slots as it needs and parks the others
below the bed; any other spacing stretches the cell). The members' ``Params`` and
``State`` are stacked along a leading member axis and advanced by ``jax.vmap`` of the
chunk; each member has its own neighbour list (stacked, one capacity for the batch).
After each chunk the host checks, for the whole batch at once, the overflow flags (one
member overflowing reallocates every member's list larger and redoes the chunk) and every
member with the single runs' guard (``driver.fault``), naming the member.

With several devices the member axis is sharded over them (``jax.sharding.NamedSharding``
on a 1-D mesh ``("members",)``) and the chunk runs under ``jax.shard_map``: each device
advances its own members with no collective between them (its rebuild decision is its own
members', so results agree with one device to round-off). On CPU ``sphks.setup_process``
makes one XLA host device per core, and XLA runs the devices' shards at once, one thread
each: independent members on separate cores (docs/performance.md). A batch of B members
uses min(B, devices) devices and is padded to a multiple of that with copies of the last
member, dropped from the results. ``set_cores`` (the config's ``run.cores``) limits the
devices a runner takes by default. On several hosts call ``jax.distributed.initialize()``
first (docs/sweeps.md); ``jax.devices()`` then lists every host's devices and the same
code shards over all of them.

Rows are raised from the bed to each member's elevation over ``ramp_time`` (the cell's
fluid was placed for the reference layout; a row appearing inside the fluid would explode
the Lennard-Jones force). The workflows above it: ``sweep`` (grids of members, tables,
files) and ``calibration`` (the finite differences' sides as one batch).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .case import Params, State
from .driver import Guards, Health, SimulationUnstable, chunk_label, fault, health
from .geometry.cell import LayoutCell, fits_cell, layout_params, moving_at
from .geometry.channel import tilted_gravity
from .geometry.common import SWEPT_PHYSICS
from .geometry.roughness import RoughnessLayout
from .neighbours import WHOLE_ROWS
from .step import make_simulation


class Member(NamedTuple):
    """One member of a sweep (SI units): bed slope S, row elevation e and spacing s (m;
    s = 0: no rows, the smooth bed), Lennard-Jones D (m^2/s^2) and r0 (m), the uniform
    initial velocity of its fluid along x (m/s; NaN: the cell's own) and the log-law wall
    roughness k_s (m; acts with wall = "lennard_jones+log_law"). The fields after the
    layout but ``initial_velocity`` are the swept physical parameters,
    ``geometry.common.SWEPT_PHYSICS`` (their unit, range and sweep list are declared on
    ``PhysicsOptions``; a test holds the two lists equal: a NamedTuple's fields are written
    out; k_s comes last, with a default, so that members written without it stay valid)."""

    slope: float
    elevation: float
    spacing: float
    wall_strength: float
    wall_range: float
    initial_velocity: float = math.nan
    wall_roughness: float = 0.0


def member_layout(cell: LayoutCell, member: Member, elevation_fraction: float = 1.0
                  ) -> RoughnessLayout:
    """A member's layout on ``cell``: with its rows in use when its spacing divides the
    cell's length into at most ``n_rows`` slots (the cell keeps its length; spacing 0: no
    rows), else stretched (``geometry.cell.layout_params``). ``elevation_fraction`` scales
    e (the rows rise from the bed at the start of a sweep)."""
    dtype = cell.case.dtype
    elevation = jnp.asarray(member.elevation * elevation_fraction, dtype)
    fit = fits_cell(cell, member.spacing)
    if fit:
        return RoughnessLayout(elevation, member.spacing, rows=max(fit, 0))
    return RoughnessLayout(elevation, jnp.asarray(member.spacing, dtype))


def member_params(cell: LayoutCell, member: Member, elevation_fraction: float = 1.0) -> Params:
    """A member's ``Params``: its layout (``member_layout``), tilted gravity and its values of
    the swept physical parameters (``geometry.common.SWEPT_PHYSICS``: D, r0 and k_s)."""
    dtype = cell.case.dtype
    params = layout_params(cell, member_layout(cell, member, elevation_fraction))
    g = tilted_gravity(member.slope, params.gravity.shape[0])
    return params.set(gravity=jnp.asarray(g, dtype),
                      **{name: jnp.asarray(getattr(member, name), dtype) for name in SWEPT_PHYSICS})


def member_state(cell: LayoutCell, member: Member) -> State:
    """A member's initial state: the cell's (stretched to the spacing if it must be), its
    fluid moving at the member's initial velocity if it has one."""
    dtype = cell.case.dtype
    state = cell.case.state
    if not fits_cell(cell, member.spacing):
        state = cell.initial_state(RoughnessLayout(jnp.asarray(member.elevation, dtype),
                                                   jnp.asarray(member.spacing, dtype)))
    if math.isfinite(member.initial_velocity):
        state = moving_at(state, member.initial_velocity)
    return state


def stack(trees):
    """Stack pytrees of equal structure along a new leading (member) axis."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def member_of(tree, k: int):
    """Member ``k`` of a stacked pytree (``stack``'s inverse for one member), unbatched."""
    return jax.tree_util.tree_map(lambda x: x[k], tree)


def batched_advance(sim, n_steps: int):
    """(states, nbrs, params) -> (states, nbrs): ``n_steps`` steps of a stacked batch.

    Each step is the members' vmapped drift, one batch-wide rebuild decision (any member
    whose list may have gone incomplete, ``Simulation.needs_rebuild``, rebuilds every
    member's list: a ``lax.cond`` outside the vmap, so a step without rebuild costs no
    rebuild), and the vmapped kick.
    """
    drift, kick = jax.vmap(sim.drift), jax.vmap(sim.kick)
    needs, rebuild = jax.vmap(sim.needs_rebuild), jax.vmap(sim.rebuild)

    def advance(states, nbrs, params):
        def body(carry, _):
            states, nbrs = carry
            velocity_half, position = drift(states, params)
            nbrs = lax.cond(jnp.any(needs(position, nbrs, params)),
                            lambda n: rebuild(position, n, params), lambda n: n, nbrs)
            return (kick(states, velocity_half, position, nbrs, params), nbrs), None

        (states, nbrs), _ = lax.scan(body, (states, nbrs), None, length=n_steps)
        return states, nbrs

    return advance


class SweepResult(NamedTuple):
    """Per-member time series at chunk ends and the final states (members in order).

    time (T,) s; bulk_velocity (T, B) m/s; wall_impulse (T, B, d) N s; snapshots: positions
    and velocities (T_s, B, N, d) of every ``snapshot_every``-th chunk with their times;
    final: the stacked final states; reallocations: batch list reallocations.
    """

    members: list
    time: np.ndarray
    bulk_velocity: np.ndarray
    wall_impulse: np.ndarray
    snapshot_time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    masses: np.ndarray
    final: State
    reallocations: int


_CORES = [0]   # set_cores: how many devices a runner takes by default (0: all)


def set_cores(count: int) -> None:
    """Batched runs take the first ``count`` devices by default (0: all of them); the
    config's ``run.cores``. Single runs are not affected (they run on device 0)."""
    _CORES[0] = int(count)


def default_devices() -> list:
    """The devices a ``BatchRunner`` takes when given none: ``jax.devices()``, the first
    ``set_cores`` of them if that is set."""
    devices = jax.devices()
    return devices[:_CORES[0]] if _CORES[0] > 0 else devices


class _Compiled(NamedTuple):
    """The jitted batch functions for one mesh (see ``BatchRunner._compiled``)."""

    mesh: Mesh
    advance: Callable
    init: Callable
    health: Callable


class BatchRunner:
    """Compiles the vmapped chunk once for a cell (and each device count it is run on);
    ``run`` advances a batch of members."""

    def __init__(self, cell: LayoutCell, steps_per_chunk: int = 500, devices=None):
        self.cell = cell
        # Vmapped members sum all neighbour columns at once: under vmap the CPU's blocked
        # neighbour sums (neighbours.neighbour_sums) run batched gathers per block, and the batched
        # sweep and calibration tests took 1.6-1.8x as long as with one block. A batch of one
        # member has no batched gathers: it sums in the backend's blocks (``single``), as an
        # unbatched run does (in one block it took 1.5x as long on a CPU).
        self.sim = make_simulation(cell.case, neighbour_block=WHOLE_ROWS)
        self.single = make_simulation(cell.case)
        self.steps_per_chunk = steps_per_chunk
        self.devices = list(devices) if devices is not None else default_devices()
        self._by_count: dict[tuple[int, bool], _Compiled] = {}
        # the largest list capacity a batch of each size has had: later lists keep it, so a
        # calibration's many short runs (spin-up, window, extensions, the rows' stages) reuse
        # one compiled chunk instead of compiling one per capacity (a new shape)
        self._capacity: dict[int, int] = {}

    @property
    def capacities(self) -> dict[int, int]:
        """The largest neighbour-list capacity (slots per particle) each batch size
        (members, padded) has had so far: the floor of that size's later lists."""
        return dict(self._capacity)

    def remember_capacities(self, capacities: dict[int, int]) -> None:
        """Take ``capacities`` (``capacities`` of another runner of the same cell, e.g. one
        saved with a calibration's progress) as this runner's floors, so that its later
        lists have the shapes that runner's would have had: a list's capacity changes the
        float32 round-off of the neighbour sums, and so a run's last digits."""
        self._capacity = {int(count): int(c) for count, c in capacities.items()}

    def devices_for(self, count: int) -> list:
        """The devices a batch of ``count`` members runs on: min(count, devices) of them."""
        return self.devices[:max(1, min(count, len(self.devices)))]

    def _compiled(self, count: int) -> _Compiled:
        """The chunk, init and health check for a (padded) batch of ``count`` members (one
        member: on ``single``, the backend's neighbour blocks)."""
        n_dev = len(self.devices_for(count))
        key = (n_dev, count == 1)
        if key not in self._by_count:
            mesh = Mesh(np.asarray(self.devices[:n_dev]), ("members",))

            def per_device(fn):
                # each device runs fn on its own members, with no collective between them
                if n_dev == 1:
                    return jax.jit(fn)
                members = PartitionSpec("members")
                return jax.jit(jax.shard_map(fn, mesh=mesh, in_specs=members,
                                             out_specs=members))

            cell = self.cell
            sim = self.single if count == 1 else self.sim
            # escapes are judged against the reference cell's walls (a member's parked row
            # slots lie below its bed and would hide a particle that crossed it)
            self._by_count[key] = _Compiled(
                mesh, per_device(batched_advance(sim, self.steps_per_chunk)),
                per_device(jax.vmap(sim.init)),
                per_device(jax.vmap(lambda state: health(state, cell.case.params,
                                                         cell.case.domain.periodic))))
        return self._by_count[key]

    def _shard(self, tree, count: int):
        """``tree``'s leading (member) axis split over the devices of a batch of ``count``."""
        compiled = self._compiled(count)
        if compiled.mesh.size == 1:
            return tree
        return jax.device_put(tree, NamedSharding(compiled.mesh, PartitionSpec("members")))

    def padded(self, members: list[Member]) -> list[Member]:
        """``members`` padded with copies of the last to a multiple of its device count."""
        n_dev = len(self.devices_for(len(members)))
        return members + [members[-1]] * (-len(members) % n_dev)

    @property
    def advance(self) -> Callable:
        """The compiled chunk of a batch (of several members) on all the runner's devices:
        (states, nbrs, params) -> (states, nbrs)."""
        return self._compiled(max(len(self.devices), 2)).advance

    @property
    def init(self) -> Callable:
        """The stacked members' ``Simulation.init`` on all the runner's devices (several
        members)."""
        return self._compiled(max(len(self.devices), 2)).init

    def chunk(self, states, nbrs, params):
        """One compiled chunk of a stacked, sharded (padded) batch: (states, nbrs)."""
        return self._compiled(states.position.shape[0]).advance(states, nbrs, params)

    def start(self, members: list[Member]):
        """(params, states, nbrs) of the padded batch at t = 0, sharded and initialised:
        what ``run`` starts from and ``chunk`` advances."""
        cell, padded = self.cell, self.padded(members)
        batch = len(padded)
        params = self._shard(stack([member_params(cell, m) for m in padded]), batch)
        states = stack([member_state(cell, m) for m in padded])
        nbrs = self._shard(self.allocate(states, params, batch), batch)
        states = self._compiled(batch).init(self._shard(states, batch), nbrs, params)
        return params, self._shard(states, batch), nbrs

    def allocate(self, states, params, count: int, extra: int = 0):
        """Per-member lists with one capacity: the largest any member needs plus ``extra``,
        or the largest this runner's batches of ``count`` members have had, if larger."""
        members = [(jax.tree_util.tree_map(lambda x, k=k: x[k], states),
                    jax.tree_util.tree_map(lambda x, k=k: x[k], params)) for k in range(count)]
        lists = [self.sim.allocate(s, p) for s, p in members]
        capacity = max(max(nb.max_occupancy for nb in lists) + extra,
                       self._capacity.get(count, 0))
        self._capacity[count] = capacity
        lists = [self.sim.allocate(s, p, extra_capacity=capacity - nb.max_occupancy)
                 for (s, p), nb in zip(members, lists)]
        return stack(lists)

    def run(self, members: list[Member], end_time: float, *, ramp_time: float = 0.0,
            snapshot_every: int = 1, growth: float = 1.5, max_reallocations: int = 4,
            on_chunk: Callable | None = None, start: State | None = None,
            guards: Guards = Guards(), reinitialise: bool = False,
            on_states: Callable | None = None) -> SweepResult:
        """Advance every member for ``end_time`` s (whole chunks).

        ``start``: the members' stacked states to continue from (``resume_states``), all at
        one time t0; the run then covers t0 .. t0 + end_time and the rows' ramp, if any,
        goes on from t0. Without it every member starts from its initial state at t = 0.
        ``reinitialise``: recompute ``start``'s derivatives at the members' parameters (a
        state carried to another layout; a resumed one carries its own).
        ``guards``: after every chunk each member is judged as a single run is
        (``driver.fault``: non-finite values, the speed limit, the Courant number, fluid
        particles beyond the reference cell's walls); the first member at fault stops the
        batch with ``SimulationUnstable``, "member k (...): " and the single run's message;
        the exception's ``partial`` is the ``SweepResult`` up to the last good chunk (its
        ``final``: the states to resume from).
        ``on_states(states, nbrs)``: given the members' stacked states and lists (padding
        dropped) at the start (after any reinitialisation) and after every chunk.
        """
        cell = self.cell
        count = len(members)
        padded = self.padded(members)
        batch = len(padded)
        compiled = self._compiled(batch)
        dt = float(cell.case.params.dt)
        n_chunks = max(1, math.ceil(end_time / (dt * self.steps_per_chunk)))

        def params_at(t):
            fraction = 1.0 if ramp_time <= 0 else min(1.0, t / ramp_time)
            return self._shard(stack([member_params(cell, m, fraction) for m in padded]), batch)

        if start is None:
            t0 = 0.0
            states = stack([member_state(cell, m) for m in padded])
        else:
            t0 = float(start.time[0])
            states = jax.tree_util.tree_map(
                lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], batch - count, axis=0)]), start)
        params = params_at(t0)
        nbrs = self._shard(self.allocate(states, params, batch), batch)
        if start is None or reinitialise:  # a continued state carries its own derivatives
            states = compiled.init(self._shard(states, batch), nbrs, params)
        states = self._shard(states, batch)

        def members_of(tree):
            """``tree`` without the padding's members."""
            return tree if batch == count else jax.tree_util.tree_map(lambda x: x[:count], tree)

        if on_states is not None:
            on_states(members_of(states), members_of(nbrs))
        times, bulk, impulse, snap_t, snap_x, snap_v = [], [], [], [], [], []
        reallocations = 0
        chunk, retries = 0, 0
        t = t0
        keep = slice(0, count)
        n, d = cell.case.n_fluid, cell.case.model.dimension

        def result() -> SweepResult:
            def series(values, shape):
                return np.asarray(values)[:, keep] if values else np.zeros((0, count) + shape)

            return SweepResult(
                members=list(members), time=np.asarray(times),
                bulk_velocity=series(bulk, ()), wall_impulse=series(impulse, (d,)),
                snapshot_time=np.asarray(snap_t), positions=series(snap_x, (n, d)),
                velocities=series(snap_v, (n, d)), masses=np.asarray(states.mass)[keep],
                final=members_of(states),
                reallocations=reallocations)

        def stop(message: str):
            err = SimulationUnstable(message, states)
            err.partial = result()
            return err

        def judge(found, where: str, overflowed: bool):
            """Stop at the first member the guard faults (dt, c0 and h are the cell's)."""
            found = [np.asarray(v)[:count] for v in found]
            for k in range(count):
                message = fault(Health(*(v[k] for v in found)), cell.case.params,
                                guards, where, overflowed=overflowed)
                if message is not None:
                    err = stop(f"member {k} ({members[k]}): {message}")
                    err.member = k   # which member (a batch's caller may rerun the others)
                    raise err

        while chunk < n_chunks:
            params = params_at(t)
            new_states, new_nbrs = compiled.advance(states, nbrs, params)
            overflowed = bool(jnp.any(new_nbrs.did_buffer_overflow))
            where = chunk_label(chunk + 1, int(states.step[0]), self.steps_per_chunk,
                                float(states.time[0]), float(new_states.time[0]))
            found = compiled.health(new_states)
            judge(found, where, overflowed=True)   # non-finite values first, in every member
            if overflowed:
                retries += 1
                if retries > max_reallocations:
                    raise stop(f"neighbour lists still overflow after {max_reallocations} "
                               f"reallocations in {where}")
                extra = max(int((growth - 1.0) * nbrs.max_occupancy), 1)
                nbrs = self._shard(self.allocate(states, params, batch, extra), batch)
                reallocations += 1
                continue
            retries = 0
            judge(found, where, overflowed=False)
            states, nbrs = new_states, new_nbrs
            chunk += 1
            t = t0 + chunk * self.steps_per_chunk * dt
            m = np.asarray(states.mass)
            times.append(t)
            bulk.append((np.asarray(states.velocity[..., 0]) * m).sum(1) / m.sum(1))
            impulse.append(np.asarray(states.wall_impulse))
            if chunk % snapshot_every == 0 or chunk == n_chunks:
                snap_t.append(t)
                snap_x.append(np.asarray(states.position))
                snap_v.append(np.asarray(states.velocity))
            if on_states is not None:
                on_states(members_of(states), members_of(nbrs))
            if on_chunk is not None:
                on_chunk(chunk, n_chunks)
        return result()


