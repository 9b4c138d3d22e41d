"""Hydrostatic tank: pressure = rho g (H - z) in the bulk; wall force = weight (every wall model)."""

import functools

import jax.numpy as jnp
import numpy as np
import pytest

import sphks
from sphks.driver import run, steps_for
from sphks.physics.eos import tait_pressure
from sphks.validation import hydrostatic_pressure

WIDTH, DEPTH, DX = 0.2, 0.2, 0.01
SETTLE, AVERAGE = 1.0, 0.25  # s: run this long, average over the last AVERAGE


@functools.lru_cache(maxsize=None)
def settle(wall):
    case = sphks.hydrostatic_tank(width=WIDTH, fluid_depth=DEPTH, spacing=DX,
                                  model=sphks.Model(wall=wall, viscosity="artificial"),
                                  options=sphks.PhysicsOptions(alpha=0.05))
    samples = []

    def record(report):
        s = report.state
        if float(s.time) > SETTLE - AVERAGE:
            samples.append(dict(
                position=np.asarray(s.position),
                pressure=np.asarray(tait_pressure(s.density, case.params.rest_density,
                                                  case.params.sound_speed)),
                wall_force=np.asarray(jnp.sum(s.mass[:, None] * s.wall_acceleration, axis=0))))

    n_chunks, per_chunk = steps_for(case, SETTLE, 50)
    state, _, _ = run(case, n_chunks, per_chunk, on_chunk=record)
    return case, state, samples


@pytest.fixture(scope="module", params=["no_slip", "lennard_jones", "monaghan_kos"])
def settled(request):
    return request.param, *settle(request.param)


def test_wall_force_equals_weight(settled):
    wall, case, state, samples = settled
    weight = float(jnp.sum(state.mass)) * 9.81
    vertical = np.mean([s["wall_force"][-1] for s in samples])
    horizontal = np.mean([s["wall_force"][0] for s in samples])
    assert vertical == pytest.approx(weight, rel=0.02), wall
    assert abs(horizontal) < 0.02 * weight, wall
    assert state.position.dtype == jnp.float32


def test_bulk_pressure_is_hydrostatic():
    # Checked with the no-slip wall: repulsive walls leave no kernel support at the wall
    # and distort the pressure next to it (their force balance is checked above).
    case, state, samples = settle("no_slip")
    offset = dict(case.info)["origin_offset"]
    position = np.mean([s["position"] for s in samples], axis=0) - offset
    pressure = np.mean([s["pressure"] for s in samples], axis=0)
    surface = samples[-1]["position"][:, -1].max() - offset[-1] + 0.5 * DX
    x, z = position[:, 0], position[:, 1]
    bulk = (z > 3 * DX) & (z < 0.75 * surface) & (x > 3 * DX) & (x < WIDTH - 3 * DX)
    assert bulk.sum() > 100
    reference = hydrostatic_pressure(z[bulk], surface)
    relative = np.abs(pressure[bulk] - reference) / reference
    assert relative.max() < 0.03
    assert surface == pytest.approx(DEPTH, abs=0.5 * DX)
