"""``sphks calibrate --slope S1,S2`` and ``--target-ks``: bad lists exit 2 with one line and
no files; one slope keeps today's calibration; eq. 7 sets the target; per-member slopes in
the batch; two conditions end to end (one layout, each condition's n +- 95 % interval in
the log, JSON, markdown and HDF5)."""

import contextlib
import io
import json
import math
from typing import NamedTuple

import h5py
import numpy as np
import pytest

from sphks.cli import EXIT_CONFIG, EXIT_NOT_CONVERGED, QUICK_CONFIG, _parser, main


def _calibrate_args(*flags):
    return _parser().parse_args(["calibrate", QUICK_CONFIG, *flags])


@pytest.mark.parametrize("flag,value,why", [
    ("--slope", "0.005,,0.01", "an empty item"),
    ("--slope", "0.01,", "an empty item"),
    ("--slope", "0.01,abc", "'abc' is not a number"),
    ("--slope", "0.01,-0.02", "-0.02 is not in (0, 1)"),
    ("--slope", "0.01,0", "0 is not in (0, 1)"),
    ("--slope", "nan", "nan is not in (0, 1)"),
    ("--slope", "0.01,nan", "nan is not in (0, 1)"),
    ("--slope", "0.01,0.01", "a slope given twice"),
    ("--target-ks", "-0.001", "a number > 0"),
    ("--target-ks", "inf", "a number > 0"),
    ("--target-ks", "nan", "a number > 0"),
    ("--depth", "0.08,0.1", "one depth > 0, m"),
])
def test_a_bad_list_exits_2_with_one_line_and_no_files(tmp_path, monkeypatch, capsys, flag,
                                                      value, why):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        main(["calibrate", QUICK_CONFIG, flag, value, "-o", str(tmp_path / "cal.h5")])
    err = capsys.readouterr().err
    assert stop.value.code == EXIT_CONFIG
    assert len(err.strip().splitlines()) == 1, err
    assert f"argument {flag}: {value!r}" in err and why in err, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("flags,key", [
    (["--target-n", "0.03", "--target-ks", "0.001"], "--target-ks"),
    (["--target-ks", "2.0"], "calibration.target_ks"),   # eq. 7 gives no n: ks > 12 H
    (["--set", "calibration.slopes=[0.01]"], "calibration.slopes"),
    (["--set", "calibration.slopes=[0.01, 1.5]"], "calibration.slopes"),
    (["--slope", "0.005,0.01", "--set", "calibration.gradient=\"adjoint\"", "--set",
      "calibration.replicas=1"], "calibration.slopes"),
])
def test_conflicting_or_impossible_conditions_are_config_errors(tmp_path, monkeypatch, capsys,
                                                               flags, key):
    monkeypatch.chdir(tmp_path)
    code = main(["calibrate", QUICK_CONFIG, *flags, "-o", str(tmp_path / "cal.h5")])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG, err
    assert err.startswith(f"sphks: config error: {key}"), err
    assert len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_one_slope_is_todays_calibration_and_a_list_its_conditions():
    from sphks.cli import _calibration_overrides
    from sphks.config import calibration_settings, load

    one = _calibrate_args("--slope", "0.02")
    assert one.slope == 0.02 and _calibration_overrides(one) == ["geometry.slope=0.02"]
    cfg, _ = load(QUICK_CONFIG, overrides=_calibration_overrides(one))
    assert cfg["geometry"]["slope"] == 0.02 and calibration_settings(cfg).slopes is None
    several = _calibrate_args("--slope", "0.005,0.01,0.02")
    assert _calibration_overrides(several) == ["calibration.slopes=[0.005, 0.01, 0.02]"]
    cfg, _ = load(QUICK_CONFIG, overrides=_calibration_overrides(several))
    assert calibration_settings(cfg).slopes == (0.005, 0.01, 0.02)


def test_target_ks_sets_the_target_by_eq_7_at_the_depth():
    from sphks.cli import _calibration_overrides
    from sphks.config import calibration_settings, load

    args = _calibrate_args("--target-ks", "0.002", "--depth", "0.12")
    cfg, _ = load(QUICK_CONFIG, overrides=_calibration_overrides(args))
    settings = calibration_settings(cfg)
    # eq. 7: n = H^(1/6) / (sqrt(g) [ln(H / ks) / kappa + 8.5 - 1 / kappa]), kappa 0.41
    H, ks, kappa = 0.12, 0.002, 0.41
    n = H ** (1 / 6) / (math.sqrt(9.81) * (math.log(H / ks) / kappa + 8.5 - 1 / kappa))
    assert settings.target_ks == 0.002 and settings.target_n == pytest.approx(n, rel=1e-12)


def test_a_batch_gives_each_member_its_own_slope():
    """Members at S = 0.005 and 0.02 in one batch: the steep one equals the same member in a
    batch at 0.02 alone (the other's slope does not leak into it; float32 round-off apart:
    the batch's list rebuilds are shared), and each member's n and energy slope use its
    own slope: n = R^(2/3) S^(1/2) / V, S_f = F / (M g) from its own weight M g S."""
    import jax

    from sphks.calibration import SteadyRunner, layout_cell
    from sphks.config import build_case, load

    cfg, _ = load(QUICK_CONFIG, overrides=["run.steps_per_chunk=100"])
    cell = layout_cell(build_case(cfg, variable_box=True))
    base, layout = cell.case.params, cell.reference
    # 4 members: the end-to-end calibration below runs the same program (2 slopes x 2
    # replicas), which the suite's compilation cache then compiles once
    states = jax.tree_util.tree_map(lambda x: np.stack([x] * 4), cell.case.state)
    runner = SteadyRunner(cell, slope=0.02, steps_per_chunk=100)
    mixed = runner.measure_batch(states, [layout] * 4, base, spin_up=0.0, average=0.03,
                                 slopes=[0.005, 0.02, 0.02, 0.02])[:2]
    alone = runner.measure_batch(states, [layout] * 4, base, spin_up=0.0, average=0.03)
    gentle, steep = mixed
    # V and n to float32 round-off; the walls' mean drag (a difference of the integrated
    # wall impulse over 0.04 s) to 1e-3. A leaked slope of 0.005 would change V by
    # g (0.02 - 0.005) t ~ 1 % of it over the window.
    for name in ("bulk_velocity", "manning_n"):
        assert getattr(steep, name) == pytest.approx(getattr(alone[1], name), rel=1e-5)
    for name in ("energy_slope", "bed_shear"):
        assert getattr(steep, name) == pytest.approx(getattr(alone[1], name), rel=1e-3)
    # from the same start, the gentler slope accelerates the fluid less
    assert gentle.bulk_velocity < steep.bulk_velocity * (1 - 1e-3)
    mass = float(np.sum(cell.case.state.mass))   # the fluid's (State holds fluid only)
    for flow, slope in zip(mixed, (0.005, 0.02)):
        assert flow.manning_n == pytest.approx(
            flow.hydraulic_radius ** (2 / 3) * math.sqrt(slope) / flow.bulk_velocity, rel=1e-6)
        length = float(cell.params(layout, base).box[0])   # the layout's periodic length
        drag = flow.bed_shear * length   # 2D: wetted perimeter 1 per unit width
        assert flow.energy_slope == pytest.approx(drag / (mass * 9.81), rel=1e-4)


SLOPES = (0.005, 0.01)
REPLICAS = 2
FAST = ["--set", "calibration.initial_spin_up=0.3", "--set", "calibration.spin_up=0.1",
        "--set", "calibration.average=0.2", "--set", "calibration.confirm_spin_up=0.3",
        "--set", "run.steps_per_chunk=100", "--set", "calibration.optimise=[\"elevation\"]",
        "--set", f"calibration.replicas={REPLICAS}", "--set", "calibration.max_iterations=2",
        "--set", "calibration.tolerance=0.5", "--set", "calibration.seed=3",
        "--set", "calibration.objective=\"manning_n\"", "--set",
        "calibration.steady_tolerance=0.9"]


class _Run(NamedTuple):
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture(scope="module")
def two_slopes(tmp_path_factory):
    """The quick cell at two slopes, 2 replicas each: one batch of 4 members; the target
    sits between the two conditions' first n (-17 % and +15 % on this machine, within the
    50 % tolerance: no differences are needed), and the fresh starts confirm, or not."""
    out = tmp_path_factory.mktemp("conditions") / "cal.h5"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["calibrate", QUICK_CONFIG, "--slope", ",".join(map(str, SLOPES)),
                     "--target-n", "0.032", "-o", str(out), *FAST])
    run = _Run(code, stdout.getvalue(), stderr.getvalue())
    return run, out, json.loads(out.with_suffix(".json").read_text())


def test_two_slopes_one_layout_each_condition_reported(two_slopes):
    run, out, report = two_slopes
    assert run.returncode in (0, EXIT_NOT_CONVERGED), run.stderr
    assert (run.returncode == 0) == report["converged"] == report["status"].startswith(
        "converged and confirmed")
    assert report["settings"]["slopes"] == list(SLOPES)
    conditions = report["conditions"]
    assert [c["slope"] for c in conditions] == list(SLOPES)
    for c in conditions:
        n = np.asarray([r["manning_n"] for r in c["confirmed_replicas"]])
        assert len(n) == REPLICAS and c["target_n"] == 0.032
        assert c["confirmed_n"] == pytest.approx(n.mean(), rel=1e-12)
        low, high = c["confirmed_interval"]
        assert low < c["confirmed_n"] < high
        assert c["confirmed_n"] - low == pytest.approx(c["relative_half_width"] * c["confirmed_n"])
        assert c["relative_error"] == pytest.approx(c["confirmed_n"] / 0.032 - 1)
        assert f"S = {c['slope']:g}: n = {c['confirmed_n']:.5g}" in report["status"]
    # the top-level confirmation is the condition furthest from the target
    worst = max(conditions, key=lambda c: abs(c["relative_error"]))
    assert report["confirmed_n"] == worst["confirmed_n"]
    # every iterate: each condition's n, interval and miss; one layout for all
    for it in report["history"]:
        assert it["condition_slope"] == list(SLOPES)
        errors = np.asarray(it["condition_n"]) / 0.032 - 1
        assert it["condition_error"] == pytest.approx(list(errors))
        assert all(h > 0 for h in it["condition_half_width"])
        assert it["relative_error"] == it["condition_error"][int(np.argmax(np.abs(errors)))]
    # the log: each iterate's line and each condition's confirmation, n +- interval
    for slope in SLOPES:
        assert f"confirmation at S = {slope:g}: n = " in run.stderr
        assert f"S = {slope:g}: target 0.03200; last iterate n = " in run.stdout
    assert "iter  0  e =" in run.stderr and " ± " in run.stderr.split("iter  0")[1]


def test_two_slopes_in_the_markdown_and_the_hdf5(two_slopes):
    _, out, report = two_slopes
    text = out.with_suffix(".md").read_text()
    assert "## Conditions" in text and "### Each condition's iterates" in text
    for c in report["conditions"]:
        assert f"| {c['slope']:g} | 0.03200 |" in text
        assert f"{c['confirmed_interval'][0]:.5f}, {c['confirmed_interval'][1]:.5f}" in text
    with h5py.File(out) as f:
        assert f.attrs["status"] == report["status"]
        for k, c in enumerate(report["conditions"]):
            attrs = f["conditions"][str(k)].attrs
            assert attrs["slope"] == c["slope"] and attrs["manning_n"] == c["confirmed_n"]
            assert attrs["interval_low"] == c["confirmed_interval"][0]
        assert f["history/condition_n"].shape == (len(report["history"]), len(SLOPES))
        # the final state: every condition's replicas, stacked
        assert f["final/state/position"].shape[0] == len(SLOPES) * REPLICAS


def test_the_memory_check_counts_slopes_times_replicas(tmp_path, monkeypatch, capsys):
    """Replicas that fit for one slope are refused for three: every layout runs
    slopes x replicas members (and a difference 4 x that)."""
    from sphks import resources
    from sphks.config import load

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(resources, "memory_limit", lambda: (64 * 2**20, "available memory"))
    per = resources.estimate(load(QUICK_CONFIG)[0]).bytes
    replicas = int(64 * 2**20 // (4 * per)) // 2          # fits alone, not x 3
    assert resources.replicas_limit(load(QUICK_CONFIG)[0], replicas) is None
    code = main(["calibrate", QUICK_CONFIG, "--slope", "0.005,0.01,0.02", "--set",
                 f"calibration.replicas={replicas}", "-o", str(tmp_path / "cal.h5")])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG
    assert err.startswith(f"sphks: config error: calibration.replicas = {replicas}: "), err
    assert f"slopes x replicas = {3 * replicas} members" in err
    assert len(err.strip().splitlines()) == 1 and list(tmp_path.iterdir()) == []
