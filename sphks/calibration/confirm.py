"""The confirmation of a calibration's layout: an ensemble of B fresh starts from the
reference cell's initial state (nothing carried over from the iterates), its fluid moving
at the last iterate's bulk velocity, run until steady (``confirm``; several conditions
``confirm_conditions``, each condition at its own V), summarised (``confirmation_summary``)
and judged (``judge_confirmation``): "converged and confirmed" only when the ensemble's mean
is within the tolerance of the target, its 95 % half-width at most the tolerance and its
replicas in one cavity regime. With the wall control and ``confirm_rounds`` > 1, a
confirmation more than half the tolerance off is followed by a Newton step on ln n from it
and fresh starts again (``confirmation_step``): the warm-started iterates settle slower than
fresh starts."""

from __future__ import annotations

import math
import time as wallclock
from dataclasses import replace

import numpy as np

from ..calibration_settings import (ROUGHNESS_SCALE, WALL_CONTROL, Settings, log_roughness,
                                    roughness_of)
from ..geometry.cell import moving_at
from .ensemble import EnsembleFlow, regime_verdict, summarise
from .lines import _label_of
from .records import ConditionConfirmation, Confirmation, Iterate, Result, Round


def confirmation_summary(flow, target: float) -> Confirmation:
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
    return Confirmation.of(out)


def confirm(result: Result, last: Iterate, group, cell, log, started: float) -> Result:
    """The confirmation of one condition: ``group``'s (``DepthBatch``) B fresh starts from
    ``cell``'s initial particles (replicas B .. 2B - 1, none of the first iterate's) at the
    last layout, moving at its V; with the wall control and ``confirm_rounds`` > 1, rounds
    of a Newton step on ln n and fresh starts again (``confirmation_step``). Returns the
    result with its confirmation, judged (``judge_confirmation``)."""
    settings, replicas = result.settings, result.settings.replicas
    wall_control = result.control == "wall_roughness"
    w, velocity, rounds = log_roughness(last.wall_roughness), last.bulk_velocity, []
    while True:
        log(f"confirming with {replicas} independent forward run{'s' * (replicas > 1)} from "
            f"the initial state at V0 = {velocity:.3f} m/s ...")
        flow, _ = group.measure({"elevation": last.elevation, "spacing": last.spacing,
                                 WALL_CONTROL: w},
                                group.fresh(moving_at(cell.case.state, velocity),
                                            replicas * (1 + len(rounds))),
                                cell.reference, settings.confirm_spin_up,
                                what="confirmation")
        c = confirmation_summary(flow, settings.target_n)
        log(f"confirmation: n = {c.manning_n:.5g} ± {c.half_width:.2g} (95 %, {replicas} "
            f"replica{'s' * (replicas > 1)}; {c.relative_error:+.2%} from the target), "
            f"n_f = {c.friction_n:.5g}, V = {c.bulk_velocity:.4g} m/s, "
            f"steady = {c.steady}, cavities {_or(c.cavity_regime, '?')} "
            f"({c.regime_verdict}), profile {c.profile_shape or 'without a verdict'}")
        moved = (confirmation_step(w, c, result.history, settings)
                 if wall_control and result.converged
                 and len(rounds) + 1 < settings.confirm_rounds else None)
        if moved is None:
            break
        rounds.append(Round(roughness_of(w), c.manning_n, c.half_width, c.relative_error,
                            c.bulk_velocity))
        log(f"the confirmation is {c.relative_error:+.2%} from the target: k_s "
            f"{roughness_of(w) * 1e3:.4g} -> {roughness_of(moved) * 1e3:.4g} mm (a Newton step "
            "on ln n from it), confirmed afresh")
        w, velocity = moved, c.bulk_velocity
    if rounds:
        c = replace(c, rounds=tuple(rounds))
        result = replace(result, wall_roughness=roughness_of(w))
    return judge_confirmation(replace(result, confirmation=c,
                                      wall_seconds=wallclock.perf_counter() - started))


def confirmation_step(w: float, c: Confirmation, history: list[Iterate], settings: Settings
                      ) -> float | None:
    """The wall control's next value of w = ln(1 + k_s / K) after the confirmation ``c``
    (``confirmation_summary``) at ``w``: a Newton step on ln n from the confirmed n,
    Delta w = ln(n* / n_c) / (d ln n / d w), with the latest dn/dk_s of the iterates
    ``history`` (d ln n / d w = dn/dk_s (k_s + K) / n, at that iterate), kept within the
    bounds. None when the confirmation needs no step (within half the tolerance) or cannot
    take one: its replicas in two regimes, its interval wider than the tolerance, or no
    usable gradient."""
    tolerance, target = settings.tolerance, settings.target_n
    if (abs(c.relative_error) <= tolerance / 2 or not c.relative_half_width <= tolerance
            or c.ambiguous):
        return None
    known = [it for it in history if math.isfinite(it.dn_dks)]
    if not known:
        return None
    it = known[-1]
    dlnn_dw = it.dn_dks * (it.wall_roughness + ROUGHNESS_SCALE) / it.manning_n
    if not (math.isfinite(dlnn_dw) and dlnn_dw > 0):
        return None
    low, high = settings.bounds(WALL_CONTROL)
    moved = min(max(w + math.log(target / c.manning_n) / dlnn_dw, low), high)
    return None if moved == w else moved


def confirm_conditions(result: Result, last: Iterate, groups: list, conditions: list,
                       log, started: float) -> Result:
    """The confirmation of several conditions: each condition's B fresh starts (moving at
    its last iterate's V) at the last layout, each depth's conditions one batch
    (``DepthBatch``), the depths in turn; the result's ``conditions`` get each one's
    ``confirmation_summary`` (with condition_depth, slope and target_n), its
    ``confirmation`` the one furthest from its target. Returns the result, judged."""
    velocities = [c.bulk_velocity for c in last.conditions]
    settings = result.settings
    replicas = settings.replicas
    log(f"confirming {len(conditions)} conditions with {replicas} independent forward "
        f"run{'s' * (replicas > 1)} each from the initial state at V0 = "
        f"{', '.join(f'{v:.3f}' for v in velocities)} m/s ...")
    values = {"elevation": last.elevation, "spacing": last.spacing,
              WALL_CONTROL: log_roughness(last.wall_roughness)}
    flows, first = [], 0
    for g in groups:
        start = g.confirmation_start(velocities[first:first + len(g.slopes)])
        first += len(g.slopes)
        flow, _ = g.measure(values, start, g.cell.reference, settings.confirm_spin_up,
                            what="confirmation")
        flows += g.split(flow)
    # condition_depth: the cell's depth geometry.depth (m); the summary's depth is the flow's
    each = tuple(ConditionConfirmation.of(confirmation_summary(f, c.target_n).as_dict(),
                                          condition_depth=c.depth, slope=c.slope,
                                          target_n=c.target_n)
                 for f, c in zip(flows, conditions))
    result = replace(result, conditions=each,
                     confirmation=max(each, key=lambda k: abs(k.relative_error)),
                     wall_seconds=wallclock.perf_counter() - started)
    for c in each:
        log(f"confirmation at {_label_of(c, settings)}: n = {c.manning_n:.5g} ± "
            f"{c.half_width:.2g} (95 %, {c.replicas} replica{'s' * (c.replicas > 1)};"
            f" {c.relative_error:+.2%} from the target {c.target_n:g}), V = "
            f"{c.bulk_velocity:.4g} m/s, steady = {c.steady}, cavities "
            f"{_or(c.cavity_regime, '?')} ({c.regime_verdict})")
    return judge_confirmation(result)


def confirmation_problems(c: Confirmation, tolerance: float) -> list[str]:
    """Why a confirmation (``confirmation_summary``) does not confirm: the ensemble mean
    more than ``tolerance`` (relative) from the target, the 95 % half-width above
    ``tolerance`` (or unknown), the replicas in two regimes; [] when it confirms."""
    problems = []
    if not abs(c.relative_error) <= tolerance:
        problems.append(f"the mean is {c.relative_error:+.1%} from the target (more than "
                        f"the tolerance {tolerance:.0%})")
    half = c.relative_half_width
    if not half <= tolerance:
        problems.append(f"the 95 % interval's half-width is {half:.1%} of n (more than the "
                        f"tolerance {tolerance:.0%})")
    if c.ambiguous:
        problems.append(f"the replicas are {c.regime_verdict}")
    return problems


def judge_confirmation(result: Result) -> Result:
    """A converged ``result`` is "converged and confirmed" only when its confirmation
    ensemble's mean is within the tolerance of the target, its 95 % half-width at most the
    tolerance and its replicas in one flow (n not bimodal; ``confirmation_problems``); otherwise
    "not confirmed", with what the confirmation found (the iterates agreed with the target,
    the fresh starts do not, or not surely enough). Returns the judged result (a new one)."""
    c, tolerance = result.confirmation, result.settings.tolerance
    if not (result.converged and c):
        return result
    if result.conditions:
        return _judge_conditions(result)
    found = (f"n = {c.manning_n:.5g} ± {c.half_width:.2g} (95 %, {c.replicas} fresh "
             f"start{'s' * (c.replicas > 1)}; {c.relative_error:+.2%} from the target "
             f"{result.settings.target_n:g})")
    problems = confirmation_problems(c, tolerance)
    if problems:
        converged = False
        status = (f"not confirmed: the iterates converged but the confirmation gives "
                  f"{found}: {'; '.join(problems)}"
                  f"{'' if c.steady else '; still drifting'}")
    else:
        converged, status = True, f"converged and confirmed: {found}; iterates {result.status}"
    if c.rounds:   # the confirmations before the last one, each followed by a step
        before = ", ".join(f"k_s = {r.wall_roughness * 1e3:.4g} mm: n = {r.manning_n:.5g} "
                           f"({r.relative_error:+.2%})" for r in c.rounds)
        status += (f"; at k_s = {result.wall_roughness * 1e3:.4g} mm after "
                   f"{len(c.rounds)} earlier confirmation"
                   f"{'s' * (len(c.rounds) > 1)} ({before})")
    return replace(result, converged=converged, status=status)


def _judge_conditions(result: Result) -> Result:
    """``judge_confirmation`` of several conditions: "converged and confirmed" only when
    every condition's confirmation confirms; else "not confirmed", with each condition's
    finding and what is wrong with those that do not."""
    tolerance = result.settings.tolerance
    found = "; ".join(
        f"{_label_of(k, result.settings)}: n = {k.manning_n:.5g} ± {k.half_width:.2g} "
        f"({k.relative_error:+.2%} from {k.target_n:g})" for k in result.conditions)
    count = result.conditions[0].replicas
    starts = f"95 %, {count} fresh start{'s' * (count > 1)} each"
    problems = [(k, confirmation_problems(k, tolerance)) for k in result.conditions]
    failed = [f"{_label_of(k, result.settings)}: {', '.join(p)}"
              f"{'' if k.steady else ', still drifting'}" for k, p in problems if p]
    if failed:
        return replace(result, converged=False, status=(
            f"not confirmed: the iterates converged but the confirmation gives {found} "
            f"({starts}): {'; '.join(failed)}"))
    return replace(result, status=f"converged and confirmed: {found} ({starts}); iterates "
                                  f"{result.status}")


def _or(value, absent: str) -> str:
    """``value``, or ``absent`` where the summary has none (None)."""
    return absent if value is None else value
