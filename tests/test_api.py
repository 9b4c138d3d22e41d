"""The Python API mirrors the CLI: build, simulate, analyze, calibrate, sweep; importing it
changes no process-wide setting."""

import inspect
import json
import os
import subprocess
import sys

import jax.numpy as jnp
import pytest

import sphks
from sphks.geometry import preset


def test_channel_simulate_analyze(tmp_path):
    case = sphks.channel(length=0.32, depth=0.1, slope=0.01, spacing=0.02, initial_velocity=0.5,
                         roughness=preset("R1"), model=sphks.Model(wall="lennard_jones"),
                         options=sphks.PhysicsOptions(alpha=0.02))
    out = tmp_path / "channel.h5"
    state = sphks.simulate(case, 0.03, steps_per_chunk=20, output=str(out))
    assert state.position.shape == case.state.position.shape
    assert state.position.dtype == jnp.float32
    result = sphks.analyze(str(out))
    assert 0.05 < result["depth"] < 0.15
    assert result["bed_slope"] == 0.01
    assert result["manning_n"] > 0 and result["bulk_velocity"] > 0


PUBLIC = ["calibrate", "Settings", "check_settings", "SteadyRunner", "layout_cell",
          "layout_params", "LayoutCell", "BatchRunner", "Member", "members_of", "sweep_table",
          "read_sweep", "write_sweep", "analyze", "simulate", "run", "setup_process", "Guards"]


@pytest.mark.parametrize("name", PUBLIC)
def test_calibration_and_sweeps_are_reachable_and_documented(name):
    value = getattr(sphks, name)
    assert name in sphks.__all__ and name in dir(sphks)
    doc = inspect.getdoc(value) or ""
    assert len(doc.split()) >= 8, f"sphks.{name} has no real docstring"
    assert inspect.getdoc(sphks.sweep) and hasattr(sphks.sweep, "members_of")


def test_public_names_resolve():
    for name in sphks.__all__:
        assert getattr(sphks, name) is not None
    with pytest.raises(AttributeError):
        sphks.no_such_name  # noqa: B018


PROCESS = """
import json, os, sys
before = {k: os.environ.get(k) for k in ("XLA_FLAGS", "PJRT_NPROC")}
import sphks, jax
after = {k: os.environ.get(k) for k in ("XLA_FLAGS", "PJRT_NPROC")}
cache = jax.config.jax_compilation_cache_dir
sphks.setup_process(cpu_threads=1, compilation_cache=False)
print(json.dumps(dict(before=before, after=after, cache=cache,
                      set_up={k: os.environ.get(k) for k in ("XLA_FLAGS", "PJRT_NPROC")})))
"""


def test_import_changes_no_process_settings():
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", "PJRT_NPROC", "SPHKS_CPU_THREADS", "_SPHKS_SET_PJRT_NPROC")}
    env["SPHKS_COMPILATION_CACHE"] = "0"
    proc = subprocess.run([sys.executable, "-c", PROCESS], capture_output=True, text=True,
                          env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["after"] == out["before"] == {"XLA_FLAGS": None, "PJRT_NPROC": None}
    assert not out["cache"]
    # the explicit call applies them (the flag only where jaxlib knows it)
    assert out["set_up"]["PJRT_NPROC"] == "1"
    from sphks import _xla_cpu

    if _xla_cpu._jaxlib_version() >= (0, 10):
        assert _xla_cpu.FLAG in out["set_up"]["XLA_FLAGS"]
        # a late host device at a collective waits instead of aborting the process
        assert all(f in out["set_up"]["XLA_FLAGS"].split() for f in _xla_cpu.COLLECTIVE_WAIT)
