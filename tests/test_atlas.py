"""The atlas: the flow-state verdict on synthetic members, the grid's checks, the lookup
against a synthetic atlas with a known answer, a tiny atlas end to end (1 x 2 layouts, short
windows) and its resume after SIGKILL, which gives the same file."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from sphks.analysis.atlas_map import AtlasMap
from sphks.atlas import NONE, ONE, STATES, TWO, MemberFlow, flow_state
from sphks.atlas.grid import batches_of, members_of, points_of
from sphks.cli import QUICK_CONFIG, main
from sphks.config import atlas_settings, loads
from sphks.io.atlas_file import read_atlas_file

RNG = np.random.default_rng(20261222)


def _members(n_by_start, error=0.005, replicas=3, spread=0.005, **flags):
    return [MemberFlow(j, n * (1 + spread * RNG.normal()), error, "flushing",
                       flags.get("steady", True), flags.get("speeding_up", False))
            for j, n in enumerate(n_by_start) for _ in range(replicas)]


def test_starts_that_agree_are_one_flow():
    state = flow_state(_members([0.030, 0.0301]), agreement=0.03)
    assert state.state == ONE
    assert state.n.mean == pytest.approx(0.03005, rel=0.01)
    assert state.hysteresis < 0.03


def test_steady_starts_far_apart_are_two_flows():
    # the quick cell's 4 mm rows (2026-12-21): 0.033 from a slow start, 0.0245 from a fast one
    state = flow_state(_members([0.033, 0.0245]), agreement=0.03)
    assert state.state == TWO
    assert state.hysteresis == pytest.approx((0.033 - 0.0245) / 0.02875, rel=0.05)


def test_starts_apart_while_drifting_have_not_met():
    state = flow_state(_members([0.033, 0.0245], steady=False), agreement=0.03)
    assert state.state == NONE and "not met" in state.reason


def test_a_runaway_member_is_no_uniform_flow():
    members = _members([0.010, 0.010])
    members[-1] = members[-1]._replace(steady=False, speeding_up=True)
    state = flow_state(members, agreement=0.03)
    assert state.state == NONE and "speed up" in state.reason


def test_a_bimodal_replica_spread_is_two_flows_and_a_label_split_is_not():
    split = [MemberFlow(0, n, 0.002, "confined" if n > 0.03 else "flushing", True, False)
             for n in (0.0330, 0.0331, 0.0332, 0.0250, 0.0251, 0.0252)]
    assert flow_state(split, agreement=0.03).state == TWO
    # the 2026-12-22 case: regimes differ, n one unimodal spread -> one flow, mixed regimes
    mixed = [MemberFlow(0, n, 0.01, regime, True, False) for n, regime in
             zip((0.0331, 0.0345, 0.0337, 0.0344, 0.0340, 0.0335),
                 ("confined", "confined", "flushing", "flushing", "flushing", "flushing"))]
    state = flow_state(mixed, agreement=0.03)
    assert state.state == ONE and state.regimes.startswith("mixed regimes")


def test_an_unstable_member_is_no_uniform_flow_and_its_n_is_left_out():
    members = _members([0.02, 0.02])
    members[0] = members[0]._replace(n=math.nan, unstable=True)
    state = flow_state(members, agreement=0.03)
    assert state.state == NONE and "unstable" in state.reason
    assert math.isfinite(state.n.mean) and len(state.starts) == 2


GRID = ["atlas.elevation=[0.006,0.01]", "atlas.spacing=[0.08,0.16]", "atlas.slope=[0.01]"]


def test_points_members_and_batches_of_the_grid():
    settings = atlas_settings(loads(open(QUICK_CONFIG).read(), GRID[:2] + ["atlas.slope=[0.01,0.02]"]))
    points = points_of(settings)
    assert len(points) == 2 * 2 * 2
    members = members_of(settings, points, replicas=3)
    assert len(members) == 8 * 2 * 3
    # the starts: the Manning velocities of n = 0.04 and 0.015 at each point's H and S
    slow, fast = settings.starts(0.02, 0.1)
    assert slow == pytest.approx(0.1 ** (2 / 3) * 0.02 ** 0.5 / 0.04)
    assert fast == pytest.approx(0.1 ** (2 / 3) * 0.02 ** 0.5 / 0.015)
    batches = batches_of(members, points, 5)
    assert sorted(k for b in batches for k in b) == list(range(len(members)))
    assert max(len(b) for b in batches) == 5


@pytest.mark.parametrize("setting, key", [
    ("atlas.spacing=[0.05]", "atlas.spacing"),          # does not divide the 0.16 m cell
    ("atlas.spacing=[0.004, 0.16]", "atlas.spacing"),   # below the boundary spacing
    ("atlas.elevation=[0.006, 0.06]", "atlas.elevation"),   # above half the depth
    ("atlas.elevation=[0.01, 0.006]", "atlas.elevation"),   # not increasing
    ("atlas.elevation=[]", "atlas.elevation"),              # empty
    ("atlas.batch=100000", "atlas.batch"),                  # more than memory holds
])
def test_a_bad_grid_is_one_line_and_no_files(setting, key, tmp_path, capsys):
    out = tmp_path / "a.h5"
    code = main(["atlas", QUICK_CONFIG, *[f"--set={g}" for g in GRID], f"--set={setting}",
                 "--set=case.spacing=0.0005" if key == "atlas.batch" else "--set=run.cores=0",
                 "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0], err
    assert not list(tmp_path.iterdir())


def _synthetic_points(slopes=(0.01, 0.02), two_flows=((0.004, 0.04),)):
    """A 3 x 3 grid with n = 0.01 + 2 e + 0.004 ln(s / 0.04) (+0.002 at S = 0.02), half-width
    1 % of n; the layouts ``two_flows`` are two flows at every slope."""
    rows = []
    for slope in slopes:
        for e in (0.004, 0.008, 0.012):
            for s in (0.04, 0.08, 0.16):
                n = 0.01 + 2 * e + 0.004 * math.log(s / 0.04) + (0.002 if slope == 0.02 else 0)
                rows.append(dict(depth_nominal=0.1, slope=slope, elevation=e, spacing=s,
                                 manning_n=n, manning_half_width=0.01 * n,
                                 flow_state=TWO if (e, s) in two_flows else ONE))
    return {k: [r[k] for r in rows] for k in rows[0]}


def test_the_lookup_finds_the_layouts_of_a_known_interpolant():
    atlas = AtlasMap(_synthetic_points())
    target = 0.01 + 2 * 0.010 + 0.004 * math.log(2.0)   # e = 10 mm at s = 80 mm, S = 0.01
    found = atlas.candidates(target, slope=0.01)
    hit = [c for c in found if c.spacing == pytest.approx(0.08)]
    assert len(hit) == 1 and hit[0].elevation == pytest.approx(0.010, rel=1e-9)
    for c in found:   # every candidate reproduces the target under the exact law
        exact = 0.01 + 2 * c.elevation + 0.004 * math.log(c.spacing / 0.04)
        assert exact == pytest.approx(target, rel=1e-9)
    # the edge from the two-flows corner (4 mm, 40 mm) gives none
    low = 0.01 + 2 * 0.006
    assert not [c for c in atlas.candidates(low, slope=0.01) if c.spacing == pytest.approx(0.04)]
    # between the slopes, n is linear in ln S: at the geometric mean, half the 0.002 offset
    mid = atlas.sheet(0.1, math.sqrt(0.01 * 0.02))
    assert mid.n[1, 1] == pytest.approx(0.01 + 0.016 + 0.004 * math.log(2) + 0.001)
    # the lowest one-flow n is (4 mm, 80 mm): (4 mm, 40 mm) is two flows
    assert atlas.reachable(0.1, 0.01) == pytest.approx(
        (0.018 + 0.004 * math.log(2), 0.034 + 0.004 * math.log(4)))
    grad = atlas.gradient(atlas.sheet(0.1, 0.01), 0.010, 0.08)
    assert grad["elevation"] == pytest.approx(2.0)


def _synthetic_file(path, config_text="", overrides="[]"):
    """An atlas file holding ``_synthetic_points`` (as if made from ``config_text``)."""
    points = _synthetic_points()
    with h5py.File(path, "w") as f:
        f.attrs.update(format="sphks-atlas", config=config_text, overrides=overrides,
                       settings="{}", grid="[]", batches="[[0]]", capacities="{}",
                       provenance="{}", done=1, complete=True)
        for k, v in points.items():
            f[f"points/{k}"] = np.asarray([str(x).encode() for x in v]) if isinstance(
                v[0], str) else np.asarray(v, float)
    return points


def test_a_lookup_outside_the_atlas_names_the_flag_and_the_range(tmp_path, capsys):
    path = tmp_path / "synthetic.h5"
    _synthetic_file(path)
    assert main(["atlas", str(path), "--target-n", "0.2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--target-n" in err and "0.0208 - 0.0395" in err
    assert main(["atlas", str(path), "--target-n", "0.03", "--slope", "0.05"]) == 2
    assert "--slope" in capsys.readouterr().err
    assert main(["atlas", str(path), "--target-n", "0.03"]) == 0
    assert "layouts" in capsys.readouterr().out


def test_the_lookup_lists_by_slope_and_says_which_layout_is_a_grid_point(tmp_path, capsys):
    path = tmp_path / "synthetic.h5"
    _synthetic_file(path)
    target = 0.01 + 2 * 0.008 + 0.004 * math.log(2.0)   # the grid point (8 mm, 80 mm), S = 0.01
    assert main(["atlas", str(path), "--target-n", f"{target:.6f}"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()[1:]
    slopes = [float(line.split("S = ")[1].split()[0]) for line in lines]
    assert slopes == sorted(slopes) and set(slopes) == {0.01, 0.02}
    points = [line for line in lines if "a grid point" in line]
    assert len(points) == 1 and "S = 0.01 " in points[0] and "e =   8.00 mm" in points[0]
    assert "s =  80.00 mm" in points[0]
    assert all("between e/s = " in line for line in lines if line not in points)


def test_a_ks_lookup_outside_the_atlas_says_the_n_it_stands_for(tmp_path, capsys):
    from sphks.hydraulic_laws import n_from_ks_loglaw

    path = tmp_path / "synthetic.h5"
    _synthetic_file(path)
    assert main(["atlas", str(path), "--target-ks", "0.002"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    n = n_from_ks_loglaw(0.002, 0.1)
    assert n < 0.0208   # below the one-flow range: no layout
    assert len(err) == 1 and "--target-ks = 0.002" in err[0]
    assert f"(n {n:.4f} at H = 0.1 m by eq. 7)" in err[0] and "0.0208 - 0.0395" in err[0]


def test_a_lookup_names_what_is_wrong_with_its_file(tmp_path, capsys):
    """A damaged atlas, another sphks file or a missing one: one line naming the file and
    what it is, not "not a config"; the lookup's flags: one of --target-n, --target-ks."""
    good = tmp_path / "atlas.h5"
    _synthetic_file(good)
    damaged = tmp_path / "damaged.h5"
    damaged.write_bytes(good.read_bytes()[:2000])
    other = tmp_path / "run.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "sphks-run"
    for path, why in ((damaged, "damaged"), (other, "'sphks-run'"),
                      (tmp_path / "none.h5", "no such file")):
        for flags in (["--target-n", "0.03"], []):
            assert main(["atlas", str(path), *flags]) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and str(path) in err[0] and why in err[0], err
            assert "not a config" not in err[0]
    assert main(["atlas", str(good)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--target-n" in err and "--target-ks" in err and "None" not in err
    assert main(["atlas", str(good), "--target-n", "0.03", "--target-ks", "0.001"]) == 2
    assert "not both" in capsys.readouterr().err


def test_an_unfinished_atlas_says_the_command_that_continues_it(tmp_path, capsys):
    """The lookup and --start-from on an unfinished atlas print the resume command with the
    atlas's own --set values, quoted for the shell: pasted, it parses back to them."""
    import shlex

    from sphks.cli import _parser

    overrides = ["atlas.elevation=[0.006, 0.01]", "calibration.replicas=1"]
    path = tmp_path / "unfinished.h5"
    _synthetic_file(path, overrides=json.dumps(overrides))
    with h5py.File(path, "a") as f:
        f.attrs.update(complete=False, done=1, batches="[[0], [1]]")
    for command in (["atlas", str(path), "--target-n", "0.03"],
                    ["calibrate", QUICK_CONFIG, "--start-from", str(path)]):
        assert main(command) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "1 of 2 batches" in err[0], err
        pasted = shlex.split(err[0].split("continue it first: sphks ")[1])
        args = _parser().parse_args([QUICK_CONFIG if a == "CONFIG" else a for a in pasted])
        assert args.command == "atlas" and args.overrides == overrides
        assert args.resume == str(path)


def test_the_reports_transfer_command_runs_on_a_preset_config(tmp_path):
    """The report's command for one layout's block and particles works on a config of the
    study's preset rows (R4) too, and writes that layout's rows in the atlas's cell."""
    import shlex

    from sphks.atlas.report import TRANSFER

    config = os.path.join(os.path.dirname(QUICK_CONFIG), "study", "R4_S001.toml")
    out = tmp_path / "layout.csv"
    command = shlex.split(TRANSFER.replace("CONFIG", config).replace("=e ", "=0.01 ")
                          .replace("=s ", "=0.16 ").replace("layout.csv", str(out)))
    assert command[0] == "sphks" and main(command[1:]) == 0
    assert out.read_text().splitlines()[1:] == ["0.08,0.01,0", "0.24,0.01,1"]   # L = 0.32 m


def test_the_report_counts_its_starts_and_replicas_in_words():
    import dataclasses
    from types import SimpleNamespace

    from sphks.atlas.report import markdown

    settings = atlas_settings(loads(open(QUICK_CONFIG).read(), ["atlas.max_extensions=0"]))
    one = SimpleNamespace(settings=settings, calibration=SimpleNamespace(replicas=1))
    text = markdown(one, [])
    assert "x 1 replica;" in text and "(not extended)" in text
    three = SimpleNamespace(settings=dataclasses.replace(settings, max_extensions=1),
                            calibration=SimpleNamespace(replicas=3))
    text = markdown(three, [])
    assert "x 3 replicas;" in text and "extended up to 1 time while drifting" in text


TINY = GRID + ["atlas.elevation=[0.01]", "calibration.replicas=1", "atlas.spin_up=0.1",
               "atlas.average=0.2", "atlas.max_extensions=0", "atlas.ramp_time=0.1",
               "atlas.batch=2"]


def _command(out):
    return ["atlas", QUICK_CONFIG, *[f"--set={o}" for o in TINY], "-o", str(out), "--quiet"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 1 x 2 atlas (e = 10 mm; s = 80 and 160 mm), 2 starts, 1 replica (2 batches of 2),
    run in this process."""
    out = tmp_path_factory.mktemp("atlas") / "tiny.h5"
    assert main(_command(out)) == 0
    return out, read_atlas_file(str(out))


def test_a_tiny_atlas_end_to_end(tiny):
    out, data = tiny
    assert data["complete"] and data["done"] == len(data["batches"]) == 2
    assert len(data["members"]["manning_n"]) == 4
    assert len(data["points"]["flow_state"]) == 2
    assert set(data["points"]["flow_state"]) <= set(STATES)
    # each point's n is the mean of its members'
    n = data["members"]["manning_n"]
    for k in range(2):
        assert data["points"]["manning_n"][k] == pytest.approx(
            np.mean(n[data["members"]["point"] == k]))
    for suffix in (".csv", ".md", "_map.png", "_discharge.png", "_ks.png"):
        assert os.path.getsize(str(out)[:-3] + suffix) > 0


def _done(path) -> int:
    try:
        with h5py.File(path, "r") as f:
            return int(f.attrs["done"])
    except (OSError, KeyError):
        return 0


def test_sigkill_then_resume_gives_the_same_file(tiny, tmp_path):
    _, expected = tiny
    out = tmp_path / "killed.h5"
    env = {**os.environ, "JAX_ENABLE_X64": "1"}   # the child computes as this process does
    child = subprocess.Popen([sys.executable, "-m", "sphks.cli", *_command(out)], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and child.poll() is None and _done(out) < 1:
        time.sleep(0.01)
    assert child.poll() is None, "the atlas finished before it could be killed"
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert _done(out) == 1
    resumed = subprocess.run([sys.executable, "-m", "sphks.cli", *_command(out)[:-1],
                              "--resume", str(out), "--quiet"], env=env, capture_output=True,
                             text=True)
    assert resumed.returncode == 0, resumed.stderr
    got = read_atlas_file(str(out))
    for group in ("members", "points"):
        assert sorted(got[group]) == sorted(expected[group])
        for key, values in expected[group].items():
            if isinstance(values, list):
                assert got[group][key] == values, key
            else:
                np.testing.assert_array_equal(got[group][key], values, err_msg=key)


def test_a_calibration_starts_from_the_atlas(tmp_path, capsys):
    """--start-from: the layout of the lookup's first candidate at a grid spacing, bounds
    inside the one-flow run around it, the interpolant's gradient as the first; a target
    outside the atlas's one-flow range exits 4 with it, an atlas of another cell exits 2."""
    from sphks.calibration.job import job_from_config

    path = tmp_path / "quick_atlas.h5"
    points = _synthetic_file(path, open(QUICK_CONFIG).read())
    job = job_from_config(QUICK_CONFIG, target_n=0.03, output=str(tmp_path / "cal.h5"),
                          start_from=str(path))
    atlas = AtlasMap(points)
    first = [c for c in atlas.candidates(0.03, slope=0.01, depth=0.1)
             if any(math.isclose(c.spacing, v) for v in atlas.spacings)][0]
    geo, settings = job.config["geometry"], job.settings
    assert (geo["roughness_elevation"], geo["roughness_spacing"]) == pytest.approx(
        (first.elevation, first.spacing))
    assert settings.elevation_bounds[0] <= first.elevation <= settings.elevation_bounds[1]
    one = [(e, s) for e, s, st in zip(points["elevation"], points["spacing"],
                                      points["flow_state"]) if st == ONE]
    assert (settings.elevation_bounds[0], first.spacing) in one
    assert (settings.elevation_bounds[1], first.spacing) in one
    gradient = atlas.gradient(atlas.sheet(0.1, 0.01), first.elevation, first.spacing)
    assert settings.initial_gradient == pytest.approx(
        (gradient["elevation"], gradient["spacing"]))
    assert job.started_from[0].startswith(f"start from {path}")
    out = tmp_path / "far.h5"
    assert main(["calibrate", QUICK_CONFIG, "--target-n", "0.2", "--start-from", str(path),
                 "-o", str(out)]) == 4
    assert "0.0208 - 0.0395" in capsys.readouterr().err and not out.exists()
    other = tmp_path / "other.h5"
    _synthetic_file(other, open(QUICK_CONFIG).read(), '["physics.wall_strength=20.0"]')
    assert main(["calibrate", QUICK_CONFIG, "--target-n", "0.03", "--start-from",
                 str(other), "-o", str(out)]) == 2
    assert "wall_strength" in capsys.readouterr().err and not out.exists()


def test_the_interpolant_gradient_follows_the_grid_line_through_the_layout():
    """At a layout on the last spacing of the grid the e-derivative is taken along that
    spacing's line (not the line below it, where a two-flows point would hide it), and the
    lookup puts a layout whose interpolated n is the target before a grid point whose wide
    interval merely holds it."""
    atlas = AtlasMap(_synthetic_points(two_flows=((0.012, 0.08),)))
    sheet = atlas.sheet(0.1, 0.01)
    assert atlas.gradient(sheet, 0.010, 0.16)["elevation"] == pytest.approx(2.0)
    assert atlas.gradient(sheet, 0.010, 0.08)["elevation"] != atlas.gradient(
        sheet, 0.010, 0.08)["elevation"]   # (8, 80) - (12, 80) crosses a two-flows point: NaN
    target = 0.01 + 2 * 0.0101 + 0.004 * math.log(4.0)   # on the 160 mm line, near 10 mm
    first = atlas.candidates(target, slope=0.01)[0]
    assert first.manning_n == pytest.approx(target) and first.edge[0] != first.edge[1]
