"""``sphks calibrate``: bad settings exit 2 with one line and no files; an unreachable target
exits 4 with the measured reachable range and keeps the history (a short end-to-end run),
and the same calibration killed and resumed ends as it did."""

import json
from pathlib import Path

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

from sphks import RoughnessLayout

from sphks.cli import EXIT_CONFIG, EXIT_NOT_CONVERGED, EXIT_UNREACHABLE, QUICK_CONFIG, main

SHORT = ["--set", "calibration.initial_spin_up=0.1", "--set", "calibration.spin_up=0.05",
         "--set", "calibration.average=0.07", "--set", "calibration.confirm_spin_up=0.1",
         "--set", "run.steps_per_chunk=100", "--set", "calibration.max_step=1.0",
         "--set", "calibration.replicas=1"]   # one trajectory: the ensemble has its own tests


def test_quick_config_is_a_calibration(capsys):
    """What ``sphks calibrate configs/quick.toml`` needs of its config, short of the
    6-minute run: a target, a cell of evenly spaced rows that stretches, settings the
    calibrator accepts for that cell, and a starting layout inside the bounds it may move
    in."""
    from sphks.calibration import check_settings, layout_cell
    from sphks.config import build_case, calibration_settings, load

    assert Path(QUICK_CONFIG).is_file()
    assert main(["validate", QUICK_CONFIG]) == 0
    assert "ok (channel, 2D" in capsys.readouterr().out
    cfg, _ = load(QUICK_CONFIG)
    settings = calibration_settings(cfg)
    cell = layout_cell(build_case(cfg, variable_box=True))
    check_settings(settings, cell)          # raises on what the calibrator would refuse
    assert settings.target_n == cfg["calibration"]["target_n"] > 0
    e0, s0 = float(cell.reference.elevation), float(cell.reference.spacing)
    assert cell.n_rows * s0 == pytest.approx(cell.reference_length, rel=1e-6)
    assert cell.n_rows >= 2 and cell.case.domain.variable_box
    (e_lo, e_hi), (s_lo, s_hi) = settings.elevation_bounds, settings.spacing_bounds
    assert e_lo <= e0 <= e_hi and s_lo <= s0 <= s_hi and set(settings.optimise) == {
        "elevation", "spacing"}
    # a layout moved inside the bounds changes the cell it runs: the rows and the box
    dtype = cell.case.dtype
    moved = cell.params(RoughnessLayout(jnp.asarray(e_hi, dtype), jnp.asarray(s_hi, dtype)))
    assert float(moved.box[0]) == pytest.approx(cell.n_rows * s_hi, rel=1e-6)
    assert float(moved.boundary.position[-1, -1]) == pytest.approx(cell.bed_level + e_hi,
                                                                  abs=1e-6)


@pytest.mark.parametrize("override,key", [
    ("calibration.elevation_bounds=[0.01, 0.005]", "calibration.elevation_bounds"),
    ("calibration.elevation_bounds=[0.0, 0.004]", "calibration.elevation_bounds"),  # e0 outside
    ("calibration.spacing_bounds=[0.005, 0.05]", "calibration.spacing_bounds"),
    ("calibration.target_n=-0.01", "calibration.target_n"),
    ("calibration.gradient=\"newton\"", "calibration.gradient"),
    ("calibration.objective=\"velocity\"", "calibration.objective"),
    ("calibration.adjoint_closure=\"linear\"", "calibration.adjoint_closure"),
    ("calibration.optimise=[\"height\"]", "calibration.optimise"),
    ("calibration.checkpoint_steps=7", "calibration.checkpoint_steps"),
    ("calibration.batch_differences=\"sometimes\"", "calibration.batch_differences"),
    ("geometry.roughness=\"none\"", "geometry.roughness"),
    ("calibration.replicas=0", "calibration.replicas"),
    ("calibration.replicas=2.5", "calibration.replicas"),
    ("calibration.replicas=\"4\"", "calibration.replicas"),
    ("calibration.replicas=100000", "calibration.replicas"),
    ("calibration.seed=-1", "calibration.seed"),
])
def test_bad_calibration_settings_exit_2(tmp_path, monkeypatch, capsys, override, key):
    monkeypatch.chdir(tmp_path)
    code = main(["calibrate", QUICK_CONFIG, "--set", override, "-o", str(tmp_path / "cal.h5")])
    captured = capsys.readouterr()
    assert code == EXIT_CONFIG, captured.err
    assert captured.err.startswith(f"sphks: config error: {key}"), captured.err
    assert len(captured.err.strip().splitlines()) == 1
    assert captured.out == ""
    assert list(tmp_path.iterdir()) == []


def test_more_replicas_than_memory_allows_is_a_config_error(tmp_path, monkeypatch, capsys):
    from sphks import resources

    monkeypatch.chdir(tmp_path)
    # this machine with 64 MiB: each quick-cell replica needs about 1.6 MiB by the estimate
    monkeypatch.setattr(resources, "memory_limit", lambda: (64 * 2**20, "available memory"))
    per = resources.estimate(__import__("sphks.config", fromlist=["load"]).load(QUICK_CONFIG)[0]
                             ).bytes
    most = int(64 * 2**20 // (4 * per))
    code = main(["calibrate", QUICK_CONFIG, "--set", f"calibration.replicas={most + 1}",
                 "-o", str(tmp_path / "cal.h5")])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG
    assert err.startswith(f"sphks: config error: calibration.replicas = {most + 1}: at most "
                          f"{most} on this machine"), err
    assert len(err.strip().splitlines()) == 1 and list(tmp_path.iterdir()) == []


def test_the_adjoint_with_replicas_is_accepted_with_one_slope_only():
    # the adjoint over B replicas (their gradients' mean); still one condition
    from dataclasses import replace

    from sphks.calibration import check_settings, layout_cell
    from sphks.config import build_case, calibration_settings, load

    cfg, _ = load(QUICK_CONFIG)
    cell = layout_cell(build_case(cfg, variable_box=True))
    settings = replace(calibration_settings(cfg), gradient="adjoint", replicas=4,
                       gradient_windows=4)
    check_settings(settings, cell)
    with pytest.raises(ValueError, match=r"^calibration.slopes = \[0.005, 0.01\]: the adjoint"):
        check_settings(replace(settings, slopes=(0.005, 0.01)), cell)


def test_the_adjoint_over_several_slopes_is_a_config_error_that_validate_gives_too(
        tmp_path, monkeypatch, capsys):
    """The adjoint with two slopes: calibrate and validate refuse it with the same line
    (validate runs the calibration settings' checks)."""
    monkeypatch.chdir(tmp_path)
    flags = ["--set", "calibration.gradient=\"adjoint\"", "--set",
             "calibration.slopes=[0.005, 0.01]"]
    code = main(["calibrate", QUICK_CONFIG, *flags, "-o", str(tmp_path / "cal.h5")])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG
    assert err.startswith("sphks: config error: calibration.slopes = [0.005, 0.01]: the adjoint")
    assert main(["validate", QUICK_CONFIG, *flags]) == EXIT_CONFIG
    assert capsys.readouterr().err == err


def test_more_adjoint_windows_than_chunk_ends_is_a_config_error(tmp_path, monkeypatch, capsys):
    # quick.toml: average 3 s in chunks of 250 steps of ~1.4e-4 s: 88 chunk ends
    monkeypatch.chdir(tmp_path)
    code = main(["calibrate", QUICK_CONFIG, "--set", "calibration.gradient=\"adjoint\"",
                 "--set", "calibration.gradient_windows=500", "--set", "calibration.replicas=1",
                 "-o", str(tmp_path / "cal.h5")])
    err = capsys.readouterr().err
    assert code == EXIT_CONFIG
    assert err.startswith("sphks: config error: calibration.gradient_windows = 500: at most 8")
    assert "calibration.average = 3 s" in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_calibrate_without_a_target_is_a_config_error(tmp_path, capsys):
    config = tmp_path / "c.toml"
    text = Path(QUICK_CONFIG).read_text().replace("target_n = 0.035", "")
    config.write_text(text)
    assert main(["calibrate", str(config), "-o", str(tmp_path / "cal.h5")]) == EXIT_CONFIG
    assert "calibration.target_n = None: required" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


# A target no layout reaches: a few cheap iterates, then the stop at a bound. The difference
# sides run one by one (the CPU default), the program every iterate runs: the batched sides
# are the conditions' batch of tests/calibration/test_cli_conditions.py.
UNREACHABLE = ["--target-n", "0.5", "--set", "calibration.optimise=[\"elevation\"]", *SHORT]


@pytest.fixture(scope="module")
def unreachable(tmp_path_factory):
    """(exit status, stderr, report folder) of the uninterrupted unreachable calibration,
    written to a folder that did not exist (it is created)."""
    import contextlib
    import io

    folder = tmp_path_factory.mktemp("unreachable") / "reports"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["calibrate", QUICK_CONFIG, *UNREACHABLE, "-o", str(folder / "cal.h5"),
                     "--quiet", "--pdf"])
    return code, err.getvalue(), folder


def test_unreachable_target_exits_4_and_keeps_the_history(unreachable):
    code, err, tmp_path = unreachable
    out = tmp_path / "cal.h5"
    assert code == EXIT_UNREACHABLE, err
    assert "not reachable" in err and "n from" in err
    report = json.loads((tmp_path / "cal.json").read_text())
    assert report["status"] == "unreachable"
    low, high = report["reachable"]
    # n >= 0 by construction; these short windows can measure n = 0 at the smooth bound
    # (the walls' mean drag over 0.07 s not positive, so S_f clipped at 0)
    assert 0 <= low < high < 0.5
    history = report["history"]
    assert len(history) >= 2
    assert history[0]["gradient_source"] == "finite_difference"
    assert np.isfinite(history[0]["dn_de"]) and history[0]["dn_de"] != 0
    # the optimiser stopped on a bound (with these short windows the measured slope of
    # n(e) is noise-dominated, so which bound is not asserted) and measured the other one
    assert min(abs(history[-1]["elevation"] - b) for b in (0.0, 0.012)) < 1e-9
    assert low <= history[-1]["manning_n"] <= high
    with h5py.File(out) as f:
        assert f.attrs["status"] == "unreachable"
        assert f.attrs["reachable_high"] == pytest.approx(high)
        assert len(f["history/manning_n"]) == len(history)
    assert (tmp_path / "cal.md").read_text().startswith("# Roughness calibration")
    assert (tmp_path / "cal_convergence.png").stat().st_size > 1000
    assert (tmp_path / "cal_convergence.pdf").read_bytes().startswith(b"%PDF")
    assert not list(tmp_path.glob("*.partial"))


def test_live_line_of_each_measurement_and_none_when_quiet(unreachable, tmp_path, capsys):
    """Not --quiet: a live line for each measurement (what, members, simulated seconds of
    its spin-up + window, ETA), rewritten with \\r and erased before each log line, which
    stay as they are; --quiet (the fixture's run): none."""
    code = main(["calibrate", QUICK_CONFIG, *UNREACHABLE, "--set",
                 "calibration.max_iterations=1", "-o", str(tmp_path / "cal.h5")])
    err = capsys.readouterr().err
    assert code == EXIT_NOT_CONVERGED, err
    lines = err.split("\n")
    live = [piece for line in lines for piece in line.split("\r") if " s simulated, ETA " in piece]
    assert any(p.startswith("iterate 0: 1 member, t = ") for p in live), err
    assert any(p.startswith("iterate 0 difference sides: 1 member, t = ") for p in live), err
    assert any(p.startswith("confirmation: 1 member, t = ") for p in live), err
    # every log line starts on a clean line: the live line erased before it
    logged = [line.split("\r")[-1] for line in lines]
    assert any(line.startswith("iter  0  e =   8.000 mm") for line in logged), err
    assert any(line.startswith("confirming with 1 independent forward run") for line in logged)
    assert not any(" s simulated" in line for line in logged), err
    assert " s simulated" not in unreachable[1] and "\r" not in unreachable[1]


def _finished_iterates(path) -> int:
    try:
        with h5py.File(path, "r") as f:
            if not str(f.attrs["status"]).startswith("in progress"):
                return -1
            return len(f["history/manning_n"])
    except (OSError, KeyError):
        return 0


def test_sigkill_then_resume_equals_an_uninterrupted_calibration(unreachable, tmp_path):
    """The unreachable calibration killed after its first finished iterate and resumed ends
    as the uninterrupted one did: the same history, stop and reachable range."""
    import os
    import signal
    import subprocess
    import sys
    import time

    expected, _, reference = unreachable
    out = tmp_path / "cal.h5"
    # the child computes as the suite does (x64 enabled), so its iterates match this process's
    env = {**os.environ, "JAX_ENABLE_X64": "1"}
    child = subprocess.Popen([sys.executable, "-m", "sphks.cli", "calibrate", QUICK_CONFIG,
                              *UNREACHABLE, "-o", str(out), "--quiet"], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and child.poll() is None and _finished_iterates(out) < 1:
        time.sleep(0.01)
    assert child.poll() is None, "the calibration finished before it could be killed"
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    finished = _finished_iterates(out)
    assert finished >= 1               # the report holds the iterates finished so far
    assert not (tmp_path / "cal.json").exists()

    assert main(["calibrate", QUICK_CONFIG, *UNREACHABLE, "--resume", str(out),
                 "--quiet"]) == expected
    a = json.loads((tmp_path / "cal.json").read_text())
    b = json.loads((reference / "cal.json").read_text())
    assert len(a["history"]) == len(b["history"]) > finished
    for mine, theirs in zip(a["history"], b["history"]):
        mine.pop("wall_seconds"), theirs.pop("wall_seconds")
        assert mine == theirs
    for key in ("layout", "achieved_n", "status", "confirmation", "reachable"):
        assert a[key] == b[key], key
    with h5py.File(out, "r") as f:
        assert "resume" not in f and not str(f.attrs["status"]).startswith("in progress")


def test_resume_refuses_another_config_and_a_finished_report(tmp_path, capsys):
    from sphks.calibration.report import write_progress
    from sphks.config import calibration_settings, load

    cfg, text = load(QUICK_CONFIG)
    report = tmp_path / "cal.h5"
    write_progress(str(report), calibration_settings(cfg), [], {"calls": "[]", "iterates": 0,
                                                               "warm": {}},
                   config_text=text + "\n# edited\n", overrides=[])
    assert main(["calibrate", QUICK_CONFIG, "--resume", str(report)]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith(f"sphks: input file error: {report}: was written with a different "
                          "config") and len(err.strip().splitlines()) == 1
    with h5py.File(report, "a") as f:
        f.attrs["status"] = "converged"
    assert main(["calibrate", QUICK_CONFIG, "--resume", str(report)]) == EXIT_CONFIG
    assert "is a finished calibration (converged); nothing to resume" in capsys.readouterr().err


def test_existing_report_is_kept_without_overwrite(tmp_path, capsys):
    (tmp_path / "cal.md").write_text("mine")
    assert main(["calibrate", QUICK_CONFIG, "-o", str(tmp_path / "cal.h5")]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "cal.md" in err and "--overwrite" in err
    assert (tmp_path / "cal.md").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.md"]


def test_a_job_is_checked_and_built_without_the_command_line(tmp_path, monkeypatch):
    """``sphks.calibration.job_from_config``: the flags as keywords, one cell per depth, the
    overrides the report records, the report's paths; bad input raises the command's
    ValueError (ConfigError, OutputError) and nothing is written."""
    import dataclasses

    from sphks.calibration import Job, job_from_config
    from sphks.config import ConfigError
    from sphks.io.paths import OutputError

    monkeypatch.chdir(tmp_path)
    job = job_from_config(QUICK_CONFIG, ["calibration.replicas=1"], target_n=0.03,
                          depth=(0.08, 0.1), output=str(tmp_path / "cal.h5"))
    assert isinstance(job, Job) and job.depths == (0.08, 0.1) and len(job.cells) == 2
    assert [float(c.case.info.depth) for c in job.cells] == [0.08, 0.1]
    assert job.overrides == ("calibration.replicas=1", "calibration.target_n=0.03",
                             "calibration.depths=[0.08, 0.1]")
    assert job.paths[0] == str(tmp_path / "cal.h5") and job.settings.target_n == 0.03
    with pytest.raises(dataclasses.FrozenInstanceError):
        job.output = "elsewhere.h5"
    with pytest.raises(ConfigError, match=r"^--target-ks = 0.001: give --target-n or"):
        job_from_config(QUICK_CONFIG, target_n=0.03, target_ks=0.001)
    with pytest.raises(ValueError, match=r"^calibration.replicas = 0: "):
        job_from_config(QUICK_CONFIG, ["calibration.replicas=0"])
    (tmp_path / "reports").mkdir()
    with pytest.raises(OutputError, match="is a folder; give a file path"):
        job_from_config(QUICK_CONFIG, output=str(tmp_path / "reports"))
    assert [p.name for p in tmp_path.iterdir()] == ["reports"]
