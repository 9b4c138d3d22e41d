"""``sphks calibrate --slope S1,S2``, ``--depth H1,H2`` and ``--target-ks``: bad lists exit 2
with one line and no files; one slope or depth keeps today's calibration; eq. 7 sets each
condition's target at its depth; per-member slopes in the batch; the memory check counts the
deepest cell's batch; each depth's warm starts in the progress file; two depths x two slopes
end to end (one layout, each depth its own cell and batch, each condition's n +- 95 %
interval in the log, JSON, markdown and HDF5)."""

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
    ("--depth", "0.05,0.05", "a depth given twice"),
    ("--depth", "0.05,", "an empty item"),
    ("--depth", "-1,0.05", "-1 is not a finite number > 0"),
    ("--slope", "-0.01,0.02", "-0.01 is not in (0, 1)"),
    ("--depth", "0.05,inf", "inf is not a finite number > 0"),
])
def test_a_bad_list_exits_2_with_one_line_and_no_files(tmp_path, monkeypatch, capsys, flag,
                                                      value, why):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        # after a space: a value starting with "-" (a negative item) is the flag's too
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
    (["--set", "calibration.depths=[0.1]"], "calibration.depths"),
    (["--set", "calibration.depths=[0.1, 0.1]"], "calibration.depths"),
    (["--depth", "0.01,0.1", "--target-ks", "0.2"], "calibration.target_ks"),  # ks > 12 H at 0.01
    (["--depth", "0.08,0.1", "--set", "calibration.gradient=\"adjoint\"", "--set",
      "calibration.replicas=1"], "calibration.depths"),
    # the bounds' check at the shallowest depth: e <= H / 2 = 10 mm < the config's 12 mm
    (["--depth", "0.1,0.02"], "calibration.elevation_bounds"),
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


def _eq7(ks, H, kappa=0.41):
    """eq. 7: n = H^(1/6) / (sqrt(g) [ln(H / ks) / kappa + 8.5 - 1 / kappa])."""
    return H ** (1 / 6) / (math.sqrt(9.81) * (math.log(H / ks) / kappa + 8.5 - 1 / kappa))


def test_target_ks_sets_the_target_by_eq_7_at_the_depth():
    from sphks.cli import _calibration_overrides
    from sphks.config import calibration_settings, load

    args = _calibrate_args("--target-ks", "0.002", "--depth", "0.12")
    cfg, _ = load(QUICK_CONFIG, overrides=_calibration_overrides(args))
    settings = calibration_settings(cfg)
    assert settings.target_ks == 0.002
    assert settings.target_n == pytest.approx(_eq7(0.002, 0.12), rel=1e-12)
    assert settings.depths is None and cfg["geometry"]["depth"] == 0.12
    assert settings.conditions(0.12, 0.01) == [(0.12, 0.01, settings.target_n)]


def test_a_depth_list_gives_depth_by_depth_conditions_each_with_eq_7_at_its_depth():
    from sphks.cli import _calibration_overrides
    from sphks.config import calibration_settings, load

    args = _calibrate_args("--depth", "0.1,0.06", "--slope", "0.005,0.01", "--target-ks",
                           "0.002")
    assert args.depth == (0.1, 0.06)
    overrides = _calibration_overrides(args)
    assert "calibration.depths=[0.1, 0.06]" in overrides
    cfg, _ = load(QUICK_CONFIG, overrides=overrides)
    settings = calibration_settings(cfg)
    conditions = settings.conditions(cfg["geometry"]["depth"], cfg["geometry"]["slope"])
    # each depth's slopes together (one batch), the depths in the order given
    assert [(c.depth, c.slope) for c in conditions] == [(0.1, 0.005), (0.1, 0.01),
                                                        (0.06, 0.005), (0.06, 0.01)]
    for c in conditions:
        assert c.target_n == pytest.approx(_eq7(0.002, c.depth), rel=1e-12)
    assert conditions[0].target_n > conditions[2].target_n   # deeper: rougher n at one ks
    assert settings.target_n == conditions[2].target_n       # the smallest
    # no ks: calibration.target_n at every condition
    cfg, _ = load(QUICK_CONFIG, overrides=["calibration.depths=[0.08, 0.1]"])
    settings = calibration_settings(cfg)
    assert [tuple(c) for c in settings.conditions(0.1, 0.01)] == [
        (0.08, 0.01, settings.target_n), (0.1, 0.01, settings.target_n)]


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
    # 2 members: the end-to-end calibration below runs the same program at 0.1 m (2 slopes
    # x 1 replica), which the suite's compilation cache then compiles once
    states = jax.tree_util.tree_map(lambda x: np.stack([x] * 2), cell.case.state)
    runner = SteadyRunner(cell, slope=0.02, steps_per_chunk=100)
    mixed = runner.measure_batch(states, [layout] * 2, base, spin_up=0.0, average=0.03,
                                 slopes=[0.005, 0.02])
    alone = runner.measure_batch(states, [layout] * 2, base, spin_up=0.0, average=0.03)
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


DEPTHS, SLOPES = (0.08, 0.1), (0.005, 0.01)
CONDITIONS = [(h, s) for h in DEPTHS for s in SLOPES]   # depth by depth
REPLICAS = 1   # the ensemble's split per condition: test_a_depths_batch_splits_... below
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
def conditions(tmp_path_factory):
    """The quick cell at two depths x two slopes, one replica each (the intervals from the
    windows): per depth one batch of 2 members (the 0.1 m one the program of the batch test
    above), the depths in turn; the target sits within the 50 % tolerance of every
    condition's first n (-14 % to +14 % on this machine: no differences are needed), and
    the fresh starts confirm, or not. 24 s for the CLI run against 23 s for two slopes at
    one depth with 2 replicas each (the fixture before depth lists), on 2 shared cores
    (load about 4.5)."""
    out = tmp_path_factory.mktemp("conditions") / "cal.h5"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["calibrate", QUICK_CONFIG, "--slope", ",".join(map(str, SLOPES)),
                     "--depth", ",".join(map(str, DEPTHS)), "--target-n", "0.032",
                     "-o", str(out), *FAST])
    run = _Run(code, stdout.getvalue(), stderr.getvalue())
    return run, out, json.loads(out.with_suffix(".json").read_text())


def _label(depth, slope):
    return f"H = {depth:g} m, S = {slope:g}"


def test_two_depths_two_slopes_one_layout_each_condition_reported(conditions):
    run, out, report = conditions
    assert run.returncode in (0, EXIT_NOT_CONVERGED), run.stderr
    assert (run.returncode == 0) == report["converged"] == report["status"].startswith(
        "converged and confirmed")
    assert report["settings"]["slopes"] == list(SLOPES)
    assert report["settings"]["depths"] == list(DEPTHS)
    conditions = report["conditions"]
    assert [(c["depth"], c["slope"]) for c in conditions] == CONDITIONS
    for c in conditions:
        n = np.asarray([r["manning_n"] for r in c["confirmed_replicas"]])
        assert len(n) == REPLICAS and c["target_n"] == 0.032
        assert c["confirmed_n"] == pytest.approx(n.mean(), rel=1e-12)
        low, high = c["confirmed_interval"]
        assert low < c["confirmed_n"] < high
        assert c["confirmed_n"] - low == pytest.approx(c["relative_half_width"] * c["confirmed_n"])
        assert c["relative_error"] == pytest.approx(c["confirmed_n"] / 0.032 - 1)
        # the confirmation's flow is at its own depth: the fluid fills H at rest density
        # less the rows' share (8 of the cell's particle places)
        assert c["confirmation"]["depth"] == pytest.approx(c["depth"], rel=0.1)
        assert c["confirmation"]["condition_depth"] == c["depth"]
        assert (f"{_label(c['depth'], c['slope'])}: n = {c['confirmed_n']:.5g}"
                in report["status"])
    # the top-level confirmation is the condition furthest from the target
    worst = max(conditions, key=lambda c: abs(c["relative_error"]))
    assert report["confirmed_n"] == worst["confirmed_n"]
    # every iterate: each condition's depth, n, interval and miss; one layout for all
    for it in report["history"]:
        assert list(zip(it["condition_depth"], it["condition_slope"])) == CONDITIONS
        errors = np.asarray(it["condition_n"]) / 0.032 - 1
        assert it["condition_error"] == pytest.approx(list(errors))
        assert all(h > 0 for h in it["condition_half_width"])
        assert it["relative_error"] == it["condition_error"][int(np.argmax(np.abs(errors)))]
    # the log: the header lists the depths, each iterate's line and each condition's
    # confirmation, n +- interval
    assert "depths 0.08, 0.1 m; H = 0.08 m: " in run.stderr
    for depth, slope in CONDITIONS:
        assert f"confirmation at {_label(depth, slope)}: n = " in run.stderr
        assert f"{_label(depth, slope)}: target 0.03200; last iterate n = " in run.stdout
    assert "iter  0  e =" in run.stderr and " ± " in run.stderr.split("iter  0")[1]


def test_each_depth_is_its_own_cell_and_batch(conditions):
    """Each depth's cell has its own particle count (the deeper cell two more layers of
    fluid, 16 particles each in the 0.16 m cell at h_f = 0.01 m), its batch its slopes x
    replicas members: the final states, per depth."""
    run, out, _ = conditions
    counts = [int(run.stderr.split(f"H = {h:g} m: ")[1].split(" fluid")[0]) for h in DEPTHS]
    assert counts[1] - counts[0] == round((DEPTHS[1] - DEPTHS[0]) / 0.01) * round(0.16 / 0.01)
    with h5py.File(out) as f:
        assert "state" not in f["final"]
        for k, (depth, count) in enumerate(zip(DEPTHS, counts)):
            g = f[f"final/depth_{k}"]
            assert g.attrs["depth"] == depth
            assert g["state/position"].shape == (len(SLOPES) * REPLICAS, count, 2)


def test_two_depths_in_the_markdown_and_the_hdf5(conditions):
    _, out, report = conditions
    text = out.with_suffix(".md").read_text()
    assert "## Conditions" in text and "### Each condition's iterates" in text
    assert "| depths H (one cell and batch each) | 0.08, 0.1 m |" in text
    for c in report["conditions"]:
        assert f"| {c['depth']:g} | {c['slope']:g} | 0.03200 |" in text
        assert f"{c['confirmed_interval'][0]:.5f}, {c['confirmed_interval'][1]:.5f}" in text
    with h5py.File(out) as f:
        assert f.attrs["status"] == report["status"]
        for k, c in enumerate(report["conditions"]):
            attrs = f["conditions"][str(k)].attrs
            assert (attrs["condition_depth"], attrs["slope"]) == CONDITIONS[k]
            assert attrs["manning_n"] == c["confirmed_n"]
            assert attrs["interval_low"] == c["confirmed_interval"][0]
        assert f["history/condition_n"].shape == (len(report["history"]), len(CONDITIONS))
        assert f["history/condition_depth"][()].tolist() == [
            [h for h, _ in CONDITIONS]] * len(report["history"])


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


def test_the_memory_check_counts_the_deepest_cells_batch(tmp_path, monkeypatch, capsys):
    """Replicas that fit the 0.05 m cell's batch are refused when the list also holds
    0.1 m: the depths' batches run in turn, the largest sets the limit."""
    from sphks import resources
    from sphks.config import load

    monkeypatch.chdir(tmp_path)
    replicas = 10
    shallow = load(QUICK_CONFIG, ["geometry.depth=0.05"])[0]
    per = resources.estimate(shallow).bytes
    assert resources.estimate(load(QUICK_CONFIG)[0]).bytes > per
    monkeypatch.setattr(resources, "memory_limit", lambda: (4 * replicas * per, "available memory"))
    assert resources.replicas_limit(shallow, replicas) is None
    code = main(["calibrate", QUICK_CONFIG, "--depth", "0.05,0.1", "--set",
                 f"calibration.replicas={replicas}", "-o", str(tmp_path / "cal.h5")])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG
    assert err.startswith(f"sphks: config error: calibration.replicas = {replicas}: "), err
    assert "counted for the largest depth's batch, H = 0.1 m" in err
    assert len(err.strip().splitlines()) == 1 and list(tmp_path.iterdir()) == []


def test_each_depths_warm_starts_have_their_own_group_in_the_progress_file(tmp_path):
    """--resume with a depth list: the warm starts of cells with different particle counts
    go under /resume/depth_<k> and come back in their own shapes; a file of other depths,
    or read as one depth's, is refused."""
    from sphks.config import build_case, load
    from sphks.io.calibration_report import IN_PROGRESS, read_progress, write_report_file
    from sphks.io.checks import BadFile

    states = [build_case(load(QUICK_CONFIG, [f"geometry.depth={h}"])[0]).state for h in DEPTHS]
    assert states[0].position.shape != states[1].position.shape
    moved = [s.set(position=s.position + 0.001 * (k + 1)) for k, s in enumerate(states)]
    path = str(tmp_path / "cal.h5")
    warm = {f"depth_{k}": {"current": (0.008, 0.04, m, None), "calm": (0.007, 0.04, m, None)}
            for k, m in enumerate(moved)}
    write_report_file(path, dict(status=f"{IN_PROGRESS}: 1 iterates finished"),
                      dict(manning_n=[0.02]),
                      resume=dict(calls="[]", iterates=1, warm=warm, depths=list(DEPTHS)))
    progress = read_progress(path, states, [None, None], depths=DEPTHS)
    for k, m in enumerate(moved):
        back = progress["warm"][f"depth_{k}"]
        assert set(back) == {"current", "calm"} and back["calm"][:2] == (0.007, 0.04)
        np.testing.assert_array_equal(back["current"][2].position, m.position)
    with pytest.raises(BadFile, match="depths"):
        read_progress(path, states[1], None)
    with pytest.raises(BadFile, match=r"the depths \[0.08, 0.1\] m, not of calibration.depths"):
        read_progress(path, states, [None, None], depths=(0.06, 0.1))
    single = str(tmp_path / "one.h5")   # a progress file of one depth
    write_report_file(single, dict(status=f"{IN_PROGRESS}: 1 iterates finished"),
                      dict(manning_n=[0.02]), resume=dict(calls="[]", iterates=1,
                                                          warm=warm["depth_1"]))
    assert read_progress(single, states[1], None)["warm"]["current"][:2] == (0.008, 0.04)
    with pytest.raises(BadFile, match=r"one depth \(no depth list\)"):
        read_progress(single, states, [None, None], depths=DEPTHS)


def _flow(n, depth, velocity=0.5):
    """A steady ``SteadyFlow`` of bed-slope n ``n`` at ``depth`` (no state: nothing runs)."""
    from sphks.calibration.steady import SteadyFlow

    return SteadyFlow(manning_n=n, bulk_velocity=velocity, depth=depth, dilation=1.0,
                      hydraulic_radius=depth, bed_shear=1.0, energy_slope=0.01, friction_n=n,
                      manning_error=0.01, friction_error=0.01, velocity_drift=0.0,
                      energy_drift=0.0, steady=True, window=1.0, simulated=1.0, state=None,
                      nbrs=None, samples=())


def test_a_depths_batch_splits_its_replicas_by_slope_and_the_depths_combine():
    """Each depth's batch (``DepthBatch``): its own cell, 2 slopes x 2 replicas, the members
    condition by condition; each condition's n is the mean of its own two replicas, and the
    conditions of both depths combine into one answer: the worst condition's, with every
    condition's own in order, depth by depth (what the optimiser and the report see)."""
    from sphks.calibration import layout_cell
    from sphks.calibration.differences import conditions_of
    from sphks.calibration.loop import combined
    from sphks.calibration.measure import DepthBatch
    from sphks.calibration.ensemble import EnsembleFlow
    from sphks.config import build_case, calibration_settings, load
    from sphks.driver import Guards

    replica_n = {0.08: (0.030, 0.032, 0.040, 0.042), 0.1: (0.031, 0.033, 0.020, 0.022)}
    conditions, sizes = [], []
    for depth in DEPTHS:
        cfg = load(QUICK_CONFIG, [f"geometry.depth={depth}", "calibration.slopes=[0.005, 0.01]",
                                  "calibration.replicas=2",
                                  "calibration.objective=\"manning_n\""])[0]
        settings = calibration_settings(cfg)
        cell = layout_cell(build_case(cfg, variable_box=True))
        batch = DepthBatch(cell, settings, settings.slopes, slope=0.01, guards=Guards(),
                           smooth=False)
        assert batch.depth == depth and batch.size == 4
        assert batch.member_slopes == [0.005, 0.005, 0.01, 0.01]
        sizes.append(cell.case.n_fluid)
        each = batch.conditions(EnsembleFlow(tuple(_flow(n, depth) for n in replica_n[depth])))
        n = replica_n[depth]
        assert [c.replica_n for c in each] == [n[:2], n[2:]]
        assert [c.manning_n for c in each] == pytest.approx([np.mean(n[:2]), np.mean(n[2:])])
        conditions += each
    assert sizes[0] < sizes[1]
    answer = combined(conditions, [0.032] * 4)
    assert [c.manning_n for c in conditions_of(answer)] == pytest.approx(
        [0.031, 0.041, 0.032, 0.021])
    assert answer.manning_n == pytest.approx(0.021)   # H = 0.1 m, S = 0.01: -34 %
