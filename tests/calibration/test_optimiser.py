"""The calibration loop on analytic resistance laws: convergence, bounds, unreachable targets.

``optimise`` only sees an ``evaluate(values, purpose)`` callback, so a known n(e, s) stands
in for the steady SPH flow: the loop must reach the target within the tolerance, stay
inside the bounds, and report an unreachable target with the range the bounds allow.
"""

import math

import pytest

from sphks.calibration import Measured, Settings, optimise

E_BOUNDS, S_BOUNDS = (0.0, 0.012), (0.03, 0.06)


def law(values):
    """A smooth, nonlinear resistance law: rises with e (saturating), falls with s."""
    e, s = values["elevation"], values["spacing"]
    return 0.022 + 0.02 * (1 - math.exp(-e / 0.006)) * (0.04 / s) ** 0.5


class Recorder:
    def __init__(self, fn=law):
        self.fn, self.calls = fn, []

    def __call__(self, values, purpose):
        self.calls.append((dict(values), purpose))
        return Measured(self.fn(values))


def settings(**kw):
    return Settings(target_n=kw.pop("target_n", 0.030), elevation_bounds=E_BOUNDS,
                    spacing_bounds=S_BOUNDS, **kw)


@pytest.mark.parametrize("target", [0.026, 0.030, 0.034])
def test_reaches_the_target_within_tolerance_and_bounds(target):
    evaluate = Recorder()
    out = optimise(evaluate, settings(target_n=target), {"elevation": 0.008, "spacing": 0.04})
    assert out.converged, out.status
    last = out.history[-1]
    assert abs(law(out.values) - target) / target < 0.01
    assert last.manning_n == pytest.approx(law(out.values))
    for values, _ in evaluate.calls:
        assert E_BOUNDS[0] <= values["elevation"] <= E_BOUNDS[1]
        assert S_BOUNDS[0] <= values["spacing"] <= S_BOUNDS[1]
    assert len(out.history) <= 6
    # finite differences once (4 sides), then secant updates
    assert sum(p == "difference" for _, p in evaluate.calls) == 4


def test_only_the_optimised_parameter_moves():
    evaluate = Recorder()
    out = optimise(evaluate, settings(optimise=("elevation",)), {"elevation": 0.008, "spacing": 0.04})
    assert out.converged
    assert all(v["spacing"] == 0.04 for v, _ in evaluate.calls)
    assert sum(p == "difference" for _, p in evaluate.calls) == 2


def test_batched_differences_give_the_same_gradient_in_one_call():
    one_by_one, batched = Recorder(), Recorder()
    batches = []

    def evaluate_many(sides, purpose):
        batches.append([dict(v) for v in sides])
        return [batched(v, purpose) for v in sides]

    s = settings(max_iterations=1, target_n=0.034)
    start = {"elevation": 0.006, "spacing": 0.04}
    a = optimise(one_by_one, s, start)
    b = optimise(batched, s, start, evaluate_many=evaluate_many)
    assert len(batches) == 1 and len(batches[0]) == 4
    assert [v for v, _ in batched.calls] == [v for v, _ in one_by_one.calls]
    assert (b.history[0].dn_de, b.history[0].dn_ds) == (a.history[0].dn_de, a.history[0].dn_ds)


def test_finite_differences_are_central_and_recorded():
    evaluate = Recorder()
    out = optimise(evaluate, settings(max_iterations=1, target_n=0.034),
                   {"elevation": 0.006, "spacing": 0.04})
    first = out.history[0]
    h = 0.15 * 0.012
    expected = (law({"elevation": 0.006 + h, "spacing": 0.04})
                - law({"elevation": 0.006 - h, "spacing": 0.04})) / (2 * h)
    assert first.dn_de == pytest.approx(expected, rel=1e-12)
    assert first.gradient_source == "finite_difference"
    assert not out.converged and out.status.startswith("not converged")


@pytest.mark.parametrize("target,corner_n", [
    (0.010, law({"elevation": 0.012, "spacing": 0.03})),   # below the smoothest layout
    (0.080, law({"elevation": 0.0, "spacing": 0.06}))])    # above the roughest layout
def test_unreachable_target_reports_the_reachable_range(target, corner_n):
    evaluate = Recorder()
    out = optimise(evaluate, settings(target_n=target, max_iterations=20),
                   {"elevation": 0.006, "spacing": 0.04})
    assert not out.converged and out.status == "unreachable" and not out.edge
    low = law({"elevation": 0.0, "spacing": 0.06})
    high = law({"elevation": 0.012, "spacing": 0.03})
    assert out.reachable == pytest.approx((low, high), rel=1e-9)
    corners = [values for values, p in evaluate.calls if p == "corner"]
    assert len(corners) == 1
    # the corner it measured is the far end of the range; the loop stopped at the near end
    assert law(corners[0]) == pytest.approx(corner_n, rel=1e-12)
    assert sorted([law(out.values), law(corners[0])]) == pytest.approx([low, high], rel=1e-9)


def test_noisy_measurements_still_converge():
    import random

    rng = random.Random(3)
    noisy = Recorder(lambda v: law(v) * (1 + 0.003 * rng.gauss(0, 1)))
    out = optimise(noisy, settings(max_iterations=12), {"elevation": 0.008, "spacing": 0.04})
    assert out.converged, out.status
    assert abs(law(out.values) - 0.030) / 0.030 < 0.02


def test_an_iterate_measured_at_n_zero_is_recorded_and_stepped_past():
    """A short window whose walls' mean drag is not positive measures n = 0 (S_f clipped
    at 0): no log of it, so the step acts as if n = STEP_MIN_N, and the loop goes on."""
    calls = []

    def evaluate(values, purpose):
        calls.append(purpose)
        return Measured(0.0 if len(calls) == 1 else law(values))

    out = optimise(evaluate, settings(max_iterations=12), {"elevation": 0.008, "spacing": 0.04})
    assert out.history[0].manning_n == 0.0
    assert out.converged, out.status
    assert abs(law(out.values) - 0.030) / 0.030 < 0.01


class DriftingSmoothBed:
    """Low layouts (e < 2 mm) read too rough and unsteady until one long spin-up has
    settled the flow: a warm-started smooth bed that is still accelerating."""

    def __init__(self):
        self.calls, self.settled = [], False

    def __call__(self, values, purpose):
        self.calls.append((dict(values), purpose))
        self.settled = self.settled or purpose == "settle"
        if values["elevation"] < 0.002 and not self.settled:
            return Measured(law(values) + 0.008, steady=False)
        return Measured(law(values), steady=True)


def test_a_drifting_flow_on_the_bounds_is_settled_before_judging_the_target():
    # The target (n = 0.0235 at e ~ 0.5 mm) lies where the unsettled flow reads n > 0.03:
    # the loop runs to the lower bound, settles that flow, finds it below the target and
    # comes back up to it instead of stopping with "unreachable".
    evaluate = DriftingSmoothBed()
    out = optimise(evaluate, settings(target_n=0.0235, max_iterations=20,
                                      optimise=("elevation",)),
                   {"elevation": 0.008, "spacing": 0.04})
    purposes = [p for _, p in evaluate.calls]
    assert "settle" in purposes and "corner" not in purposes
    assert out.converged, out.status
    assert abs(law(out.values) - 0.0235) / 0.0235 < 0.01


def test_a_settled_flow_beyond_the_target_is_unreachable():
    evaluate = DriftingSmoothBed()
    out = optimise(evaluate, settings(target_n=0.015, max_iterations=20,
                                      optimise=("elevation",)),
                   {"elevation": 0.008, "spacing": 0.04})
    assert [p for _, p in evaluate.calls].count("settle") == 1
    assert out.status == "unreachable"
    assert out.reachable[0] == pytest.approx(law({"elevation": 0.0, "spacing": 0.04}))


E_EDGE = 0.0015


class RunawayBelowEdge:
    """A bed that holds a uniform flow (n = ``law``) only for e >= 1.5 mm; smoother layouts
    keep speeding up, reading an n that falls the longer they run (the study cell's rows of
    a few mm inside the bed's Lennard-Jones range)."""

    def __init__(self):
        self.calls = []

    def __call__(self, values, purpose):
        self.calls.append((dict(values), purpose))
        if values["elevation"] < E_EDGE:
            runs = sum(v["elevation"] < E_EDGE for v, _ in self.calls)
            return Measured(0.6 * law(values) / runs, steady=False, accelerating=True)
        return Measured(law(values), steady=True)


def test_a_target_below_the_edge_of_uniform_flow_is_unreachable_with_the_edge_reported():
    # law(e = 1.5 mm) = 0.0264: 0.024 needs e ~ 0.5 mm, where the flow runs away.
    evaluate = RunawayBelowEdge()
    s = settings(target_n=0.024, max_iterations=20, optimise=("elevation",))
    out = optimise(evaluate, s, {"elevation": 0.008, "spacing": 0.04})
    assert out.status.startswith("unreachable: no uniform flow found below"), out.status
    assert not out.converged and out.edge
    # the reported layout holds a uniform flow, within half a difference step of the edge
    e = out.values["elevation"]
    assert E_EDGE <= e < E_EDGE + 0.5 * s.fd_step * 0.012
    assert out.reachable[0] == pytest.approx(law(out.values))
    assert out.reachable[1] == pytest.approx(law({"elevation": 0.012, "spacing": 0.04}))
    purposes = [p for _, p in evaluate.calls]
    assert "settle" in purposes and "bisect" in purposes
    # every runaway iterate was settled once before it was called runaway
    runaways = [it for it in out.history if it.runaway]
    assert runaways and all(it.elevation < E_EDGE for it in runaways)
    assert all(not it.runaway for it in out.history if it.elevation >= E_EDGE)
    # no gradient was taken at a runaway layout once a uniform flow above the target is known
    assert all(it.gradient_source == "none" for it in runaways)


def test_a_target_just_above_the_edge_is_reached_past_an_overshoot_into_runaway():
    # law = 0.0270 at e ~ 1.7 mm: the first Gauss-Newton step from 8 mm overshoots past
    # the edge; the loop settles, bisects back and converges.
    evaluate = RunawayBelowEdge()
    out = optimise(evaluate, settings(target_n=0.0270, max_iterations=20,
                                      optimise=("elevation",)),
                   {"elevation": 0.008, "spacing": 0.04})
    assert out.converged, out.status
    assert out.values["elevation"] >= E_EDGE
    assert abs(law(out.values) - 0.0270) / 0.0270 < 0.01
    assert any(it.runaway for it in out.history)


def test_a_difference_side_without_uniform_flow_gives_a_one_sided_difference():
    # at e = 2.5 mm the lower side (e = 0.7 mm) runs away: its n is no uniform-flow n, so
    # the gradient is the one-sided difference between the centre and the upper side
    evaluate = RunawayBelowEdge()
    s = settings(max_iterations=1, target_n=0.020, optimise=("elevation",))
    out = optimise(evaluate, s, {"elevation": 0.0025, "spacing": 0.04})
    h = s.fd_step * 0.012
    centre, upper = ({"elevation": e, "spacing": 0.04} for e in (0.0025, 0.0025 + h))
    assert out.history[0].dn_de == pytest.approx((law(upper) - law(centre)) / h, rel=1e-12)


AMBIGUOUS_BELOW = 0.004   # m: rows lower than this settle in two regimes (replicas disagree)


def two_regimes(values, purpose):
    """``law``, with the replicas of rows below ``AMBIGUOUS_BELOW`` in two regimes."""
    low = values["elevation"] < AMBIGUOUS_BELOW
    return Measured(law(values), verdict="ambiguous: 2 confined, 2 flushing" if low else "single")


def test_an_ambiguous_layout_never_converges_the_loop_keeps_to_one_regime():
    # law = 0.0266 at e = 3 mm: within tolerance there, but the replicas disagree
    target = law({"elevation": 0.003, "spacing": 0.04})
    calls = []

    def evaluate(values, purpose):
        calls.append((dict(values), purpose))
        return two_regimes(values, purpose)

    out = optimise(evaluate, settings(target_n=target, optimise=("elevation",), tolerance=0.03),
                   {"elevation": 0.008, "spacing": 0.04})
    assert not out.converged
    assert out.status.startswith("stopped: the layouts between") and "one flow" in out.status
    assert all(not it.regime_verdict.startswith("ambiguous") or it.relative_error > -1
               for it in out.history)
    ambiguous = [it for it in out.history if it.regime_verdict.startswith("ambiguous")]
    assert ambiguous                                      # it went there, and came back
    after = [v for v, p in calls if p == "bisect"]
    assert after and all(v["elevation"] > min(it.elevation for it in ambiguous) for v in after)
    # the layout it reports is the last single-regime one, at the edge of the two regimes
    assert out.values["elevation"] >= AMBIGUOUS_BELOW
    assert out.values["elevation"] - AMBIGUOUS_BELOW < 0.5 * 0.15 * 0.012 + 1e-3


def test_a_target_within_one_regime_converges_past_an_ambiguous_overshoot():
    # the first step overshoots below 4 mm (max_step 1.0); the target lies at e = 5 mm
    target = law({"elevation": 0.005, "spacing": 0.04})
    out = optimise(two_regimes, settings(target_n=target, optimise=("elevation",),
                                         max_step=1.0),
                   {"elevation": 0.012, "spacing": 0.04})
    assert out.converged, out.status
    assert out.history[-1].regime_verdict == "single"
    assert out.values["elevation"] >= AMBIGUOUS_BELOW


def test_each_iterate_is_saved_before_its_line_is_logged():
    """``on_iterate`` (the report's save) runs before the iterate's line: a kill once the
    line is out leaves that iterate in the report."""
    saved, lines = [], []

    def log(line):
        if line.startswith("iter "):
            iteration = int(line.split()[1])
            assert saved and saved[-1] == iteration + 1, (line, saved)
        lines.append(line)

    out = optimise(Recorder(), settings(), {"elevation": 0.008, "spacing": 0.04}, log=log,
                   on_iterate=lambda history: saved.append(len(history)))
    assert out.converged, out.status
    assert sum(line.startswith("iter ") for line in lines) == len(out.history) == len(saved)


def test_an_initial_gradient_replaces_the_first_central_differences():
    """calibration.initial_gradient (an atlas's interpolant): no difference side is measured,
    the first step's gradient is the one given, and the loop still converges (secant updates
    from it). The given gradient is the law's own at the start, so it is the right one."""
    start = {"elevation": 0.008, "spacing": 0.04}
    h = 1e-7
    exact = [(law(dict(start, **{p: start[p] + h})) - law(dict(start, **{p: start[p] - h})))
             / (2 * h) for p in ("elevation", "spacing")]
    evaluate = Recorder()
    out = optimise(evaluate, settings(target_n=0.030, initial_gradient=tuple(exact)), start)
    assert out.converged, out.status
    assert not [p for _, p in evaluate.calls if p == "difference"]
    assert out.history[0].gradient_source == "atlas"
    assert out.history[0].dn_de == pytest.approx(exact[0])


def test_the_adjoints_interval_over_replicas_reaches_the_iterate_and_its_line():
    """An ``adjoint`` answering a "half_width" per parameter (the mean over replicas): the
    step uses the gradient alone, each iterate records the half-widths and its line shows
    them; without them (one trajectory) the fields stay NaN and the line as it was."""
    from sphks.calibration.lines import _iterate_line
    from sphks.calibration.records import Iterate

    h = 1e-7

    def exact(v):
        return {p: (law(dict(v, **{p: v[p] + h})) - law(dict(v, **{p: v[p] - h}))) / (2 * h)
                for p in ("elevation", "spacing")}

    start = {"elevation": 0.008, "spacing": 0.04}
    with_band = optimise(Recorder(), settings(gradient="adjoint"), start, adjoint=lambda v, n: {
        **exact(v), "half_width": {"elevation": 0.4, "spacing": 0.1}})
    plain = optimise(Recorder(), settings(gradient="adjoint"), start,
                     adjoint=lambda v, n: exact(v))
    assert with_band.converged and [it.elevation for it in with_band.history] == \
        [it.elevation for it in plain.history]
    first = with_band.history[0]
    assert (first.dn_de_half_width, first.dn_ds_half_width) == (0.4, 0.1)
    assert f"dn/de = {first.dn_de:.3g} ± 0.4/m" in _iterate_line(first, 0.03)
    assert "± 95 % over the replicas" in _iterate_line(first, 0.03)
    assert math.isnan(plain.history[0].dn_de_half_width)
    assert "±" not in _iterate_line(plain.history[0], 0.03).split("V =")[1]
    assert Iterate.of_flat(first.flat()) == first   # the reports keep the new fields
