"""Batched sweeps: a vmapped batch equals its members run one by one, and sharding the
batch over 4 (forced) CPU devices equals one device."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphks import Model, PhysicsOptions, RoughnessLayout, channel
from sphks.calibration import layout_cell
from sphks.driver import run
from sphks.step import make_simulation
from sphks.sweep import BatchRunner, member_params, member_state, members_of

CHUNK, CHUNKS = 20, 2


def small_cell(dtype=jnp.float64):
    case = channel(dimension=2, length=0.16, depth=0.05, slope=0.01, spacing=0.01,
                   boundary_spacing=0.005, initial_velocity=0.5, expected_velocity=2.0,
                   roughness=RoughnessLayout(jnp.asarray(0.004, dtype), jnp.asarray(0.04, dtype)),
                   model=Model(dimension=2, viscosity="laminar", wall="lennard_jones",
                               turbulence="sps"),
                   options=PhysicsOptions(alpha=0.0, wall_range=0.01, sound_speed=20.0),
                   variable_box=True, dtype=dtype)
    return layout_cell(case)


@pytest.fixture(scope="module")
def batch():
    cell = small_cell()
    members = members_of(cell, 0.01, slope=[0.01, 0.02], elevation=[0.004, 0.005],
                         spacing=[0.04, 0.044])
    runner = BatchRunner(cell, steps_per_chunk=CHUNK, devices=jax.devices()[:1])
    result = runner.run(members, CHUNKS * CHUNK * float(cell.case.params.dt) * 0.999)
    return cell, members, result


def test_members_are_the_cartesian_product(batch):
    _, members, result = batch
    assert len(members) == 8 and len(set(members)) == 8
    assert result.positions.shape[1] == 8 and result.bulk_velocity.shape == (CHUNKS, 8)


def one_by_one(cell, members, n_chunks=CHUNKS, steps=CHUNK):
    """Each member of ``members`` run alone through ``driver.run``: one compiled chunk for
    all (a list allocated once with room to spare, brought up to date for each member)."""
    from sphks.driver import advance_fn

    sim = make_simulation(cell.case)
    advance, init = jax.jit(advance_fn(sim, steps)), jax.jit(sim.init)
    room = sim.allocate(member_state(cell, members[0]), member_params(cell, members[0]),
                        extra_capacity=8)
    finals = []
    for member in members:
        params, start = member_params(cell, member), member_state(cell, member)
        nbrs = sim.update(start.position, room, params)
        assert not bool(nbrs.did_buffer_overflow)
        state, _, _ = run(cell.case, n_chunks, steps, state=init(start, nbrs, params),
                          params=params, nbrs=nbrs, sim=sim, advance=advance)
        finals.append(state)
    return finals


def test_batched_run_equals_members_one_by_one(batch):
    cell, members, result = batch
    for k, state in enumerate(one_by_one(cell, members)):
        np.testing.assert_allclose(result.final.position[k], state.position, atol=1e-10)
        np.testing.assert_allclose(result.final.velocity[k], state.velocity, atol=1e-8)
        np.testing.assert_allclose(result.wall_impulse[-1, k], state.wall_impulse, rtol=1e-9)
    # the members really differ
    assert np.abs(result.final.velocity[0] - result.final.velocity[-1]).max() > 1e-4


SHARDED = textwrap.dedent("""
    import json, sys
    import sphks, jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, {tests!r})
    from test_sweep import small_cell
    from sphks.sweep import BatchRunner, members_of
    cell = small_cell()
    members = members_of(cell, 0.01, slope=[0.01, 0.015, 0.02], wall_strength=[8.0])
    t = 30 * float(cell.case.params.dt) * 0.999
    many = BatchRunner(cell, steps_per_chunk=10).run(members, t)
    one = BatchRunner(cell, steps_per_chunk=10, devices=jax.devices()[:1]).run(members, t)
    print(json.dumps(dict(devices=len(jax.devices()), members=len(members),
        dx=float(np.abs(many.positions - one.positions).max()),
        dv=float(np.abs(many.velocities - one.velocities).max()),
        sharded=str(many.final.position.sharding))))
""")


def test_sharded_sweep_on_2_cpu_devices_equals_one_device():
    # as many host devices as the machine's 2 cores (the command's default); 3 members
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    code = SHARDED.format(tests=os.path.dirname(__file__))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == 2 and out["members"] == 3   # padded to 4 inside
    assert out["dx"] < 1e-12 and out["dv"] < 1e-10


QUICK_SWEEP = ["--set", "sweep.slope=[0.01, 0.02]", "--set", "sweep.elevation=[0.008]",
               "--set", "sweep.ramp_time=0.05", "--set", "run.steps_per_chunk=100"]


@pytest.fixture(scope="module")
def quick_sweep(tmp_path_factory):
    """``sphks sweep`` of configs/quick.toml, two members, 0.1 s: (exit code, output file)."""
    from sphks.cli import QUICK_CONFIG, main

    out = tmp_path_factory.mktemp("quick") / "sweeps" / "sw.h5"   # folder made by the command
    code = main(["sweep", QUICK_CONFIG, "-o", str(out), "--quiet",
                 "--set", "sweep.end_time=0.1", "--set", "sweep.window=0.05",
                 "--set", "sweep.initial_velocity=[0.3, 0.9]"] + QUICK_SWEEP)
    return code, out


def test_sweep_command_writes_a_member_table_and_the_figures(quick_sweep):
    from pathlib import Path

    import h5py

    from sphks.cli import main

    code, out = quick_sweep
    assert code == 0
    tmp_path = out.parent
    rows = (tmp_path / "sw.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and "manning_n [s/m^(1/3)]" in rows[0].split(",")
    for column in ("cavity_regime", "cavity_residence_time [s]", "cavity_exchange_rate [1/s]",
                   "slope [-]", "elevation [m]", "wall_strength [m^2/s^2]"):
        assert column in rows[0].split(",")
    with h5py.File(out) as f:
        assert f.attrs["format"] == "sphks-sweep"
        # what produced it: sphks.io.provenance.origin()
        provenance = json.loads(f.attrs["provenance"])
        assert set(provenance) == {"commit", "command", "written"} and provenance["commit"]
        assert list(f["members/slope"][()]) == [0.01, 0.02]
        assert f["snapshots/position"].shape[1] == 2          # the member axis
        assert np.all(f["analysis/manning_n"][()] > 0)
        # each member starts at its own velocity (g S t ~ 2e-3 m/s of change by chunk 1)
        assert list(f["members/initial_velocity"][()]) == [0.3, 0.9]
        np.testing.assert_allclose(f["series/bulk_velocity"][0], [0.3, 0.9], atol=0.05)
    assert main(["plot", str(out)]) == 0
    assert Path(str(tmp_path / "sw_fig9.png")).stat().st_size > 1000
    assert Path(str(tmp_path / "sw_fig10.png")).stat().st_size > 1000


def test_sweep_progress_line_has_simulated_seconds_and_an_eta(tmp_path, capsys):
    """Not --quiet: one chunk line rewritten with \\r (chunk k/K, t of the run's simulated
    seconds, the members, an ETA from the chunks' wall times), ended with a newline before
    the member lines; --quiet: none."""
    from sphks.cli import QUICK_CONFIG, main

    sets = ["--set", "sweep.end_time=0.03", "--set", "sweep.window=0.02"] + QUICK_SWEEP
    assert main(["sweep", QUICK_CONFIG, "-o", str(tmp_path / "a.h5"), *sets]) == 0
    err = capsys.readouterr().err
    line = next(line for line in err.split("\n") if line.startswith("\rchunk "))
    shown = line.split("\r")[1:]
    assert len(shown) == 3, line   # 0.03 s in chunks of 100 steps of 1.364e-4 s
    assert shown[-1].startswith("chunk 3/3: t = 0.041 of 0.041 s simulated, 2 members, ETA ")
    assert shown[-1].rstrip().endswith(" s")
    assert main(["sweep", QUICK_CONFIG, "-o", str(tmp_path / "b.h5"), "--quiet", *sets]) == 0
    err = capsys.readouterr().err
    assert "chunk" not in err and "ETA" not in err


def test_a_sweep_file_reads_back_with_its_overrides_and_window(quick_sweep):
    import h5py

    from sphks.sweep import read_sweep, sweep_table

    _, out = quick_sweep
    cell, result = read_sweep(str(out))
    with h5py.File(out) as f:
        np.testing.assert_array_equal(result.positions, f["snapshots/position"][()])
        np.testing.assert_array_equal(result.wall_impulse, f["series/wall_impulse"][()])
        stored = {k: f["analysis"][k][()] for k in ("manning_n", "bulk_velocity", "depth")}
    assert [m.initial_velocity for m in result.members] == [0.3, 0.9]
    # the cell is rebuilt with the command's --set overrides: the same table comes back
    table = sweep_table(cell, result, window=0.05)
    for key, values in stored.items():
        np.testing.assert_allclose([r[key] for r in table], values, rtol=1e-12)
    # each member's cavity regime, its cavities below e + r0 (Lennard-Jones walls)
    for row, member in zip(table, result.members):
        assert row["cavity_regime"] in ("confined", "flushing")
        assert row["cavity_top"] == pytest.approx(member.elevation + member.wall_range)
        assert row["cavity_mean_count"] > 0
    with h5py.File(out) as f:
        assert json.loads(f.attrs["overrides"])[-2:] == QUICK_SWEEP[-3::2]
    early_end = float(result.time[len(result.time) // 2])
    _, early = read_sweep(str(out), end=early_end)
    assert early.time[-1] == early_end and early.snapshot_time[-1] <= early_end
    assert early.positions.shape[0] == len(early.snapshot_time) < len(result.snapshot_time)


def test_read_sweep_rebuilds_the_cell_with_the_stored_overrides(quick_sweep, tmp_path):
    import shutil

    import h5py

    from sphks.sweep import read_sweep

    _, out = quick_sweep
    copy = tmp_path / "copy.h5"
    shutil.copyfile(out, copy)
    with h5py.File(copy, "a") as f:
        f.attrs["overrides"] = json.dumps(["physics.rest_density=1010.0"])
    cell, _ = read_sweep(str(copy))
    assert float(cell.case.params.rest_density) == pytest.approx(1010.0)
    assert float(read_sweep(str(out))[0].case.params.rest_density) != pytest.approx(1010.0)


def test_sweep_spacing_outside_the_stretch_range_is_a_config_error(tmp_path, capsys):
    from sphks.cli import EXIT_CONFIG, QUICK_CONFIG, main

    code = main(["sweep", QUICK_CONFIG, "-o", str(tmp_path / "sw.h5"),
                 "--set", "sweep.spacing=[0.04, 0.1]"])
    assert code == EXIT_CONFIG
    assert capsys.readouterr().err.startswith("sphks: config error: sweep.spacing")
    assert list(tmp_path.iterdir()) == []


def test_initial_velocities_must_match_the_members(tmp_path, capsys):
    from sphks.cli import EXIT_CONFIG, QUICK_CONFIG, main

    code = main(["sweep", QUICK_CONFIG, "-o", str(tmp_path / "sw.h5"),
                 "--set", "sweep.slope=[0.01, 0.02, 0.03]", "--set", "sweep.elevation=[0.008]",
                 "--set", "sweep.spacing=[0.04]", "--set", "sweep.initial_velocity=[1.0, 2.0]"])
    assert code == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith("sphks: config error: sweep.initial_velocity")
    assert "2 initial velocities for 3 members" in err
    assert list(tmp_path.iterdir()) == []


def test_parked_row_slots_do_not_interact():
    # A member with 2 rows (s = 0.08 m) in the 4-slot cell parks 2 slots below the bed; the
    # same run with those particles removed altogether must give the same flow.
    from sphks.sweep import Member, parked_level

    cell = small_cell()
    member = Member(0.01, 0.004, 0.08, 10.0, 0.01)
    params = member_params(cell, member)
    z = np.asarray(params.boundary.position[:, -1])
    parked = np.isclose(z, parked_level(cell))
    assert parked.sum() == 2
    rows = np.asarray(params.boundary.position[-4:])
    np.testing.assert_allclose(rows[~parked[-4:], 0], [0.04, 0.12], atol=1e-12)
    reach = cell.case.cutoff + cell.case.skin
    assert float(cell.case.state.position[:, -1].min()) - parked_level(cell) > reach
    reduced = params.set(boundary=params.boundary.set(
        position=params.boundary.position[~parked], normal=params.boundary.normal[~parked],
        mass=params.boundary.mass[~parked]))
    finals = []
    for p, case in ((params, cell.case), (reduced, cell.case.set(params=reduced))):
        sim = make_simulation(case)
        nbrs = sim.allocate(case.state, p)
        state, _, _ = run(case, 2, 20, state=jax.jit(sim.init)(case.state, nbrs, p), params=p,
                          nbrs=nbrs, sim=sim)
        finals.append(state)
    np.testing.assert_allclose(finals[0].position, finals[1].position, atol=1e-13)
    np.testing.assert_allclose(finals[0].velocity, finals[1].velocity, atol=1e-11)


def test_presets_share_one_cell_with_padding():
    from sphks.geometry.roughness import PRESETS
    from sphks.sweep import parked_level

    case = channel(dimension=2, length=0.32, depth=0.1, slope=0.01, spacing=0.02,
                   boundary_spacing=0.01, initial_velocity=0.5, expected_velocity=2.0,
                   roughness=RoughnessLayout(jnp.asarray(0.02), jnp.asarray(0.08)),
                   model=Model(dimension=2, viscosity="laminar", wall="lennard_jones"),
                   options=PhysicsOptions(alpha=0.0, wall_range=0.02), variable_box=True,
                   dtype=jnp.float64)
    cell = layout_cell(case)
    members = members_of(cell, 0.01, layouts=["smooth", "R1", "R2", "R3", "R4"])
    assert [(m.elevation, m.spacing) for m in members] == [(0.0, 0.0)] + [
        PRESETS[k] for k in ("R1", "R2", "R3", "R4")]
    for m, active in zip(members, (0, 4, 2, 2, 4)):
        params = member_params(cell, m)
        rows = np.asarray(params.boundary.position[-4:])
        raised = ~np.isclose(rows[:, -1], parked_level(cell))
        assert raised.sum() == active
        np.testing.assert_allclose(rows[raised, -1], cell.bed_level + m.elevation, atol=1e-12)
        if active:
            np.testing.assert_allclose(rows[raised, 0], (np.arange(active) + 0.5) * m.spacing,
                                       atol=1e-12)
        assert float(params.box[0]) == pytest.approx(0.32)   # one cell, no stretch


@pytest.fixture(scope="module")
def resumed(batch, tmp_path_factory):
    """The batch's members run one chunk, written, and continued from the file for one more."""
    from sphks.sweep import resume_states, write_sweep

    cell, members, _ = batch
    runner = BatchRunner(cell, steps_per_chunk=CHUNK, devices=jax.devices()[:1])
    one_chunk = CHUNK * float(cell.case.params.dt) * 0.999
    first = runner.run(members, one_chunk)
    path = str(tmp_path_factory.mktemp("resume") / "first.h5")
    write_sweep(path, cell, first, [dict(member=k) for k in range(len(members))])
    second = runner.run(members, one_chunk, start=resume_states(path, cell, members))
    return path, first, second, runner


def test_a_resumed_sweep_continues_the_uninterrupted_run(batch, resumed):
    _, _, whole = batch
    _, first, second, _ = resumed
    np.testing.assert_allclose(second.final.position, whole.final.position, atol=1e-10)
    np.testing.assert_allclose(second.final.velocity, whole.final.velocity, atol=1e-8)
    np.testing.assert_allclose(second.final.density, whole.final.density, rtol=1e-10)
    np.testing.assert_allclose(second.wall_impulse[-1], whole.wall_impulse[-1], rtol=1e-9)
    np.testing.assert_allclose(second.time, whole.time[1:], rtol=1e-12)   # time goes on
    assert int(second.final.step[0]) == 2 * CHUNK


def test_resume_from_a_file_without_final_states_rebuilds_hydrostatic_densities(batch, resumed,
                                                                                tmp_path):
    # Files written before /final kept only the last snapshot's positions and velocities.
    import shutil

    import h5py

    from sphks.sweep import resume_states

    cell, members, _ = batch
    path, first, _, _ = resumed
    old = str(tmp_path / "old.h5")
    shutil.copy(path, old)
    with h5py.File(old, "a") as f:
        del f["final"]
    rebuilt = resume_states(old, cell, members[::-1])   # matched by member, not by order
    exact = jax.tree_util.tree_map(lambda x: x[::-1], first.final)
    np.testing.assert_array_equal(rebuilt.position, exact.position)
    np.testing.assert_array_equal(rebuilt.velocity, exact.velocity)
    np.testing.assert_allclose(rebuilt.wall_impulse, exact.wall_impulse, rtol=1e-12)
    # the rebuilt pressure is hydrostatic: the piezometric head p / (rho0 g_n) + z is one
    # level, the top fluid layer's, for every particle below it
    from sphks.physics.eos import tait_pressure

    params = cell.case.params
    rho0 = float(params.rest_density)
    for k, member in enumerate(members[::-1]):
        g_n = -float(member_params(cell, member).gravity[-1])
        z = np.asarray(rebuilt.position[k, :, -1])
        p = np.asarray(tait_pressure(rebuilt.density[k], rho0, float(params.sound_speed)))
        below = p > 0
        head = p[below] / (rho0 * g_n) + z[below]
        assert below.sum() > 0.8 * z.size
        assert head.std() < 1e-4 * np.ptp(z)          # exact Tait inverse, to first order in p/B
        assert abs(head.mean() - z.max()) < float(dict(cell.case.info)["spacing"])
    assert np.asarray(rebuilt.acceleration).any()   # derivatives recomputed


def test_a_sweep_file_without_the_shear_accumulators_resumes_at_zero_or_is_refused(
        batch, resumed, tmp_path):
    # /final as sweeps wrote it before State had shear_force and shear_impulse
    import shutil

    import h5py

    from sphks.io import BadFile
    from sphks.io.checks import FileNote
    from sphks.io.sweep_file import read_resume_data
    from sphks.sweep import resume_states

    cell, members, _ = batch
    path, first, _, _ = resumed
    old = str(tmp_path / "old.h5")
    shutil.copy(path, old)
    with h5py.File(old, "a") as f:
        del f["final/shear_force"], f["final/shear_impulse"]
    with pytest.warns(FileNote, match="at zero, exact for the \"lennard_jones\" wall"):
        state = resume_states(old, cell, members)    # no shear law: exact
    np.testing.assert_array_equal(state.position, first.final.position)
    np.testing.assert_array_equal(state.wall_impulse, first.final.wall_impulse)
    assert state.shear_impulse.shape == first.final.shear_impulse.shape
    assert not np.asarray(state.shear_impulse).any()
    with pytest.raises(BadFile, match="lacks /final/shear_force, /final/shear_impulse .*"
                                      "run the sweep afresh"):
        read_resume_data(old, lambda count: first.final, cell.case.n_fluid,
                         wall="lennard_jones+log_law")


def test_resume_of_a_member_the_file_does_not_hold_is_a_config_error(resumed, tmp_path, capsys):
    from sphks.cli import EXIT_CONFIG, QUICK_CONFIG, main

    path, _, _, _ = resumed
    out = tmp_path / "next.h5"
    code = main(["sweep", QUICK_CONFIG, "-o", str(out), "--resume", str(tmp_path / "none.h5")])
    assert code == EXIT_CONFIG
    assert "--resume" in capsys.readouterr().err and not out.exists()
    code = main(["sweep", QUICK_CONFIG, "-o", str(out), "--resume", path])
    assert code == EXIT_CONFIG
    assert capsys.readouterr().err.startswith("sphks: config error: --resume")
    assert list(tmp_path.iterdir()) == []


def test_a_member_whose_particles_cross_the_bed_stops_the_sweep(batch, resumed):
    from sphks.driver import SimulationUnstable

    cell, members, _ = batch
    _, first, _, runner = resumed
    bed = float(cell.case.params.boundary.position[:, -1].min())
    leaky = first.final.set(position=first.final.position.at[3, 7, -1].set(bed - 0.04))
    with pytest.raises(SimulationUnstable, match="member 3 .*1 fluid particles crossed a wall"
                       ) as err:
        runner.run(members, CHUNK * float(cell.case.params.dt) * 0.999, start=leaky)
    partial = err.value.partial    # nothing accepted: the last good states are the start
    assert partial.time.shape == (0,) and partial.positions.shape[:2] == (0, len(members))
    np.testing.assert_array_equal(partial.final.position, leaky.position)


def test_an_unstable_sweep_keeps_its_last_good_states(quick_sweep, tmp_path, capsys):
    import shutil

    import h5py

    from sphks.calibration import layout_cell
    from sphks.cli import EXIT_UNSTABLE, QUICK_CONFIG, main
    from sphks.config import build_case, load

    _, previous = quick_sweep
    cell = layout_cell(build_case(load(QUICK_CONFIG)[0], variable_box=True))
    bed = float(cell.case.params.boundary.position[:, -1].min())
    leaky = str(tmp_path / "leaky.h5")
    shutil.copy(previous, leaky)
    with h5py.File(leaky, "a") as f:
        # member 1: one particle out of every neighbour's reach under the bed
        f["final/position"][1, 0, -1] = bed - 0.04
        expected = f["final/position"][()]
    out = tmp_path / "next.h5"
    code = main(["sweep", QUICK_CONFIG, "-o", str(out), "--quiet", "--resume", leaky,
                 "--set", "sweep.end_time=0.05"] + QUICK_SWEEP)
    assert code == EXIT_UNSTABLE
    err = capsys.readouterr().err
    assert "member 1" in err and "crossed a wall" in err and "next.unstable.h5" in err
    assert not out.exists()
    with h5py.File(tmp_path / "next.unstable.h5") as f:
        np.testing.assert_array_equal(f["final/position"][()], expected)


def test_a_runner_keeps_its_largest_list_capacity_for_later_batches(batch, resumed):
    # a calibration runs many short batches (spin-up, window, extensions): a smaller list
    # would be a new shape and a new compilation of the chunk each time
    from sphks.batch import stack

    cell, members, _ = batch
    _, first, _, runner = resumed
    params = stack([member_params(cell, m) for m in members])
    needed = runner.allocate(first.final, params, len(members)).idx.shape[-1]
    grown = runner.allocate(first.final, params, len(members), extra=7).idx.shape[-1]
    assert grown >= needed + 7
    assert runner.allocate(first.final, params, len(members)).idx.shape[-1] == grown
    fresh = BatchRunner(cell, steps_per_chunk=CHUNK, devices=jax.devices()[:1])
    assert fresh.allocate(first.final, params, len(members)).idx.shape[-1] < grown


@pytest.mark.parametrize("value", ["[-0.001]", "[0.0, 0.3]", "[nan]", "[]"])
def test_a_bad_swept_wall_roughness_names_the_key_and_range(tmp_path, capsys, value):
    from sphks.cli import EXIT_CONFIG, QUICK_CONFIG, main

    code = main(["sweep", QUICK_CONFIG, "-o", str(tmp_path / "sw.h5"),
                 "--set", "model.wall=lennard_jones+log_law",
                 "--set", f"sweep.wall_roughness={value}"])
    assert code == EXIT_CONFIG
    err = capsys.readouterr().err
    assert err.startswith("sphks: config error: sweep.wall_roughness"), err
    assert "a list of numbers in [0.0, 0.2]" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_sweep_over_the_wall_roughness_equals_its_members_one_by_one():
    # the small cell with the log-law wall: two k_s, one vmapped batch, then one by one
    case = channel(dimension=2, length=0.16, depth=0.05, slope=0.01, spacing=0.01,
                   boundary_spacing=0.005, initial_velocity=0.5, expected_velocity=2.0,
                   roughness=RoughnessLayout(jnp.asarray(0.004, jnp.float64),
                                             jnp.asarray(0.04, jnp.float64)),
                   model=Model(dimension=2, viscosity="laminar",
                               wall="lennard_jones+log_law", turbulence="sps"),
                   options=PhysicsOptions(alpha=0.0, wall_range=0.01, sound_speed=20.0),
                   variable_box=True, dtype=jnp.float64)
    cell = layout_cell(case)
    members = members_of(cell, 0.01, wall_roughness=[0.0, 0.01])
    assert [m.wall_roughness for m in members] == [0.0, 0.01]
    runner = BatchRunner(cell, steps_per_chunk=CHUNK, devices=jax.devices()[:1])
    result = runner.run(members, CHUNKS * CHUNK * float(case.params.dt) * 0.999)
    for k, (member, state) in enumerate(zip(members, one_by_one(cell, members))):
        assert float(member_params(cell, member).wall_roughness) == member.wall_roughness
        np.testing.assert_allclose(result.final.velocity[k], state.velocity, atol=1e-10)
        np.testing.assert_allclose(result.wall_impulse[-1, k], state.wall_impulse, rtol=1e-9)
    # the rougher wall holds the fluid back
    assert result.wall_impulse[-1, 1, 0] < result.wall_impulse[-1, 0, 0] < 0.0
