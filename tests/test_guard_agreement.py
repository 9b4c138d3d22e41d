"""One guard for single and batched runs: the same fault stops both with the same message."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphks import Model, PhysicsOptions, RoughnessLayout, channel
from sphks.batch import BatchRunner, Member, member_params, stack
from sphks.driver import Guards, SimulationUnstable, run
from sphks.geometry.cell import layout_cell
from sphks.step import make_simulation

CHUNK = 10


@pytest.fixture(scope="module")
def cell():
    case = channel(dimension=2, length=0.16, depth=0.05, slope=0.01, spacing=0.01,
                   boundary_spacing=0.005, initial_velocity=0.5, expected_velocity=2.0,
                   roughness=RoughnessLayout(jnp.asarray(0.004, jnp.float64),
                                             jnp.asarray(0.04, jnp.float64)),
                   model=Model(dimension=2, viscosity="laminar", wall="lennard_jones"),
                   options=PhysicsOptions(alpha=0.0, wall_range=0.01, sound_speed=20.0),
                   variable_box=True, dtype=jnp.float64)
    return layout_cell(case)


def _nan_density(state):
    return state.set(density=state.density.at[5].set(jnp.nan))


def _below_the_bed(cell):
    bed = float(cell.case.params.boundary.position[:, -1].min())
    return lambda state: state.set(position=state.position.at[7, -1].set(bed - 0.04))


@pytest.mark.parametrize("fault, guards, expected", [
    ("density", Guards(), "non-finite values in chunk 1"),
    ("courant", Guards(max_courant=0.05), "CFL condition violated in chunk 1"),
    ("escape", Guards(), "1 fluid particles crossed a wall in chunk 1"),
])
def test_the_same_fault_stops_a_single_and_a_batched_run_alike(cell, fault, guards, expected):
    member = Member(0.01, float(cell.reference.elevation), float(cell.reference.spacing),
                    float(cell.case.params.wall_strength), float(cell.case.params.wall_range))
    params = member_params(cell, member)
    sim = make_simulation(cell.case)
    state = jax.jit(sim.init)(cell.case.state, sim.allocate(cell.case.state, params), params)
    spoil = {"density": _nan_density, "courant": lambda s: s, "escape": _below_the_bed(cell)}
    start = spoil[fault](state)
    with pytest.raises(SimulationUnstable) as single:
        run(cell.case, 1, CHUNK, state=start, params=params, sim=sim, guards=guards)
    runner = BatchRunner(cell, steps_per_chunk=CHUNK, devices=jax.devices()[:1])
    with pytest.raises(SimulationUnstable) as batched:
        runner.run([member], CHUNK * float(cell.case.params.dt) * 0.999,
                   start=stack([start]), guards=guards)
    assert expected in str(single.value)
    assert str(batched.value) == f"member 0 ({member}): {single.value}"
    # both keep the state the chunk started from
    np.testing.assert_array_equal(single.value.last_good.position, start.position)
    np.testing.assert_array_equal(batched.value.partial.final.position[0], start.position)
