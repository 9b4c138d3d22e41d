"""Nothing lost, no traceback: every output location checked before any work, every input
file checked, resources and physics checked before allocation, flags named right."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import h5py
import pytest

from sphks.cli import EXIT_CONFIG, main

ROOT = Path(__file__).resolve().parent.parent
PERIODIC_BOX = ROOT / "configs/validation/periodic_box.toml"
QUICK = ROOT / "configs/quick.toml"
TINY = ["--set", "run.end_time=0.002", "--set", "run.steps_per_chunk=5",
        "--set", "geometry.side=0.05", "--quiet"]


def _one_error(capsys, start: str) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(start), lines[0]
    assert "Traceback" not in captured.err
    return lines[0]


@pytest.fixture(scope="module")
def box_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("box")
    out = folder / "box.h5"
    assert main(["run", str(PERIODIC_BOX), *TINY, "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def channel_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("channel") / "r4.h5"
    assert main(["run", str(ROOT / "configs/study/R4_S001.toml"), "--set", "run.end_time=0.02",
                 "--set", "run.steps_per_chunk=50", "--set", "geometry.depth=0.1", "-o",
                 str(out), "--quiet"]) == 0
    return out


def test_an_existing_output_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "x.h5"
    out.write_bytes(b"precious")
    assert main(["run", str(PERIODIC_BOX), *TINY, "-o", str(out)]) == EXIT_CONFIG
    line = _one_error(capsys, "sphks: output error: --output = ")
    assert "exists; give --overwrite" in line
    assert out.read_bytes() == b"precious"
    assert main(["run", str(PERIODIC_BOX), *TINY, "-o", str(out), "--overwrite"]) == 0
    with h5py.File(out) as f:
        assert f.attrs["status"] == "complete"


@pytest.mark.parametrize("name, reason", [
    ("folder", "is a folder"), ("config", "is an input of this command"),
    ("empty", "an empty path"), ("under-a-file", "is a file, not a folder")])
def test_bad_output_locations_are_refused_before_any_work(tmp_path, capsys, name, reason):
    config = tmp_path / "box.toml"
    shutil.copy(PERIODIC_BOX, config)
    (tmp_path / "outdir").mkdir()
    (tmp_path / "plain").write_text("a file")
    output = {"folder": tmp_path / "outdir", "config": config, "empty": "",
              "under-a-file": tmp_path / "plain" / "x.h5"}[name]
    before = {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert main(["run", str(config), *TINY, "-o", str(output)]) == EXIT_CONFIG
    assert reason in _one_error(capsys, "sphks: output error: --output")
    assert {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    assert list((tmp_path / "outdir").iterdir()) == []


def test_an_unwritable_folder_is_refused_before_any_work(tmp_path, capsys, monkeypatch):
    real = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if str(path) == str(tmp_path)
                        else real(path, mode))   # root may write anywhere: pretend it may not
    for argv in (["run", str(PERIODIC_BOX), *TINY], ["calibrate", str(QUICK), "--quiet"],
                 ["sweep", str(QUICK), "--quiet"]):
        assert main(argv + ["-o", str(tmp_path / "out.h5")]) == EXIT_CONFIG
        assert "is not writable" in _one_error(capsys, "sphks: output error: --output")
    assert list(tmp_path.iterdir()) == []


def test_derived_files_keep_the_outputs_own_stem_and_folder(tmp_path, monkeypatch):
    from sphks.io.paths import derived

    monkeypatch.chdir(tmp_path)
    assert derived("my.dir/out", ".ckpt.h5") == os.path.join("my.dir", "out.ckpt.h5")
    assert derived("runs/a.h5", "_profile.png") == os.path.join("runs", "a_profile.png")
    assert main(["run", str(PERIODIC_BOX), *TINY, "--set", "run.checkpoint_every=1",
                 "--set", "run.end_time=0.006", "-o", "my.dir/out"]) == 0
    assert sorted(os.listdir(tmp_path)) == ["my.dir"]
    assert os.listdir(tmp_path / "my.dir") == ["out"]


def test_a_stale_checkpoint_is_not_overwritten_by_a_fresh_run(tmp_path, capsys):
    out = tmp_path / "x.h5"
    (tmp_path / "x.ckpt.h5").write_bytes(b"an interrupted run")
    assert main(["run", str(PERIODIC_BOX), *TINY, "-o", str(out)]) == EXIT_CONFIG
    assert f"--resume {out}" in _one_error(capsys, "sphks: output error")
    assert (tmp_path / "x.ckpt.h5").read_bytes() == b"an interrupted run"


def _damaged(tmp_path: Path, source: Path, kind: str) -> Path:
    path = tmp_path / f"{kind}.h5"
    if kind == "text":
        path.write_text("not a run\n")
    elif kind == "truncated":
        data = source.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "foreign":
        with h5py.File(path, "w") as f:
            f.attrs["format"] = "sphks-calibration"
    elif kind == "no-snapshots":
        shutil.copy(source, path)
        with h5py.File(path, "a") as f:
            del f["snapshots/position"]
    return path


@pytest.mark.parametrize("kind, reason", [
    ("text", "is not an HDF5 file"), ("truncated", ""), ("foreign", "is an 'sphks-calibration' file"),
    ("no-snapshots", "lacks /snapshots/position")])
@pytest.mark.parametrize("command", [["export"], ["export", "--format", "vtk"], ["analyze"],
                                     ["plot"]])
def test_bad_input_files_exit_2_naming_the_file(tmp_path, capsys, box_run, kind, reason,
                                                command):
    path = _damaged(tmp_path, box_run, kind)
    before = sorted(tmp_path.iterdir())
    assert main([command[0], str(path), *command[1:]]) == EXIT_CONFIG
    line = _one_error(capsys, f"sphks: input file error: {path}: ")
    assert reason in line
    assert sorted(tmp_path.iterdir()) == before   # nothing written, not even a folder


def test_a_damaged_or_foreign_checkpoint_is_refused(tmp_path, capsys, box_run):
    out = tmp_path / "x.h5"
    (tmp_path / "x.ckpt.h5").write_bytes(box_run.read_bytes()[:2000])
    assert main(["run", str(PERIODIC_BOX), *TINY, "--resume", str(out)]) == EXIT_CONFIG
    assert "x.ckpt.h5" in _one_error(capsys, "sphks: input file error: ")
    shutil.copy(box_run, tmp_path / "x.ckpt.h5")   # a run file, not a checkpoint
    assert main(["run", str(PERIODIC_BOX), *TINY, "--resume", str(out)]) == EXIT_CONFIG
    assert "lacks /neighbors" in _one_error(capsys, "sphks: input file error: ")
    assert not out.exists()


def test_a_bad_sweep_resume_file_is_refused(tmp_path, capsys, box_run):
    assert main(["sweep", str(QUICK), "--resume", str(box_run), "-o",
                 str(tmp_path / "s.h5")]) == EXIT_CONFIG
    assert "is an 'sphks-run' file" in _one_error(capsys, f"sphks: input file error: {box_run}")
    assert main(["sweep", str(QUICK), "--resume", str(tmp_path / "s.h5"), "-o",
                 str(tmp_path / "s.h5")]) == EXIT_CONFIG
    assert "is an input of this command" in _one_error(capsys, "sphks: output error")
    assert list(tmp_path.iterdir()) == []


def test_non_utf8_config(tmp_path, capsys):
    config = tmp_path / "b.toml"
    config.write_bytes(b"\xff\xfe\x00garbage")
    assert main(["validate", str(config)]) == EXIT_CONFIG
    assert "is not UTF-8 text" in _one_error(capsys, "sphks: config error: <config file>")


@pytest.mark.parametrize("overrides, words", [
    (["case.spacing=4e-6", "case.boundary_spacing=2e-6"],
     ["about 1e+09 particles", "TiB, more than the available memory"]),
    (["case.spacing=1e-300"], ["the particle count overflows"]),
    (["run.end_time=1e12"], ["steps of", "the step counter holds at most 2147483647"]),
    (["physics.wall_range=1e9"], ["at most half the domain's smallest size (geometry.depth"]),
    (["physics.sound_speed=0.5"], ["must be well above"]),
])
def test_what_cannot_work_is_refused_before_allocation(capsys, overrides, words):
    argv = ["validate", str(QUICK)] + [a for o in overrides for a in ("--set", o)]
    assert main(argv) == EXIT_CONFIG
    line = _one_error(capsys, "sphks: config error: ")
    assert all(w in line for w in words), line


def test_validate_shows_the_memory_and_warns_about_a_low_sound_speed(capsys):
    assert main(["validate", str(QUICK)]) == 0
    captured = capsys.readouterr()
    # the memory at the built counts, and no particle estimate beside them
    assert "152 fluid + 36 boundary particles" in captured.out
    assert "memory about 1.41 MiB" in captured.out and "estimated" not in captured.out
    assert captured.err == ""
    assert main(["validate", str(QUICK), "--set", "physics.sound_speed=10"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sphks: warning: physics.sound_speed = 10 m/s "
                                               "is only 5 x the expected velocity")


@pytest.mark.parametrize("flags, flag", [
    (["--tolerance", "-1"], "--tolerance"), (["--window", "1e9"], "--window"),
    (["--window", "0"], "--window"), (["--band", "0.05", "0.01"], "--band"),
    (["--band", "-1", "0.01"], "--band")])
def test_analyze_flag_errors_name_the_flag(channel_run, capsys, flags, flag):
    try:
        code = main(["analyze", str(channel_run), *flags])
    except SystemExit as stop:   # argparse's own check of the value
        code = stop.code
    assert code == EXIT_CONFIG
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0] and "Traceback" not in captured.err, lines
    assert not channel_run.with_suffix(".csv").exists()


def test_ctrl_c_prints_one_line_saying_how_to_resume_and_exits_130(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out, checkpoint = tmp_path / "run.h5", tmp_path / "run.ckpt.h5"
    child = subprocess.Popen(
        [sys.executable, "-m", "sphks.cli", "run", str(ROOT / "configs/validation/falling_block.toml"),
         "--set", "run.steps_per_chunk=40", "--set", "run.end_time=5", "--set",
         "run.checkpoint_every=2", "-o", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # as from a terminal: SIGINT at its default, whatever this process inherited or
        # was set to by earlier tests (an ignored SIGINT is inherited, and Python then
        # never raises KeyboardInterrupt in the child)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 240
    while time.time() < deadline and child.poll() is None and not checkpoint.exists():
        time.sleep(0.02)
    assert child.poll() is None, "the run finished before it could be interrupted"
    child.send_signal(signal.SIGINT)
    stdout, stderr = child.communicate(timeout=120)
    assert child.returncode == 130, (stderr, f"SIGINT here: {signal.getsignal(signal.SIGINT)}")
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith(f"sphks: interrupted; the last checkpoint is {checkpoint}")
    assert f"--resume {out}" in last
    assert len(stderr.strip().splitlines()) == 2   # the run's header line, then this one
    assert checkpoint.exists() and not out.exists()
    assert not list(tmp_path.glob("*.partial"))


@pytest.mark.parametrize("command", ["run", "calibrate", "sweep"])
def test_an_existing_folder_is_no_output_of_any_command(tmp_path, monkeypatch, capsys,
                                                        command):
    """``-o DIR`` with DIR a folder: refused by every command with run's message, not
    turned into DIR.h5 (and DIR.csv) beside the folder."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "outdir").mkdir()
    config = PERIODIC_BOX if command == "run" else QUICK
    extra = TINY if command == "run" else ["--quiet"]
    assert main([command, str(config), *extra, "-o", str(tmp_path / "outdir")]) == EXIT_CONFIG
    line = _one_error(capsys, f"sphks: output error: --output = '{tmp_path / 'outdir'}': ")
    assert line.endswith("is a folder; give a file path")
    assert [p.name for p in tmp_path.iterdir()] == ["outdir"]
    assert list((tmp_path / "outdir").iterdir()) == []


@pytest.mark.parametrize("command", ["run", "calibrate"])
def test_resume_with_another_output_is_refused(tmp_path, monkeypatch, capsys, command):
    """``--resume X.h5 -o Y.h5``: X is continued in place, so another -o is refused (not
    ignored); -o X itself is allowed."""
    monkeypatch.chdir(tmp_path)
    config = PERIODIC_BOX if command == "run" else QUICK
    resumed, other = tmp_path / "x.h5", tmp_path / "y.h5"
    assert main([command, str(config), "--quiet", "--resume", str(resumed), "-o",
                 str(other)]) == EXIT_CONFIG
    line = _one_error(capsys, f"sphks: output error: --output = '{other}': --resume "
                              f"{resumed} continues that file in place")
    assert "leave --output out, or give the same path" in line
    assert list(tmp_path.iterdir()) == []
    # the same path: past the output check, to what is wrong with X (it does not exist)
    assert main([command, str(config), "--quiet", "--resume", str(resumed), "-o",
                 str(resumed)]) == EXIT_CONFIG
    line = _one_error(capsys, "sphks: ")
    assert "--output" not in line.split(":")[1]
    assert list(tmp_path.iterdir()) == []


def test_resuming_another_configs_report_says_so_before_reading_its_arrays(tmp_path, capsys):
    """A progress report of 2 replicas resumed with the config's replicas: refused as
    written with other overrides, not by the shape of its stacked warm starts."""
    import jax
    import jax.numpy as jnp

    from sphks.calibration.report import write_progress
    from sphks.config import build_case, calibration_settings, load

    sets = ["calibration.replicas=2"]
    cfg, text = load(str(QUICK), sets)
    state = build_case(cfg).state
    stacked = jax.tree_util.tree_map(lambda x: jnp.stack([x] * 2), state)
    report = tmp_path / "cal.h5"
    write_progress(str(report), calibration_settings(cfg), [],
                   {"calls": "[]", "iterates": 0,
                    "warm": {"calm": (0.01, 0.04, stacked, None)}},
                   config_text=text, overrides=sets)
    before = report.read_bytes()
    assert main(["calibrate", str(QUICK), "--quiet", "--resume", str(report)]) == EXIT_CONFIG
    line = _one_error(capsys, f"sphks: input file error: {report}: was written with a "
                              "different --set overrides and flags")
    assert "shape" not in line
    assert report.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["cal.h5"]


def test_too_many_cpu_threads_are_refused(tmp_path, monkeypatch, capsys):
    """``--cpu-threads`` and ``$SPHKS_CPU_THREADS`` above the machine's cores (XLA hangs
    starting that many host devices) or not a count: one line naming the flag or the
    variable, the value and what is allowed, exit 2."""
    from sphks import _xla_cpu

    monkeypatch.chdir(tmp_path)
    most = _xla_cpu.cores()
    with pytest.raises(SystemExit) as stop:
        main(["--cpu-threads", "100000", "validate", str(QUICK)])
    assert stop.value.code == EXIT_CONFIG
    line = _one_error(capsys, "sphks: error: argument --cpu-threads: '100000': ")
    assert f"at most {most}, the cores this machine has (0: all)" in line
    for value, why in (("abc", "'abc' is not a whole number of threads (0: all cores)"),
                       ("100000", f"'100000': at most {most}, the cores this machine has")):
        monkeypatch.setenv("SPHKS_CPU_THREADS", value)
        assert main(["validate", str(QUICK)]) == EXIT_CONFIG
        line = _one_error(capsys, "sphks: error: $SPHKS_CPU_THREADS: ")
        assert why in line
    assert capsys.readouterr().out == "" and list(tmp_path.iterdir()) == []


def test_a_ctrl_c_that_python_drops_is_raised_again_until_the_command_honours_it():
    # Python drops a KeyboardInterrupt raised inside a finalizer or weakref callback (and
    # prints "Exception ignored ... Traceback"); the command's handler raises it again every
    # half second until it is honoured, and the dropped one prints nothing
    import signal
    import sys
    import time
    from collections import namedtuple

    UnraisableHookArgs = namedtuple("UnraisableHookArgs",
                                    "exc_type exc_value exc_traceback err_msg object")

    from sphks import cli

    before = signal.signal(signal.SIGINT, signal.default_int_handler)   # as in a terminal
    hook, reported = sys.unraisablehook, []
    sys.unraisablehook = reported.append   # Python's own prints the traceback
    try:
        with cli._interrupts_delivered():
            assert signal.getsignal(signal.SIGINT) is cli._on_interrupt
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt as dropped:   # as Python drops it in a weakref callback,
                sys.unraisablehook(UnraisableHookArgs(   # reported to the hook
                    KeyboardInterrupt, dropped, dropped.__traceback__, None, None))
            started = time.monotonic()
            with pytest.raises(KeyboardInterrupt):
                while time.monotonic() - started < 5:
                    time.sleep(0.01)
            assert time.monotonic() - started < 2
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert reported == []   # the dropped interrupt reported nowhere
        time.sleep(0.7)   # and nothing is raised once the command is over
    finally:
        signal.signal(signal.SIGINT, before)
        sys.unraisablehook = hook
