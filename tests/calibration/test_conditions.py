"""Several conditions at once (``calibration.slopes``): the least-squares Gauss-Newton loop on
synthetic resistance laws whose optimum is known in closed form.

``optimise`` sees only ``evaluate(values, purpose)``; here each condition's n is a law of
(e, s) linear in the parameters (so central differences are exact), and the loop must take
the Gauss-Newton step (J^T J)^-1 J^T r of the residuals r_c = ln(n_c / n*_c), reach a layout
that meets every condition when one exists, and stop with each condition's miss at the
least-squares optimum when none does."""

import json
import math

import numpy as np
import pytest
from scipy import optimize

from sphks.calibration import Measured, Settings, optimise
from sphks.calibration.differences import conditions_of
from sphks.calibration.loop import combined, gauss_newton_step
from sphks.calibration.resume import Replay

E_BOUNDS, S_BOUNDS = (0.0, 0.012), (0.03, 0.06)
SPAN = {"elevation": E_BOUNDS[1] - E_BOUNDS[0], "spacing": S_BOUNDS[1] - S_BOUNDS[0]}
START = {"elevation": 0.006, "spacing": 0.045}
SLOPES = (0.005, 0.02)
# n_c = a_c + b_c e + d_c s: rows raise n, wider spacing lowers it, each slope its own way
LAWS = [(0.024, 1.0, -0.10), (0.018, 1.6, -0.05)]


def law(c, values):
    a, b, d = LAWS[c]
    return a + b * values["elevation"] + d * values["spacing"]


class Conditions:
    """``evaluate`` of the synthetic conditions: one ``Measured`` with one entry each."""

    def __init__(self, laws=LAWS, targets=None):
        self.laws, self.calls = laws, []
        self.targets = targets

    def __call__(self, values, purpose):
        self.calls.append((dict(values), purpose))
        each = [Measured(a + b * values["elevation"] + d * values["spacing"])
                for a, b, d in self.laws]
        return combined(each, self.targets)


def each(it, field):
    """Each condition's ``field`` of an iterate (``Iterate.conditions``)."""
    return tuple(getattr(c, field) for c in it.conditions)


def settings(**kw):
    return Settings(target_n=0.03, elevation_bounds=E_BOUNDS, spacing_bounds=S_BOUNDS,
                    slopes=SLOPES, **kw)


def test_the_step_is_the_gauss_newton_step_of_every_residual():
    rng = np.random.default_rng(4)
    for conditions, parameters in ((2, 2), (3, 2), (3, 1)):
        J, r = rng.normal(size=(conditions, parameters)), rng.normal(size=conditions)
        rate, direction = gauss_newton_step(J, r)
        analytic = np.linalg.solve(J.T @ J, J.T @ r)
        assert rate * direction == pytest.approx(analytic, rel=1e-10, abs=1e-12)
    # one residual: the single-condition step, rate 1 / |J|^2 on r J^T (minimum norm)
    J, r = rng.normal(size=(1, 2)), rng.normal(size=1)
    rate, direction = gauss_newton_step(J, r)
    assert rate == pytest.approx(1 / np.sum(J**2)) and direction == pytest.approx(r[0] * J[0])
    assert rate * direction == pytest.approx(np.linalg.pinv(J) @ r)


def test_the_loop_takes_that_step_from_exact_differences():
    targets = (0.028, 0.0288)   # met at e = 8 mm, s = 40 mm
    evaluate = Conditions(targets=targets)
    out = optimise(evaluate, settings(max_iterations=2, max_step=1.0), START,
                   targets=targets, slopes=SLOPES)
    first, second = out.history[:2]
    n = np.array([law(c, START) for c in range(2)])
    J = np.array([[LAWS[c][1] * SPAN["elevation"] / n[c], LAWS[c][2] * SPAN["spacing"] / n[c]]
                  for c in range(2)])
    step = -np.linalg.solve(J.T @ J, J.T @ np.log(n / np.array(targets)))
    assert second.elevation == pytest.approx(START["elevation"] + step[0] * SPAN["elevation"],
                                             rel=1e-9)
    assert second.spacing == pytest.approx(START["spacing"] + step[1] * SPAN["spacing"], rel=1e-9)
    # the central differences are exact for these laws: dn_c/de = b_c
    assert first.gradient_source == "finite_difference"
    assert each(first, "manning_n") == pytest.approx(tuple(n))
    assert sum(p == "difference" for _, p in evaluate.calls) == 4   # 4 sides, all conditions


def test_two_conditions_converge_to_the_layout_that_meets_both():
    targets = (0.028, 0.0288)   # met at e = 8 mm, s = 40 mm
    # the layout meeting both: the 2 x 2 linear system of the laws
    A = np.array([[LAWS[c][1], LAWS[c][2]] for c in range(2)])
    exact = np.linalg.solve(A, np.array(targets) - np.array([LAWS[c][0] for c in range(2)]))
    assert E_BOUNDS[0] < exact[0] < E_BOUNDS[1] and S_BOUNDS[0] < exact[1] < S_BOUNDS[1]
    out = optimise(Conditions(targets=targets), settings(tolerance=1e-4), START,
                   targets=targets, slopes=SLOPES)
    assert out.converged, out.status
    assert out.status.startswith("converged: every condition within")
    last = out.history[-1]
    assert all(abs(e) < 1e-4 for e in each(last, "error"))
    assert out.values["elevation"] == pytest.approx(exact[0], rel=1e-3)
    assert out.values["spacing"] == pytest.approx(exact[1], rel=1e-3)
    assert len(out.history) <= 6
    # the per-condition record: slopes, targets, n and errors of every iterate
    for it in out.history:
        assert each(it, "slope") == SLOPES and each(it, "target_n") == targets
        n = [law(c, {"elevation": it.elevation, "spacing": it.spacing}) for c in range(2)]
        assert each(it, "manning_n") == pytest.approx(tuple(n))
        assert each(it, "error") == pytest.approx(tuple((v - t) / t for v, t in zip(n, targets)))
        worst = int(np.argmax(np.abs(each(it, "error"))))
        assert it.manning_n == each(it, "manning_n")[worst]


def test_no_layout_meets_both_the_loop_stops_at_the_least_squares_optimum():
    # rows only (s fixed): the slopes pull e apart; the misfit's minimum in e is interior
    targets = (0.030, 0.036)
    s = START["spacing"]

    def misfit(e):
        return sum(math.log(law(c, {"elevation": e, "spacing": s}) / t) ** 2
                   for c, t in enumerate(targets))

    best = optimize.minimize_scalar(misfit, bounds=E_BOUNDS, method="bounded",
                                    options=dict(xatol=1e-10)).x
    errors_at_best = [law(c, {"elevation": best, "spacing": s}) / t - 1
                      for c, t in enumerate(targets)]
    assert min(errors_at_best) < -0.01 < 0.01 < max(errors_at_best)   # both miss, each its way
    cfg = settings(optimise=("elevation",), tolerance=0.01)
    out = optimise(Conditions(targets=targets), cfg, START, targets=targets, slopes=SLOPES)
    assert not out.converged
    assert out.status.startswith("stopped: one layout cannot meet every condition"), out.status
    for slope in SLOPES:
        assert f"S = {slope:g}: n = " in out.status
    # stopped within the resolution (half a difference step) of the optimum
    assert abs(out.values["elevation"] - best) <= 0.5 * cfg.fd_step * SPAN["elevation"]
    last = out.history[-1]
    assert np.sign(last.conditions[0].error) != np.sign(last.conditions[1].error)
    # the stop rests on measured differences, not on the secant estimate
    assert last.gradient_source == "finite_difference" and len(out.history) > 1


def test_targets_beyond_the_bounds_stop_on_the_bound_with_each_miss():
    targets = (0.05, 0.06)   # both above what e <= 12 mm gives
    out = optimise(Conditions(targets=targets), settings(optimise=("elevation",)), START,
                   targets=targets, slopes=SLOPES)
    assert not out.converged
    assert out.values["elevation"] == pytest.approx(E_BOUNDS[1])
    assert "elevation at its upper bound" in out.status, out.status
    last = out.history[-1]
    assert all(e < -0.01 for e in each(last, "error"))


def test_an_answer_of_several_conditions_survives_the_resume_record():
    """``--resume`` replays recorded answers through JSON: each condition's ``Measured``
    comes back equal."""
    answer = combined([Measured(0.03, steady=True, replica_n=(0.029, 0.031), verdict="single"),
                       Measured(0.02, steady=False, verdict="ambiguous: two regimes")],
                      (0.031, 0.029))
    replay = Replay()
    live = replay.wrap("evaluate", lambda v, p: answer, lambda m: Measured(*m))(
        {"elevation": 0.01}, "iterate")
    again = Replay(json.loads(replay.text())).wrap("evaluate", None, lambda m: Measured(*m))(
        {"elevation": 0.01}, "iterate")
    for one in (live, again):
        parts = conditions_of(one)
        assert [p.manning_n for p in parts] == [0.03, 0.02]
        assert list(parts[0].replica_n) == [0.029, 0.031]
        assert one.ambiguous and not one.steady   # ambiguous when any condition is
        assert one.manning_n == 0.02              # the condition furthest from its target


def test_a_layout_ambiguous_at_one_condition_never_converges():
    """Where one condition's replicas settle in two regimes (here: rows above 9.5 mm at
    S = 0.02) the layout cannot converge, even where both n meet their targets (10 mm):
    the loop bisects back towards the last single-regime layout and stops between."""
    s = START["spacing"]
    targets = tuple(law(c, {"elevation": 0.010, "spacing": s}) for c in range(2))

    def evaluate(values, purpose):
        each = [Measured(law(c, values), verdict="single") for c in range(2)]
        if values["elevation"] > 0.0095:
            each[1] = each[1]._replace(verdict="ambiguous: two regimes")
        return combined(each, targets)

    out = optimise(evaluate, settings(optimise=("elevation",)), START, targets=targets,
                   slopes=SLOPES)
    assert not out.converged
    assert out.status.startswith("stopped: the layouts between"), out.status
    assert out.values["elevation"] <= 0.0095
    assert any(it.elevation > 0.0095 and it.regime_verdict.startswith("ambiguous")
               for it in out.history)
    assert all(it.conditions[1].verdict.startswith("ambiguous") ==
               (it.elevation > 0.0095) for it in out.history)


def test_each_iterate_of_several_conditions_is_saved_before_its_line_is_logged():
    targets = (0.028, 0.0288)
    saved, logged = [], []

    def log(line):
        if line.startswith("iter "):
            assert saved and saved[-1] == int(line.split()[1]) + 1, (line, saved)
            logged.append(line)

    out = optimise(Conditions(targets=targets), settings(), START, targets=targets,
                   slopes=SLOPES, log=log, on_iterate=lambda history: saved.append(len(history)))
    assert out.converged, out.status
    assert len(logged) == len(out.history) == len(saved)


E_EDGE = 0.004   # m: below it the flow at S = 0.02 keeps speeding up


class RunawayAtTheSteepSlope(Conditions):
    """``Conditions``, but at S = 0.02 rows lower than ``E_EDGE`` hold no uniform flow: the
    flow keeps speeding up, reading an n that falls the longer it runs."""

    def __call__(self, values, purpose):
        self.calls.append((dict(values), purpose))
        each = [Measured(law(c, values)) for c in range(2)]
        if values["elevation"] < E_EDGE:
            runs = sum(v["elevation"] < E_EDGE for v, _ in self.calls)
            each[1] = Measured(0.6 * law(1, values) / runs, steady=False, accelerating=True)
        return combined(each, self.targets)


def test_a_runaway_condition_bisects_towards_the_anchor_and_stops_at_the_edge():
    """The same rule as one condition's: the layout meeting both targets (e = 2 mm) lies
    where the flow at S = 0.02 runs away; the loop settles it, bisects towards the last
    layout where no condition ran away (S = 0.02 above its target there) and stops at the
    edge of uniform flow with the reachable range of the condition that runs away."""
    s = START["spacing"]
    targets = tuple(law(c, {"elevation": 0.002, "spacing": s}) for c in range(2))
    evaluate = RunawayAtTheSteepSlope(targets=targets)
    cfg = settings(optimise=("elevation",), max_iterations=30)
    out = optimise(evaluate, cfg, START, targets=targets, slopes=SLOPES)
    assert not out.converged and out.edge
    assert out.status.startswith("unreachable: no uniform flow found below n = "), out.status
    assert " at S = 0.02: at e = " in out.status and "S = 0.02 still speeds up" in out.status
    e = out.values["elevation"]
    assert E_EDGE <= e < E_EDGE + 0.5 * cfg.fd_step * SPAN["elevation"]
    assert out.reachable[0] == pytest.approx(law(1, out.values))
    assert out.reachable[1] == pytest.approx(law(1, {"elevation": E_BOUNDS[1], "spacing": s}))
    purposes = [p for _, p in evaluate.calls]
    assert "settle" in purposes and "bisect" in purposes and purposes[-1] == "corner"
    runaways = [it for it in out.history if it.runaway]
    assert runaways and all(it.elevation < E_EDGE for it in runaways)
    assert all(not it.runaway for it in out.history if it.elevation >= E_EDGE)


def test_a_difference_side_speeding_up_at_one_condition_is_one_sided_and_logged():
    from sphks.calibration.differences import differences

    targets = (0.03, 0.03)
    evaluate, lines = RunawayAtTheSteepSlope(targets=targets), []
    values = {"elevation": 0.005, "spacing": START["spacing"]}
    n = [law(c, values) for c in range(2)]
    cfg = settings(optimise=("elevation",))
    found, source = differences(evaluate, None, cfg, ("elevation",), values, n, None, None,
                                {"elevation": E_BOUNDS[0]}, {"elevation": SPAN["elevation"]},
                                lines.append, ["S = 0.005", "S = 0.02"])
    h = cfg.fd_step * SPAN["elevation"]
    assert source == "finite_difference"
    assert found[1]["elevation"] == pytest.approx(LAWS[1][1], rel=1e-9)   # centre to upper
    assert found[0]["elevation"] == pytest.approx(LAWS[0][1], rel=1e-9)   # central
    assert lines[1].startswith("  finite difference in elevation at S = 0.02: ")
    assert lines[1].endswith(f"(n({values['elevation'] - h:.4g}) speeds up: one-sided)")
    assert "one-sided" not in lines[0]


def test_several_conditions_record_dn_dks_when_the_wall_moves():
    from dataclasses import replace

    from sphks.calibration_settings import LOG_LAW_WALL, log_roughness, roughness_of

    def evaluate(values, purpose):
        k_s = roughness_of(values["wall_roughness"])
        return combined([Measured(f * 0.0089 * (1 + k_s / 1e-3) ** (1 / 6)) for f in (1, 1.1)],
                        targets)

    targets = (0.012, 0.0125)
    cfg = settings(control="wall_roughness", max_iterations=1)
    cfg = replace(cfg, optimise=cfg.moved(LOG_LAW_WALL))
    out = optimise(evaluate, cfg, dict(START, wall_roughness=log_roughness(0.002)),
                   targets=targets, slopes=SLOPES)
    first = out.history[0]
    # the worst condition's (S = 0.005, 11 % low): 0.0089 / 6 (1 + k_s / 1 mm)^(-5/6) / 1 mm,
    # by a central difference in w
    assert first.conditions[0].error < first.conditions[1].error < 0
    assert first.dn_dks == pytest.approx(0.0089 / 6 * (1 + 0.002 / 1e-3) ** (-5 / 6) / 1e-3,
                                         rel=0.02)
