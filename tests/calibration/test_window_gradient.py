"""The adjoint windows: reverse mode through checkpointed steps against central differences.

float64, a small channel cell with raised rows and the fluid moving over them: the
window's mean wall drag f (N/m) is differentiated with respect to the row elevation e,
the row spacing s (through the stretched cell), the wall strength D and the velocity
scale lambda, and compared with central differences of the same function.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphks import Model, PhysicsOptions, RoughnessLayout, channel
from sphks.calibration import bed_drag_fn, layout_cell
from sphks.calibration.gradient import checkpointed_advance, controls_at
from sphks.driver import advance_fn
from sphks.step import make_simulation

STEPS, CHECKPOINT = 30, 10


@pytest.fixture(scope="module")
def window():
    model = Model(dimension=2, viscosity="laminar", wall="lennard_jones", turbulence="sps")
    options = PhysicsOptions(alpha=0.0, wall_range=0.01, sound_speed=20.0)
    case = channel(dimension=2, length=0.08, depth=0.04, slope=0.01, spacing=0.01,
                   boundary_spacing=0.005, initial_velocity=0.6, expected_velocity=2.0,
                   roughness=RoughnessLayout(jnp.asarray(0.006), jnp.asarray(0.04)),
                   model=model, options=options, variable_box=True, dtype=jnp.float64)
    cell = layout_cell(case)
    sim = make_simulation(case)
    nbrs = sim.allocate(case.state, case.params, extra_capacity=6)
    state = jax.jit(sim.init)(case.state, nbrs, case.params)
    # Let the fluid settle against the rows for a moment, so every row is in contact.
    state, nbrs = jax.jit(advance_fn(sim, 600))(state, nbrs, case.params)
    drag = bed_drag_fn(sim, cell, STEPS, CHECKPOINT)
    f = jax.jit(lambda c: drag(c, state, cell.reference, nbrs, case.params)[0])

    def value_and_grad(controls, state, nbrs, params):
        """((f, nbrs), df/d(controls)) of the window from ``state`` with ``params``."""
        return jax.value_and_grad(lambda c: drag(c, state, cell.reference, nbrs, params),
                                  has_aux=True)(controls)

    value_and_grad = jax.jit(value_and_grad)
    (value, out), grads = value_and_grad(controls_at(cell.reference, case.params), state, nbrs,
                                         case.params)
    assert not bool(out.did_buffer_overflow)
    return dict(f=f, value=value, grads=grads, controls=controls_at(cell.reference, case.params),
                sim=sim, state=state, nbrs=nbrs, case=case, cell=cell,
                value_and_grad=value_and_grad)


@pytest.mark.parametrize("name,eps", [("elevation", 1e-7), ("spacing", 1e-7),
                                      ("wall_strength", 1e-5), ("velocity_scale", 1e-7)])
def test_window_gradient_matches_central_differences(window, name, eps):
    c = window["controls"]
    plus = c.set(**{name: getattr(c, name) + eps})
    minus = c.set(**{name: getattr(c, name) - eps})
    fd = (window["f"](plus) - window["f"](minus)) / (2 * eps)
    ad = getattr(window["grads"], name)
    assert abs(float(fd)) > 1e-3  # the drag depends on this control
    assert float(ad) == pytest.approx(float(fd), rel=1e-4)


def test_checkpointed_window_equals_the_plain_scan(window):
    sim, state, nbrs, params = window["sim"], window["state"], window["nbrs"], window["case"].params
    a, _ = jax.jit(checkpointed_advance(sim, STEPS, CHECKPOINT))(state, nbrs, params)
    b, _ = jax.jit(advance_fn(sim, STEPS))(state, nbrs, params)
    np.testing.assert_array_equal(np.asarray(a.position), np.asarray(b.position))
    with pytest.raises(ValueError, match="multiple"):
        checkpointed_advance(sim, 25, CHECKPOINT)


def test_window_drag_is_the_momentum_balance(window):
    # f = -(wall impulse)/(T L): the fluid's x-momentum change equals the weight's impulse
    # minus f T L over the window.
    sim, state, nbrs, params = window["sim"], window["state"], window["nbrs"], window["case"].params
    start = jax.jit(sim.init)(state, nbrs, params)
    end, _ = jax.jit(advance_fn(sim, STEPS))(start, nbrs, params)
    duration = STEPS * float(params.dt)
    momentum = lambda s: float(jnp.sum(s.mass * s.velocity[:, 0]))  # noqa: E731
    weight = float(jnp.sum(state.mass)) * float(params.gravity[0])
    drag = (weight * duration - (momentum(end) - momentum(start))) / (duration * float(params.box[0]))
    assert float(window["value"]) == pytest.approx(drag, rel=1e-9)


def test_vmapped_gradient_equals_members_one_by_one(window):
    # The window's value and gradient vmapped over two members whose slope and D differ (as
    # a batch of sweep members or replicas runs) equal each member's alone.
    from sphks.sweep import Member, member_params, stack

    cell, state, nbrs = window["cell"], window["state"], window["nbrs"]
    e, s = float(cell.reference.elevation), float(cell.reference.spacing)
    members = [Member(0.01, e, s, 10.0, 0.01), Member(0.02, e, s, 6.0, 0.01)]
    params = [member_params(cell, m) for m in members]
    controls = [controls_at(cell.reference, p) for p in params]
    vg = window["value_and_grad"]
    batched = jax.jit(jax.vmap(vg.__wrapped__))(stack(controls), stack([state, state]),
                                                stack([nbrs, nbrs]), stack(params))
    for k in range(2):
        (f, _), g = vg(controls[k], state, nbrs, params[k])
        assert float(batched[0][0][k]) == pytest.approx(float(f), rel=1e-10)
        for name in ("elevation", "spacing", "wall_strength", "velocity_scale"):
            assert float(getattr(batched[1], name)[k]) == pytest.approx(
                float(getattr(g, name)), rel=1e-8, abs=1e-10)
    assert abs(float(batched[0][0][0]) - float(batched[0][0][1])) > 1e-6   # members differ
