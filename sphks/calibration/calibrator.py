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
cavity regime (``judge_confirmation``); else "not confirmed". Every steady n is the mean
of B replicas run as one batch (``calibration.ensemble``; B = 1: one trajectory); an
iterate whose replicas settle in different cavity regimes, or whose n are bimodal, is
"ambiguous": it never converges, and the loop bisects back towards the last single-regime
iterate (and limits later steps towards it to half the way). A target outside what the bounds allow stops with ``TargetUnreachable``
carrying the measured reachable range and the history; so does a target below the lowest n
at which the cell still holds a uniform flow (layouts smoother than that keep speeding up:
the loop bisects towards the edge between the two and reports it, see ``optimise``).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..batch import stack
from ..calibration_settings import (MOVABLE, PARAMETERS, ROUGHNESS_SCALE,  # noqa: F401
                                    WALL_CONTROL, Settings, log_roughness, roughness_of)
from ..driver import Guards
from ..geometry.cell import LayoutCell, moving_at
from ..geometry.roughness import RoughnessLayout
from ..parameters import check_fields
from .ensemble import EnsembleFlow, regime_verdict, summarise
from .ensemble import replicas as stacked_replicas
from .gradient import GradientEstimator
from .resume import Replay, ResumeMismatch, WarmStart
from .steady import SteadyFlow, SteadyRunner


RUNAWAY_IMBALANCE = 0.25
"""An unsteady iterate counts as speeding up when the walls' drag falls short of the driving
weight by more than this fraction (S_f < 0.75 S, so dV/dt > 0.25 g S by the momentum
balance). A flow creeping towards its uniform state is within a few per cent of the balance;
the study cell's smooth bed, running away, holds S_f ~ 0.2-0.3 S."""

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
    control: str = "rows"           # what moved: "rows" or "wall_roughness" (Settings.moved)
    wall_roughness: float = 0.0     # m, the log-law wall's k_s of the result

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
        return dict(confirmed, settings=asdict(self.settings),
                    history=[it._asdict() for it in self.history],
                    layout=dict(elevation=self.layout.elevation, spacing=self.layout.spacing),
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


def speeding_up(flow: SteadyFlow, slope: float) -> bool:
    """Whether ``flow`` is unsteady and far from its uniform state, still speeding up: the
    walls' drag short of the driving weight by more than ``RUNAWAY_IMBALANCE``."""
    return not flow.steady and flow.energy_slope < (1.0 - RUNAWAY_IMBALANCE) * slope


def measured_flow(flow, *, objective: str, slope: float) -> Measured:
    """The ``Measured`` of a ``SteadyFlow`` (one trajectory) or an ``EnsembleFlow`` (B
    replicas: the means, the ensemble's error and interval, each replica's n and regime)."""
    flows = flow.flows if isinstance(flow, EnsembleFlow) else (flow,)
    friction = objective == "friction_n"
    values = [f.friction_n if friction else f.manning_n for f in flows]
    errors = [f.friction_error if friction else f.manning_error for f in flows]
    stats = summarise(values, errors)
    regimes = [f.cavity.regime if f.cavity is not None else "" for f in flows]
    mean = lambda name: float(np.mean([getattr(f, name) for f in flows]))  # noqa: E731
    steady = all(f.steady for f in flows)
    counts = {r: regimes.count(r) for r in regimes}
    return Measured(
        stats.mean, mean("bulk_velocity"), mean("depth"), mean("energy_slope"), steady,
        flows[0].simulated, mean("manning_n"), stats.standard_error / abs(stats.mean)
        if stats.mean else math.nan,
        speeding_up(flows[0]._replace(steady=steady, energy_slope=mean("energy_slope")), slope),
        max(counts, key=counts.get), float(np.mean([f.cavity.exchange_rate for f in flows]))
        if all(f.cavity is not None for f in flows) else math.nan,
        stats.relative_half_width, tuple(values), ",".join(regimes),
        regime_verdict(regimes, values, errors))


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


def _layout(values: dict, dtype) -> RoughnessLayout:
    return _layout_of(values, dtype)


def _layout_of(values: dict, dtype, smooth: bool = False) -> RoughnessLayout:
    """The layout of ``values``; ``smooth``: the cell as built with every row parked below
    the bed (``geometry.cell.layout_params`` with rows = 0: the smooth bed)."""
    return RoughnessLayout(jnp.asarray(values["elevation"], dtype),
                           jnp.asarray(values["spacing"], dtype), rows=0 if smooth else None)


class Measured(NamedTuple):
    """What an ``evaluate`` callback returns for a layout (SI units).

    manning_n: the n the optimiser steers by (``Settings.objective``); uniform_n: the
    bed-slope n R^(2/3) S^(1/2) / V of the same window, for the report. accelerating: the
    flow was not steady and far from uniform flow, still speeding up (the walls held less
    than ``1 - RUNAWAY_IMBALANCE`` of the driving weight over the window). n_error and
    half_width: the ensemble's relative standard error and 95 % half-width
    (``ensemble.summarise``); replica_n, replica_regimes (comma-separated) and verdict
    (``ensemble.regime_verdict``): each replica's n and cavity regime, and whether they
    agree."""

    manning_n: float
    bulk_velocity: float = math.nan
    depth: float = math.nan
    energy_slope: float = math.nan
    steady: bool = True
    simulated: float = 0.0
    uniform_n: float = math.nan
    n_error: float = math.nan
    accelerating: bool = False
    cavity_regime: str = ""
    cavity_exchange_rate: float = math.nan
    half_width: float = math.nan
    replica_n: tuple = ()
    replica_regimes: str = ""
    verdict: str = ""

    @property
    def ambiguous(self) -> bool:
        """The replicas settled in different cavity regimes or their n are bimodal."""
        return self.verdict.startswith("ambiguous")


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
             on_iterate: Callable[[list], None] = lambda history: None) -> Outcome:
    """The optimisation loop over layouts ``{"elevation": e, "spacing": s}`` (m).

    ``evaluate(values, purpose)`` measures the steady n of a layout; purpose is "iterate"
    (the new iterate: the caller warm-starts later calls from it), "settle" (the same
    layout again after a long spin-up: an iterate on the bounds whose flow still drifted,
    or one still speeding up below the target), "bisect" (an iterate half way back to the
    last layout that held a uniform flow, after one that did not: the caller warm-starts it
    from its last flow that was not speeding up), "difference" (a finite-difference side)
    or "corner" (a bound corner, for the reachable range); "iterate", "settle" and
    "bisect" calls move the warm start. ``adjoint(values, n)`` returns dn/dp when
    ``settings.gradient == "adjoint"``. ``evaluate_many(list_of_values, "difference")``, if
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
            f"e = {corner['elevation'] * 1e3:.3f} mm, s = {corner['spacing'] * 1e3:.3f} mm")
        other = evaluate(corner, "corner").manning_n
        status = (f"unreachable: no uniform flow found below n = {a_n:.4g}: at e = "
                  f"{a_values['elevation'] * 1e3:.3g} mm, s = {a_values['spacing'] * 1e3:.4g} mm "
                  f"the flow holds n = {a_n:.4g}, at e = "
                  f"{runaway_values['elevation'] * 1e3:.3g} mm, s = "
                  f"{runaway_values['spacing'] * 1e3:.4g} mm it still speeds up after "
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
            elif settings.gradient == "adjoint":
                gradient, source = adjoint(dict(values), n), "adjoint"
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
        log(_iterate_line(history[-1], target))
        on_iterate(history)
        if action == "retreat":
            # The replicas of this layout settle in different regimes (or two modes of n):
            # the loop keeps to single-regime layouts, bisecting back towards the last one.
            ambiguous_at = (dict(values), {p: float(u[p]) for p in names})
            if _distance(single_at[1], ambiguous_at[1]) < resolution:
                return Outcome(history, dict(single_at[0]), False, (
                    f"stopped: the layouts between e = {single_at[0]['elevation'] * 1e3:.3g} mm,"
                    f" s = {single_at[0]['spacing'] * 1e3:.4g} mm (one regime) and e = "
                    f"{values['elevation'] * 1e3:.3g} mm, s = {values['spacing'] * 1e3:.4g} mm "
                    f"({measured.verdict}) are closer than the bisection's resolution; the "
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
                f"e = {corner['elevation'] * 1e3:.3f} mm, s = {corner['spacing'] * 1e3:.3f} mm")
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


def calibrate(cell: LayoutCell, settings: Settings, *, slope: float,
              log: Callable[[str], None] = lambda line: None, guards: Guards | None = None,
              on_progress: Callable[[list, dict], None] | None = None,
              resume: dict | None = None) -> Result:
    """Calibrate ``cell``'s layout to ``settings.target_n`` (see module docstring).

    ``slope``: the bed slope S (for n); ``log``: receives one line per event (progress);
    ``guards``: the driver's run guards (``SimulationUnstable`` stops the calibration).
    ``on_progress(history, resume_data)`` runs after every finished iterate, with what
    ``resume`` needs to continue from there: {"calls": JSON text, "iterates": K, "warm":
    {name: (elevation, spacing, state, nbrs)}} (``io.calibration_report`` stores it);
    ``resume``: that data read back (the calls parsed, plus "history"), to continue an interrupted
    calibration: the result equals an uninterrupted one (``calibration.resume``).
    Raises ``TargetUnreachable`` (with the history) when the target is out of reach.
    """
    check_settings(settings, cell)
    started = wallclock.perf_counter()
    dtype = cell.case.dtype
    moved = settings.moved(cell.case.model.wall)
    wall_control = moved == (WALL_CONTROL,)
    settings = replace(settings, optimise=moved)  # what the loop moves (and the report says)
    what = "the wall roughness k_s alone, on the smooth bed" if wall_control else "the rows"
    log(f"control: {what} (calibration.control = {settings.control}: target n = "
        f"{settings.target_n:g}, wall {cell.case.model.wall})")

    def _layout(values: dict, dtype) -> RoughnessLayout:   # noqa: F811 (the rows parked)
        return _layout_of(values, dtype, smooth=wall_control)
    runner = SteadyRunner(cell, slope=slope, steps_per_chunk=settings.steps_per_chunk,
                          tolerance=settings.steady_tolerance,
                          n_samples=settings.gradient_windows, guards=guards or Guards(),
                          depth=settings.depth)
    base_params = cell.case.params
    max_jump = 0.2 * float(base_params.wall_range)

    def base_of(values: dict):
        """The cell's parameters with the wall's k_s of ``values`` (the layout is set apart)."""
        return base_params.set(wall_roughness=jnp.asarray(
            roughness_of(values[WALL_CONTROL]), base_params.wall_roughness.dtype))

    def move(values: dict, state, layout_from, nbrs):
        """Carry ``state`` to the layout ``values``: the cell is restretched at once, the rows
        are raised or lowered in steps of at most ``max_jump`` with one chunk after each, so
        that a row never lands deep inside the fluid's wall range."""
        layout = _layout(values, dtype)
        e_from = float(layout_from.elevation)
        stages = max(1, math.ceil(abs(values["elevation"] - e_from) / max_jump))
        state = cell.restretch(state, layout_from, layout)
        for k in range(1, stages):
            stage = dict(values, elevation=e_from + (values["elevation"] - e_from) * k / stages)
            state, nbrs = runner.relax(state, cell.params(_layout(stage, dtype), base_of(values)),
                                       nbrs)
        return state, layout, nbrs

    replicas = settings.replicas
    spacing = float(cell.case.info.spacing)

    def move_batch(values: dict, states, layout_from):
        """``move`` for stacked replica states (the stages as one batch each)."""
        layout = _layout(values, dtype)
        e_from = float(layout_from.elevation)
        stages = max(1, math.ceil(abs(values["elevation"] - e_from) / max_jump))
        states = jax.vmap(lambda s: cell.restretch(s, layout_from, layout))(states)
        for k in range(1, stages):
            stage = _layout(dict(values, elevation=e_from + (values["elevation"] - e_from)
                                 * k / stages), dtype)
            states = runner.relax_batch(states, [stage] * replicas, base_of(values))
        return states, layout

    def measure(values: dict, state, layout_from, nbrs, spin_up):
        """The flow at ``values`` from ``state`` (stacked replica states when B > 1: an
        ``EnsembleFlow`` of one batch), and its layout."""
        if replicas > 1:
            states, layout = move_batch(values, state, layout_from)
            flows = runner.measure_batch(states, [layout] * replicas, base_of(values),
                                         spin_up=spin_up, average=settings.average)
            return EnsembleFlow(tuple(flows)), layout
        state, layout, nbrs = move(values, state, layout_from, nbrs)
        flow = runner.measure(state, cell.params(layout, base_of(values)), nbrs,
                              spin_up=spin_up, average=settings.average)
        return flow, layout

    def fresh(state, first: int):
        """The replicas ``first`` .. ``first + B - 1`` of a fresh ``state`` (reference
        cell), stacked; ``state`` itself when B = 1."""
        if replicas == 1:
            return state
        return stacked_replicas(state, replicas, seed=settings.seed, spacing=spacing,
                                length=float(cell.reference_length), first=first)

    # the warm start (the last iterate's flow and layout) and the last iterate's flow that
    # was not speeding up (a bisection away from a runaway layout starts from it)
    current = {"flow": None, "layout": cell.reference, "calm": None}

    def evaluate(values: dict, purpose: str) -> Measured:
        start = current["calm"] if purpose == "bisect" and current["calm"] else current
        flow = start["flow"]
        if flow is None:
            new, layout = measure(values, fresh(cell.case.state, 0), cell.reference, None,
                                  settings.initial_spin_up)
        else:
            spin_up = settings.settle_spin_up if purpose == "settle" else settings.spin_up
            new, layout = measure(values, flow.state, start["layout"], flow.nbrs, spin_up)
        result = measured(new)
        if purpose in ("iterate", "settle", "bisect"):
            current.update(flow=new, layout=layout)
            if not result.accelerating and not result.ambiguous:
                current["calm"] = dict(flow=new, layout=layout)
        return result

    def measured(flow) -> Measured:
        return measured_flow(flow, objective=settings.objective, slope=slope)

    def evaluate_many(sides: list, purpose: str) -> list:
        """The finite differences' sides as one vmapped batch (B replicas each), each
        warm-started from the current flow (one by one where a side's rows would move by
        more than ``max_jump``)."""
        flow, layout_from = current["flow"], current["layout"]
        e_from = float(layout_from.elevation)
        if flow is None or any(abs(v["elevation"] - e_from) > max_jump for v in sides) or len(
                {v[WALL_CONTROL] for v in sides}) > 1:   # one k_s per batch: one by one
            return [evaluate(v, purpose) for v in sides]
        layouts = [_layout(v, dtype) for v in sides]
        if replicas == 1:
            states = stack([cell.restretch(flow.state, layout_from, lay) for lay in layouts])
        else:
            states = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *[
                jax.vmap(lambda s, lay=lay: cell.restretch(s, layout_from, lay))(flow.state)
                for lay in layouts])
        members = [lay for lay in layouts for _ in range(replicas)]
        flows = runner.measure_batch(states, members, base_of(sides[0]),
                                     spin_up=settings.spin_up, average=settings.average)
        if replicas == 1:
            return [measured(f) for f in flows]
        return [measured(EnsembleFlow(tuple(flows[k * replicas:(k + 1) * replicas])))
                for k in range(len(sides))]

    adjoint = None
    if settings.gradient == "adjoint":
        estimator = GradientEstimator(runner.sim, cell, window_steps=settings.window_steps,
                                      checkpoint_steps=settings.checkpoint_steps,
                                      closure=settings.adjoint_closure)

        def adjoint(values: dict, n: float) -> dict:
            flow, layout = current["flow"], current["layout"]
            g = estimator(flow.samples, layout, cell.params(layout, base_params), n)
            return {"elevation": g.dn_de, "spacing": g.dn_ds}

    def restore_warm_start():
        """The saved warm start of the last finished iterate, once the replay reaches it."""
        for name, (elevation, spacing, state, nbrs) in resume["warm"].items():
            warm = dict(flow=WarmStart(state, nbrs),
                        layout=_layout({"elevation": elevation, "spacing": spacing}, dtype))
            if name == "current":
                current.update(warm)
            else:
                current[name] = warm

    recorded = resume["calls"] if resume else []
    replay = Replay(recorded, restore_warm_start)
    done = resume["iterates"] if resume else 0
    finished = _recorded(resume["history"], done) if resume else []
    if resume:
        log(f"resuming after {done} finished iterates (replaying {len(recorded)} recorded "
            "measurements)")

    def warm_starts() -> dict:
        return {name: (float(w["layout"].elevation), float(w["layout"].spacing),
                       w["flow"].state, w["flow"].nbrs)
                for name, w in (("current", current), ("calm", current["calm"]))
                if w is not None and w["flow"] is not None}

    def on_iterate(history):
        if on_progress is not None and len(history) > done and not replay.replaying:
            on_progress(history, {"calls": replay.text(), "iterates": len(history),
                                  "warm": warm_starts()})

    def measured_list(answers):
        return [Measured(*m) for m in answers]

    initial = {"elevation": float(cell.reference.elevation),
               "spacing": float(cell.reference.spacing),
               WALL_CONTROL: log_roughness(float(base_params.wall_roughness))}
    outcome = optimise(
        replay.wrap("evaluate", evaluate, lambda m: Measured(*m)), settings, initial,
        adjoint=None if adjoint is None else replay.wrap("adjoint", adjoint), log=log,
        evaluate_many=(replay.wrap("evaluate_many", evaluate_many, measured_list)
                       if _batched(settings) or replicas > 1 else None),
        on_iterate=on_iterate)
    if resume:
        outcome = outcome._replace(history=finished + outcome.history[done:])
    last = outcome.history[-1]
    layout, achieved = RoughnessLayout(last.elevation, last.spacing), last.manning_n
    if outcome.edge:
        # the edge of uniform flow: report the layout at the edge, not the runaway one
        layout = RoughnessLayout(outcome.values["elevation"], outcome.values["spacing"])
        achieved = outcome.reachable[0]
    result = Result(settings, outcome.history, layout, achieved, outcome.converged,
                    outcome.status, reachable=outcome.reachable, flow=current["flow"],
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
    log(f"confirming with {replicas} independent forward run{'s' * (replicas > 1)} from the "
        f"initial state at V0 = {last.bulk_velocity:.3f} m/s ...")
    confirm, _ = measure({"elevation": last.elevation, "spacing": last.spacing,
                          WALL_CONTROL: log_roughness(last.wall_roughness)},
                         fresh(moving_at(cell.case.state, last.bulk_velocity), replicas),
                         cell.reference, None, settings.confirm_spin_up)
    result.confirmation = confirmation_summary(confirm, settings.target_n)
    result.wall_seconds = wallclock.perf_counter() - started
    c = result.confirmation
    log(f"confirmation: n = {c['manning_n']:.5g} ± {c['half_width']:.2g} (95 %, {replicas} "
        f"replica{'s' * (replicas > 1)}; {c['relative_error']:+.2%} from the target), "
        f"n_f = {c['friction_n']:.5g}, V = {c['bulk_velocity']:.4g} m/s, "
        f"steady = {c['steady']}, cavities {c.get('cavity_regime', '?')} ({c['regime_verdict']})"
        f", profile {c.get('profile_shape') or 'without a verdict'}")
    return judge_confirmation(result)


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
            note = f" (n({side:.4g}) speeds up: one-sided)"
            if m_lo.accelerating:
                lo_value, n_lo = values[p], n
            else:
                hi_value, n_hi = values[p], n
        g[p] = (n_hi - n_lo) / (hi_value - lo_value)
        log(f"  finite difference in {p}: n({steps[p][0]:.4g}) = {m_lo.manning_n:.5g}, "
            f"n({steps[p][1]:.4g}) = {m_hi.manning_n:.5g} -> dn/d{p[0]} = {g[p]:.4g} per m"
            f"{note}")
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


def _iterate_line(it: Iterate, target: float) -> str:
    parts = [f"dn/d{p} = {v:.3g}/m" for p, v in (("e", it.dn_de), ("s", it.dn_ds),
                                                 ("k_s", it.dn_dks))
             if not math.isnan(v)]
    grad = f"  {'  '.join(parts)} ({it.gradient_source})" if parts else ""
    count = len(it.replica_n)
    ensemble = (f"± {it.n_half_width:.1%} (95 %, {count} replicas: "
                f"{' '.join(f'{v:.4f}' for v in it.replica_n)}; {_regimes(it)})"
                if count > 1 else f"± {it.n_error:.1%}")
    wall = f"  k_s = {it.wall_roughness * 1e3:.4g} mm" if it.wall_roughness or not math.isnan(
        it.dn_dks) else ""
    return (f"iter {it.iteration:2d}  e = {it.elevation * 1e3:7.3f} mm  s = {it.spacing * 1e3:7.3f}"
            f" mm{wall}  n = {it.manning_n:.5f} {ensemble} (target {target:.5f}, "
            f"{it.relative_error:+.2%})  "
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
