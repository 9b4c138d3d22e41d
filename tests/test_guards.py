"""Guards: an exploding or leaking run stops with a clear message and keeps its last good state."""

from pathlib import Path

import h5py
import numpy as np
import pytest

import sphks
from sphks.cli import main
from sphks.driver import Guards, SimulationUnstable, escaped_count, run

ROOT = Path(__file__).parent.parent


def test_weak_wall_leak_stops_the_run_and_keeps_the_last_good_state(tmp_path, capsys):
    out = tmp_path / "leak.h5"
    # A Lennard-Jones bed 10^4 times too weak for a 2 m/s impact lets the block through.
    code = main(["run", str(ROOT / "configs/validation/falling_block.toml"),
                 "--set", "physics.wall_strength=0.001", "--set", "geometry.drop_height=0.2",
                 "--set", "geometry.block_width=0.05", "--set", "geometry.block_height=0.05",
                 "--set", "run.steps_per_chunk=200", "-o", str(out), "--quiet"])
    assert code == 3
    err = capsys.readouterr().err
    assert "crossed a wall" in err and "wall_strength" in err and "t = " in err
    kept = tmp_path / "leak.unstable.h5"
    assert not out.exists() and not Path(str(out) + ".partial").exists()
    with h5py.File(kept, "r") as f:
        assert f.attrs["status"].startswith("unstable: ")
        last_good = f["state/position"][()]
        offset = np.asarray(__import__("json").loads(f.attrs["info"])["origin_offset"])
        bed = f["boundary/position"][:, -1].min()
    assert np.all(last_good[:, -1] >= bed)          # the kept state is the good one
    assert np.all(np.isfinite(last_good)) and offset.shape == (2,)


def test_speed_limit_stops_an_exploding_run():
    case = sphks.hydrostatic_tank(width=0.1, fluid_depth=0.05, spacing=0.01,
                                  model=sphks.Model(wall="lennard_jones"),
                                  options=sphks.PhysicsOptions(alpha=0.05))
    with pytest.raises(SimulationUnstable, match="exceeds the limit") as info:
        run(case, 3, 20, guards=Guards(max_speed=1e-6))
    assert int(info.value.last_good.step) == 0


def test_escape_count_sees_particles_below_the_bed():
    case = sphks.hydrostatic_tank(width=0.1, fluid_depth=0.05, spacing=0.01,
                                  model=sphks.Model(wall="lennard_jones"),
                                  options=sphks.PhysicsOptions())
    assert int(escaped_count(case.state, case.params, case.domain.periodic)) == 0
    sunk = case.state.set(position=case.state.position.at[:3, -1].set(0.0))
    assert int(escaped_count(sunk, case.params, case.domain.periodic)) == 3
    up = case.state.set(position=case.state.position.at[:2, -1].add(10.0))  # the top is open
    assert int(escaped_count(up, case.params, case.domain.periodic)) == 0


def test_cfl_violation_stops_the_run():
    # A fixed dt four times what the CFL condition allows: Courant = dt c0 / h ~ 0.9 > 0.5.
    case = sphks.hydrostatic_tank(width=0.1, fluid_depth=0.05, spacing=0.01,
                                  model=sphks.Model(wall="lennard_jones"),
                                  options=sphks.PhysicsOptions(alpha=0.05, dt=2e-3))
    courant = 2e-3 * float(case.params.sound_speed) / float(case.params.smoothing_length)
    assert courant > 0.5
    with pytest.raises(SimulationUnstable, match="CFL condition violated") as info:
        run(case, 3, 1)
    assert int(info.value.last_good.step) == 0
    assert f"{courant:.2g}"[:3] in str(info.value)
    run(case, 1, 1, guards=Guards(max_courant=2.0))  # a looser limit lets it through
