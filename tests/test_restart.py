"""Checkpoint and restart: a run killed with SIGKILL resumes to the uninterrupted result, bitwise."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest
import numpy as np

from sphks.cli import main

ROOT = Path(__file__).parent.parent
CONFIG = str(ROOT / "configs/validation/falling_block.toml")
SETS = ["--set", "geometry.block_width=0.05", "--set", "geometry.block_height=0.05",
        "--set", "geometry.drop_height=0.05", "--set", "run.steps_per_chunk=40",
        "--set", "run.end_time=0.45", "--set", "run.checkpoint_every=5"]


def args(*extra):
    return [a for pair in zip(SETS[::2], SETS[1::2]) for a in pair] + list(extra)


def test_sigkill_then_resume_equals_an_uninterrupted_run(tmp_path):
    reference = tmp_path / "reference.h5"
    assert main(["run", CONFIG, *args("-o", str(reference), "--quiet")]) == 0
    assert not (tmp_path / "reference.ckpt.h5").exists()  # removed after success

    out = tmp_path / "run.h5"
    checkpoint = tmp_path / "run.ckpt.h5"
    # the child with float64 enabled, as this process (conftest): it then compiles the same
    # programs as the reference run above and finds them in the test run's compilation cache
    child = subprocess.Popen([sys.executable, "-m", "sphks.cli", "run", CONFIG,
                              *args("-o", str(out), "--quiet")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             env=dict(os.environ, JAX_ENABLE_X64="1"))
    deadline = time.time() + 240
    while time.time() < deadline and child.poll() is None:
        if checkpoint.exists():
            with h5py.File(checkpoint, "r") as f:
                if f.attrs["chunk"] >= 10:
                    break
        time.sleep(0.02)
    assert child.poll() is None, "the run finished before it could be killed"
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    assert not out.exists()                      # no file that looks finished
    with h5py.File(checkpoint, "r") as f:        # the checkpoint is whole
        chunk = int(f.attrs["chunk"])
        assert 10 <= chunk and f["state/position"].shape[1] == 2

    assert main(["run", CONFIG, *args("--resume", str(out), "--quiet")]) == 0
    with h5py.File(out, "r") as a, h5py.File(reference, "r") as b:
        assert a.attrs["status"] == "complete"
        for name in ("position", "velocity", "density"):
            assert np.array_equal(a[f"state/{name}"][()], b[f"state/{name}"][()]), name
        for name in ("position", "time", "step", "wall_force"):
            assert np.array_equal(a[f"snapshots/{name}"][()], b[f"snapshots/{name}"][()]), name
    assert not checkpoint.exists()


def test_resume_without_a_checkpoint_is_a_clear_error(tmp_path, capsys):
    assert main(["run", CONFIG, *args("--resume", str(tmp_path / "none.h5"), "--quiet")]) == 2
    assert "no checkpoint" in capsys.readouterr().err



def test_a_checkpoint_without_the_shear_accumulators_resumes_at_zero_or_is_refused(
        tmp_path, capsys):
    # a checkpoint as sphks wrote them before State had shear_force and shear_impulse
    from sphks import config
    from sphks.cli import _one_line_warning
    from sphks.io import BadFile
    from sphks.io.checkpoint import check_checkpoint, load_checkpoint
    from sphks.io.checks import FileNote
    from sphks.io.run_file import RunWriter
    from sphks.step import make_simulation

    sets = SETS[1::2][:4]
    cfg, text = config.load(CONFIG, sets)
    case = config.build_case(cfg)
    sim = make_simulation(case)
    nbrs = sim.allocate(case.state, case.params)
    checkpoint = str(tmp_path / "old.ckpt.h5")
    with RunWriter(str(tmp_path / "old.h5"), case, text, overrides=tuple(sets)) as writer:
        writer.snapshot(case.state, case.params)
        writer.checkpoint(checkpoint, case.state, case.params, nbrs, 3)
    with h5py.File(checkpoint, "a") as f:
        for name in ("state/shear_force", "state/shear_impulse", "snapshots/shear_impulse"):
            del f[name]
    # the Lennard-Jones wall has no shear law: its accumulators are zero, the resume exact,
    # and one line says so
    check_checkpoint(checkpoint, text, sets, wall="lennard_jones")
    with RunWriter(str(tmp_path / "new.h5"), case, text, overrides=tuple(sets)) as writer:
        with pytest.warns(FileNote, match="at zero") as notes:
            start = load_checkpoint(checkpoint, case, sim, writer)
        assert len(notes) == 1 and checkpoint in str(notes[0].message)
        assert start["first_chunk"] == 3
        np.testing.assert_array_equal(start["state"].position, case.state.position)
        assert not np.asarray(start["state"].shear_impulse).any()
        writer.snapshot(start["state"], case.params)     # the series gains its zero column
    with h5py.File(tmp_path / "new.h5", "r") as f:
        assert f["snapshots/shear_impulse"][()].tolist() == [[0.0, 0.0], [0.0, 0.0]]
    _one_line_warning(notes[0].message, FileNote, "", 0)
    assert capsys.readouterr().err == f"sphks: note: {notes[0].message}\n"
    # a wall with a shear law: its impulse before the checkpoint is lost: refused by name
    with pytest.raises(BadFile, match=r"lacks /state/shear_force, /state/shear_impulse .*"
                                      r"start the run afresh") as err:
        check_checkpoint(checkpoint, text, sets, wall="lennard_jones+log_law")
    assert err.value.path == checkpoint


def test_a_calibration_progress_file_without_the_shear_accumulators_resumes_at_zero(tmp_path):
    # a progress file (sphks calibrate, in progress) as written before State had
    # shear_force and shear_impulse: its warm start resumes with them at zero, and says so
    from sphks import config
    from sphks.io.calibration_report import IN_PROGRESS, read_progress, write_report_file
    from sphks.io.checks import FileNote

    cfg, _ = config.load(CONFIG, SETS[1::2][:4])
    state = config.build_case(cfg).state
    moved = state.set(position=state.position + 0.001,
                      shear_impulse=state.shear_impulse + 1.0)   # not the template's values
    path = str(tmp_path / "cal.h5")
    write_report_file(path, dict(status=f"{IN_PROGRESS}: 1 iterates finished"),
                      dict(manning_n=[0.02]),
                      resume=dict(calls="[]", iterates=1,
                                  warm={"current": (0.008, 0.04, moved, None)}))
    with h5py.File(path, "a") as f:
        for name in ("shear_force", "shear_impulse"):
            del f[f"resume/current/state/{name}"]
    with pytest.warns(FileNote, match="at zero") as notes:
        progress = read_progress(path, state, allocate=None)
    assert len(notes) == 1 and path in str(notes[0].message)
    warm = progress["warm"]["current"][2]
    np.testing.assert_array_equal(warm.position, moved.position)
    assert not np.asarray(warm.shear_impulse).any() and not np.asarray(warm.shear_force).any()
    assert progress["history"] == {"manning_n": [0.02]} and progress["iterates"] == 1
