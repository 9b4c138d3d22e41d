"""The optimisation loop over layouts: one loop for one condition or several (C >= 1
residuals r_c = ln(n_c / n*_c), one per depth x bed slope).

Each iterate is a steady n of every condition at one layout (``evaluate``). The step is
Gauss-Newton through optax, in parameters u scaled to [0, 1] by their bounds: the loss
(1/2) sum_c r_c^2, J_cp = dr_c/du_p = (dn_c/dp) span_p / n_c; ``gauss_newton_step`` gives
the learning rate and direction (one residual: rate 1 / |J|^2 on r J^T, the plain
gradient-descent step scaled by Gauss-Newton; several: rate 1 on J^+ r), injected into
``optax.sgd`` (``optax.inject_hyperparams``), each component's step clipped
(``optax.clip``) and the result projected onto the bounds
(``optax.projections.projection_box``). The gradients dn_c/dp are Broyden's secant update
or central differences (``differences``), or with one condition the adjoint's or the
log law's (``adjoint``).

The rules, in the order the loop applies them to a measured iterate:

- converged: every condition within the tolerance, and no condition's replicas ambiguous;
- settle: a condition's flow still speeding up below its target is settled once (a long
  spin-up, purpose "settle"); still speeding up after it, the layout runs away;
- runaway: the loop bisects towards the anchor, the last layout at which no condition sped
  up and each condition that runs away was above its target, and stops at the edge of
  uniform flow once the two are closer than the resolution (half a difference step):
  "unreachable", the anchor's n of the (first) condition that runs away the low end of its
  reachable range, the roughest corner's the high end; without an anchor it steps on;
  later steps go at most half way towards the last runaway layout;
- retreat: an ambiguous layout (two flows) bisects back towards the last layout of one flow and stops
  when the two are closer than the resolution; later steps go at most half way towards the
  last ambiguous (and the last runaway) layout;
- the step, where it cannot get closer to the targets: a layout whose flow still drifts is
  settled first (a stop rests on settled flows); one residual's unclipped Gauss-Newton step
  meets its target exactly, so it stops only against the bounds: stuck on them, the loop
  measures the opposite corner and stops "unreachable" with the range; several conditions
  stop when the step to the best layout within the bounds is shorter than the resolution
  while a condition stays off by more than the tolerance (the misfit at its minimum; a stop
  rests on measured differences, not on a secant estimate).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import optax

from ..calibration_settings import (MOVABLE, PARAMETERS, ROUGHNESS_SCALE, WALL_CONTROL, Settings,
                                    roughness_of)
from .differences import conditions_of, differences
from .lines import _iterate_line, _named, _point, condition_labels, iterate_line, misses
from .records import ConditionIterate, Iterate, Measured, Outcome, Verdict


STEP_MIN_N = 1e-3
"""The smallest n the Gauss-Newton step takes ln(n / n_target) and dr/dp = (dn/dp) / n of.
A short window can measure n = 0 (its walls' mean drag not positive, so S_f is clipped
to 0); the step then acts as if n were this, a third of the smoothest particle wall's n,
and the iterate keeps its measured n."""


def combined(conditions: list[Measured], targets) -> Measured:
    """One ``Measured`` for several conditions: the fields of the condition furthest from
    its target (relative), steady only when all are, ambiguous when any is, and every
    condition's own in ``conditions``."""
    worst = int(np.argmax([abs(c.manning_n - t) / t for c, t in zip(conditions, targets)]))
    verdicts = [c.verdict for c in conditions]
    ambiguous = next((v for v in verdicts if Verdict.of(v).ambiguous), None)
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


def optimise(evaluate: Callable[[dict, str], Measured], settings: Settings, initial: dict, *,
             adjoint: Callable[[dict, float], dict] | None = None,
             evaluate_many: Callable[[list, str], list] | None = None,
             log: Callable[[str], None] = lambda line: None,
             on_iterate: Callable[[list], None] = lambda history: None,
             targets: tuple | None = None, slopes: tuple | None = None,
             depths: tuple | None = None) -> Outcome:
    """The optimisation loop over layouts ``{"elevation": e, "spacing": s}`` (m) (see the
    module docstring for the rules).

    ``targets``, ``slopes`` and ``depths`` (several conditions, one target n, bed slope and,
    with a depth list, depth each, named in the lines and ``Iterate.condition_*``): every
    condition's residual, each answer of ``evaluate`` a ``Measured`` with one entry per
    condition in ``conditions`` (in the order of ``slopes`` and ``targets``); without them,
    one condition at ``settings.target_n``.

    ``evaluate(values, purpose)`` measures the steady n of a layout; purpose is "iterate"
    (the new iterate: the caller warm-starts later calls from it), "settle" (the same
    layout again after a long spin-up: an iterate on the bounds whose flow still drifted,
    or one still speeding up below the target), "bisect" (an iterate half way back to the
    last layout that held a uniform flow, after one that did not: the caller warm-starts it
    from its last flow that was not speeding up), "difference" (a finite-difference side)
    or "corner" (a bound corner, for the reachable range); "iterate", "settle" and
    "bisect" calls move the warm start. ``adjoint(values, n)`` returns dn/dp when
    ``settings.gradient`` is "adjoint" (or "log_law": the law's own dn/dk_s; one condition),
    and may add under "half_width" {p: the 95 % half-width of dn/dp} (the adjoint over B
    replicas; ``Iterate.dn_de_half_width``, ``dn_ds_half_width``).
    ``evaluate_many(list_of_values, "difference")``, if given, measures all the sides of
    the central differences at once (a batched run) and returns their ``Measured`` in
    order. ``on_iterate(history)`` runs after every finished iterate (the report is saved
    there), before its line is logged: a line in the log is an iterate in the report.

    Runaway layouts: an iterate whose flow (at some condition) is still speeding up below
    the target is settled once; if it still speeds up, the layout has no uniform flow within
    reach (a bed too smooth to hold the flow; n only falls the longer it runs). The loop
    then never steps onto or past it again: it bisects between it and the anchor, the last
    layout at which no condition sped up and each condition that runs away was above its
    target (and limits any later step towards it to half the way), and stops with
    "unreachable: no uniform flow found below n = ..." once the two are closer than half a
    finite-difference step.
    """
    several = targets is not None and len(targets) > 1
    loop = _Loop(evaluate, settings, initial, tuple(targets) if several else (settings.target_n,),
                 condition_labels(slopes, depths) if several else None,
                 adjoint=adjoint, evaluate_many=evaluate_many, log=log, on_iterate=on_iterate,
                 slopes=slopes, depths=depths)
    return loop.run()


class _Step(NamedTuple):
    """A Gauss-Newton step at the current layout."""

    rate: float
    direction: np.ndarray
    residuals: np.ndarray   # r_c = ln(n_c / n*_c) at the layout
    predicted: np.ndarray   # the residuals the linear model predicts at the step's end
    stalled: bool


class _Judged(NamedTuple):
    """What the loop makes of a measured iterate."""

    measured: Measured
    conditions: list        # each condition's ``Measured``
    n: np.ndarray
    errors: np.ndarray      # (n - target) / target
    settled: bool           # measured after a settling spin-up
    ambiguous: bool
    converged: bool
    speeding: list          # per condition: still speeding up below its target
    runaway: bool
    action: str             # done, settle, bisect, retreat or step


class _Loop:
    """The state of one run of ``optimise``: the layout (``values``; ``u`` scaled to [0, 1]),
    optax's state, the history, the gradients and the layouts the rules remember.
    ``labels`` None: one condition (``targets`` its one target)."""

    def __init__(self, evaluate, settings: Settings, initial: dict, targets: tuple, labels, *,
                 adjoint, evaluate_many, log, on_iterate, slopes, depths):
        self.evaluate, self.settings, self.adjoint = evaluate, settings, adjoint
        self.evaluate_many, self.log, self.on_iterate = evaluate_many, log, on_iterate
        self.one, self.labels = labels is None, labels
        self.targets = np.asarray(targets, float)
        self.slopes, self.depths = slopes, depths
        self.names = settings.optimise
        self.lo = {p: settings.bounds(p)[0] for p in MOVABLE}
        self.span = {p: settings.bounds(p)[1] - settings.bounds(p)[0] for p in MOVABLE}
        self.resolution = 0.5 * settings.fd_step   # layouts closer (in u) are not told apart
        self.optimiser = optax.chain(optax.inject_hyperparams(optax.sgd)(learning_rate=1.0),
                                     optax.clip(settings.max_step))
        self.values = {p: float(initial.get(p, 0.0)) for p in MOVABLE}
        self.u = {p: jnp.asarray((self.values[p] - self.lo[p]) / self.span[p])
                  for p in self.names}
        self.opt_state = self.optimiser.init(self.u)
        self.history: list[Iterate] = []
        self.gradients = None    # per condition: dn_c/dp (1/m)
        self.half_widths = {}    # p -> 95 % half-width of dn/dp (1/m): the replicas' adjoint
        self.previous = None     # (values, n per condition) of the previous iterate (secant)
        self.purpose = "iterate"  # of the next evaluation
        # (values, n per condition, u) of every iterate at which no condition sped up (the
        # candidates for the anchor of the bisection towards the edge of uniform flow)
        self.calm_at = []
        self.runaway_at = None    # (values, u, speeding) of the last layout without a uniform
        # flow, speeding: per condition, whether it still sped up below its target there
        self.single_at = None     # (values, u) of the last iterate of one flow at every condition
        self.ambiguous_at = None  # (values, u) of the last iterate whose replicas do not

    def scaled(self) -> dict:
        return {p: float(self.u[p]) for p in self.names}

    def move_to(self, new_u) -> None:
        self.u = {p: jnp.asarray(new_u[p]) for p in self.names}
        self.values.update({p: self.lo[p] + self.span[p] * float(self.u[p]) for p in self.names})

    def anchor_for(self, speeding) -> tuple | None:
        """The anchor of a bisection away from a layout whose conditions ``speeding`` run
        away: the last layout at which no condition sped up and each of those was above its
        target ((values, n per condition, u)); None when there is none."""
        runaway = np.asarray(speeding, bool)
        return next((a for a in reversed(self.calm_at)
                     if np.all(a[1][runaway] > self.targets[runaway])), None)

    def run(self) -> Outcome:
        for iteration in range(self.settings.max_iterations):
            outcome = self.iterate(iteration)
            if outcome is not None:
                return outcome
        last = self.history[-1]
        miss = (f"n = {last.manning_n:.5g} ({last.relative_error:+.2%})" if self.one else
                misses(self.labels, [c.manning_n for c in last.conditions], self.targets))
        return Outcome(self.history, self.values, False, (
            f"not converged after {self.settings.max_iterations} iterations: {miss}"), None)

    def iterate(self, iteration: int) -> Outcome | None:
        """Measure the current layout, record it (saved, then logged) and apply the rules."""
        t0 = wallclock.perf_counter()
        at = self.judge(self.evaluate(dict(self.values), self.purpose),
                        settled=self.purpose == "settle")
        source = self.gradient(at) if at.action == "step" else "none"
        self.history.append(self.record(iteration, at, source, wallclock.perf_counter() - t0))
        self.on_iterate(self.history)   # saved before its line says it is done
        wall = tuple(self.names) == (WALL_CONTROL,)
        self.log(_iterate_line(self.history[-1], self.settings.target_n, wall=wall) if self.one
                 else iterate_line(self.history[-1], wall=wall))
        return self.decide(at)

    def judge(self, measured: Measured, settled: bool) -> _Judged:
        conds = conditions_of(measured)
        if len(conds) != len(self.targets):
            raise ValueError(f"evaluate answered {len(conds)} conditions, not "
                             f"{len(self.targets)}")
        n = np.array([c.manning_n for c in conds])
        errors = (n - self.targets) / self.targets
        ambiguous = any(c.ambiguous for c in conds)
        converged = bool(np.all(np.abs(errors) < self.settings.tolerance)) and not ambiguous
        speeding = [not converged and c.accelerating and c.manning_n < t
                    for c, t in zip(conds, self.targets)]
        runaway = any(speeding) and (settled or not self.settings.settle_spin_up > 0)
        action = ("done" if converged else "settle" if any(speeding) and not runaway
                  else "bisect" if runaway and self.anchor_for(speeding) is not None
                  else "retreat" if ambiguous and self.single_at is not None else "step")
        return _Judged(measured, conds, n, errors, settled, ambiguous, converged, speeding,
                       runaway, action)

    def gradient(self, at: _Judged) -> str:
        """The gradients at a layout the loop steps from (``self.gradients``); their source."""
        if at.settled and self.gradients is not None:
            return "kept"   # same layout: the gradients stay
        if self.gradients is None and self.settings.initial_gradient is not None:
            # the atlas's interpolant (--start-from): the first gradient, then secant updates
            given = dict(zip(PARAMETERS, self.settings.initial_gradient))
            self.gradients = [{p: given[p] for p in self.names} for _ in self.targets]
            self.log("  gradient from the atlas's interpolant: " + ", ".join(
                f"dn/d{p[0]} = {given[p]:.4g} /m" for p in self.names))
            return "atlas"
        if self.settings.gradient in ("adjoint", "log_law"):   # one condition (Settings)
            answer = dict(self.adjoint(dict(self.values), at.conditions[0].manning_n))
            self.half_widths = answer.pop("half_width", {})
            self.gradients = [answer]
            return self.settings.gradient
        self.half_widths = {}
        self.gradients, source = self.differences(at, self.previous, self.gradients)
        if not self.one and source == "secant" and getattr(self.model(at.n), "stalled", False):
            # a stop rests on measured differences, not on a secant estimate
            self.log("  the secant gradients say no layout meets every condition: central "
                     "differences again before stopping")
            self.gradients, source = self.differences(at, None, None)
        return source

    def differences(self, at: _Judged, previous, gradients) -> tuple[list, str]:
        return differences(self.evaluate, self.evaluate_many, self.settings, self.names,
                           self.values, at.n, previous, gradients, self.lo, self.span,
                           self.log, self.labels)

    def record(self, iteration: int, at: _Judged, source: str, wall: float) -> Iterate:
        """The ``Iterate``: the fields of the condition furthest from its target (the one
        condition's) and each condition's ``ConditionIterate`` (several conditions)."""
        conds, values = at.conditions, self.values
        worst = int(np.argmax(np.abs(at.errors)))
        m, g = conds[worst], (self.gradients[worst] if self.gradients else None)
        k_s = roughness_of(values[WALL_CONTROL])   # the loop moves w = ln(1 + k/K)
        each = () if self.one else tuple(
            ConditionIterate(float(s), None if h is None else float(h), float(t), n, e,
                             c.half_width, c.bulk_velocity, c.verdict or "")
            for s, h, t, n, e, c in zip(self.slopes, self.depths or [None] * len(conds),
                                        self.targets, at.n, at.errors, conds))
        return Iterate(
            iteration=iteration, elevation=values["elevation"], spacing=values["spacing"],
            manning_n=m.manning_n, relative_error=at.errors[worst], n_error=m.n_error,
            uniform_n=m.uniform_n, bulk_velocity=m.bulk_velocity, depth=m.depth,
            energy_slope=m.energy_slope, steady=all(c.steady for c in conds),
            runaway=at.runaway, dn_de=g.get("elevation", math.nan) if g else math.nan,
            dn_ds=g.get("spacing", math.nan) if g else math.nan, gradient_source=source,
            dn_de_half_width=self.half_widths.get("elevation", math.nan),
            dn_ds_half_width=self.half_widths.get("spacing", math.nan),
            wall_seconds=wall, simulated=max(c.simulated for c in conds),
            cavity_regime=m.cavity_regime, cavity_exchange_rate=m.cavity_exchange_rate,
            n_half_width=m.half_width, replica_n=tuple(m.replica_n),
            replica_regimes=m.replica_regimes, regime_verdict=m.verdict, wall_roughness=k_s,
            # dn/dw dw/dk_s, dw/dk = 1/(K + k)
            dn_dks=g.get(WALL_CONTROL, math.nan) / (ROUGHNESS_SCALE + k_s) if g else math.nan,
            conditions=each)

    def decide(self, at: _Judged) -> Outcome | None:
        """The rules after an iterate: an outcome to stop with, or None (the next layout and
        purpose set)."""
        if at.action == "retreat":
            return self.retreat(at)
        if not at.ambiguous:
            self.single_at = (dict(self.values), self.scaled())
        if at.converged:
            tolerance = self.settings.tolerance
            return Outcome(self.history, self.values, True, (
                f"converged: |n - target| / target = {abs(at.errors[0]):.2%} < {tolerance:.0%}"
                if self.one else
                f"converged: every condition within {tolerance:.0%} (largest |n - target| / "
                f"target = {np.max(np.abs(at.errors)):.2%}): {self.misses(at.n)}"), None)
        self.purpose = "iterate"
        spin_up = self.settings.settle_spin_up
        if at.action == "settle":
            self.log(f"  still speeding up below the target: settling this layout "
                     f"({spin_up:g} s) to see whether it holds a uniform flow" if self.one else
                     f"  still speeding up below the target at "
                     f"{_named(self.labels, at.speeding)}: settling this layout ({spin_up:g} s)")
            self.purpose = "settle"
            return None
        if at.runaway:
            self.runaway_at = (dict(self.values), self.scaled(), at.speeding)
            self.log(f"  no uniform flow at this layout (V = {at.measured.bulk_velocity:.3f} "
                     "m/s and rising after settling)")
        if at.action == "bisect":
            anchor = self.anchor_for(at.speeding)
            if _distance(anchor[2], self.runaway_at[1]) < self.resolution:
                return self.edge()
            self.move_to({p: 0.5 * (anchor[2][p] + self.runaway_at[1][p]) for p in self.names})
            self.log("  bisecting towards the last layout with a uniform flow")
            self.purpose = "bisect"
            return None
        if not any(at.speeding):
            self.calm_at.append((dict(self.values), np.array(at.n), self.scaled()))
        self.previous = (dict(self.values), at.n)
        return self.step(at)

    def retreat(self, at: _Judged) -> Outcome | None:
        """The replicas' n at this layout split into two modes (two flows): the loop keeps to
        layouts of one flow, bisecting back towards the last one."""
        self.ambiguous_at = (dict(self.values), self.scaled())
        single = self.single_at
        if _distance(single[1], self.ambiguous_at[1]) < self.resolution:
            between = f"stopped: the layouts between {_point(single[0], self.names)} (one flow)"
            return Outcome(self.history, dict(single[0]), False, (
                f"{between} and {_point(self.values, self.names)} ({at.measured.verdict}) are "
                "closer than the bisection's resolution; the target lies where the replicas "
                "do not settle in one flow" if self.one else
                f"{between} and {self.where()} (ambiguous) are closer than the bisection's "
                f"resolution: {self.misses(at.n)}"), None)
        self.log(f"  {at.measured.verdict if self.one else 'ambiguous at a condition'}: going "
                 "half way back to the last layout of one flow")
        self.move_to({p: 0.5 * (single[1][p] + self.ambiguous_at[1][p]) for p in self.names})
        self.purpose = "bisect"
        return None

    def model(self, n) -> _Step | None:
        """The Gauss-Newton model at the current layout: the step's rate and direction,
        the residuals it predicts at its (projected, unclipped) end, and whether it stalls
        (that end closer than the resolution while a condition stays off by more than the
        tolerance); None when the gradient vanished."""
        n_step = np.maximum(n, STEP_MIN_N)
        r = np.log(n_step / self.targets)
        J = np.array([[self.gradients[c][p] * self.span[p] / n_step[c] for p in self.names]
                      for c in range(len(self.targets))])
        if (not np.all(np.isfinite(J)) or not np.any(J != 0)
                or not 0 < float(np.sum(J * J)) < math.inf):
            return None
        rate, direction = gauss_newton_step(J, r)
        u = self.scaled()
        full = {p: min(max(u[p] - rate * direction[k], 0.0), 1.0)
                for k, p in enumerate(self.names)}
        predicted = r + J @ np.array([full[p] - u[p] for p in self.names])
        stalled = bool(_distance(full, u) < self.resolution
                       and np.any(np.abs(np.expm1(predicted)) >= self.settings.tolerance))
        return _Step(rate, direction, r, predicted, stalled)

    def step(self, at: _Judged) -> Outcome | None:
        """The Gauss-Newton step through optax, limited by the rules on the bounds and
        towards the last runaway and ambiguous layouts."""
        step = self.model(at.n)
        if step is None:
            return Outcome(self.history, self.values, False,
                           "stopped: the gradient of n vanished", None)
        if not self.one and step.stalled:
            if self.unsettled(at):   # a stop rests on settled flows
                self.log(f"  the step stalls while the flow still drifts: settling this "
                         f"layout ({self.settings.settle_spin_up:g} s) before judging it")
                self.purpose = "settle"
                return None
            best = self.targets * np.exp(step.predicted)
            return Outcome(self.history, self.values, False, (
                f"stopped: one layout cannot meet every condition: at {self.where()}: "
                f"{self.misses(at.n)}; the least-squares misfit is at its minimum within the "
                f"bounds (the Gauss-Newton model's best: {self.misses(best)})"), None)
        u, names = self.u, self.names
        self.opt_state[0].hyperparams["learning_rate"] = jnp.asarray(step.rate)
        grads = {p: jnp.asarray(float(step.direction[k])) for k, p in enumerate(names)}
        updates, self.opt_state = self.optimiser.update(grads, self.opt_state, u)
        new_u = optax.projections.projection_box(
            optax.apply_updates(u, updates), {p: 0.0 for p in names}, {p: 1.0 for p in names})
        if self.one and max(abs(float(new_u[p] - u[p])) for p in names) < 1e-4:
            return self.on_bounds(at, step)
        if (self.runaway_at is not None and not at.runaway
                and _reaches(u, new_u, self.runaway_at[1])):
            # The step would go more than half way to a layout without uniform flow (or past
            # it): bisect instead (safeguarded Newton).
            if (self.anchor_for(self.runaway_at[2]) is not None
                    and _distance(u, self.runaway_at[1]) < self.resolution):
                return self.edge()
            new_u = {p: 0.5 * (float(u[p]) + self.runaway_at[1][p]) for p in names}
            self.log("  the step would reach a layout without uniform flow: going half way")
        if (self.ambiguous_at is not None and not at.ambiguous
                and _reaches(u, new_u, self.ambiguous_at[1])):
            new_u = {p: 0.5 * (float(u[p]) + self.ambiguous_at[1][p]) for p in names}
            self.log("  the step would reach a layout of two regimes: going half way")
        self.move_to(new_u)
        return None

    def on_bounds(self, at: _Judged, step: _Step) -> Outcome | None:
        """One condition stuck on the bounds: settle a flow that still drifts (a smooth bed
        accelerates for tens of seconds: its n is not final), else the target lies beyond
        the bounds: measure the other extreme for the reachable range."""
        if self.unsettled(at):
            self.log(f"  on the bounds while the flow still drifts: settling this layout "
                     f"({self.settings.settle_spin_up:g} s) before judging the target")
            self.purpose = "settle"
            return None
        corner = _opposite_corner(self.values, self.names, self.gradients[0],
                                  step.residuals[0], self.lo, self.span)
        self.log(f"  the target lies beyond the bounds; measuring the opposite corner "
                 f"{_point(corner, self.names)}")
        n, other = at.conditions[0].manning_n, self.evaluate(corner, "corner").manning_n
        return Outcome(self.history, self.values, False, "unreachable",
                       (min(n, other), max(n, other)))

    def unsettled(self, at: _Judged) -> bool:
        """Whether the loop settles this layout before it stops at it: its flow (at some
        condition) still drifts and has not been settled yet."""
        return not at.measured.steady and not at.settled and self.settings.settle_spin_up > 0

    def edge(self) -> Outcome:
        """Stop at the edge of uniform flow: the anchor's n of the (first) condition that runs
        away is the lowest it reaches; the other end of its range is the roughest corner's."""
        runaway_values, _, speeding = self.runaway_at
        a_values, a_n, _ = self.anchor_for(speeding)
        k, names = int(np.argmax(speeding)), self.names
        at = "" if self.one else f" at {self.labels[k]}"
        corner = _opposite_corner(a_values, names, self.gradients[k], 1.0, self.lo, self.span)
        self.log(f"  no uniform flow found below n = {a_n[k]:.5g}{at}; measuring the roughest "
                 f"corner {_point(corner, names)}")
        other = conditions_of(self.evaluate(corner, "corner"))[k].manning_n
        held = (f"the flow holds n = {a_n[k]:.4g}, at {_point(runaway_values, names)} it still "
                if self.one else f"the flows hold {self.misses(a_n)}, at "
                f"{_point(runaway_values, names)} {_named(self.labels, speeding)} still ")
        status = (f"unreachable: no uniform flow found below n = {a_n[k]:.4g}{at}: at "
                  f"{_point(a_values, names)} {held}speeds up after settling (n keeps "
                  "falling); the layouts between are closer than the bisection's resolution "
                  "(half a difference step)")
        return Outcome(self.history, dict(a_values), False, status,
                       (float(a_n[k]), float(max(a_n[k], other))), edge=True)

    def where(self) -> str:
        """The current layout in words, with the parameters on a bound named."""
        u = self.scaled()
        at = [f"{p} at its {'lower' if u[p] <= 1e-9 else 'upper'} bound"
              for p in self.names if u[p] <= 1e-9 or u[p] >= 1 - 1e-9]
        return _point(self.values, self.names) + (f" ({', '.join(at)})" if at else "")

    def misses(self, n) -> str:
        return misses(self.labels, n, self.targets)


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
