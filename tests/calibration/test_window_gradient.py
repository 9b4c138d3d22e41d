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
from sphks.calibration.gradient import GradientEstimator, checkpointed_advance, controls_at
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
    # the calibrator's estimator: its value-and-gradient, ((f, nbrs), df/d(controls)) of
    # the window from a state at the reference layout, and its vmapped form compile once
    # for every test of the module (the vmapped one for batches of 2)
    estimator = GradientEstimator(sim, cell, window_steps=STEPS, checkpoint_steps=CHECKPOINT)
    controls = controls_at(cell.reference, case.params)
    (value, out), grads = estimator.value_and_grad(controls, state, cell.reference, nbrs,
                                                   case.params)
    assert not bool(out.did_buffer_overflow)
    return dict(f=f, value=value, grads=grads, controls=controls, sim=sim, state=state,
                nbrs=nbrs, case=case, cell=cell, estimator=estimator)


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
    est, layout = window["estimator"], cell.reference
    batched = est.batched(stack(controls), stack([state, state]), layout, stack([nbrs, nbrs]),
                          stack(params))
    for k in range(2):
        (f, _), g = est.value_and_grad(controls[k], state, layout, nbrs, params[k])
        assert float(batched[0][0][k]) == pytest.approx(float(f), rel=1e-10)
        for name in ("elevation", "spacing", "wall_strength", "velocity_scale"):
            assert float(getattr(batched[1], name)[k]) == pytest.approx(
                float(getattr(g, name)), rel=1e-8, abs=1e-10)
    assert abs(float(batched[0][0][0]) - float(batched[0][0][1])) > 1e-6   # members differ


# The adjoint over replicas: the replicas' windows at one sample run as one vmapped pass
# (their lists share one capacity); each replica's gradient is the ratio of its windows'
# means, the estimate their mean with a 95 % interval from their spread (t at B - 1).


@pytest.fixture(scope="module")
def replicas(window):
    """2 replicas' samples, 2 each: perturbed copies of the settled state
    (``ensemble.perturb``, replica k of seed 1 and 2) sharing its list."""
    from sphks.calibration.ensemble import perturb

    cell, state, nbrs = window["cell"], window["state"], window["nbrs"]
    length = float(cell.reference_length)
    samples = [[(perturb(state, k, seed=seed, spacing=0.01, length=length), nbrs)
                for seed in (1, 2)] for k in (1, 2)]
    return dict(estimator=window["estimator"], samples=samples, params=window["case"].params,
                layout=cell.reference)


def test_the_vmapped_windows_equal_the_windows_one_by_one(replicas, monkeypatch):
    est, params, layout = replicas["estimator"], replicas["params"], replicas["layout"]
    controls = controls_at(layout, params)
    pairs = [s[0] for s in replicas["samples"]]
    one_by_one = [est.window(controls, state, layout, nbrs, params) for state, nbrs in pairs]
    calls = []
    monkeypatch.setattr(est, "window", lambda *a: calls.append(a))   # the loop: not taken
    batched = est.windows(controls, pairs, layout, params)
    assert calls == [] and len(batched) == 2
    for (f, g), (f1, g1) in zip(batched, one_by_one):
        assert f == pytest.approx(f1, rel=1e-10)
        for name in ("elevation", "spacing", "wall_strength", "velocity_scale"):
            assert float(getattr(g, name)) == pytest.approx(float(getattr(g1, name)),
                                                            rel=1e-8, abs=1e-10)
    assert abs(batched[0][0] - batched[1][0]) > 1e-6   # the replicas differ


def test_the_replica_gradient_is_each_replicas_own_then_their_mean(replicas):
    from sphks.calibration.ensemble import t_quantile

    est, params, layout = replicas["estimator"], replicas["params"], replicas["layout"]
    g = est.over_replicas(replicas["samples"], layout, params, 0.035)
    for mine, samples in zip(g.replicas, replicas["samples"]):
        alone = est(samples, layout, params, 0.035)   # one trajectory's windows in a loop
        assert mine.n_windows == alone.n_windows == 2
        assert mine.dn_de == pytest.approx(alone.dn_de, rel=1e-8)
        assert mine.dn_ds == pytest.approx(alone.dn_ds, rel=1e-8)
    values = np.array([r.dn_de for r in g.replicas])
    assert g.dn_de == pytest.approx(values.mean(), rel=1e-12)
    assert g.elevation.half_width == pytest.approx(
        t_quantile(1) * values.std(ddof=1) / np.sqrt(2), rel=1e-12)
    assert g.elevation.half_width > 0 and g.elevation.dof == 1
