"""``sphks.cli.main`` in-process (bad configs, validate, one tiny run) and one subprocess."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphks.cli import EXIT_CONFIG, main
from sphks.config import apply_override, validate

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs" / "validation"
FALLING_BLOCK = CONFIGS / "falling_block.toml"
PERIODIC_BOX = CONFIGS / "periodic_box.toml"


def _replace(old: str, new: str):
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)

    return edit


# (id, edit of falling_block.toml's text, --set overrides, key, value as the message prints it)
BAD_CONFIGS = [
    ("negative-spacing", _replace("spacing = 0.01", "spacing = -0.01"), [],
     "case.spacing", "-0.01"),
    ("string-spacing", _replace("spacing = 0.01", 'spacing = "0.01"'), [],
     "case.spacing", "'0.01'"),
    ("unknown-wall", _replace('wall = "lennard_jones"', 'wall = "rubber"'), [],
     "model.wall", "'rubber'"),
    ("unknown-key", None, ["physics.viscosity_typo=0.1"], "physics.viscosity_typo", "0.1"),
    ("unknown-section", lambda t: t + "\n[solver]\norder = 2\n", [], "<section>", "'solver'"),
    ("misspelled-section", _replace("[geometry]", "[geomtry]"), [], "<section>",
     "'geomtry': unknown section (did you mean [geometry]?)"),
    ("cfl", None, ["run.cfl=1.5"], "run.cfl", "1.5"),
    ("wall-exponents", _replace("wall_p1 = 4.0", "wall_p1 = 1.5"), [], "physics.wall_p1", "1.5"),
    ("gravity-components", None, ["physics.gravity=[0.0, 0.0, -9.81]"], "physics.gravity",
     "[0.0, 0.0, -9.81]"),
    ("block-wider-than-tank", None, ["geometry.block_width=0.5"], "geometry.block_width", "0.5"),
    ("missing-geometry", _replace('geometry = "falling_block"\n', ""), [], "case.geometry",
     "None"),
    ("bad-set-syntax", None, ["run.cfl"], "--set", "'run.cfl'"),
    ("not-toml", _replace("[case]", "[case"), [], "<config file>", "falling_block.toml"),
]


def _write_config(tmp_path: Path, edit) -> Path:
    text = FALLING_BLOCK.read_text()
    if edit is not None:
        text = edit(text)
    path = tmp_path / "falling_block.toml"
    path.write_text(text)
    return path


def _set_args(overrides):
    return [arg for item in overrides for arg in ("--set", item)]


@pytest.mark.parametrize("command", ["run", "validate"])
@pytest.mark.parametrize("name, edit, overrides, key, value", BAD_CONFIGS,
                         ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config_exits_2_with_one_line(tmp_path, capsys, command, name, edit, overrides, key,
                                          value):
    config = _write_config(tmp_path, edit)
    out_file = tmp_path / "OUT.h5"
    argv = [command, str(config)] + _set_args(overrides)
    if command == "run":
        argv += ["-o", str(out_file), "--quiet"]
    before = set(tmp_path.iterdir())

    assert main(argv) == EXIT_CONFIG == 2

    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert captured.err.endswith("\n")
    assert key in lines[0], lines[0]
    assert value in lines[0], lines[0]
    assert "Traceback" not in captured.err
    assert captured.out == ""
    assert not out_file.exists()
    assert not Path(str(out_file) + ".partial").exists()
    assert set(tmp_path.iterdir()) == before  # nothing else was written either


def test_missing_config_file(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    assert main(["validate", str(missing)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "<config file>" in err[0] and "nope.toml" in err[0]


@pytest.mark.parametrize("command", ["calibrate", "run", "sweep", "validate"])
def test_a_bare_command_names_config_and_starts_nothing(tmp_path, monkeypatch, capsys,
                                                        command):
    """``sphks calibrate`` typed to see what it does: one line naming CONFIG (for calibrate
    the main job, configs/quick_wall.toml), exit 2, no default case started, nothing
    written."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        main([command])
    assert stop.value.code == EXIT_CONFIG
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert len(err) == 1 and captured.out == "", captured
    assert err[0].startswith(f"sphks {command}: error: ") and "CONFIG" in err[0]
    if command == "calibrate":
        assert "sphks calibrate configs/quick_wall.toml" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_bad_config_subprocess_has_no_traceback(tmp_path):
    out_file = tmp_path / "OUT.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "sphks.cli", "run", str(FALLING_BLOCK), "--set", "run.cfl=2",
         "-o", str(out_file)],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
        env={**os.environ, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")})
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "run.cfl = 2" in proc.stderr
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert proc.stdout == ""
    assert not out_file.exists()
    assert not Path(str(out_file) + ".partial").exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("config", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.stem)
def test_validate_shipped_configs(config, capsys):
    assert main(["validate", str(config)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    geometry = tomllib.loads(config.read_text())["case"]["geometry"]
    assert captured.out.startswith(f"{config}: ok ({geometry}, 2D, ")


def test_validate_reports_a_build_time_override(capsys):
    # --set reaches the built case: a 0.05 m periodic box at dx = 0.01 m has 5 x 5 particles.
    argv = ["validate", str(PERIODIC_BOX), "--set", "geometry.side=0.05"]
    assert main(argv) == 0
    assert "25 fluid + 0 boundary particles" in capsys.readouterr().out


RUN_OVERRIDES = ["run.end_time=0.002", "run.steps_per_chunk=5", "geometry.side=0.05",
                 "case.spacing=0.01"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """One real run of the periodic box (25 particles, one chunk of 5 steps)."""
    out_file = tmp_path_factory.mktemp("run") / "x.h5"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = main(["run", str(PERIODIC_BOX)] + _set_args(RUN_OVERRIDES)
                      + ["-o", str(out_file), "--quiet"])
    return status, out_file, stdout.getvalue(), stderr.getvalue()


def test_run_writes_a_complete_file(tiny_run):
    status, out_file, stdout, stderr = tiny_run
    assert status == 0, stderr
    assert stdout.strip() == str(out_file)
    assert out_file.exists()
    assert not Path(str(out_file) + ".partial").exists()
    assert [p.name for p in out_file.parent.iterdir()] == ["x.h5"]
    assert "25 fluid + 0 boundary particles" in stderr


def test_run_file_schema(tiny_run):
    _, out_file, _, _ = tiny_run
    with h5py.File(out_file, "r") as f:
        attrs = f.attrs
        assert attrs["format"] == "sphks-run"
        assert attrs["format_version"] >= 1
        assert attrs["dtype"] == "float32"
        assert isinstance(attrs["device"], str) and attrs["device"]
        assert int(attrs["n_fluid"]) == 25
        assert int(attrs["n_boundary"]) == 0
        assert int(attrs["dimension"]) == 2
        config = tomllib.loads(attrs["config"])
        assert config["case"]["geometry"] == "periodic_box"
        np.testing.assert_allclose(attrs["box"], [0.05, 0.05], rtol=1e-12)
        assert list(attrs["periodic"]) == [True, True]

        n = int(attrs["n_fluid"])
        snaps = f["snapshots"]
        position = snaps["position"]
        assert position.ndim == 3
        T = position.shape[0]
        assert T >= 2
        assert position.shape == (T, n, 2)
        assert position.dtype == np.float32
        assert snaps["velocity"].shape == (T, n, 2)
        assert snaps["density"].shape == (T, n)
        assert snaps["pressure"].shape == (T, n)
        assert snaps["wall_force"].shape == (T, 2)
        time, step = snaps["time"][()], snaps["step"][()]
        assert time.shape == step.shape == (T,)
        assert time[0] == 0.0 and step[0] == 0
        assert np.all(np.diff(time) > 0)
        assert step[-1] == 5  # one chunk of 5 steps covers 0.002 s
        assert time[-1] >= 0.002
        assert np.all(np.isfinite(position[()]))
        # The particles moved (random initial velocities) and stayed inside the box.
        assert not np.array_equal(position[0], position[-1])
        assert np.all((position[()] >= 0.0) & (position[()] < 0.05))

        assert "position" in f["state"]
        final = f["state/position"][()]
        assert final.shape == (n, 2)
        np.testing.assert_array_equal(final, position[-1])
        assert int(f["state/step"][()]) == step[-1]
        assert "dt" in f["params"]
        assert f["boundary/position"].shape == (0, 2)


def test_run_file_config_reproduces_the_run(tiny_run):
    """The stored config, with any overrides the file records, must describe the run made.

    The file says n_fluid = 25 (side 0.05 m); a ``config`` attribute that still says
    side = 0.2 m (400 particles) and end_time = 0.1 s, with the --set overrides recorded
    nowhere, cannot reproduce the run.
    """
    _, out_file, _, _ = tiny_run
    with h5py.File(out_file, "r") as f:
        raw = tomllib.loads(f.attrs["config"])
        overrides = f.attrs.get("overrides", [])
    if isinstance(overrides, str):
        overrides = [overrides]
    for item in overrides:
        apply_override(raw, str(item))
    cfg = validate(raw)
    assert cfg["geometry"]["side"] == 0.05, "the --set overrides are not recorded in the run file"
    assert cfg["run"]["end_time"] == 0.002
    assert cfg["run"]["steps_per_chunk"] == 5


def test_compilation_cache_is_reused_and_changes_nothing(tmp_path):
    # Two `sphks run` processes of the same tiny case with the cache on: the first fills
    # the folder, the second reads it and writes the same snapshots.
    from sphks import _xla_cpu

    # XLA's default threads here (the suite's workers run with one thread each)
    env = {k: v for k, v in os.environ.items()
           if k not in ("PJRT_NPROC", _xla_cpu.THREADS, _xla_cpu._OWN_NPROC)}
    env["SPHKS_COMPILATION_CACHE"] = str(tmp_path / "cache")
    outs = []
    for k in range(2):
        out = tmp_path / f"run{k}.h5"
        proc = subprocess.run([sys.executable, "-m", "sphks.cli", "run", str(PERIODIC_BOX),
                               *_set_args(RUN_OVERRIDES), "-o", str(out), "--quiet"],
                              capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs.append(out)
        if k == 0:
            entries = sorted(p.name for p in (tmp_path / "cache").iterdir())
            assert entries, "the first run cached nothing"
    with h5py.File(outs[0]) as a, h5py.File(outs[1]) as b:
        np.testing.assert_array_equal(a["snapshots/position"][()], b["snapshots/position"][()])
        np.testing.assert_array_equal(a["snapshots/velocity"][()], b["snapshots/velocity"][()])
    # the second run added no new program of its own: it found them all
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == entries
    # one CPU thread for XLA: the same snapshots, bit for bit
    out = tmp_path / "one_thread.h5"
    proc = subprocess.run([sys.executable, "-m", "sphks.cli", "--cpu-threads", "1", "run",
                           str(PERIODIC_BOX), *_set_args(RUN_OVERRIDES), "-o", str(out), "--quiet"],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with h5py.File(outs[0]) as a, h5py.File(out) as b:
        np.testing.assert_array_equal(a["snapshots/position"][()], b["snapshots/position"][()])


def test_cpu_threads_setting(monkeypatch, capsys):
    from sphks import _xla_cpu

    monkeypatch.delenv("PJRT_NPROC", raising=False)
    monkeypatch.delenv(_xla_cpu._OWN_NPROC, raising=False)
    monkeypatch.setenv(_xla_cpu.THREADS, "3")
    _xla_cpu.apply()
    assert os.environ["PJRT_NPROC"] == "3"
    _xla_cpu.set_threads(0)  # back to all cores: sphks's own setting is withdrawn
    assert "PJRT_NPROC" not in os.environ
    monkeypatch.setenv("PJRT_NPROC", "5")  # the user's own setting wins
    _xla_cpu.set_threads(2)
    assert os.environ["PJRT_NPROC"] == "5"
    monkeypatch.setenv(_xla_cpu.THREADS, "many")
    with pytest.warns(UserWarning, match="SPHKS_CPU_THREADS ignored: 'many' is not a whole number"):
        _xla_cpu.apply()
    with pytest.raises(SystemExit) as exit_info:
        main(["--cpu-threads", "-1", "validate", "x.toml"])
    assert exit_info.value.code == 2
    assert "--cpu-threads: '-1' is not a whole number" in capsys.readouterr().err


def test_the_calibration_live_line_says_when_a_window_is_extended():
    """The planned seconds grow when a drifting window is extended: the live line says so
    instead of letting its total change without a word."""
    import io

    from sphks.cli import _LiveLine, _measuring

    stream = io.StringIO()
    on_chunk = _measuring(_LiveLine(stream), [2])
    on_chunk("iterate", 4, 1.0, 4.5)
    assert "window extended" not in stream.getvalue()
    on_chunk("iterate", 4, 5.0, 7.5)   # the same measurement, 3 s more planned
    last = stream.getvalue().split("\r")[-1]
    assert "iterate 2: 4 members, t = 5.00 of 7.50 s simulated, window extended" in last
