"""Checkpoint and restart: a run killed with SIGKILL resumes to the uninterrupted result, bitwise."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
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
