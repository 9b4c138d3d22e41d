"""A short sloped-channel run: mass conserved, nothing leaves through the bed, bed drag opposes the flow."""

import jax.numpy as jnp
import numpy as np
import pytest

import sphks
from sphks.driver import run, steps_for
from sphks.geometry import preset

SLOPE, U0 = 0.01, 1.0


@pytest.fixture(scope="module")
def short_run():
    case = sphks.channel(length=0.32, depth=0.12, slope=SLOPE, spacing=0.02,
                         initial_velocity=U0, roughness=preset("R4"),
                         model=sphks.Model(wall="lennard_jones", viscosity="artificial"),
                         options=sphks.PhysicsOptions(alpha=0.02))
    offset = np.asarray(dict(case.info)["origin_offset"])
    history = []

    def record(report):
        s = report.state
        history.append(dict(time=float(s.time), position=np.asarray(s.position) - offset,
                            wall_force=np.asarray(jnp.sum(s.mass[:, None] * s.wall_acceleration, 0)),
                            mass=float(jnp.sum(s.mass))))

    n_chunks, per_chunk = steps_for(case, 0.5, 100)
    state, _, _ = run(case, n_chunks, per_chunk, on_chunk=record)
    return case, state, history


def test_gravity_is_tilted_by_the_slope(short_run):
    case, _, _ = short_run
    g = np.asarray(case.params.gravity)
    assert g[0] == pytest.approx(9.81 * SLOPE)
    assert np.linalg.norm(g) == pytest.approx(9.81)


def test_mass_is_conserved_and_no_particle_leaves(short_run):
    case, state, history = short_run
    initial = float(jnp.sum(case.state.mass))
    assert all(h["mass"] == pytest.approx(initial, rel=1e-7) for h in history)
    assert state.position.shape == case.state.position.shape
    assert all(np.all(h["position"][:, -1] > 0.0) for h in history)   # above the bed
    assert np.all(np.isfinite(np.asarray(state.velocity)))


def test_bed_force_points_against_the_flow(short_run):
    """Newton: M du/dt = F_bed + M g sin(theta), so the mean bed force follows from the
    momentum change; the instantaneous force is impulsive (rows) and only its mean is asked."""
    case, state, history = short_run
    mass = float(jnp.sum(case.state.mass))
    momentum_change = float(jnp.sum(state.mass * state.velocity[:, 0])) - mass * U0
    duration = float(state.time)
    mean_bed_force = momentum_change / duration - mass * float(case.params.gravity[0])
    assert mean_bed_force < 0.0                           # the rows drag the flow back
    assert float(jnp.mean(state.velocity[:, 0])) > 0.0    # which still moves downstream
    # the integrated wall force is exactly that momentum balance (trapezoidal leapfrog)
    impulse = float(state.wall_impulse[0])
    assert impulse == pytest.approx(momentum_change - mass * float(case.params.gravity[0]) * duration,
                                    rel=1e-3)
