"""The log-law wall roughness k_s as the calibrated control (calibration.control).

``optimise`` on a synthetic n(k_s) in place of the steady SPH flow: the loop moves k_s
alone and converges on the target; a target below the smooth wall's n stops as
unreachable with the range the bounds give. The automatic choice, and bad control values
(config errors, exit 2, no files).
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from sphks.calibration import Measured, Settings, optimise
from sphks.calibration_settings import LOG_LAW_WALL, ROUGHNESS_SCALE, log_roughness, roughness_of
from sphks.cli import EXIT_CONFIG, QUICK_CONFIG, main

SMOOTH_N = 0.0089   # n of the smooth log-law wall in the study cell (docs/wall_shear.md)


def n_of(k_s):
    """A Strickler-like n(k_s): n0 (1 + k_s / 1 mm)^(1/6), rising and concave (k_s in m)."""
    return SMOOTH_N * (1.0 + k_s / 1e-3) ** (1.0 / 6.0)


def law(values):
    """n of the loop's values: it moves w = ln(1 + k_s / K) (``log_roughness``)."""
    return n_of(roughness_of(values["wall_roughness"]))


class Recorder:
    def __init__(self):
        self.calls = []

    def __call__(self, values, purpose):
        self.calls.append((dict(values), purpose))
        return Measured(law(values))


def wall_settings(target):
    s = Settings(target_n=target, elevation_bounds=(0.0, 0.012), spacing_bounds=(0.03, 0.06),
                 control="wall_roughness")
    return replace(s, optimise=s.moved(LOG_LAW_WALL))


START = {"elevation": 0.008, "spacing": 0.04, "wall_roughness": log_roughness(0.0)}


@pytest.mark.parametrize("target", [0.010, 0.012, 0.014])
def test_the_loop_moves_the_wall_roughness_alone_and_converges(target):
    evaluate = Recorder()
    out = optimise(evaluate, wall_settings(target), START)
    assert out.converged, out.status
    assert abs(law(out.values) - target) / target < 0.01
    # the rows stay where they were; k_s within its bounds [0, 0.2] m
    for values, _ in evaluate.calls:
        assert values["elevation"] == 0.008 and values["spacing"] == 0.04
        assert 0.0 <= roughness_of(values["wall_roughness"]) <= 0.2 * (1 + 1e-12)
    last = out.history[-1]
    assert last.wall_roughness == pytest.approx(roughness_of(out.values["wall_roughness"]))
    # the exact k_s of the target: n0 (1 + k / 1 mm)^(1/6) = target
    exact = 1e-3 * ((target / SMOOTH_N) ** 6 - 1.0)
    assert last.wall_roughness == pytest.approx(exact, rel=0.07)
    # dn/dk_s reported in 1/m (from differences in w: a chord, so only its sign is exact)
    slopes = [it.dn_dks for it in out.history if not math.isnan(it.dn_dks)]
    assert slopes and all(0.0 < g < math.inf for g in slopes)


def test_a_target_below_the_smooth_wall_is_unreachable_with_the_range():
    out = optimise(Recorder(), wall_settings(0.006), START)
    assert not out.converged and out.status == "unreachable"
    low, high = out.reachable
    assert low == pytest.approx(SMOOTH_N) and high == pytest.approx(n_of(0.2))


def test_auto_takes_the_wall_control_below_the_rows_floor_with_the_log_law_wall():
    floor = Settings.__dataclass_fields__["rows_floor_n"].default   # the study cell's
    assert floor == 0.0134
    below, above = 0.9 * floor, 1.1 * floor

    def moved(target, wall=LOG_LAW_WALL, control="auto", **more):
        return Settings(target_n=target, elevation_bounds=(0.0, 0.012),
                        spacing_bounds=(0.03, 0.06), control=control, **more).moved(wall)

    assert moved(below) == ("wall_roughness",)
    assert moved(above) == ("elevation", "spacing")
    assert moved(below, wall="lennard_jones") == ("elevation", "spacing")
    assert moved(above, control="wall_roughness") == ("wall_roughness",)
    assert moved(below, control="rows") == ("elevation", "spacing")
    # another cell's floor, set in its config (calibration.rows_floor_n)
    assert moved(above, rows_floor_n=1.2 * floor) == ("wall_roughness",)
    assert moved(below, rows_floor_n=0.8 * floor) == ("elevation", "spacing")


@pytest.mark.parametrize("sets, key", [
    (["calibration.control=\"walls\""], "calibration.control"),
    (["calibration.control=\"wall_roughness\""], "calibration.control"),   # LJ wall
    (["calibration.control=\"wall_roughness\"", "model.wall=\"lennard_jones+log_law\"",
      "calibration.wall_roughness_bounds=[0.0, 0.3]"], "calibration.wall_roughness_bounds"),
    (["calibration.wall_roughness_bounds=[0.1, 0.05]"], "calibration.wall_roughness_bounds"),
    (["calibration.gradient=\"log_law\""], "calibration.gradient"),   # the rows move
])
def test_a_bad_control_exits_2_and_writes_nothing(tmp_path, monkeypatch, capsys, sets, key):
    monkeypatch.chdir(tmp_path)
    argv = ["calibrate", QUICK_CONFIG, "--target-n", "0.012", "-o", str(tmp_path / "cal.h5")]
    for s in sets:
        argv += ["--set", s]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG, err
    assert err.startswith(f"sphks: config error: {key}"), err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_the_law_gradient_steps_without_difference_runs():
    # the SPH flow's n 4 % below the law's (docs/wall_shear.md: 2-6 %): Newton steps with the
    # law's elasticity at the measured n converge in a few iterates, no difference sides
    from sphks.physics.wall_models.log_law import roughness_elasticity, uniform_flow_velocity

    depth, slope, nu = 0.095, 0.01, 1e-6
    def n_law(k_s):
        return depth ** (2 / 3) * slope ** 0.5 / float(
            uniform_flow_velocity(k_s, depth, slope, nu))

    def evaluate(values, purpose):
        calls.append(purpose)
        return Measured(0.96 * n_law(roughness_of(values["wall_roughness"])))

    def gradient(values, n):
        k_s = roughness_of(values["wall_roughness"])
        return {"wall_roughness": n * float(roughness_elasticity(k_s, depth, slope, nu))
                * (k_s + ROUGHNESS_SCALE)}

    calls = []
    settings = replace(wall_settings(0.020), gradient="log_law")
    start = dict(START, wall_roughness=log_roughness(0.01))
    out = optimise(evaluate, settings, start, adjoint=gradient)
    assert out.converged, out.status
    assert "difference" not in calls and len(calls) <= 4
    assert out.history[0].gradient_source == "log_law"
    assert abs(out.history[-1].manning_n - 0.020) / 0.020 < settings.tolerance


def test_the_report_and_progress_lines_show_k_s_when_the_wall_moves(tmp_path):
    # a synthetic calibration of the wall control (the loop on n(k_s) above): the report's
    # table, bounds, history, plot panel and iterate lines give k_s, not the parked rows
    from sphks.calibration.lines import _iterate_line
    from sphks.calibration.records import Result
    from sphks.calibration.report import control_series, control_text, markdown
    from sphks.geometry.roughness import RoughnessLayout

    settings = replace(wall_settings(0.012), wall_roughness_bounds=(0.0, 0.05))
    out = optimise(Recorder(), settings, START)
    last = out.history[-1]
    result = Result(settings, out.history, RoughnessLayout(0.008, 0.04), last.manning_n,
                    out.converged, out.status, control="wall_roughness",
                    wall_roughness=last.wall_roughness)
    k_mm = [h.wall_roughness * 1e3 for h in out.history]
    text = markdown(result)
    assert f"| wall roughness k_s (log-law wall, rows parked) | {k_mm[-1]:.4g} mm |" in text
    assert "row elevation" not in text and "| e (mm) |" not in text
    assert "Bounds: k_s in [0, 50] mm;" in text
    header = next(line for line in text.splitlines() if line.startswith("| iter |"))
    assert "| k_s (mm) |" in header and "| dn/dk_s (1/m) |" in header
    rows = [line for line in text.splitlines() if line[:4] in {f"| {h.iteration} " for h in
                                                               out.history}]
    assert [row.split(" | ")[1] for row in rows] == [f"{k:.4g}" for k in k_mm]
    assert all(len(row.split("|")) == len(header.split("|")) for row in rows)
    assert control_series(result) == ("wall roughness (mm)", [("wall roughness k_s", "o-", k_mm)])
    assert control_text(result).startswith(f"wall roughness k_s = {k_mm[-1]:.4g} mm")
    data = result.as_dict()   # the JSON: what moved, k_s of the result and of each iterate
    assert data["control"] == "wall_roughness" and data["wall_roughness"] == last.wall_roughness
    assert [h["wall_roughness"] for h in data["history"]] == [
        h.wall_roughness for h in out.history]
    # the bed is smooth: the layout says the rows are parked, not the cell's parked e and s
    assert data["layout"] == dict(rows="parked", elevation=None, spacing=None,
                                  wall_roughness=last.wall_roughness)
    line = _iterate_line(last, 0.012, wall=True)
    assert f"k_s = {k_mm[-1]:7.4g} mm" in line and "e = " not in line and "dn/de" not in line
    # the rows' report as before
    rows_result = Result(settings, out.history, RoughnessLayout(0.008, 0.04), last.manning_n,
                         out.converged, out.status)
    assert "| row elevation e | 8.000 mm |" in markdown(rows_result)
    assert rows_result.as_dict()["layout"] == dict(rows="raised", elevation=0.008, spacing=0.04)
    assert "Bounds: e in [0, 12] mm, s in [30, 60] mm;" in markdown(rows_result)
    assert [label for label, _, _ in control_series(rows_result)[1]] == [
        "row elevation e", "row spacing s"]
    assert "e =   8.000 mm" in _iterate_line(last, 0.012)


def _iterate(k_s, dn_dks):
    """An iterate of the wall control at ``k_s`` (m) on the power law ``power_n``."""
    from sphks.calibration.records import Iterate

    required = [f for f in Iterate._fields if f not in Iterate._field_defaults]
    values = dict.fromkeys(required, 0.0)
    values.update(iteration=1, manning_n=power_n(k_s), gradient_source="log_law",
                  steady=True, runaway=False)
    return Iterate(**values, wall_roughness=k_s, dn_dks=dn_dks)


def power_n(k_s):
    """n = n0 (1 + k_s / K)^(1/6): ln n is linear in the loop's w, so one Newton step on
    ln n from an exact measurement lands on the target."""
    return SMOOTH_N * (1.0 + k_s / ROUGHNESS_SCALE) ** (1.0 / 6.0)


def _confirmed(n, target, half=0.005, verdict="single"):
    from sphks.calibration.records import Confirmation

    return Confirmation(manning_n=n, relative_error=(n - target) / target,
                        relative_half_width=half, regime_verdict=verdict)


def test_a_confirmation_off_the_target_steps_k_s_by_newton_on_ln_n():
    from sphks.calibration.confirm import confirmation_step

    settings = Settings(target_n=0.020, elevation_bounds=(0.0, 0.012), spacing_bounds=(0.03, 0.06),
                        tolerance=0.03, control="wall_roughness")
    k_iter = 0.0137
    # dn/dk_s of the power law at the iterate: n / (6 (k_s + K))
    history = [_iterate(0.010, math.nan), _iterate(k_iter, power_n(k_iter) / (6 * (
        k_iter + ROUGHNESS_SCALE)))]
    # the fresh starts read the law 3 % low at k_s = 13.7 mm (the confirmation's n is the
    # truth here): the step lands where the law gives the target
    w = log_roughness(k_iter)
    target = settings.target_n
    n_c = 0.97 * target
    moved = confirmation_step(w, _confirmed(n_c, target), history, settings)
    # with n(w) = n_c exp((w - w0) / 6): the target at w0 + 6 ln(target / n_c)
    assert moved == pytest.approx(w + 6.0 * math.log(target / n_c), rel=1e-12)
    assert roughness_of(moved) > k_iter
    # no step: within half the tolerance, two regimes, an interval wider than the tolerance,
    # no gradient in the history; and a step beyond the bounds stops at the bound
    assert confirmation_step(w, _confirmed(0.99 * target, target), history, settings) is None
    assert confirmation_step(w, _confirmed(n_c, target, verdict="ambiguous: two regimes"),
                             history, settings) is None
    assert confirmation_step(w, _confirmed(n_c, target, half=0.04), history, settings) is None
    assert confirmation_step(w, _confirmed(n_c, target), history[:1], settings) is None
    tight = replace(settings, wall_roughness_bounds=(0.0, 0.014))
    assert confirmation_step(w, _confirmed(n_c, target), history, tight) == pytest.approx(
        log_roughness(0.014))


def test_a_confirmation_with_earlier_rounds_fits_the_hdf5_report(tmp_path):
    # the earlier confirmations (a list of dicts) go to the report file as JSON text, the
    # replicas' regimes (a list of strings) joined, numbers as they are
    import json

    import h5py

    from sphks.calibration.report import hdf5_attrs

    rounds = [dict(wall_roughness=0.01366, manning_n=0.019426, half_width=0.00016,
                   relative_error=-0.0287, bulk_velocity=1.072)]
    c = dict(manning_n=0.019839, replica_n=[0.0198, 0.0199],
             replica_regimes=["no cavities", "no cavities"], rounds=rounds)
    with h5py.File(tmp_path / "r.h5", "w") as f:
        f.create_group("confirmation").attrs.update(hdf5_attrs(c))
    with h5py.File(tmp_path / "r.h5") as f:
        attrs = f["confirmation"].attrs
        assert json.loads(attrs["rounds"]) == rounds
        assert attrs["replica_regimes"] == "no cavities,no cavities"
        assert list(attrs["replica_n"]) == [0.0198, 0.0199] and attrs["manning_n"] == 0.019839


def test_the_progress_line_of_several_slopes_shows_k_s_when_the_wall_moves():
    from sphks.calibration.lines import iterate_line
    from sphks.calibration.records import ConditionIterate

    it = _iterate(0.0137, 0.3)._replace(
        elevation=0.008, spacing=0.04, conditions=tuple(
            ConditionIterate(slope, None, math.nan, n, error, 0.01, math.nan)
            for slope, n, error in ((0.005, 0.0199, -0.005), (0.01, 0.0201, 0.005))))
    wall = iterate_line(it, wall=True)
    assert "k_s =    13.7 mm" in wall and "e = " not in wall
    assert "S = 0.005: n = 0.01990 ± 1.0% (-0.50%)" in wall
    assert "e =   8.000 mm  s =  40.000 mm" in iterate_line(it)


def test_a_difference_in_the_wall_control_is_logged_in_k_s_with_dn_dw_without_a_unit():
    from sphks.calibration.lines import _difference_text

    w = (log_roughness(0.0023), log_roughness(0.044))
    text = _difference_text("wall_roughness", w, (0.014079, 0.027194), 0.004414)
    assert text.startswith("n(k_s = 2.3 mm) = 0.014079, n(k_s = 44 mm) = 0.027194 -> dn/dw = ")
    assert "per m" not in text
    assert _difference_text("elevation", (0.006, 0.008), (0.03, 0.032), 1.0).endswith(
        "dn/de = 1 per m")


def test_a_one_sided_difference_in_the_wall_control_names_the_side_in_k_s():
    """The smoother side's flow still speeds up: the difference is one-sided, from the
    iterate to the other side, and the log names the dropped side by its k_s."""
    from sphks.calibration.differences import _difference_gradient

    settings = wall_settings(0.012)
    low, high = settings.bounds("wall_roughness")
    w = log_roughness(0.01)
    lines = []

    def evaluate(values, purpose):
        k_s = roughness_of(values["wall_roughness"])
        return Measured(n_of(k_s), accelerating=k_s < 0.01)

    g, source = _difference_gradient(evaluate, settings, ("wall_roughness",),
                                     {"wall_roughness": w}, n_of(0.01), None, None,
                                     {"wall_roughness": low}, {"wall_roughness": high - low},
                                     lines.append)
    side = w - settings.fd_step * (high - low)
    assert source == "finite_difference"
    assert f"(n(k_s = {roughness_of(side) * 1e3:.4g} mm) speeds up: one-sided)" in lines[0]
    upper = w + settings.fd_step * (high - low)
    assert g["wall_roughness"] == pytest.approx(
        (n_of(roughness_of(upper)) - n_of(0.01)) / (upper - w), rel=1e-12)


def test_the_difference_sides_of_the_wall_control_run_as_one_batch_each_at_its_k_s():
    """The two sides of a k_s difference are one batch: each side's members carry that
    side's k_s (the batch's parameters are each member's, ``batch.member_params``; that a
    batch over k_s equals its members one by one is tests/test_sweep.py's)."""
    import jax

    from sphks.batch import member_params
    from sphks.calibration import layout_cell
    from sphks.calibration.measure import DepthBatch
    from sphks.calibration.resume import WarmStart
    from sphks.config import build_case, calibration_settings, load
    from sphks.driver import Guards

    cfg, _ = load("configs/quick_wall.toml", overrides=["calibration.replicas=2"])
    cell = layout_cell(build_case(cfg, variable_box=True))
    settings = calibration_settings(cfg)
    batch = DepthBatch(cell, settings, (0.01,), slope=0.01, guards=Guards(), smooth=True)
    seen = {}

    def measure_batch(states, layouts, base, **options):   # what the runner is asked
        seen.update(options, members=batch.runner._members(
            layouts, base, options["slopes"], options["roughness"]), count=len(layouts))
        return [f"flow {k}" for k in range(len(layouts))]

    batch.runner.measure_batch = measure_batch
    sides = [dict(elevation=0.008, spacing=0.04, wall_roughness=log_roughness(k_s))
             for k_s in (0.012, 0.016)]
    warm = WarmStart(jax.tree_util.tree_map(lambda x: np.stack([x] * 2), cell.case.state), None)
    flows = batch.sides(warm, cell.reference, sides)
    assert seen["count"] == 4                        # 2 sides x 2 replicas, one batch
    assert [m.wall_roughness for m in seen["members"]] == pytest.approx(
        [0.012, 0.012, 0.016, 0.016], rel=1e-12)
    assert [float(member_params(cell, m).wall_roughness) for m in seen["members"]] == (
        pytest.approx([0.012, 0.012, 0.016, 0.016], rel=1e-6))
    assert [f.flows for f in flows] == [("flow 0", "flow 1"), ("flow 2", "flow 3")]


def test_a_stop_between_one_regime_and_an_ambiguous_wall_names_both_by_k_s():
    """The wall control on a law whose replicas disagree below k_s = 4 mm, the target at
    2 mm: the loop keeps to one flow and stops between the two, naming both points by
    their k_s (it named the parked rows' e and s)."""
    def evaluate(values, purpose):
        k_s = roughness_of(values["wall_roughness"])
        return Measured(n_of(k_s), verdict="ambiguous: n bimodal" if k_s < 0.004 else "single")

    s = wall_settings(n_of(0.002))
    out = optimise(evaluate, s, dict(START, wall_roughness=log_roughness(0.01)))
    assert not out.converged
    assert out.status.startswith("stopped: the layouts between k_s = "), out.status
    assert " (one flow) and k_s = " in out.status and "e = " not in out.status
    k_one = float(out.status.split("k_s = ")[1].split(" mm")[0]) * 1e-3
    k_two = float(out.status.split("k_s = ")[2].split(" mm")[0]) * 1e-3
    assert k_two < 0.004 <= k_one
