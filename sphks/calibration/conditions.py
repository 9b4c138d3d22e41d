"""Several flow conditions at once: one roughness layout calibrated for every bed slope.

A condition is a bed slope S_c with its target n*_c (``calibration.slopes``; the targets
are all ``target_n``, or eq. 7 of the reference study at the channel's depth with
``calibration.target_ks``). Every layout is measured at all the conditions in one batch
(conditions x replicas members, ``SteadyRunner.measure_batch`` with per-member slopes);
the optimiser's ``evaluate`` answers one ``Measured`` whose ``conditions`` hold each
condition's own (``conditions_of``).

The objective is the least-squares misfit (1/2) sum_c r_c^2 with r_c = ln(n_c / n*_c), in
parameters u scaled to [0, 1] by their bounds. Each iterate takes the Gauss-Newton step
u <- u - J^+ r, J_cp = dr_c/du_p = (dn_c/dp) span_p / n_c, J^+ the pseudo-inverse
((J^T J)^-1 J^T where J has full column rank; the minimum-norm step otherwise). It goes
through the same optax chain as one condition's (``optax.sgd`` with its learning rate
injected, ``optax.clip``, ``optax.projections.projection_box``): ``gauss_newton_step``
gives the rate and the direction, for one residual exactly the single-condition step
(rate 1 / |J|^2 on r J^T), for several rate 1 on J^+ r.

Converged: every condition within the tolerance (and no condition's replicas ambiguous).
When one layout cannot meet every condition the loop stops with each condition's miss:
when the Gauss-Newton step to the best layout the linear model sees within the bounds is
shorter than the resolution (half a finite-difference step) and the model still leaves a
condition off by more than the tolerance (the misfit's minimum, or the bounds, reached).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np
import optax

from ..calibration_settings import PARAMETERS, Settings
from .calibrator import STEP_MIN_N, Iterate, Measured, Outcome, _distance, _reaches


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


def misses(slopes, n, targets) -> str:
    """Each condition's n and its relative miss, for status lines."""
    return "; ".join(f"S = {s:g}: n = {v:.5g} ({(v - t) / t:+.2%} from {t:.5g})"
                     for s, v, t in zip(slopes, n, targets))


def _condition_iterate(iteration, values, conds, targets, slopes, gradients, source,
                       wall, runaway) -> Iterate:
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
        condition_target_n=tuple(float(t) for t in targets), condition_n=tuple(n),
        condition_error=tuple(errors),
        condition_half_width=tuple(c.half_width for c in conds),
        condition_bulk_velocity=tuple(c.bulk_velocity for c in conds),
        condition_verdict=" | ".join(c.verdict or "-" for c in conds))


def iterate_line(it: Iterate) -> str:
    """The log line of an iterate of several conditions: the layout, then each condition's
    n +- its 95 % interval and its miss."""
    parts = []
    for s, n, err, half in zip(it.condition_slope, it.condition_n, it.condition_error,
                               it.condition_half_width):
        band = f" ± {half:.1%}" if math.isfinite(half) else ""
        parts.append(f"S = {s:g}: n = {n:.5f}{band} ({err:+.2%})")
    flow = " (runaway)" if it.runaway else "" if it.steady else " (drifting)"
    return (f"iter {it.iteration:2d}  e = {it.elevation * 1e3:7.3f} mm  s = "
            f"{it.spacing * 1e3:7.3f} mm  {';  '.join(parts)}{flow}  ({it.gradient_source})"
            f"  [{it.wall_seconds:.0f} s]")


def _gradients(evaluate, evaluate_many, settings, names, values, n, previous, gradients,
               lo, span, slopes, log) -> tuple[list, str]:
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
    gradients = [{} for _ in slopes]
    for k, p in enumerate(names):
        for c, s in enumerate(slopes):
            (lo_value, hi_value) = steps[p]
            m_lo, m_hi = per_side[2 * k][c], per_side[2 * k + 1][c]
            n_lo, n_hi = m_lo.manning_n, m_hi.manning_n
            if m_lo.accelerating != m_hi.accelerating:
                if m_lo.accelerating:
                    lo_value, n_lo = values[p], n[c]
                else:
                    hi_value, n_hi = values[p], n[c]
            gradients[c][p] = (n_hi - n_lo) / (hi_value - lo_value)
            log(f"  finite difference in {p} at S = {s:g}: n({steps[p][0]:.4g}) = "
                f"{m_lo.manning_n:.5g}, n({steps[p][1]:.4g}) = {m_hi.manning_n:.5g} -> "
                f"dn/d{p[0]} = {gradients[c][p]:.4g} per m")
    return gradients, "finite_difference"


def optimise_conditions(evaluate: Callable, settings: Settings, initial: dict, targets,
                        slopes, *, evaluate_many: Callable | None = None,
                        log: Callable[[str], None] = lambda line: None,
                        on_iterate: Callable[[list], None] = lambda history: None) -> Outcome:
    """``calibrator.optimise`` for several conditions (see the module docstring): the same
    callbacks and purposes ("iterate", "settle", "bisect", "difference"), each answer a
    ``Measured`` with one entry per condition in ``conditions`` (in the order of
    ``slopes`` and ``targets``). A layout where a condition's flow still speeds up below
    its target is settled once; if it still speeds up the loop stops (no bisection towards
    the edge of uniform flow, as one condition's loop does). A layout whose replicas are
    ambiguous at any condition never converges; the loop bisects back towards the last
    layout without (as one condition's loop does)."""
    names = settings.optimise
    targets = np.asarray(targets, float)
    lo = {p: settings.bounds(p)[0] for p in PARAMETERS}
    span = {p: settings.bounds(p)[1] - settings.bounds(p)[0] for p in PARAMETERS}
    resolution = 0.5 * settings.fd_step
    tolerance = settings.tolerance
    optimiser = optax.chain(optax.inject_hyperparams(optax.sgd)(learning_rate=1.0),
                            optax.clip(settings.max_step))
    values = {p: float(initial[p]) for p in PARAMETERS}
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

    def where() -> str:
        at = [f"{p} at its {'lower' if float(u[p]) <= 1e-9 else 'upper'} bound"
              for p in names if float(u[p]) <= 1e-9 or float(u[p]) >= 1 - 1e-9]
        return (f"e = {values['elevation'] * 1e3:.3g} mm, s = {values['spacing'] * 1e3:.4g} mm"
                + (f" ({', '.join(at)})" if at else ""))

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
                                               slopes, log)
        history.append(_condition_iterate(iteration, values, conds, targets, slopes,
                                          gradients, source, wallclock.perf_counter() - t0,
                                          runaway))
        log(iterate_line(history[-1]))
        on_iterate(history)
        if action == "retreat":
            ambiguous_at = (dict(values), {p: float(u[p]) for p in names})
            if _distance(single_at[1], ambiguous_at[1]) < resolution:
                return Outcome(history, dict(single_at[0]), False, (
                    f"stopped: the layouts between e = {single_at[0]['elevation'] * 1e3:.3g} "
                    f"mm, s = {single_at[0]['spacing'] * 1e3:.4g} mm (one regime) and {where()}"
                    f" (ambiguous) are closer than the bisection's resolution: "
                    f"{misses(slopes, n, targets)}"), None)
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
                f"target = {np.max(np.abs(errors)):.2%}): {misses(slopes, n, targets)}"), None)
        purpose = "iterate"
        if action == "settle":
            log(f"  still speeding up below the target at S = "
                f"{', '.join(f'{s:g}' for s, v in zip(slopes, speeding) if v)}: settling this "
                f"layout ({settings.settle_spin_up:g} s)")
            purpose = "settle"
            continue
        if action == "stop":
            which = ", ".join(f"{s:g}" for s, v in zip(slopes, speeding) if v)
            return Outcome(history, values, False, (
                f"stopped: no uniform flow at {where()} for S = {which} (still speeding up "
                f"after settling); one layout cannot meet every condition here: "
                f"{misses(slopes, n, targets)}"), None)
        previous = (dict(values), n)
        n_step = np.maximum(n, STEP_MIN_N)
        r = np.log(n_step / targets)
        J = np.array([[gradients[c][p] * span[p] / n_step[c] for p in names]
                      for c in range(len(targets))])
        if not np.all(np.isfinite(J)) or not np.any(J != 0):
            return Outcome(history, values, False, "stopped: the gradient of n vanished", None)
        rate, direction = gauss_newton_step(J, r)
        full = {p: min(max(float(u[p]) - rate * direction[k], 0.0), 1.0)
                for k, p in enumerate(names)}
        predicted = r + J @ np.array([full[p] - float(u[p]) for p in names])
        if (_distance(full, u) < resolution
                and np.any(np.abs(np.expm1(predicted)) >= tolerance)):
            best = targets * np.exp(predicted)
            return Outcome(history, values, False, (
                f"stopped: one layout cannot meet every condition: at {where()}: "
                f"{misses(slopes, n, targets)}; the least-squares misfit is at its minimum "
                f"within the bounds (the Gauss-Newton model's best: "
                f"{misses(slopes, best, targets)})"), None)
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
        f"{misses(slopes, last.condition_n, last.condition_target_n)}"), None)
