"""The steady runner's measurements close the momentum balance of the fluid.

float64, a small channel cell with rows, the fluid decelerating from 0.6 m/s: the energy
slope S_f = S F / (M g_x) from the walls' drag F over the window must equal the one the
fluid's own momentum change implies, S (1 - dV/dt / g_x) (the walls and gravity are the
only external forces on a periodic cell), and the friction n = R^(2/3) S_f^(1/2) / V must
equal the bed-slope n times (S_f / S)^(1/2).
"""

import jax.numpy as jnp
import numpy as np
import pytest

from sphks import Model, PhysicsOptions, RoughnessLayout, channel
from sphks.calibration import layout_cell
from sphks.batch import stack
from sphks.calibration.steady import SteadyRunner, bulk_velocity

SLOPE = 0.01


@pytest.fixture(scope="module")
def runner():
    case = channel(dimension=2, length=0.08, depth=0.04, slope=SLOPE, spacing=0.01,
                   boundary_spacing=0.005, initial_velocity=0.6, expected_velocity=2.0,
                   roughness=RoughnessLayout(jnp.asarray(0.006), jnp.asarray(0.04)),
                   model=Model(dimension=2, viscosity="laminar", wall="lennard_jones",
                               turbulence="sps"),
                   options=PhysicsOptions(alpha=0.0, wall_range=0.01, sound_speed=20.0),
                   variable_box=True, dtype=jnp.float64)
    return SteadyRunner(layout_cell(case), slope=SLOPE, steps_per_chunk=20, n_samples=2,
                        max_extensions=0)


@pytest.fixture(scope="module")
def flow(runner):
    case = runner.cell.case
    dt = float(case.params.dt)
    # one trajectory: a batch of one
    return case, runner.measure_batch(stack([case.state]), [runner.cell.reference], case.params,
                                      spin_up=100 * dt, average=200 * dt)[0]


def test_energy_slope_is_the_momentum_balance(flow):
    case, f = flow
    start = f.samples[0][0]          # the window's first state
    v0, v1 = float(bulk_velocity(start)), float(bulk_velocity(f.state))
    g_x = float(case.params.gravity[0])
    expected = SLOPE * (1.0 - (v1 - v0) / (f.window * g_x))
    assert f.energy_slope == pytest.approx(expected, rel=1e-6)
    # the rows drag the fast start hard: the fluid decelerates, S_f well above S
    assert f.energy_slope > 2 * SLOPE


def test_friction_n_is_manning_with_the_energy_slope(flow):
    _, f = flow
    assert f.friction_n == pytest.approx(f.manning_n * np.sqrt(f.energy_slope / SLOPE),
                                         rel=1e-9)
    assert f.manning_n == pytest.approx(f.hydraulic_radius ** (2 / 3) * np.sqrt(SLOPE)
                                        / f.bulk_velocity, rel=1e-9)


def test_the_flow_carries_its_cavity_regime_and_profile_verdict(flow, runner):
    from sphks.analysis.cavity import cavity_exchange, evenly_spaced_rows

    case, f = flow
    summary = f.summary()
    # rows at e = 6 mm with r0 = 10 mm: the cavities reach 16 mm above the bed
    assert f.cavity.top == pytest.approx(0.016, rel=1e-6)
    assert summary["cavity_regime"] == f.cavity.regime in ("confined", "flushing")
    assert summary["cavity_window"] == pytest.approx(f.window, rel=1e-9)
    # this 4 cm deep cell leaves too few profile bins above the roughness for the fits:
    # the verdict is absent and says why (deeper cells get "log-law", "parabolic", "neither")
    assert summary["profile_shape"] == ""
    assert summary["profile_verdict_reasons"].startswith("no verdict: the fitting band holds")
    # the rows the runner finds in the parameters are the builder's, x = (k + 1/2) s: half a
    # spacing of shift moves the same particles out of their cavities for both
    final = np.asarray(f.state.position) - np.array([0.0, runner.cell.bed_level])
    moved = np.stack([final, final + np.array([0.02, 0.0])])
    mine = runner._cavity(np.array([0.0, 1.0]), moved, case.params, 0.08)
    builder = cavity_exchange([0.0, 1.0], moved, evenly_spaced_rows(0.04, 0.08), length=0.08,
                              top=f.cavity.top)
    assert mine.mean_count > 0 and 0 < mine.exits
    assert (mine.exits, mine.mean_count) == (builder.exits, builder.mean_count)


def test_block_standard_error():
    from sphks.calibration.steady import _standard_error

    # mean 2.5, sample std sqrt(5/3), 4 blocks: (sqrt(5/3) / 2) / 2.5
    assert _standard_error([1.0, 2.0, 3.0, 4.0]) == pytest.approx(np.sqrt(5 / 3) / 2 / 2.5)
    assert np.isnan(_standard_error([1.0]))


def test_speeding_up_reads_the_momentum_balance(flow):
    from sphks.calibration.measure import speeding_up

    _, f = flow
    # the fast start decelerates (S_f > 2 S): not speeding up, steady or not
    assert not speeding_up(f, SLOPE) and not speeding_up(f._replace(steady=False), SLOPE)
    # walls holding a fifth of the weight: speeding up, unless the window was steady
    runaway = f._replace(steady=False, energy_slope=0.2 * SLOPE)
    assert speeding_up(runaway, SLOPE)
    assert not speeding_up(runaway._replace(steady=True), SLOPE)
    # creeping towards uniform flow (walls hold 90 % of the weight): not a runaway
    assert not speeding_up(f._replace(steady=False, energy_slope=0.9 * SLOPE), SLOPE)


def test_a_batch_of_layouts_measures_what_each_does_alone(flow, runner):
    # the calibrator's finite-difference sides run as one vmapped batch: each member's
    # SteadyFlow must equal the one-by-one measurement (a batch of one) from the same start
    from sphks import RoughnessLayout

    case, f = flow
    cell = runner.cell
    dt = float(case.params.dt)
    layouts = [RoughnessLayout(jnp.asarray(e, jnp.float64), jnp.asarray(s, jnp.float64))
               for e, s in ((0.005, 0.04), (0.007, 0.044))]
    starts = [cell.restretch(f.state, cell.reference, lay) for lay in layouts]
    alone = [runner.measure_batch(stack([s]), [lay], case.params, spin_up=40 * dt,
                                  average=60 * dt)[0] for s, lay in zip(starts, layouts)]
    batch = runner.measure_batch(stack(starts), layouts, case.params, spin_up=40 * dt,
                                 average=60 * dt)
    for a, b in zip(alone, batch):
        for key in ("manning_n", "friction_n", "bulk_velocity", "depth", "energy_slope",
                    "bed_shear", "window", "simulated"):
            assert getattr(b, key) == pytest.approx(getattr(a, key), rel=1e-8), key
        assert b.steady == a.steady
        # the same cavities: the rows in use at each layout, the same particles in them
        assert b.cavity.top == pytest.approx(a.cavity.top, rel=1e-9)
        assert (b.cavity.exits, b.cavity.mean_count) == (a.cavity.exits, a.cavity.mean_count)
        # every member gets what one trajectory gets: its profile verdict and its samples,
        # unbatched (state, nbrs) pairs from the same places of the window
        assert (b.profile_shape, b.profile_verdict_reasons) == (a.profile_shape,
                                                                a.profile_verdict_reasons)
        assert b.profile_verdict_reasons
        assert len(b.samples) == len(a.samples) == runner.n_samples
        for (state, nbrs), (alone_state, _) in zip(b.samples, a.samples):
            assert state.position.shape == case.state.position.shape and nbrs.idx.ndim == 2
            assert float(state.time) == pytest.approx(float(alone_state.time), rel=1e-12)
            np.testing.assert_allclose(np.asarray(state.position),
                                       np.asarray(alone_state.position), rtol=0, atol=1e-9)
    # the two layouts differ: the batch did not measure one member twice
    assert batch[0].friction_n != pytest.approx(batch[1].friction_n, rel=1e-3)


def test_depth_is_the_volume_the_mass_fills(flow):
    # default depth: the fluid's mass at rest density over the cell's bed (2D: per unit
    # width); the free surface stands within a particle spacing of it in this short run
    case, f = flow
    volume = float(np.sum(case.state.mass)) / (float(case.params.rest_density)
                                                * float(case.params.box[0]))
    assert f.depth == pytest.approx(volume, rel=1e-9)
    assert f.hydraulic_radius == pytest.approx(volume, rel=1e-9)   # 2D: R = H
    assert abs(f.dilation * f.depth - f.depth) < 0.01


@pytest.mark.parametrize("depth", ["volume", "surface"])
def test_analysis_and_the_calibrator_report_the_same_energy_slope(runner, flow, depth):
    from sphks.analysis.channel_run import analyze_channel
    from sphks.batch import member_of as _member
    from sphks.calibration.steady import SteadyRunner

    case, f = flow
    dt = float(case.params.dt)
    seen = []
    measured = SteadyRunner(runner.cell, slope=SLOPE, steps_per_chunk=20, n_samples=2,
                            max_extensions=0, depth=depth).measure_batch(
        stack([f.state]), [runner.cell.reference], case.params, spin_up=0.0, average=100 * dt,
        on_chunk=lambda states: seen.append(_member(states, 0)))[0]
    offset = np.asarray(dict(case.info)["origin_offset"])
    time = np.array([float(s.time) for s in seen])
    table = analyze_channel(
        time, np.stack([np.asarray(s.position) for s in seen]) - offset,
        np.stack([np.asarray(s.velocity) for s in seen]), np.asarray(seen[-1].mass),
        np.zeros((len(seen), 2)), slope=SLOPE, length=float(case.params.box[0]),
        spacing=0.01, window=time[-1] - time[0], depth=depth,
        wall_impulse=np.stack([np.asarray(s.wall_impulse) for s in seen]))
    assert measured.window == pytest.approx(time[-1] - time[0], rel=1e-12)
    assert table["energy_slope"] == pytest.approx(measured.energy_slope, rel=1e-12)
    # the dilation moves R and n between the depths, never the energy slope
    assert measured.energy_slope == pytest.approx(
        float(-(seen[-1].wall_impulse[0] - seen[0].wall_impulse[0]) / (time[-1] - time[0]))
        / (float(np.sum(seen[-1].mass)) * 9.81), rel=1e-9)
