"""The calibrator: target Manning n in, roughness layout (e, s) out.

Each iterate is a steady uniform flow of the layout cell, warm-started from the previous
iterate's steady state (the cell is restretched to the new spacing, the rows moved to the
new elevation) and measured by ``SteadyRunner``. The optimiser is optax: plain gradient
descent on the loss (1/2) r^2, r = ln(n / n_target), in parameters scaled to [0, 1] by
their bounds, with the learning rate set every iteration to 1 / |dr/du|^2 (the
Gauss-Newton step of a single residual, through ``optax.inject_hyperparams``), each
component's step clipped (``optax.clip``) and the result projected onto the bounds
(``optax.projections.projection_box``).

The gradient dn/d(e, s) comes from one of:

- ``"finite_difference"`` (default): central differences of the steady-state n at the
  first iterate (each side warm-started and run to steady state), then Broyden's rank-one
  secant update from every new iterate; the differences are redone when an update would
  flip the gradient's sign or the step stalls.
- ``"adjoint"``: the force-balance rule of ``calibration.gradient`` from checkpointed
  reverse-mode windows started at the steady state (see docs/gradients.md for how well it
  agrees with finite differences at this resolution); with B replicas the mean of the
  replicas' gradients, with a 95 % interval from their spread.

The loop stops when |n - n_target| / n_target < tolerance, or after ``max_iterations``;
then an ensemble of B fresh starts from the reference cell's initial state confirms the
final layout: "converged and confirmed" only when the ensemble's mean is within the
tolerance of the target and its 95 % half-width at most the tolerance, its replicas one
flow (``judge_confirmation``); else "not confirmed". With the wall control and
``confirm_rounds`` > 1, a confirmation more than half the tolerance off is followed by a
Newton step on ln n from it and fresh starts again (``confirmation_step``): the
warm-started iterates settle slower than fresh starts. Every steady n is the mean
of B replicas run as one batch (``calibration.ensemble``; B = 1: one trajectory); an
iterate whose replicas' n are bimodal (two flows; replicas whose cavity regimes differ while
their n agree are one flow, "mixed regimes") is "ambiguous": it never converges, and the loop bisects back towards the last one-flow
iterate (and limits later steps towards it to half the way). A target outside what the
bounds allow stops with ``TargetUnreachable`` carrying the measured reachable range and the
history; so does a target below the lowest n at which the cell still holds a uniform flow
(layouts smoother than that keep speeding up: the loop bisects towards the edge between the
two and reports it, see ``loop.optimise``).

The modules: ``records`` (the records: ``Measured``, ``Iterate``, ``Outcome``, ``Result``,
``Verdict``), ``loop`` (the optimisation loop, ``optimise``), ``differences`` (secant and
central differences), ``confirm`` (the confirmation), ``lines`` (log lines and labels),
``warm`` (the measurements and their warm starts); this one wires them (``calibrate``).

Several conditions (``calibration.slopes``, ``calibration.depths``): one layout for every
depth x bed slope. Each depth has its own layout cell and ``SteadyRunner``
(``DepthBatch``, the cell built from the same config with geometry.depth set to it: other
depths are other particle counts); a depth's slopes x B replicas are the members of one
batch, and a layout's measurement runs each depth's batch in turn, the conditions'
``Measured`` combined over all of them (``combined``), so the loop sees one list of
conditions, depth by depth (``Settings.conditions``). Each condition's target is
``target_n``, or with ``target_ks`` the study's eq. 7 at its depth. The loop is least-squares
Gauss-Newton over every condition's residual (``calibration.loop``: one loop for one
condition or several); the confirmation runs each depth's fresh starts in turn, each
condition at its own V (``calibration.confirm``).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable, Sequence
from dataclasses import replace

import jax

from ..batch import default_devices
from ..calibration_settings import WALL_CONTROL, Settings, log_roughness, roughness_of
from ..driver import Guards
from ..geometry.cell import LayoutCell
from ..geometry.roughness import RoughnessLayout
from ..parameters import check_fields
from .confirm import confirm, confirm_conditions
from .loop import optimise
from .measure import DepthBatch
from .records import Iterate, Measured, Outcome, Result
from .resume import Replay, ResumeMismatch
from .warm import WarmStarts, adjoint_gradient, law_gradient

class TargetUnreachable(RuntimeError):
    """The target n lies outside the range the bounds allow; ``result`` keeps the history."""

    def __init__(self, message: str, result: Result):
        super().__init__(message)
        self.result = result


def _batched(settings: Settings) -> bool:
    """Whether the finite differences' sides run as one batch (``Settings.batch_differences``)."""
    if settings.batch_differences == "auto":
        return jax.default_backend() != "cpu"
    return settings.batch_differences == "always"


def check_settings(settings: Settings, cell: LayoutCell) -> None:
    """Raise ValueError (naming the setting, value and what is allowed) for bad settings:
    each field's own rule, the control and the bounds, the gradients' conditions ("log_law"
    and "adjoint" one slope and depth, the atlas's first gradient with finite differences)
    and the adjoint's windows (at most the chunk ends of one average; any number of
    replicas: with B > 1 the gradient is the mean over the replicas,
    ``GradientEstimator.over_replicas``)."""
    check_fields(settings)   # each setting's own rule, as the config checks it
    problem = settings.control_problem(cell.case.model.wall,
                                       float(cell.case.params.wall_roughness))
    if problem is not None:
        key, value, allowed = problem
        raise ValueError(f"{key} = {value!r}: {allowed}")
    problem = settings.bounds_problem(
        (float(cell.reference.elevation), float(cell.reference.spacing)),
        float(cell.case.info.depth), float(cell.case.info.boundary_spacing))
    if problem is not None:
        key, value, allowed = problem
        raise ValueError(f"{key} = {value!r}: {allowed}")
    for key, values, what in (("slopes", settings.slopes, "slope"),
                              ("depths", settings.depths, "depth")):
        if settings.gradient == "log_law" and values:
            raise ValueError(f"calibration.gradient = \"log_law\": one {what} at a time (it "
                             f"is the law's dn/dk_s at one flow); calibration.{key} = "
                             f"{list(values)}: use \"finite_difference\"")
        if settings.gradient == "adjoint" and values:
            raise ValueError(f"calibration.{key} = {list(values)}: the adjoint gradient "
                             f"is one condition's, at one {what}; use calibration.gradient "
                             f"= \"finite_difference\" with several {what}s")
    if settings.initial_gradient is not None and (
            settings.gradient != "finite_difference"
            or settings.moved(cell.case.model.wall) == (WALL_CONTROL,)):
        raise ValueError(f"calibration.initial_gradient = {list(settings.initial_gradient)}: "
                         "the rows' first gradient with calibration.gradient = "
                         "\"finite_difference\" (its later ones are secant updates)")
    if settings.gradient == "adjoint":
        # the windows start at the chunk ends of one averaging window
        dt = float(cell.case.params.dt)
        available = int(settings.average / (settings.steps_per_chunk * dt))
        if settings.gradient_windows > available:
            raise ValueError(
                f"calibration.gradient_windows = {settings.gradient_windows}: at most "
                f"{available}, the chunk ends in one averaging window (calibration.average = "
                f"{settings.average:g} s in chunks of run.steps_per_chunk = "
                f"{settings.steps_per_chunk} steps of {dt:.3g} s); lengthen the average or "
                "shorten the chunks")


def calibrate(cell: LayoutCell | Sequence[LayoutCell], settings: Settings, *, slope: float,
              log: Callable[[str], None] = lambda line: None, guards: Guards | None = None,
              on_progress: Callable[[list, dict], None] | None = None,
              resume: dict | None = None, on_chunk: Callable | None = None) -> Result:
    """Calibrate ``cell``'s layout to ``settings.target_n`` (see module docstring).

    ``cell``: the layout cell; with ``settings.depths`` one per depth, in that order (each
    built from the same config with geometry.depth set to it). ``slope``: the bed slope S
    (for n); ``log``: receives one line per event (progress);
    ``guards``: the driver's run guards (``SimulationUnstable`` stops the calibration).
    ``on_progress(history, resume_data)`` runs after every finished iterate, with what
    ``resume`` needs to continue from there: {"calls": JSON text, "iterates": K, "warm":
    {name: (elevation, spacing, state, nbrs)}, "capacities": [{batch size: list capacity},
    one per depth]} (with several depths "warm" holds {"depth_<k>": {name: ...}} per
    depth: their states have different shapes; ``io.calibration_report`` stores it);
    ``resume``: that data read back (the calls parsed, plus "history"), to continue an interrupted
    calibration: the result equals an uninterrupted one (``calibration.resume``; bit for
    bit when it holds "capacities", else possibly but for round-off).
    ``on_chunk(what, members, simulated, planned)``: after every chunk of a measurement,
    its name (the loop's purpose: "iterate", "settle", "bisect", "corner", "difference";
    or "confirmation"), its batch's member count, and the seconds it has simulated and
    plans to (spin-up + window); a progress report (the command's live line).
    Raises ``TargetUnreachable`` (with the history) when the target is out of reach.
    """
    cells = list(cell) if isinstance(cell, (list, tuple)) else [cell]
    if len(cells) != len(settings.depths or (None,)) or settings.depths and any(
            not math.isclose(float(c.case.info.depth), h, rel_tol=1e-9)
            for c, h in zip(cells, settings.depths)):
        raise ValueError(f"calibrate needs one layout cell per depth of calibration.depths = "
                         f"{list(settings.depths or ())} (else one), in that order; got "
                         f"{len(cells)} at {[float(c.case.info.depth) for c in cells]} m")
    for c in cells:
        check_settings(settings, c)
    cell = cells[0]
    started = wallclock.perf_counter()
    moved = settings.moved(cell.case.model.wall)
    wall_control = moved == (WALL_CONTROL,)
    settings = replace(settings, optimise=moved)  # what the loop moves (and the report says)
    what = "the wall roughness k_s alone, on the smooth bed" if wall_control else "the rows"
    log(f"control: {what} (calibration.control = {settings.control}: target n = "
        f"{settings.target_n:g}, wall {cell.case.model.wall})")
    # the conditions: every depth (one cell and batch each) with every slope, depth by
    # depth; each depth's batch holds its slopes' B replicas, condition by condition
    conditions = settings.conditions(float(cell.case.info.depth), float(slope))
    groups = [DepthBatch(c, settings, settings.slopes or (float(slope),), slope=slope,
                         guards=guards or Guards(), smooth=wall_control, on_chunk=on_chunk)
              for c in cells]
    warm = WarmStarts(groups, settings, cell.reference, tuple(c.target_n for c in conditions))
    outcome = _optimise(warm, cell, settings, slope, conditions, log=log,
                        on_progress=on_progress, resume=resume)
    result = _result(outcome, warm, settings, wall_control)
    if outcome.reachable is not None:
        result = replace(result, wall_seconds=wallclock.perf_counter() - started)
        low, high = outcome.reachable
        why = (outcome.status.removeprefix("unreachable: ") if outcome.edge else
               "measured at the bounds' corners")
        allowed = (f"the wall roughness k_s in {list(settings.wall_roughness_bounds)} m gives"
                   if wall_control else "the layouts allowed give")
        what = (f"target n = {settings.target_n:g} is" if len(conditions) == 1 else
                "the conditions' targets are")   # several: the range of the one running away
        raise TargetUnreachable(
            f"{what} not reachable within the bounds: {allowed} n from {low:.4g} to "
            f"{high:.4g} ({why})", result)
    # The confirmation: an ensemble of fresh starts from the cell's initial particles
    # (nothing carried over from the iterates; replicas B .. 2B - 1, none of the first
    # iterate's), its fluid set moving at the last iterate's bulk velocity, close to the
    # uniform flow (as study runs start), run until steady.
    last = outcome.history[-1]
    if len(conditions) > 1:   # every condition's fresh starts, each depth's batch in turn
        return confirm_conditions(result, last, groups, conditions, log, started)
    return confirm(result, last, groups[0], cell, log, started)


def _optimise(warm: WarmStarts, cell: LayoutCell, settings: Settings, slope: float,
              conditions: list, *, log, on_progress, resume) -> Outcome:
    """The loop (``loop.optimise``) on ``warm``'s measurements, each call recorded (and,
    with ``resume``, the recorded ones replayed: ``calibration.resume``), the resume data
    handed to ``on_progress`` after every finished iterate; the outcome's history the
    recorded iterates' and the new ones."""
    groups = warm.groups
    if resume and resume.get("capacities") is not None:
        # the batches' list capacities at the last finished iterate: the runs after it
        # allocate the lists the uninterrupted calibration's did (the capacity changes the
        # neighbour sums' float32 round-off)
        if len(resume["capacities"]) != len(groups):
            raise ResumeMismatch(f"{len(resume['capacities'])} depths' list capacities "
                                 f"recorded, the calibration has {len(groups)}")
        for g, capacities in zip(groups, resume["capacities"]):
            g.runner.batch.remember_capacities(capacities)
    recorded = resume["calls"] if resume else []
    replay = Replay(recorded, lambda: warm.restore(resume["warm"]))
    done = resume["iterates"] if resume else 0
    finished = _recorded(resume["history"], done) if resume else []
    if resume:
        log(f"resuming after {done} finished iterates (replaying {len(recorded)} recorded "
            "measurements)")

    def on_iterate(history):
        if on_progress is not None and len(history) > done and not replay.replaying:
            on_progress(history, {"calls": replay.text(), "iterates": len(history),
                                  "warm": warm.saved(),
                                  "capacities": [g.runner.list_capacities for g in groups],
                                  "devices": len(default_devices()),
                                  **({"depths": list(settings.depths)} if len(groups) > 1
                                     else {})})

    adjoint = (adjoint_gradient(warm, cell, settings) if settings.gradient == "adjoint" else
               law_gradient(cell, slope) if settings.gradient == "log_law" else None)
    several = len(conditions) > 1
    initial = {"elevation": float(cell.reference.elevation),
               "spacing": float(cell.reference.spacing),
               WALL_CONTROL: log_roughness(float(cell.case.params.wall_roughness))}
    outcome = optimise(
        replay.wrap("evaluate", warm.evaluate, lambda m: Measured(*m)), settings, initial,
        adjoint=None if adjoint is None else replay.wrap("adjoint", adjoint), log=log,
        evaluate_many=(replay.wrap("evaluate_many", warm.evaluate_many,
                                   lambda answers: [Measured(*m) for m in answers])
                       if _batched(settings) or any(g.size > 1 for g in groups) else None),
        on_iterate=on_iterate,
        **(dict(targets=tuple(c.target_n for c in conditions),
                slopes=tuple(c.slope for c in conditions),
                depths=tuple(c.depth for c in conditions) if settings.depths else None)
           if several else {}))
    if resume:
        outcome = outcome._replace(history=finished + outcome.history[done:])
    return outcome


def _result(outcome: Outcome, warm: WarmStarts, settings: Settings, wall_control: bool
            ) -> Result:
    """The result of the loop's outcome, before its confirmation: the last iterate's
    layout and n (at the edge of uniform flow: the edge's), the last flows."""
    last = outcome.history[-1]
    layout, achieved = RoughnessLayout(last.elevation, last.spacing), last.manning_n
    if outcome.edge:
        # the edge of uniform flow: report the layout at the edge, not the runaway one
        layout = RoughnessLayout(outcome.values["elevation"], outcome.values["spacing"])
        achieved = outcome.reachable[0]
    flows, depths = warm.flow, len(warm.groups)
    return Result(settings, outcome.history, layout, achieved, outcome.converged,
                  outcome.status, reachable=outcome.reachable,
                  flow=None if flows is None or depths > 1 else flows[0],
                  depth_flows=tuple(flows) if flows is not None and depths > 1 else (),
                  control="wall_roughness" if wall_control else "rows",
                  wall_roughness=(roughness_of(outcome.values[WALL_CONTROL]) if outcome.edge
                                  else last.wall_roughness))


def _recorded(history: dict, count: int) -> list[Iterate]:
    """The first ``count`` iterates of a report's history (field -> values), as recorded
    (their wall times are the first run's); ``ResumeMismatch`` when fields are missing."""
    short = [name for name in Iterate._fields if len(history.get(name, ())) < count
             and name not in Iterate._field_defaults]   # older reports lack the cavity's
    if short:
        raise ResumeMismatch(f"the history lacks entries of {short}")
    # the report's flat layout (``Iterate.flat``): each condition's fields as condition_*
    return [Iterate.of_flat({name: values[k] for name, values in history.items()
                             if len(values) >= count}) for k in range(count)]
