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
  agrees with finite differences at this resolution).

The loop stops when |n - n_target| / n_target < tolerance, or after ``max_iterations``;
then an ensemble of B fresh starts from the reference cell's initial state confirms the
final layout: "converged and confirmed" only when the ensemble's mean is within the
tolerance of the target and its 95 % half-width at most the tolerance, its replicas in one
cavity regime (``judge_confirmation``); else "not confirmed". With the wall control and
``confirm_rounds`` > 1, a confirmation more than half the tolerance off is followed by a
Newton step on ln n from it and fresh starts again (``confirmation_step``): the
warm-started iterates settle slower than fresh starts. Every steady n is the mean
of B replicas run as one batch (``calibration.ensemble``; B = 1: one trajectory); an
iterate whose replicas settle in different cavity regimes, or whose n are bimodal, is
"ambiguous": it never converges, and the loop bisects back towards the last single-regime
iterate (and limits later steps towards it to half the way). A target outside what the bounds allow stops with ``TargetUnreachable``
carrying the measured reachable range and the history; so does a target below the lowest n
at which the cell still holds a uniform flow (layouts smoother than that keep speeding up:
the loop bisects towards the edge between the two and reports it, see ``optimise``).

Several conditions (``calibration.slopes``, ``calibration.depths``): one layout for every
depth x bed slope. Each depth has its own layout cell and ``SteadyRunner``
(``DepthBatch``, the cell built from the same config with geometry.depth set to it: other
depths are other particle counts); a depth's slopes x B replicas are the members of one
batch, and a layout's measurement runs each depth's batch in turn, the conditions'
``Measured`` combined over all of them (``combined``), so the loop sees one list of
conditions, depth by depth (``Settings.conditions``). Each condition's target is
``target_n``, or with ``target_ks`` the study's eq. 7 at its depth. The loop is least-squares
Gauss-Newton over every condition's residual (``optimise_conditions``, the section at the
end of this module); the confirmation runs each depth's fresh starts in turn, each
condition at its own V.
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..analysis.channel_run import volume_depth
from ..batch import default_devices
from ..calibration_settings import (MOVABLE, ROUGHNESS_SCALE, WALL_CONTROL, Settings,
                                    log_roughness, roughness_of)
from ..driver import Guards
from ..geometry.cell import LayoutCell, moving_at
from ..geometry.roughness import RoughnessLayout
from ..parameters import check_fields
from ..physics.wall_models.log_law import roughness_elasticity
from .ensemble import EnsembleFlow, regime_verdict, summarise
from .gradient import GradientEstimator
from .resume import Replay, ResumeMismatch, WarmStart
from .measure import DepthBatch
from .records import Measured
from .steady import SteadyFlow


STEP_MIN_N = 1e-3
"""The smallest n the Gauss-Newton step takes ln(n / n_target) and dr/dp = (dn/dp) / n of.
A short window can measure n = 0 (its walls' mean drag not positive, so S_f is clipped
to 0); the step then acts as if n were this, a third of the smoothest particle wall's n,
and the iterate keeps its measured n."""

class Iterate(NamedTuple):
    """One iterate of the history (SI units; gradients in 1/m, NaN when not computed).

    runaway: the layout held no uniform flow (still speeding up below the target after a
    settling spin-up)."""

    iteration: int
    elevation: float
    spacing: float
    manning_n: float
    relative_error: float
    n_error: float
    uniform_n: float
    bulk_velocity: float
    depth: float
    energy_slope: float
    steady: bool
    runaway: bool
    dn_de: float
    dn_ds: float
    gradient_source: str
    wall_seconds: float
    simulated: float
    cavity_regime: str = ""                 # analysis.cavity: confined, flushing, no cavities
    cavity_exchange_rate: float = math.nan  # 1/s
    n_half_width: float = math.nan          # the 95 % interval's half-width / n
    replica_n: tuple = ()                   # each replica's n (the steered one)
    replica_regimes: str = ""               # each replica's cavity regime, comma-separated
    regime_verdict: str = ""                # ensemble.regime_verdict: single or ambiguous: why
    # several conditions (calibration.slopes, depths; ``conditions``): the fields above are
    # the condition furthest from its target; these give each condition's, in the order of
    # ``Settings.conditions`` (depth by depth, each depth's slopes)
    condition_slope: tuple = ()             # bed slope S
    condition_depth: tuple = ()             # flow depth H, m (calibration.depths only)
    condition_target_n: tuple = ()          # its target n
    condition_n: tuple = ()                 # its n (the steered one)
    condition_error: tuple = ()             # (n - target) / target
    condition_half_width: tuple = ()        # its 95 % half-width / n
    condition_bulk_velocity: tuple = ()     # its V, m/s
    condition_verdict: str = ""             # each condition's regime verdict, " | "-separated
    wall_roughness: float = 0.0             # m, the log-law wall's k_s (Settings.control)
    dn_dks: float = math.nan                # 1/m, dn/dk_s when the wall control moves


@dataclass
class Result:
    """What a calibration produced (see ``report.write_report``)."""

    settings: Settings
    history: list[Iterate]
    layout: RoughnessLayout
    achieved_n: float
    converged: bool
    status: str
    confirmation: dict = field(default_factory=dict)
    reachable: tuple[float, float] | None = None
    flow: SteadyFlow | None = None
    wall_seconds: float = 0.0
    conditions: list = field(default_factory=list)   # several conditions: each one's
    # confirmation (``confirmation_summary`` with its slope and target_n); ``confirmation``
    # is then the condition furthest from its target
    depth_flows: tuple = ()         # several depths: each depth's last flow (``flow`` None)
    control: str = "rows"           # what moved: "rows" or "wall_roughness" (Settings.moved)
    wall_roughness: float = 0.0     # m, the log-law wall's k_s of the result

    def layout_dict(self) -> dict:
        """What the bed is: the rows' e and s (m); with the wall control the rows are
        parked below the bed (a smooth bed, e and s None) and the wall's k_s (m) is the
        answer."""
        if self.control == "wall_roughness":
            return dict(rows="parked", elevation=None, spacing=None,
                        wall_roughness=self.wall_roughness)
        return dict(rows="raised", elevation=self.layout.elevation, spacing=self.layout.spacing)

    def as_dict(self) -> dict:
        """The result as plain data (the report's JSON): target, the confirmation
        ensemble's mean n, interval, replicas' n and regimes (also under
        ``confirmation``), the layout, the history."""
        c = self.confirmation
        confirmed = dict(target_n=self.settings.target_n, confirmed_n=c.get("manning_n"),
                         confirmed_interval=[c.get("interval_low"), c.get("interval_high")],
                         confirmed_replicas=[dict(manning_n=n, cavity_regime=r) for n, r in
                                             zip(c.get("replica_n", []),
                                                 c.get("replica_regimes", []))],
                         regime_verdict=c.get("regime_verdict"))
        if self.conditions:
            confirmed["conditions"] = [dict(
                depth=k.get("condition_depth"), slope=k["slope"], target_n=k["target_n"],
                confirmed_n=k["manning_n"],
                confirmed_interval=[k["interval_low"], k["interval_high"]],
                relative_error=k["relative_error"], relative_half_width=k["relative_half_width"],
                confirmed_replicas=[dict(manning_n=n, cavity_regime=r) for n, r in
                                    zip(k["replica_n"], k["replica_regimes"])],
                regime_verdict=k["regime_verdict"], confirmation=k) for k in self.conditions]
        return dict(confirmed, settings=asdict(self.settings),
                    history=[it._asdict() for it in self.history],
                    layout=self.layout_dict(),
                    achieved_n=self.achieved_n, converged=self.converged, status=self.status,
                    confirmation=self.confirmation,
                    reachable=None if self.reachable is None else list(self.reachable),
                    wall_seconds=self.wall_seconds, control=self.control,
                    wall_roughness=self.wall_roughness)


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
    """Raise ValueError (naming the setting, value and what is allowed) for bad settings."""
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
                             f"follows one trajectory at one {what}; use calibration.gradient "
                             f"= \"finite_difference\" with several {what}s")
    if settings.gradient == "adjoint" and settings.replicas > 1:
        raise ValueError(f"calibration.replicas = {settings.replicas}: the adjoint gradient "
                         "follows one trajectory; use calibration.replicas = 1 with "
                         "calibration.gradient = \"adjoint\"")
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


class Outcome(NamedTuple):
    """The optimiser's result: history, last layout, whether it converged and why.

    reachable: (low, high) n when the target is out of reach; edge: True when the low end
    is the edge of uniform flow (``values`` is then the edge's layout), False when both
    ends were measured at the bounds.
    """

    history: list
    values: dict
    converged: bool
    status: str
    reachable: tuple | None
    edge: bool = False


def optimise(evaluate: Callable[[dict, str], Measured], settings: Settings, initial: dict, *,
             adjoint: Callable[[dict, float], dict] | None = None,
             evaluate_many: Callable[[list, str], list] | None = None,
             log: Callable[[str], None] = lambda line: None,
             on_iterate: Callable[[list], None] = lambda history: None,
             targets: tuple | None = None, slopes: tuple | None = None,
             depths: tuple | None = None) -> Outcome:
    """The optimisation loop over layouts ``{"elevation": e, "spacing": s}`` (m).

    ``targets``, ``slopes`` and ``depths`` (several conditions, one target n, bed slope and,
    with a depth list, depth each):
    ``optimise_conditions``, the least-squares Gauss-Newton loop over every
    condition's residual; without them, one condition at ``settings.target_n``:

    ``evaluate(values, purpose)`` measures the steady n of a layout; purpose is "iterate"
    (the new iterate: the caller warm-starts later calls from it), "settle" (the same
    layout again after a long spin-up: an iterate on the bounds whose flow still drifted,
    or one still speeding up below the target), "bisect" (an iterate half way back to the
    last layout that held a uniform flow, after one that did not: the caller warm-starts it
    from its last flow that was not speeding up), "difference" (a finite-difference side)
    or "corner" (a bound corner, for the reachable range); "iterate", "settle" and
    "bisect" calls move the warm start. ``adjoint(values, n)`` returns dn/dp when
    ``settings.gradient`` is "adjoint" (or "log_law": the law's own dn/dk_s). ``evaluate_many(list_of_values, "difference")``, if
    given, measures all the sides of the central differences at once (a batched run) and
    returns their ``Measured`` in order. ``on_iterate(history)`` runs after every finished
    iterate (the report is saved there). See the module docstring for the method.

    Runaway layouts: an iterate whose flow is still speeding up below the target is settled
    once; if it still speeds up, the layout has no uniform flow within reach (a bed too
    smooth to hold the flow; n only falls the longer it runs). The loop then never steps
    onto or past it again: it bisects between it and the last layout above the target that
    was not running away (and limits any later step towards it to half the way), and stops
    with "unreachable: no uniform flow found below n = ..." once the two are closer than half a
    finite-difference step.
    """
    if targets is not None and len(targets) > 1:
        return optimise_conditions(evaluate, settings, initial, targets, slopes,
                                   evaluate_many=evaluate_many, log=log, on_iterate=on_iterate,
                                   depths=depths)
    names = settings.optimise
    lo = {p: settings.bounds(p)[0] for p in MOVABLE}
    span = {p: settings.bounds(p)[1] - settings.bounds(p)[0] for p in MOVABLE}
    target = settings.target_n
    resolution = 0.5 * settings.fd_step   # layouts closer than this (in u) are not told apart
    # optax: Gauss-Newton-scaled gradient descent, per-component clipping, box projection.
    optimiser = optax.chain(optax.inject_hyperparams(optax.sgd)(learning_rate=1.0),
                            optax.clip(settings.max_step))
    values = {p: float(initial.get(p, 0.0)) for p in MOVABLE}
    u = {p: jnp.asarray((values[p] - lo[p]) / span[p]) for p in names}
    opt_state = optimiser.init(u)
    history: list[Iterate] = []
    gradient = None      # dn/dp of the optimised parameters (1/m)
    previous = None      # (values, n) of the previous iterate, for the secant update
    purpose = "iterate"  # of the next evaluation
    anchor = None        # (values, n, u) of the last iterate above the target not running away
    runaway_at = None    # (values, u) of the last layout without a uniform flow
    single_at = None     # (values, u) of the last iterate whose replicas agree on one regime
    ambiguous_at = None  # (values, u) of the last iterate whose replicas do not

    def move_to(new_u):
        nonlocal u
        u = {p: jnp.asarray(new_u[p]) for p in names}
        values.update({p: lo[p] + span[p] * float(u[p]) for p in names})

    def edge(runaway_values) -> Outcome:
        """Stop at the edge of uniform flow: the anchor's n is the lowest reachable."""
        a_values, a_n, _ = anchor
        corner = _opposite_corner(a_values, names, gradient, 1.0, lo, span)
        log(f"  no uniform flow found below n = {a_n:.5g}; measuring the roughest corner "
            f"{_point(corner, names)}")
        other = evaluate(corner, "corner").manning_n
        status = (f"unreachable: no uniform flow found below n = {a_n:.4g}: at "
                  f"{_point(a_values, names)} the flow holds n = {a_n:.4g}, at "
                  f"{_point(runaway_values, names)} it still speeds up after "
                  f"settling (n keeps falling); the layouts between are closer than the "
                  f"bisection's resolution (half a difference step)")
        return Outcome(history, dict(a_values), False, status, (a_n, max(a_n, other)),
                       edge=True)

    for iteration in range(settings.max_iterations):
        t0 = wallclock.perf_counter()
        measured = evaluate(dict(values), purpose)
        settled = purpose == "settle"
        n = measured.manning_n
        error = (n - target) / target
        ambiguous = measured.ambiguous
        converged = abs(error) < settings.tolerance and not ambiguous
        speeding = not converged and measured.accelerating and n < target
        runaway = speeding and (settled or not settings.settle_spin_up > 0)
        action = ("done" if converged else "settle" if speeding and not runaway
                  else "bisect" if runaway and anchor is not None
                  else "retreat" if ambiguous and single_at is not None else "step")
        source = "none"
        if action == "step":
            if settled and gradient is not None:
                source = "kept"   # same layout: the gradient stays
            elif settings.gradient in ("adjoint", "log_law"):
                gradient, source = adjoint(dict(values), n), settings.gradient
            else:
                gradient, source = _difference_gradient(
                    evaluate, settings, names, values, n, previous, gradient, lo, span, log,
                    evaluate_many)
        history.append(Iterate(
            iteration=iteration, elevation=values["elevation"], spacing=values["spacing"],
            manning_n=n, relative_error=error, n_error=measured.n_error,
            uniform_n=measured.uniform_n,
            bulk_velocity=measured.bulk_velocity,
            depth=measured.depth, energy_slope=measured.energy_slope, steady=measured.steady,
            runaway=runaway,
            dn_de=gradient.get("elevation", math.nan) if gradient else math.nan,
            dn_ds=gradient.get("spacing", math.nan) if gradient else math.nan,
            gradient_source=source, wall_seconds=wallclock.perf_counter() - t0,
            simulated=measured.simulated, cavity_regime=measured.cavity_regime,
            cavity_exchange_rate=measured.cavity_exchange_rate,
            n_half_width=measured.half_width, replica_n=tuple(measured.replica_n),
            replica_regimes=measured.replica_regimes, regime_verdict=measured.verdict,
            wall_roughness=roughness_of(values[WALL_CONTROL]),   # the loop moves w = ln(1 + k/K)
            dn_dks=(gradient.get(WALL_CONTROL, math.nan)   # dn/dw dw/dk_s, dw/dk = 1/(K + k)
                    / (ROUGHNESS_SCALE + roughness_of(values[WALL_CONTROL]))
                    if gradient else math.nan)))
        log(_iterate_line(history[-1], target, wall=tuple(names) == (WALL_CONTROL,)))
        on_iterate(history)
        if action == "retreat":
            # The replicas of this layout settle in different regimes (or two modes of n):
            # the loop keeps to single-regime layouts, bisecting back towards the last one.
            ambiguous_at = (dict(values), {p: float(u[p]) for p in names})
            if _distance(single_at[1], ambiguous_at[1]) < resolution:
                return Outcome(history, dict(single_at[0]), False, (
                    f"stopped: the layouts between {_point(single_at[0], names)} (one regime) "
                    f"and {_point(values, names)} ({measured.verdict}) are closer than the bisection's resolution; the "
                    "target lies where the replicas do not settle in one regime"), None)
            log(f"  {measured.verdict}: going half way back to the last single-regime layout")
            move_to({p: 0.5 * (single_at[1][p] + ambiguous_at[1][p]) for p in names})
            purpose = "bisect"
            continue
        if not ambiguous:
            single_at = (dict(values), {p: float(u[p]) for p in names})
        if converged:
            return Outcome(history, values, True, f"converged: |n - target| / target = "
                           f"{abs(error):.2%} < {settings.tolerance:.0%}", None)
        purpose = "iterate"
        if action == "settle":
            log(f"  still speeding up below the target: settling this layout "
                f"({settings.settle_spin_up:g} s) to see whether it holds a uniform flow")
            purpose = "settle"
            continue
        if runaway:
            runaway_at = (dict(values), {p: float(u[p]) for p in names})
            log(f"  no uniform flow at this layout (V = {measured.bulk_velocity:.3f} m/s and "
                "rising after settling)")
        if action == "bisect":
            if _distance(anchor[2], runaway_at[1]) < resolution:
                return edge(runaway_at[0])
            move_to({p: 0.5 * (anchor[2][p] + runaway_at[1][p]) for p in names})
            log("  bisecting towards the last layout with a uniform flow")
            purpose = "bisect"
            continue
        if not speeding and n > target:
            anchor = (dict(values), n, {p: float(u[p]) for p in names})
        previous = (dict(values), n)
        # Gauss-Newton through optax: loss 1/2 r^2, r = ln(n / target), u in [0, 1].
        n_step = max(n, STEP_MIN_N)
        r = math.log(n_step / target)
        dr_du = {p: gradient[p] * span[p] / n_step for p in names}
        norm2 = sum(v * v for v in dr_du.values())
        if not norm2 > 0 or not math.isfinite(norm2):
            return Outcome(history, values, False, "stopped: the gradient of n vanished", None)
        opt_state[0].hyperparams["learning_rate"] = jnp.asarray(1.0 / norm2)
        grads = {p: jnp.asarray(r * dr_du[p]) for p in names}
        updates, opt_state = optimiser.update(grads, opt_state, u)
        new_u = optax.projections.projection_box(
            optax.apply_updates(u, updates), {p: 0.0 for p in names}, {p: 1.0 for p in names})
        if max(abs(float(new_u[p] - u[p])) for p in names) < 1e-4:
            if not measured.steady and not settled and settings.settle_spin_up > 0:
                # On a bound while the flow still drifts (a smooth bed accelerates for tens
                # of seconds): its n is not final. Settle it before judging the target.
                log(f"  on the bounds while the flow still drifts: settling this layout "
                    f"({settings.settle_spin_up:g} s) before judging the target")
                purpose = "settle"
                continue
            # Stuck on the bounds with the target beyond them: measure the other extreme.
            corner = _opposite_corner(values, names, gradient, r, lo, span)
            log(f"  the target lies beyond the bounds; measuring the opposite corner "
                f"{_point(corner, names)}")
            other = evaluate(corner, "corner").manning_n
            reachable = (min(n, other), max(n, other))
            return Outcome(history, values, False, "unreachable", reachable)
        if runaway_at is not None and not runaway and _reaches(u, new_u, runaway_at[1]):
            # The step would go more than half way to a layout without uniform flow (or past
            # it): bisect instead (safeguarded Newton).
            if anchor is not None and _distance(u, runaway_at[1]) < resolution:
                return edge(runaway_at[0])
            new_u = {p: 0.5 * (float(u[p]) + runaway_at[1][p]) for p in names}
            log("  the step would reach a layout without uniform flow: going half way")
        if ambiguous_at is not None and not ambiguous and _reaches(u, new_u, ambiguous_at[1]):
            new_u = {p: 0.5 * (float(u[p]) + ambiguous_at[1][p]) for p in names}
            log("  the step would reach a layout of two regimes: going half way")
        move_to(new_u)
    last = history[-1]
    return Outcome(history, values, False, f"not converged after {settings.max_iterations} "
                   f"iterations: n = {last.manning_n:.5g} ({last.relative_error:+.2%})", None)


def _point(values: dict, names) -> str:
    """A point of the loop in words: the wall's k_s (mm) when the wall control moves alone
    (``names``), else the rows' e and s (mm)."""
    if tuple(names) == (WALL_CONTROL,):
        return f"k_s = {roughness_of(values[WALL_CONTROL]) * 1e3:.4g} mm"
    return f"e = {values['elevation'] * 1e3:.3g} mm, s = {values['spacing'] * 1e3:.4g} mm"


def _distance(a: dict, b: dict) -> float:
    """Largest parameter difference between two scaled layouts (fractions of the bounds)."""
    return max(abs(float(a[p]) - float(b[p])) for p in a)


def _reaches(u: dict, new_u: dict, point: dict) -> bool:
    """Whether the step u -> new_u goes more than half way to ``point`` in its direction."""
    d = {p: float(point[p]) - float(u[p]) for p in point}
    size2 = sum(v * v for v in d.values())
    if size2 == 0:
        return True
    along = sum((float(new_u[p]) - float(u[p])) * d[p] for p in d) / size2
    return along > 0.5


def calibrate(cell: LayoutCell | Sequence[LayoutCell], settings: Settings, *, slope: float,
              log: Callable[[str], None] = lambda line: None, guards: Guards | None = None,
              on_progress: Callable[[list, dict], None] | None = None,
              resume: dict | None = None) -> Result:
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

    base_params = cell.case.params
    replicas = settings.replicas
    # the conditions: every depth (one cell and batch each) with every slope, depth by
    # depth; each depth's batch holds its slopes' B replicas, condition by condition
    conditions = settings.conditions(float(cell.case.info.depth), float(slope))
    several = len(conditions) > 1
    slopes = tuple(c.slope for c in conditions)
    targets = tuple(c.target_n for c in conditions)
    depths = tuple(c.depth for c in conditions) if settings.depths else None
    groups = [DepthBatch(c, settings, settings.slopes or (float(slope),), slope=slope,
                         guards=guards or Guards(), smooth=wall_control) for c in cells]

    # the warm start (the last iterate's flows, one per depth, and layout) and the last
    # iterate's flows that were not speeding up (a bisection away from a runaway layout
    # starts from them)
    current = {"flow": None, "layout": cell.reference, "calm": None}

    def measured(flows) -> Measured:
        """One ``Measured`` of every depth's flow: one condition's, or the conditions'
        ``combined`` over all the depths."""
        each = [m for g, f in zip(groups, flows) for m in g.conditions(f)]
        return each[0] if not several else combined(each, targets)

    def evaluate(values: dict, purpose: str) -> Measured:
        start = current["calm"] if purpose == "bisect" and current["calm"] else current
        flows = start["flow"]
        if flows is None:
            new = [g.measure(values, g.fresh(g.cell.case.state, 0), g.cell.reference, None,
                             settings.initial_spin_up) for g in groups]
        else:
            spin_up = settings.settle_spin_up if purpose == "settle" else settings.spin_up
            new = [g.measure(values, f.state, start["layout"], f.nbrs, spin_up)
                   for g, f in zip(groups, flows)]
        flows, layout = [f for f, _ in new], new[0][1]
        result = measured(flows)
        if purpose in ("iterate", "settle", "bisect"):
            current.update(flow=flows, layout=layout)
            if not result.accelerating and not result.ambiguous:
                current["calm"] = dict(flow=flows, layout=layout)
        return result

    def evaluate_many(sides: list, purpose: str) -> list:
        """The finite differences' sides as one vmapped batch per depth (B replicas each,
        each side's members at its own k_s), each warm-started from the current flows (one
        by one where a side's rows would move by more than ``max_jump``)."""
        flows, layout_from = current["flow"], current["layout"]
        e_from = float(layout_from.elevation)
        if flows is None or any(abs(v["elevation"] - e_from) > groups[0].max_jump
                                for v in sides):
            return [evaluate(v, purpose) for v in sides]
        each = [g.sides(f, layout_from, sides) for g, f in zip(groups, flows)]
        return [measured([per_depth[k] for per_depth in each]) for k in range(len(sides))]

    adjoint = None
    if settings.gradient == "adjoint":
        estimator = GradientEstimator(groups[0].runner.sim, cell,
                                      window_steps=settings.window_steps,
                                      checkpoint_steps=settings.checkpoint_steps,
                                      closure=settings.adjoint_closure)

        def adjoint(values: dict, n: float) -> dict:
            flow, layout = current["flow"][0], current["layout"]
            g = estimator(flow.samples, layout, cell.params(layout, base_params), n)
            return {"elevation": g.dn_de, "spacing": g.dn_ds}

    if settings.gradient == "log_law":
        # dn/dw from the law's own uniform flow (w = ln(1 + k_s / K), dk_s/dw = k_s + K), at
        # the measured n: a Newton step on ln n with the law's elasticity
        law_depth = volume_depth(np.asarray(cell.case.state.mass), float(cell.reference_length),
                                 float(cell.case.info.breadth) or None,
                                 float(base_params.rest_density))
        nu = float(base_params.kinematic_viscosity)

        def adjoint(values: dict, n: float) -> dict:   # noqa: F811 (the law's, not reverse mode)
            k_s = roughness_of(values[WALL_CONTROL])
            elasticity = float(roughness_elasticity(k_s, law_depth, slope, nu))
            return {WALL_CONTROL: n * elasticity * (k_s + ROUGHNESS_SCALE)}

    def restore_warm_start():
        """The saved warm starts of the last finished iterate, once the replay reaches it
        (several depths: each depth's under its own ``depth_<k>``)."""
        per_depth = ([resume["warm"][f"depth_{k}"] for k in range(len(groups))]
                     if len(groups) > 1 else [resume["warm"]])
        for name in ("current", "calm"):
            if name not in per_depth[0]:
                continue
            elevation, spacing = per_depth[0][name][:2]
            warm = dict(flow=[WarmStart(*w[name][2:]) for w in per_depth],
                        layout=groups[0].layout({"elevation": elevation, "spacing": spacing}))
            if name == "current":
                current.update(warm)
            else:
                current[name] = warm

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
    replay = Replay(recorded, restore_warm_start)
    done = resume["iterates"] if resume else 0
    finished = _recorded(resume["history"], done) if resume else []
    if resume:
        log(f"resuming after {done} finished iterates (replaying {len(recorded)} recorded "
            "measurements)")

    def warm_starts() -> dict:
        starts = [{name: (float(w["layout"].elevation), float(w["layout"].spacing),
                          w["flow"][k].state, w["flow"][k].nbrs)
                   for name, w in (("current", current), ("calm", current["calm"]))
                   if w is not None and w["flow"] is not None} for k in range(len(groups))]
        return starts[0] if len(groups) == 1 else {f"depth_{k}": w for k, w in enumerate(starts)}

    def on_iterate(history):
        if on_progress is not None and len(history) > done and not replay.replaying:
            on_progress(history, {"calls": replay.text(), "iterates": len(history),
                                  "warm": warm_starts(),
                                  "capacities": [g.runner.list_capacities for g in groups],
                                  "devices": len(default_devices()),
                                  **({"depths": list(settings.depths)} if len(groups) > 1
                                     else {})})

    def measured_list(answers):
        return [Measured(*m) for m in answers]

    initial = {"elevation": float(cell.reference.elevation),
               "spacing": float(cell.reference.spacing),
               WALL_CONTROL: log_roughness(float(base_params.wall_roughness))}
    outcome = optimise(
        replay.wrap("evaluate", evaluate, lambda m: Measured(*m)), settings, initial,
        adjoint=None if adjoint is None else replay.wrap("adjoint", adjoint), log=log,
        evaluate_many=(replay.wrap("evaluate_many", evaluate_many, measured_list)
                       if _batched(settings) or any(g.size > 1 for g in groups) else None),
        on_iterate=on_iterate,
        **(dict(targets=targets, slopes=slopes, depths=depths) if several else {}))
    if resume:
        outcome = outcome._replace(history=finished + outcome.history[done:])
    last = outcome.history[-1]
    layout, achieved = RoughnessLayout(last.elevation, last.spacing), last.manning_n
    if outcome.edge:
        # the edge of uniform flow: report the layout at the edge, not the runaway one
        layout = RoughnessLayout(outcome.values["elevation"], outcome.values["spacing"])
        achieved = outcome.reachable[0]
    flows = current["flow"]
    result = Result(settings, outcome.history, layout, achieved, outcome.converged,
                    outcome.status, reachable=outcome.reachable,
                    flow=None if flows is None or len(groups) > 1 else flows[0],
                    depth_flows=tuple(flows) if flows is not None and len(groups) > 1 else (),
                    control="wall_roughness" if wall_control else "rows",
                    wall_roughness=(roughness_of(outcome.values[WALL_CONTROL]) if outcome.edge
                                    else last.wall_roughness))
    if outcome.reachable is not None:
        result.wall_seconds = wallclock.perf_counter() - started
        low, high = outcome.reachable
        why = (outcome.status.removeprefix("unreachable: ") if outcome.edge else
               "measured at the bounds' corners")
        allowed = (f"the wall roughness k_s in {list(settings.wall_roughness_bounds)} m gives"
                   if wall_control else "the layouts allowed give")
        raise TargetUnreachable(
            f"target n = {settings.target_n:g} is not reachable within the bounds: {allowed} "
            f"n from {low:.4g} to {high:.4g} ({why})", result)
    # The confirmation: an ensemble of fresh starts from the cell's initial particles
    # (nothing carried over from the iterates; replicas B .. 2B - 1, none of the first
    # iterate's), its fluid set moving at the last iterate's bulk velocity, close to the
    # uniform flow (as study runs start), run until steady.
    if several:   # every condition's fresh starts, each depth's batch in turn, each at its V
        return judge_confirmation(_confirm_conditions(result, last, groups, conditions, log,
                                                      started))
    group = groups[0]
    w, velocity, rounds = log_roughness(last.wall_roughness), last.bulk_velocity, []
    while True:
        log(f"confirming with {replicas} independent forward run{'s' * (replicas > 1)} from "
            f"the initial state at V0 = {velocity:.3f} m/s ...")
        confirm, _ = group.measure({"elevation": last.elevation, "spacing": last.spacing,
                                    WALL_CONTROL: w},
                                   group.fresh(moving_at(cell.case.state, velocity),
                                               replicas * (1 + len(rounds))),
                                   cell.reference, None, settings.confirm_spin_up)
        c = confirmation_summary(confirm, settings.target_n)
        log(f"confirmation: n = {c['manning_n']:.5g} ± {c['half_width']:.2g} (95 %, {replicas} "
            f"replica{'s' * (replicas > 1)}; {c['relative_error']:+.2%} from the target), "
            f"n_f = {c['friction_n']:.5g}, V = {c['bulk_velocity']:.4g} m/s, "
            f"steady = {c['steady']}, cavities {c.get('cavity_regime', '?')} "
            f"({c['regime_verdict']}), profile {c.get('profile_shape') or 'without a verdict'}")
        moved = (confirmation_step(w, c, outcome.history, settings)
                 if wall_control and result.converged
                 and len(rounds) + 1 < settings.confirm_rounds else None)
        if moved is None:
            break
        rounds.append(dict(wall_roughness=roughness_of(w), manning_n=c["manning_n"],
                           half_width=c["half_width"], relative_error=c["relative_error"],
                           bulk_velocity=c["bulk_velocity"]))
        log(f"the confirmation is {c['relative_error']:+.2%} from the target: k_s "
            f"{roughness_of(w) * 1e3:.4g} -> {roughness_of(moved) * 1e3:.4g} mm (a Newton step "
            "on ln n from it), confirmed afresh")
        w, velocity = moved, c["bulk_velocity"]
    if rounds:
        c["rounds"] = rounds
        result.wall_roughness = roughness_of(w)
    result.confirmation = c
    result.wall_seconds = wallclock.perf_counter() - started
    return judge_confirmation(result)


def confirmation_step(w: float, c: dict, history: list[Iterate], settings: Settings
                      ) -> float | None:
    """The wall control's next value of w = ln(1 + k_s / K) after the confirmation ``c``
    (``confirmation_summary``) at ``w``: a Newton step on ln n from the confirmed n,
    Delta w = ln(n* / n_c) / (d ln n / d w), with the latest dn/dk_s of the iterates
    ``history`` (d ln n / d w = dn/dk_s (k_s + K) / n, at that iterate), kept within the
    bounds. None when the confirmation needs no step (within half the tolerance) or cannot
    take one: its replicas in two regimes, its interval wider than the tolerance, or no
    usable gradient."""
    tolerance, target = settings.tolerance, settings.target_n
    if (abs(c["relative_error"]) <= tolerance / 2 or not c["relative_half_width"] <= tolerance
            or str(c.get("regime_verdict", "single")).startswith("ambiguous")):
        return None
    known = [it for it in history if math.isfinite(it.dn_dks)]
    if not known:
        return None
    it = known[-1]
    dlnn_dw = it.dn_dks * (it.wall_roughness + ROUGHNESS_SCALE) / it.manning_n
    if not (math.isfinite(dlnn_dw) and dlnn_dw > 0):
        return None
    low, high = settings.bounds(WALL_CONTROL)
    moved = min(max(w + math.log(target / c["manning_n"]) / dlnn_dw, low), high)
    return None if moved == w else moved


def _confirm_conditions(result: Result, last: Iterate, groups: list, conditions: list,
                        log, started) -> Result:
    """The confirmation of several conditions: each condition's B fresh starts (moving at
    its last iterate's V) at the last layout, each depth's conditions one batch
    (``DepthBatch``), the depths in turn; ``result.conditions`` gets each one's
    ``confirmation_summary`` (with condition_depth, slope and target_n),
    ``result.confirmation``
    the one furthest from its target."""
    velocities = list(last.condition_bulk_velocity)
    replicas = result.settings.replicas
    log(f"confirming {len(conditions)} conditions with {replicas} independent forward "
        f"run{'s' * (replicas > 1)} each from the initial state at V0 = "
        f"{', '.join(f'{v:.3f}' for v in velocities)} m/s ...")
    settings = result.settings
    values = {"elevation": last.elevation, "spacing": last.spacing,
              WALL_CONTROL: log_roughness(last.wall_roughness)}
    flows, first = [], 0
    for g in groups:
        start = g.confirmation_start(velocities[first:first + len(g.slopes)])
        first += len(g.slopes)
        confirm, _ = g.measure(values, start, g.cell.reference, None, settings.confirm_spin_up)
        flows += g.split(confirm)
    # condition_depth: the cell's depth geometry.depth (m); the summary's depth is the flow's
    result.conditions = [dict(confirmation_summary(f, c.target_n), condition_depth=c.depth,
                              slope=c.slope, target_n=c.target_n)
                         for f, c in zip(flows, conditions)]
    result.confirmation = max(result.conditions, key=lambda k: abs(k["relative_error"]))
    result.wall_seconds = wallclock.perf_counter() - started
    for c in result.conditions:
        log(f"confirmation at {_label_of(c, settings)}: n = {c['manning_n']:.5g} ± "
            f"{c['half_width']:.2g} (95 %, {c['replicas']} replica{'s' * (c['replicas'] > 1)};"
            f" {c['relative_error']:+.2%} from the target {c['target_n']:g}), V = "
            f"{c['bulk_velocity']:.4g} m/s, steady = {c['steady']}, cavities "
            f"{c.get('cavity_regime', '?')} ({c['regime_verdict']})")
    return result


def _label_of(c: dict, settings: Settings) -> str:
    """``condition_label`` of a condition's confirmation (its depth named with a depth list)."""
    return condition_label(c["slope"], c.get("condition_depth") if settings.depths else None)


def confirmation_summary(flow, target: float) -> dict:
    """The confirmation's numbers: one trajectory's ``SteadyFlow.summary`` (replica 0's
    for an ensemble), with the ensemble's bed-slope n (``manning_n``: the mean), its
    standard error, 95 % half-width and interval, the mean n_f, V, H, S_f, each replica's
    n and regime, the regime verdict, and the mean's relative error from ``target``."""
    flows = flow.flows if isinstance(flow, EnsembleFlow) else (flow,)
    values = [f.manning_n for f in flows]
    stats = summarise(values, [f.manning_error for f in flows])
    regimes = [f.cavity.regime if f.cavity is not None else "" for f in flows]
    out = dict(flows[0].summary())
    for name in ("friction_n", "bulk_velocity", "depth", "energy_slope", "dilation",
                 "velocity_drift", "energy_drift"):
        out[name] = float(np.mean([getattr(f, name) for f in flows]))
    out.update(manning_n=stats.mean, standard_error=stats.standard_error,
               half_width=stats.half_width, relative_half_width=stats.relative_half_width,
               interval_low=stats.interval[0], interval_high=stats.interval[1],
               interval_source=stats.source, replicas=len(flows),
               steady=all(f.steady for f in flows), replica_n=list(values),
               replica_friction_n=[f.friction_n for f in flows], replica_regimes=regimes,
               regime_verdict=regime_verdict(regimes, values, [f.manning_error for f in flows]),
               relative_error=(stats.mean - target) / target)
    return out


def _recorded(history: dict, count: int) -> list[Iterate]:
    """The first ``count`` iterates of a report's history (field -> values), as recorded
    (their wall times are the first run's); ``ResumeMismatch`` when fields are missing."""
    short = [name for name in Iterate._fields if len(history.get(name, ())) < count
             and name not in Iterate._field_defaults]   # older reports lack the cavity's
    if short:
        raise ResumeMismatch(f"the history lacks entries of {short}")
    return [Iterate(**{name: history[name][k] for name in Iterate._fields
                       if len(history.get(name, ())) >= count}) for k in range(count)]


def confirmation_problems(c: dict, tolerance: float) -> list[str]:
    """Why a confirmation (``confirmation_summary``) does not confirm: the ensemble mean
    more than ``tolerance`` (relative) from the target, the 95 % half-width above
    ``tolerance`` (or unknown), the replicas in two regimes; [] when it confirms."""
    problems = []
    if not abs(c["relative_error"]) <= tolerance:
        problems.append(f"the mean is {c['relative_error']:+.1%} from the target (more than "
                        f"the tolerance {tolerance:.0%})")
    half = c.get("relative_half_width", math.nan)
    if not half <= tolerance:
        problems.append(f"the 95 % interval's half-width is {half:.1%} of n (more than the "
                        f"tolerance {tolerance:.0%})")
    if str(c.get("regime_verdict", "single")).startswith("ambiguous"):
        problems.append(f"the replicas are {c['regime_verdict']}")
    return problems


def judge_confirmation(result: Result) -> Result:
    """A converged ``result`` is "converged and confirmed" only when its confirmation
    ensemble's mean is within the tolerance of the target, its 95 % half-width at most the
    tolerance and its replicas in one regime (``confirmation_problems``); otherwise
    "not confirmed", with what the confirmation found (the iterates agreed with the target,
    the fresh starts do not, or not surely enough)."""
    c, tolerance = result.confirmation, result.settings.tolerance
    if not (result.converged and c):
        return result
    if result.conditions:
        return _judge_conditions(result)
    found = (f"n = {c['manning_n']:.5g} ± {c['half_width']:.2g} (95 %, {c['replicas']} fresh "
             f"start{'s' * (c['replicas'] > 1)}; {c['relative_error']:+.2%} from the target "
             f"{result.settings.target_n:g})")
    problems = confirmation_problems(c, tolerance)
    if problems:
        result.converged = False
        result.status = (f"not confirmed: the iterates converged but the confirmation gives "
                         f"{found}: {'; '.join(problems)}"
                         f"{'' if c.get('steady', True) else '; still drifting'}")
    else:
        result.status = f"converged and confirmed: {found}; iterates {result.status}"
    if c.get("rounds"):   # the confirmations before the last one, each followed by a step
        before = ", ".join(f"k_s = {r['wall_roughness'] * 1e3:.4g} mm: n = {r['manning_n']:.5g} "
                           f"({r['relative_error']:+.2%})" for r in c["rounds"])
        result.status += (f"; at k_s = {result.wall_roughness * 1e3:.4g} mm after "
                          f"{len(c['rounds'])} earlier confirmation"
                          f"{'s' * (len(c['rounds']) > 1)} ({before})")
    return result


def _difference_text(name: str, sides: tuple, n: tuple, slope: float) -> str:
    """A central difference for the log: the two sides' n and the slope, the rows' e or s
    in m (dn/de per m), the wall control as k_s in mm with dn/dw (w = ln(1 + k_s / K), no
    unit)."""
    if name == WALL_CONTROL:
        return (f"n(k_s = {roughness_of(sides[0]) * 1e3:.4g} mm) = {n[0]:.5g}, n(k_s = "
                f"{roughness_of(sides[1]) * 1e3:.4g} mm) = {n[1]:.5g} -> dn/dw = {slope:.4g} "
                f"(w = ln(1 + k_s / {ROUGHNESS_SCALE:g} m))")
    return (f"n({sides[0]:.4g}) = {n[0]:.5g}, n({sides[1]:.4g}) = {n[1]:.5g} -> "
            f"dn/d{name[0]} = {slope:.4g} per m")


def _judge_conditions(result: Result) -> Result:
    """``judge_confirmation`` of several conditions: "converged and confirmed" only when
    every condition's confirmation confirms; else "not confirmed", with each condition's
    finding and what is wrong with those that do not."""
    tolerance = result.settings.tolerance
    found = "; ".join(
        f"{_label_of(k, result.settings)}: n = {k['manning_n']:.5g} ± {k['half_width']:.2g} "
        f"({k['relative_error']:+.2%} from {k['target_n']:g})" for k in result.conditions)
    count = result.conditions[0]["replicas"]
    starts = f"95 %, {count} fresh start{'s' * (count > 1)} each"
    problems = [(k, confirmation_problems(k, tolerance)) for k in result.conditions]
    failed = [f"{_label_of(k, result.settings)}: {', '.join(p)}"
              f"{'' if k.get('steady', True) else ', still drifting'}" for k, p in problems if p]
    if failed:
        result.converged = False
        result.status = (f"not confirmed: the iterates converged but the confirmation gives "
                         f"{found} ({starts}): {'; '.join(failed)}")
    else:
        result.status = f"converged and confirmed: {found} ({starts}); iterates {result.status}"
    return result


def _difference_gradient(evaluate, settings, names, values, n, previous, gradient, lo, span,
                         log, evaluate_many=None):
    """dn/dp: Broyden's secant update of the last gradient, or central differences."""
    if gradient is not None and previous is not None:
        step = {p: values[p] - previous[0][p] for p in names}
        size2 = sum(v * v for v in step.values())
        if size2 > 0:
            mismatch = (n - previous[1]) - sum(gradient[p] * step[p] for p in names)
            updated = {p: gradient[p] + mismatch * step[p] / size2 for p in names}
            if all(np.sign(updated[p]) == np.sign(gradient[p]) for p in names):
                return updated, "secant"
    steps = {}
    for p in names:
        delta = settings.fd_step * span[p]
        steps[p] = (max(values[p] - delta, lo[p]), min(values[p] + delta, lo[p] + span[p]))
    sides = [dict(values, **{p: v}) for p in names for v in steps[p]]
    if evaluate_many is not None:
        measured = evaluate_many(sides, "difference")
    else:
        measured = [evaluate(side, "difference") for side in sides]
    g = {}
    for k, p in enumerate(names):
        (lo_value, hi_value), (m_lo, m_hi) = steps[p], measured[2 * k: 2 * k + 2]
        n_lo, n_hi = m_lo.manning_n, m_hi.manning_n
        note = ""
        # a side whose flow still speeds up has no uniform-flow n yet: one-sided instead
        if m_lo.accelerating != m_hi.accelerating:
            side = steps[p][0] if m_lo.accelerating else steps[p][1]
            where = (f"k_s = {roughness_of(side) * 1e3:.4g} mm" if p == WALL_CONTROL
                     else f"{side:.4g}")
            note = f" (n({where}) speeds up: one-sided)"
            if m_lo.accelerating:
                lo_value, n_lo = values[p], n
            else:
                hi_value, n_hi = values[p], n
        g[p] = (n_hi - n_lo) / (hi_value - lo_value)
        log(f"  finite difference in {p}: "
            f"{_difference_text(p, steps[p], (m_lo.manning_n, m_hi.manning_n), g[p])}{note}")
    return g, "finite_difference"


def _opposite_corner(values, names, gradient, r, lo, span) -> dict:
    """The bound corner at the other end of the reachable range: each optimised parameter
    moved to the bound that changes n against the current residual's sign (by the
    gradient's sign)."""
    corner = dict(values)
    for p in names:
        towards_higher_n = lo[p] + span[p] if gradient[p] > 0 else lo[p]
        towards_lower_n = lo[p] if gradient[p] > 0 else lo[p] + span[p]
        corner[p] = towards_higher_n if r > 0 else towards_lower_n
    return corner


def _iterate_line(it: Iterate, target: float, wall: bool = False) -> str:
    """The progress line of one iterate: where it stands (k_s alone when ``wall``, the wall
    roughness being the control and the rows parked; else e and s, and k_s if not 0), its n,
    V and gradient."""
    moved = (("k_s", it.dn_dks),) if wall else (("e", it.dn_de), ("s", it.dn_ds),
                                                ("k_s", it.dn_dks))
    parts = [f"dn/d{p} = {v:.3g}/m" for p, v in moved if not math.isnan(v)]
    grad = f"  {'  '.join(parts)} ({it.gradient_source})" if parts else ""
    count = len(it.replica_n)
    ensemble = (f"± {it.n_half_width:.1%} (95 %, {count} replicas: "
                f"{' '.join(f'{v:.4f}' for v in it.replica_n)}; {_regimes(it)})"
                if count > 1 else f"± {it.n_error:.1%}")
    if wall:
        at = f"k_s = {it.wall_roughness * 1e3:7.4g} mm"
    else:
        at = (f"e = {it.elevation * 1e3:7.3f} mm  s = {it.spacing * 1e3:7.3f} mm" +
              (f"  k_s = {it.wall_roughness * 1e3:.4g} mm" if it.wall_roughness
               or not math.isnan(it.dn_dks) else ""))
    return (f"iter {it.iteration:2d}  {at}  n = {it.manning_n:.5f} {ensemble} (target "
            f"{target:.5f}, {it.relative_error:+.2%})  "
            f"V = {it.bulk_velocity:.3f} m/s{_flow_word(it)}{grad}  "
            f"[{it.wall_seconds:.0f} s]")


def _regimes(it: Iterate) -> str:
    """The replicas' regimes in an iterate line: "all confined", or the verdict."""
    found = sorted(set(it.replica_regimes.split(","))) if it.replica_regimes else []
    if it.regime_verdict == "single":
        return f"all {found[0]}" if found else "one regime"
    return it.regime_verdict or "no regime"


def _flow_word(it: Iterate) -> str:
    return " (runaway)" if it.runaway else "" if it.steady else " (drifting)"


# Several flow conditions at once: one roughness layout calibrated for every depth x slope.
#
# A condition is a depth H_c and bed slope S_c with its target n*_c (``calibration.depths``,
# ``calibration.slopes``, ``Settings.conditions``; the targets are all ``target_n``, or eq. 7
# of the reference study at each condition's depth with ``calibration.target_ks``). Every
# layout is measured at all the conditions: each depth's in one batch (its slopes x replicas
# members, ``SteadyRunner.measure_batch`` with per-member slopes), the depths' batches in
# turn (``DepthBatch``); the optimiser's ``evaluate`` answers one ``Measured`` whose
# ``conditions`` hold each condition's own (``conditions_of``).
#
# The objective is the least-squares misfit (1/2) sum_c r_c^2 with r_c = ln(n_c / n*_c), in
# parameters u scaled to [0, 1] by their bounds. Each iterate takes the Gauss-Newton step
# u <- u - J^+ r, J_cp = dr_c/du_p = (dn_c/dp) span_p / n_c, J^+ the pseudo-inverse
# ((J^T J)^-1 J^T where J has full column rank; the minimum-norm step otherwise). It goes
# through the same optax chain as one condition's (``optax.sgd`` with its learning rate
# injected, ``optax.clip``, ``optax.projections.projection_box``): ``gauss_newton_step``
# gives the rate and the direction, for one residual exactly the single-condition step
# (rate 1 / |J|^2 on r J^T), for several rate 1 on J^+ r.
#
# Converged: every condition within the tolerance (and no condition's replicas ambiguous).
# When one layout cannot meet every condition the loop stops with each condition's miss:
# when the Gauss-Newton step to the best layout the linear model sees within the bounds is
# shorter than the resolution (half a finite-difference step) and the model still leaves a
# condition off by more than the tolerance (the misfit's minimum, or the bounds, reached).

def conditions_of(measured) -> list[Measured]:
    """The per-condition ``Measured`` of an ``evaluate`` answer (itself when it has none);
    entries read back from JSON (lists) become ``Measured`` again."""
    if not measured.conditions:
        return [measured]
    return [c if isinstance(c, Measured) else Measured(*c) for c in measured.conditions]


def combined(conditions: list[Measured], targets) -> Measured:
    """One ``Measured`` for several conditions: the fields of the condition furthest from
    its target (relative), steady only when all are, ambiguous when any is, and every
    condition's own in ``conditions``."""
    worst = int(np.argmax([abs(c.manning_n - t) / t for c, t in zip(conditions, targets)]))
    verdicts = [c.verdict for c in conditions]
    ambiguous = next((v for v in verdicts if v.startswith("ambiguous")), None)
    return conditions[worst]._replace(
        steady=all(c.steady for c in conditions),
        simulated=max(c.simulated for c in conditions),
        verdict=ambiguous or conditions[worst].verdict, conditions=tuple(conditions))


def gauss_newton_step(jacobian, residuals) -> tuple[float, np.ndarray]:
    """(learning rate, direction) whose optax sgd update -rate x direction is the
    Gauss-Newton step of the residuals r (C,) with Jacobian J (C, P) = dr/du: for one
    residual rate 1 / |J|^2 on r J^T (the minimum-norm step), for several rate 1 on
    J^+ r (the least-squares step (J^T J)^-1 J^T r where J has full column rank)."""
    J = np.atleast_2d(np.asarray(jacobian, float))
    r = np.atleast_1d(np.asarray(residuals, float))
    if len(r) == 1:
        return 1.0 / float(J[0] @ J[0]), r[0] * J[0]
    return 1.0, np.linalg.lstsq(J, r, rcond=None)[0]


def condition_label(slope: float, depth: float | None = None) -> str:
    """A condition in a line: "S = 0.01", or with a depth list "H = 0.08 m, S = 0.01"."""
    return f"S = {slope:g}" if depth is None else f"H = {depth:g} m, S = {slope:g}"


def condition_labels(slopes, depths=None) -> list[str]:
    """``condition_label`` of each condition (``depths`` None or empty: slopes alone)."""
    return [condition_label(s, h) for s, h in zip(slopes, depths or [None] * len(slopes))]


def misses(labels, n, targets) -> str:
    """Each condition's n and its relative miss, for status lines (``labels``:
    ``condition_labels``)."""
    return "; ".join(f"{label}: n = {v:.5g} ({(v - t) / t:+.2%} from {t:.5g})"
                     for label, v, t in zip(labels, n, targets))


def _named(labels, flags) -> str:
    """The flagged conditions in a line: "S = 0.005, 0.01" (slopes alone) or their labels."""
    chosen = [label for label, flag in zip(labels, flags) if flag]
    if all(label.startswith("S = ") for label in chosen):
        return "S = " + ", ".join(label.removeprefix("S = ") for label in chosen)
    return "; ".join(chosen)


def _condition_iterate(iteration, values, conds, targets, slopes, gradients, source,
                       wall, runaway, depths=None) -> Iterate:
    """An ``Iterate`` of several conditions: the worst condition's fields (as ``combined``
    gives) and each condition's in the ``condition_*`` fields."""
    n = [c.manning_n for c in conds]
    errors = [(v - t) / t for v, t in zip(n, targets)]
    worst = int(np.argmax(np.abs(errors)))
    m, g = conds[worst], (gradients[worst] if gradients else None)
    return Iterate(
        iteration=iteration, elevation=values["elevation"], spacing=values["spacing"],
        manning_n=m.manning_n, relative_error=errors[worst], n_error=m.n_error,
        uniform_n=m.uniform_n, bulk_velocity=m.bulk_velocity, depth=m.depth,
        energy_slope=m.energy_slope, steady=all(c.steady for c in conds), runaway=runaway,
        dn_de=g.get("elevation", math.nan) if g else math.nan,
        dn_ds=g.get("spacing", math.nan) if g else math.nan,
        gradient_source=source, wall_seconds=wall, simulated=max(c.simulated for c in conds),
        cavity_regime=m.cavity_regime, cavity_exchange_rate=m.cavity_exchange_rate,
        n_half_width=m.half_width, replica_n=tuple(m.replica_n),
        replica_regimes=m.replica_regimes, regime_verdict=m.verdict,
        condition_slope=tuple(float(s) for s in slopes),
        condition_depth=tuple(float(h) for h in depths or ()),
        condition_target_n=tuple(float(t) for t in targets), condition_n=tuple(n),
        condition_error=tuple(errors),
        condition_half_width=tuple(c.half_width for c in conds),
        condition_bulk_velocity=tuple(c.bulk_velocity for c in conds),
        condition_verdict=" | ".join(c.verdict or "-" for c in conds),
        wall_roughness=roughness_of(values[WALL_CONTROL]))


class _Step(NamedTuple):
    """A Gauss-Newton step of several conditions (``optimise_conditions``)."""

    rate: float
    direction: np.ndarray
    predicted: np.ndarray   # the residuals the linear model predicts at the step's end
    stalled: bool


def iterate_line(it: Iterate, wall: bool = False) -> str:
    """The log line of an iterate of several conditions: the layout (k_s alone when
    ``wall``: the wall roughness moves, the rows parked), then each condition's n +- its
    95 % interval and its miss."""
    parts = []
    verdicts = it.condition_verdict.split(" | ") + [""] * len(it.condition_slope)
    labels = condition_labels(it.condition_slope, it.condition_depth)
    for label, n, err, half, verdict in zip(labels, it.condition_n, it.condition_error,
                                            it.condition_half_width, verdicts):
        band = f" ± {half:.1%}" if math.isfinite(half) else ""
        two = f", {verdict}" if verdict.startswith("ambiguous") else ""
        parts.append(f"{label}: n = {n:.5f}{band} ({err:+.2%}{two})")
    flow = " (runaway)" if it.runaway else "" if it.steady else " (drifting)"
    at = (f"k_s = {it.wall_roughness * 1e3:7.4g} mm" if wall else
          f"e = {it.elevation * 1e3:7.3f} mm  s = {it.spacing * 1e3:7.3f} mm")
    return (f"iter {it.iteration:2d}  {at}  {';  '.join(parts)}{flow}  ({it.gradient_source})"
            f"  [{it.wall_seconds:.0f} s]")


def _gradients(evaluate, evaluate_many, settings, names, values, n, previous, gradients,
               lo, span, labels, log) -> tuple[list, str]:
    """dn_c/dp per condition: Broyden's secant update of each condition's last gradient
    (while no component flips sign), else central differences, every side measured at all
    conditions at once (a side whose flow still speeds up while the other does not: that
    condition's difference is one-sided, from the iterate)."""
    if gradients is not None and previous is not None:
        step = {p: values[p] - previous[0][p] for p in names}
        size2 = sum(v * v for v in step.values())
        if size2 > 0:
            updated = []
            for c, g in enumerate(gradients):
                mismatch = (n[c] - previous[1][c]) - sum(g[p] * step[p] for p in names)
                updated.append({p: g[p] + mismatch * step[p] / size2 for p in names})
            if all(np.sign(u[p]) == np.sign(g[p]) for u, g in zip(updated, gradients)
                   for p in names):
                return updated, "secant"
    steps = {}
    for p in names:
        delta = settings.fd_step * span[p]
        steps[p] = (max(values[p] - delta, lo[p]), min(values[p] + delta, lo[p] + span[p]))
    sides = [dict(values, **{p: v}) for p in names for v in steps[p]]
    measured = (evaluate_many(sides, "difference") if evaluate_many is not None
                else [evaluate(side, "difference") for side in sides])
    per_side = [conditions_of(m) for m in measured]
    gradients = [{} for _ in labels]
    for k, p in enumerate(names):
        for c, label in enumerate(labels):
            (lo_value, hi_value) = steps[p]
            m_lo, m_hi = per_side[2 * k][c], per_side[2 * k + 1][c]
            n_lo, n_hi = m_lo.manning_n, m_hi.manning_n
            if m_lo.accelerating != m_hi.accelerating:
                if m_lo.accelerating:
                    lo_value, n_lo = values[p], n[c]
                else:
                    hi_value, n_hi = values[p], n[c]
            gradients[c][p] = (n_hi - n_lo) / (hi_value - lo_value)
            sides = (m_lo.manning_n, m_hi.manning_n)
            log(f"  finite difference in {p} at {label}: "
                f"{_difference_text(p, steps[p], sides, gradients[c][p])}")
    return gradients, "finite_difference"


def optimise_conditions(evaluate: Callable, settings: Settings, initial: dict, targets,
                        slopes, *, evaluate_many: Callable | None = None,
                        log: Callable[[str], None] = lambda line: None,
                        on_iterate: Callable[[list], None] = lambda history: None,
                        depths=None) -> Outcome:
    """``calibrator.optimise`` for several conditions (see the module docstring): the same
    callbacks and purposes ("iterate", "settle", "bisect", "difference"), each answer a
    ``Measured`` with one entry per condition in ``conditions`` (in the order of
    ``slopes`` and ``targets``; ``depths``, with a depth list, each condition's depth H, m:
    named in the lines and ``Iterate.condition_depth``). A layout where a condition's flow
    still speeds up below its target is settled once; if it still speeds up the loop stops (no bisection towards
    the edge of uniform flow, as one condition's loop does). A layout whose replicas are
    ambiguous at any condition never converges; the loop bisects back towards the last
    layout without (as one condition's loop does)."""
    names = settings.optimise
    targets = np.asarray(targets, float)
    labels = condition_labels(slopes, depths)
    lo = {p: settings.bounds(p)[0] for p in MOVABLE}
    span = {p: settings.bounds(p)[1] - settings.bounds(p)[0] for p in MOVABLE}
    resolution = 0.5 * settings.fd_step
    tolerance = settings.tolerance
    optimiser = optax.chain(optax.inject_hyperparams(optax.sgd)(learning_rate=1.0),
                            optax.clip(settings.max_step))
    values = {p: float(initial.get(p, 0.0)) for p in MOVABLE}
    u = {p: jnp.asarray((values[p] - lo[p]) / span[p]) for p in names}
    opt_state = optimiser.init(u)
    history: list[Iterate] = []
    gradients = None     # per condition: dn_c/dp (1/m)
    previous = None      # (values, n per condition) of the previous iterate (secant)
    purpose = "iterate"
    single_at = ambiguous_at = None

    def move_to(new_u):
        nonlocal u
        u = {p: jnp.asarray(new_u[p]) for p in names}
        values.update({p: lo[p] + span[p] * float(u[p]) for p in names})

    def model(gradients, n):
        """The Gauss-Newton model at the current layout: the step's rate and direction,
        the residuals it predicts at its (projected, unclipped) end, and whether it stalls
        (that end closer than the resolution while a condition stays off by more than the
        tolerance); None when the gradient vanished."""
        n_step = np.maximum(n, STEP_MIN_N)
        r = np.log(n_step / targets)
        J = np.array([[gradients[c][p] * span[p] / n_step[c] for p in names]
                      for c in range(len(targets))])
        if not np.all(np.isfinite(J)) or not np.any(J != 0):
            return None
        rate, direction = gauss_newton_step(J, r)
        full = {p: min(max(float(u[p]) - rate * direction[k], 0.0), 1.0)
                for k, p in enumerate(names)}
        predicted = r + J @ np.array([full[p] - float(u[p]) for p in names])
        stalled = bool(_distance(full, u) < resolution
                       and np.any(np.abs(np.expm1(predicted)) >= tolerance))
        return _Step(rate, direction, predicted, stalled)

    def where() -> str:
        at = [f"{p} at its {'lower' if float(u[p]) <= 1e-9 else 'upper'} bound"
              for p in names if float(u[p]) <= 1e-9 or float(u[p]) >= 1 - 1e-9]
        return _point(values, names) + (f" ({', '.join(at)})" if at else "")

    for iteration in range(settings.max_iterations):
        t0 = wallclock.perf_counter()
        measured = evaluate(dict(values), purpose)
        settled = purpose == "settle"
        conds = conditions_of(measured)
        if len(conds) != len(targets):
            raise ValueError(f"evaluate answered {len(conds)} conditions, not {len(targets)}")
        n = np.array([c.manning_n for c in conds])
        errors = (n - targets) / targets
        ambiguous = any(c.ambiguous for c in conds)
        converged = bool(np.all(np.abs(errors) < tolerance)) and not ambiguous
        speeding = [not converged and c.accelerating and c.manning_n < t
                    for c, t in zip(conds, targets)]
        runaway = any(speeding) and (settled or not settings.settle_spin_up > 0)
        action = ("done" if converged else "settle" if any(speeding) and not runaway
                  else "stop" if runaway
                  else "retreat" if ambiguous and single_at is not None else "step")
        source = "none"
        if action == "step":
            if settled and gradients is not None:
                source = "kept"
            else:
                gradients, source = _gradients(evaluate, evaluate_many, settings, names,
                                               values, n, previous, gradients, lo, span,
                                               labels, log)
            if source == "secant" and getattr(model(gradients, n), "stalled", False):
                # a stop rests on measured differences, not on a secant estimate
                log("  the secant gradients say no layout meets every condition: central "
                    "differences again before stopping")
                gradients, source = _gradients(evaluate, evaluate_many, settings, names,
                                               values, n, None, None, lo, span, labels, log)
        history.append(_condition_iterate(iteration, values, conds, targets, slopes,
                                          gradients, source, wallclock.perf_counter() - t0,
                                          runaway, depths))
        log(iterate_line(history[-1], wall=tuple(names) == (WALL_CONTROL,)))
        on_iterate(history)
        if action == "retreat":
            ambiguous_at = (dict(values), {p: float(u[p]) for p in names})
            if _distance(single_at[1], ambiguous_at[1]) < resolution:
                return Outcome(history, dict(single_at[0]), False, (
                    f"stopped: the layouts between {_point(single_at[0], names)} (one regime) "
                    f"and {where()}"
                    f" (ambiguous) are closer than the bisection's resolution: "
                    f"{misses(labels, n, targets)}"), None)
            log("  ambiguous at a condition: going half way back to the last single-regime "
                "layout")
            move_to({p: 0.5 * (single_at[1][p] + ambiguous_at[1][p]) for p in names})
            purpose = "bisect"
            continue
        if not ambiguous:
            single_at = (dict(values), {p: float(u[p]) for p in names})
        if converged:
            return Outcome(history, values, True, (
                f"converged: every condition within {tolerance:.0%} (largest |n - target| / "
                f"target = {np.max(np.abs(errors)):.2%}): {misses(labels, n, targets)}"), None)
        purpose = "iterate"
        if action == "settle":
            log(f"  still speeding up below the target at {_named(labels, speeding)}: "
                f"settling this layout ({settings.settle_spin_up:g} s)")
            purpose = "settle"
            continue
        if action == "stop":
            return Outcome(history, values, False, (
                f"stopped: no uniform flow at {where()} for {_named(labels, speeding)} (still "
                f"speeding up after settling); one layout cannot meet every condition here: "
                f"{misses(labels, n, targets)}"), None)
        previous = (dict(values), n)
        step = model(gradients, n)
        if step is None:
            return Outcome(history, values, False, "stopped: the gradient of n vanished", None)
        rate, direction = step.rate, step.direction
        if step.stalled:
            best = targets * np.exp(step.predicted)
            return Outcome(history, values, False, (
                f"stopped: one layout cannot meet every condition: at {where()}: "
                f"{misses(labels, n, targets)}; the least-squares misfit is at its minimum "
                f"within the bounds (the Gauss-Newton model's best: "
                f"{misses(labels, best, targets)})"), None)
        opt_state[0].hyperparams["learning_rate"] = jnp.asarray(rate)
        grads = {p: jnp.asarray(direction[k]) for k, p in enumerate(names)}
        updates, opt_state = optimiser.update(grads, opt_state, u)
        new_u = optax.projections.projection_box(
            optax.apply_updates(u, updates), {p: 0.0 for p in names}, {p: 1.0 for p in names})
        if ambiguous_at is not None and not ambiguous and _reaches(u, new_u, ambiguous_at[1]):
            new_u = {p: 0.5 * (float(u[p]) + ambiguous_at[1][p]) for p in names}
            log("  the step would reach a layout of two regimes: going half way")
        move_to(new_u)
    last = history[-1]
    return Outcome(history, values, False, (
        f"not converged after {settings.max_iterations} iterations: "
        f"{misses(labels, last.condition_n, last.condition_target_n)}"), None)
