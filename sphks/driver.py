"""The time loop: chunks of steps in ``lax.scan``, with host checks only between chunks.

After each chunk the neighbour list's overflow flag is read once; an overflowed chunk is
thrown away, the list is reallocated larger from the chunk's starting state, and the chunk
is redone, so a result never depends on a truncated list. At the same point the guards
judge the chunk (``health`` on the device, ``fault`` on the host: finite values, speed,
Courant number, escaped particles); a chunk at fault stops the run with
``SimulationUnstable`` carrying the last good state. ``batch.BatchRunner`` judges each of
its members with the same two functions.
"""

from __future__ import annotations

import os
import time as wallclock
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from .case import Case, Params, State
from .io import RunWriter, load_checkpoint
from .io.checkpoint import check_checkpoint
from .io.paths import derived
from .step import Simulation, make_simulation


class SimulationUnstable(RuntimeError):
    """The run produced non-finite values; ``last_good`` is the state before the chunk."""

    def __init__(self, message: str, last_good: State):
        super().__init__(message)
        self.last_good = last_good


class Guards(NamedTuple):
    """Limits checked after every chunk (once per chunk, on the host).

    max_speed: the largest particle speed allowed, m/s (None: the sound speed c0; beyond
    it the weakly-compressible model and the time step are no longer valid).
    max_courant: the largest Courant number dt (c0 + max |v|) / h allowed (the time step
    was sized for the expected speed; a faster flow violates the CFL condition).
    max_escaped: how many fluid particles may be beyond the walls: below the lowest, or
    beside the outermost, boundary particles along a non-periodic axis (the top is open).
    """

    max_speed: float | None = None
    max_escaped: int = 0
    max_courant: float = 0.5


def escaped_count(state: State, params: Params, periodic) -> jax.Array:
    """Fluid particles beyond the boundary particles' extent along non-periodic axes."""
    boundary = params.boundary.position
    if boundary.shape[0] == 0:
        return jnp.zeros((), jnp.int32)
    dim = state.position.shape[1]
    outside = jnp.zeros(state.position.shape[0], bool)
    for axis in range(dim):
        if periodic[axis]:
            continue
        lower = jnp.min(boundary[:, axis])
        outside |= state.position[:, axis] < lower
        if axis < dim - 1:  # the last axis is vertical: the top is open
            outside |= state.position[:, axis] > jnp.max(boundary[:, axis])
    return jnp.sum(outside)


class Health(NamedTuple):
    """What the guards judge after a chunk: jnp values of one run, or (B,) of a batch."""

    finite: jax.Array   # every position, velocity and density finite
    speed: jax.Array    # the largest particle speed, m/s
    escaped: jax.Array  # fluid particles beyond the walls (``escaped_count``)


def health(state: State, walls: Params, periodic) -> Health:
    """The ``Health`` of ``state``; escapes judged against ``walls``' boundary particles.
    Pure: ``jax.vmap`` it (``walls`` unmapped) for a batch."""
    finite = (jnp.all(jnp.isfinite(state.position)) & jnp.all(jnp.isfinite(state.velocity))
              & jnp.all(jnp.isfinite(state.density)))
    speed = jnp.max(jnp.linalg.norm(state.velocity, axis=-1))
    return Health(finite, speed, escaped_count(state, walls, periodic))


_health = jax.jit(health, static_argnums=2)


def chunk_label(chunk: int, first_step: int, steps: int, start: float, end: float) -> str:
    """Where a fault happened: chunk (1-based), its steps and its times (s)."""
    return (f"chunk {chunk} (steps {first_step}-{first_step + steps}, "
            f"t = {start:.6g}-{end:.6g} s)")


def fault(found: Health, params: Params, guards: Guards, where: str, *,
          overflowed: bool = False) -> str | None:
    """The guards' verdict on one run's chunk: None if it may be accepted, else why not.

    ``found``: the chunk's ``Health`` (host scalars); ``params``: the run's (time step,
    sound speed and smoothing length); ``where``: ``chunk_label``. The checks, in order:
    non-finite values; then, unless the neighbour list ``overflowed`` (the chunk is redone
    with a larger list, its values untrustworthy), the speed limit, the Courant number
    dt (c0 + max |v|) / h and the escaped particles. ``driver.run`` and
    ``batch.BatchRunner.run`` both judge every chunk (every member) with it.
    """
    if not bool(found.finite):
        return (f"non-finite values in {where}; likely cause: time step too large for the "
                "sound speed or wall forces")
    if overflowed:
        return None
    speed = float(found.speed)
    c0 = float(params.sound_speed)
    max_speed = c0 if guards.max_speed is None else guards.max_speed
    if speed > max_speed:
        return (f"particle speed {speed:.4g} m/s exceeds the limit {max_speed:.4g} m/s in "
                f"{where}; likely cause: a wall or pressure force too strong for the time step, "
                "or a sound speed too low for the flow (raise physics.sound_speed)")
    courant = float(params.dt) * (c0 + speed) / float(params.smoothing_length)
    if courant > guards.max_courant:
        return (f"CFL condition violated in {where}: Courant number dt (c0 + max|v|) / h = "
                f"{courant:.3g} exceeds {guards.max_courant:g} (max |v| = {speed:.4g} m/s); likely "
                "cause: the flow is faster than the expected velocity the time step was sized "
                "for (raise geometry.expected_velocity or lower run.cfl)")
    escaped = int(found.escaped)
    if escaped > guards.max_escaped:
        return (f"{escaped} fluid particles crossed a wall in {where} (allowed: "
                f"{guards.max_escaped}); likely cause: walls too weak for the flow (raise "
                "physics.wall_strength) or boundary particles too far apart")
    return None


class ChunkReport(NamedTuple):
    """What the driver tells ``on_chunk`` after each accepted chunk."""

    state: State
    chunk: int
    n_chunks: int
    steps_per_chunk: int
    wall_seconds: float
    reallocations: int
    nbrs: object = None


def advance_fn(sim: Simulation, n_steps: int) -> Callable:
    """A pure function (state, nbrs, params) -> (state, nbrs) taking ``n_steps`` steps."""

    def advance(state, nbrs, params):
        def body(carry, _):
            return sim.step(*carry, params), None

        (state, nbrs), _ = lax.scan(body, (state, nbrs), None, length=n_steps)
        return state, nbrs

    return advance


def steps_for(case: Case, end_time: float, steps_per_chunk: int) -> tuple[int, int]:
    """(number of chunks, steps per chunk) covering ``end_time`` s in whole chunks."""
    dt = float(case.params.dt)
    n_steps = max(int(-(-end_time // dt)), 1)
    n_chunks = -(-n_steps // steps_per_chunk)
    return n_chunks, steps_per_chunk


def run(case: Case, n_chunks: int, steps_per_chunk: int, *, state: State | None = None,
        params: Params | None = None, nbrs=None, on_chunk: Callable | None = None,
        sim: Simulation | None = None, growth: float = 1.5,
        max_reallocations: int = 4, guards: Guards = Guards(), first_chunk: int = 0,
        advance: Callable | None = None):
    """Run ``n_chunks`` chunks of ``steps_per_chunk`` steps; returns (state, nbrs, reallocations).

    ``state`` defaults to the case's initial state (its derivatives filled in), ``params`` to
    the case's; ``nbrs`` to a list allocated on the starting state (pass an undersized one
    to exercise the overflow path). ``on_chunk(ChunkReport)`` runs after every accepted chunk.
    ``guards`` stop the run (``SimulationUnstable``, with the last good state) at the
    first chunk ``fault`` finds wrong: non-finite values, a particle over the speed limit,
    a Courant number over its limit, or too many particles escaped through the walls.
    ``first_chunk`` continues a run (restart): chunks first_chunk .. n_chunks - 1 are run.
    ``advance``: a jitted ``advance_fn(sim, steps_per_chunk)`` to reuse across calls (a
    loop of short runs then compiles once).
    """
    sim = sim or make_simulation(case)
    params = case.params if params is None else params
    advance = advance or jax.jit(advance_fn(sim, steps_per_chunk))
    start = case.state if state is None else state
    reallocations = 0
    if nbrs is None:
        nbrs = sim.allocate(start, params)
    else:
        nbrs = sim.update(start.position, nbrs, params)
        if bool(nbrs.did_buffer_overflow):
            nbrs = sim.allocate(start, params)
            reallocations += 1
    if state is None:
        state = jax.jit(sim.init)(case.state, nbrs, params)
    chunk = first_chunk
    started = wallclock.perf_counter()
    retries = 0
    while chunk < n_chunks:
        new_state, new_nbrs = advance(state, nbrs, params)
        overflowed = bool(new_nbrs.did_buffer_overflow)
        where = chunk_label(chunk + 1, int(state.step), steps_per_chunk, float(state.time),
                            float(new_state.time))
        message = fault(_health(new_state, params, case.domain.periodic), params, guards, where,
                        overflowed=overflowed)
        if message is not None:
            raise SimulationUnstable(message, state)
        if overflowed:
            retries += 1
            if retries > max_reallocations:
                raise SimulationUnstable(
                    f"neighbour list still overflows after {max_reallocations} reallocations "
                    f"in chunk {chunk + 1} (t = {float(state.time):.6g} s, capacity "
                    f"{nbrs.max_occupancy} per particle); particles are clustering: the run "
                    "is unstable or the wall/pressure forces are too weak", state)
            extra = max(int(growth * nbrs.max_occupancy) - nbrs.max_occupancy, 1)
            nbrs = sim.allocate(state, params, extra_capacity=extra)
            reallocations += 1
            continue
        retries = 0
        state, nbrs = new_state, new_nbrs
        chunk += 1
        if on_chunk is not None:
            on_chunk(ChunkReport(state, chunk, n_chunks, steps_per_chunk,
                                 wallclock.perf_counter() - started, reallocations, nbrs))
    return state, nbrs, reallocations


class Progress:
    """A one-line progress bar on a stream: steps, simulated time, particle-steps/s, ETA."""

    def __init__(self, stream, n_particles: int, dt: float, width: int = 24):
        self.stream, self.n_particles, self.dt, self.width = stream, n_particles, dt, width

    def __call__(self, report: ChunkReport) -> None:
        done = report.chunk / report.n_chunks
        steps = report.chunk * report.steps_per_chunk
        rate = self.n_particles * steps / max(report.wall_seconds, 1e-9)
        eta = report.wall_seconds * (1.0 - done) / max(done, 1e-9)
        bar = "#" * int(self.width * done)
        self.stream.write(
            f"\r[{bar:<{self.width}}] step {steps:>8d}  t = {steps * self.dt:9.4f} s  "
            f"{rate:9.3e} particle-steps/s  ETA {eta:6.0f} s")
        if report.chunk == report.n_chunks:
            self.stream.write("\n")
        self.stream.flush()


def simulate(case: Case, end_time: float, *, steps_per_chunk: int = 100, output: str | None = None,
             snapshot_every: int = 1, config_text: str = "", overrides: tuple[str, ...] = (),
             progress=None, guards: Guards = Guards(), checkpoint_every: int = 0,
             resume: bool = False):
    """Run ``case`` for ``end_time`` s (whole chunks) and return the final ``State``.

    With ``output``, writes the run file described in ``sphks.io`` (atomically: nothing is
    left at ``output`` if the run fails). If the run goes unstable, the snapshots so far
    and the last good state are kept in ``STEM.unstable.h5`` (attribute status =
    "unstable: ...") and ``SimulationUnstable`` is raised. ``progress`` is a stream for the
    progress bar. Every ``checkpoint_every`` chunks (0: never) the state, the neighbour
    list and the snapshots so far go atomically to ``STEM.ckpt.h5``; with ``resume`` the
    run continues from that checkpoint, and the result equals an uninterrupted run
    bitwise (the neighbour list is restored too). The checkpoint is removed on success.
    """
    n_chunks, steps_per_chunk = steps_for(case, end_time, steps_per_chunk)
    sim = make_simulation(case)
    callbacks = []
    if progress is not None:
        callbacks.append(Progress(progress, case.n_fluid + case.n_boundary, float(case.params.dt)))

    checkpoint = derived(output, ".ckpt.h5") if output is not None else None

    def run_with(writer):
        def on_chunk(report: ChunkReport):
            if writer is not None and report.chunk % snapshot_every == 0:
                writer.snapshot(report.state, case.params)
            if writer is not None and checkpoint_every and report.chunk % checkpoint_every == 0 \
                    and report.chunk < report.n_chunks:
                writer.checkpoint(checkpoint, report.state, case.params, report.nbrs, report.chunk)
            for cb in callbacks:
                cb(report)

        start = dict(state=None, nbrs=None, first_chunk=0)
        if resume:
            check_checkpoint(checkpoint, config_text, overrides, wall=case.model.wall)
            start = load_checkpoint(checkpoint, case, sim, writer)
        elif writer is not None:
            init_nbrs = sim.allocate(case.state, case.params)
            writer.snapshot(jax.jit(sim.init)(case.state, init_nbrs, case.params), case.params)
        try:
            state, _, _ = run(case, n_chunks, steps_per_chunk, on_chunk=on_chunk, sim=sim,
                              guards=guards, **start)
        except SimulationUnstable as err:
            if writer is not None:
                writer.final(err.last_good, case.params)
                writer.keep_as(derived(output, ".unstable.h5"), f"unstable: {err}")
            raise
        if writer is not None:
            writer.final(state, case.params)
        return state

    if resume and (checkpoint is None or not os.path.isfile(checkpoint)):
        raise FileNotFoundError(f"no checkpoint {checkpoint} to resume from")
    if output is None:
        return run_with(None)
    with RunWriter(output, case, config_text, overrides=overrides) as writer:
        final = run_with(writer)
    if checkpoint is not None and os.path.exists(checkpoint):
        os.remove(checkpoint)
    return final
