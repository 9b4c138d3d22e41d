"""The loop's gradients by measurement: each condition's dn/dp from Broyden's secant update
of its last gradient, or from central differences of the steady-state n (``differences``)."""

from __future__ import annotations

import numpy as np

from ..calibration_settings import WALL_CONTROL, roughness_of
from .lines import _difference_text
from .records import Measured


def conditions_of(measured) -> list[Measured]:
    """The per-condition ``Measured`` of an ``evaluate`` answer (itself when it has none);
    entries read back from JSON (lists) become ``Measured`` again."""
    if not measured.conditions:
        return [measured]
    return [c if isinstance(c, Measured) else Measured(*c) for c in measured.conditions]


def secant(names, values: dict, n, previous: tuple, gradients: list) -> list | None:
    """Broyden's rank-one update of each condition's gradient dn_c/dp from the step
    ``previous`` (its values and each condition's n) -> ``values`` (each condition's n
    ``n``); None when the step is empty or an update would flip a component's sign."""
    step = {p: values[p] - previous[0][p] for p in names}
    size2 = sum(v * v for v in step.values())
    if not size2 > 0:
        return None
    updated = []
    for c, g in enumerate(gradients):
        mismatch = (n[c] - previous[1][c]) - sum(g[p] * step[p] for p in names)
        updated.append({p: g[p] + mismatch * step[p] / size2 for p in names})
    if all(np.sign(u[p]) == np.sign(g[p]) for u, g in zip(updated, gradients) for p in names):
        return updated
    return None


def differences(evaluate, evaluate_many, settings, names, values: dict, n, previous, gradients,
                lo: dict, span: dict, log, labels=None) -> tuple[list, str]:
    """dn_c/dp of each condition c (``n``: each one's n at ``values``; ``gradients`` and
    ``previous``: the last gradients and the (values, n) they were taken at, or None):
    Broyden's secant update of each condition's last gradient (while no component flips
    sign), else central differences, every side measured at all conditions at once (with
    ``evaluate_many`` in one call; a side whose flow still speeds up while the other does
    not: that condition's difference is one-sided, from the iterate). ``labels``: the
    conditions' labels, named in the log lines (several conditions); None: one condition,
    whose lines name the side that speeds up. Returns (gradients, source)."""
    if gradients is not None and previous is not None:
        updated = secant(names, values, n, previous, gradients)
        if updated is not None:
            return updated, "secant"
    steps = {}
    for p in names:
        delta = settings.fd_step * span[p]
        steps[p] = (max(values[p] - delta, lo[p]), min(values[p] + delta, lo[p] + span[p]))
    sides = [dict(values, **{p: v}) for p in names for v in steps[p]]
    measured = (evaluate_many(sides, "difference") if evaluate_many is not None
                else [evaluate(side, "difference") for side in sides])
    per_side = [conditions_of(m) for m in measured]
    found = [{} for _ in n]
    for k, p in enumerate(names):
        for c in range(len(n)):
            (lo_value, hi_value), m_lo, m_hi = steps[p], per_side[2 * k][c], per_side[2 * k + 1][c]
            n_lo, n_hi = m_lo.manning_n, m_hi.manning_n
            note = ""
            # a side whose flow still speeds up has no uniform-flow n yet: one-sided instead
            if m_lo.accelerating != m_hi.accelerating:
                side = steps[p][0] if m_lo.accelerating else steps[p][1]
                where = (f"k_s = {roughness_of(side) * 1e3:.4g} mm" if p == WALL_CONTROL
                         else f"{side:.4g}")
                note = f" (n({where}) speeds up: one-sided)"
                if m_lo.accelerating:
                    lo_value, n_lo = values[p], n[c]
                else:
                    hi_value, n_hi = values[p], n[c]
            found[c][p] = (n_hi - n_lo) / (hi_value - lo_value)
            at = "" if labels is None else f" at {labels[c]}"
            text = _difference_text(p, steps[p], (m_lo.manning_n, m_hi.manning_n), found[c][p])
            log(f"  finite difference in {p}{at}: {text}{note}")
    return found, "finite_difference"


def _difference_gradient(evaluate, settings, names, values, n, previous, gradient, lo, span,
                         log, evaluate_many=None):
    """One condition's ``differences``: (dn/dp, source), ``previous`` its (values, n)."""
    found, source = differences(evaluate, evaluate_many, settings, names, values, [n],
                                None if previous is None else (previous[0], [previous[1]]),
                                None if gradient is None else [gradient], lo, span, log)
    return found[0], source
