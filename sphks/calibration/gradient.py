"""Gradients of the steady-state Manning n: windowed adjoints and the force-balance (implicit) rule.

Back-propagating through a whole spin-up is hopeless (hundreds of thousands of steps of
chaotic particle dynamics: the memory grows with the run and the sensitivities explode).
sphks differentiates short **windows** started from the steady state instead, and turns
them into the steady-state gradient with the force balance (docs/gradients.md).

In uniform flow the walls' mean drag per unit channel length, f, balances the weight's
component along the flow, which does not depend on the layout (the cell's fluid mass per
unit length is fixed). With f = f(theta, V) at steady state, the implicit-function rule
gives dV/dtheta = -(df/dtheta) / (df/dV), and since n = R^(2/3) S^(1/2) / V,

    dn/dtheta = n (df/dtheta) / (df/dlambda),

where lambda scales the window's initial velocities by (1 + lambda) (so df/dlambda =
V df/dV). Both partial derivatives come from one reverse pass through the window
(``closure="measured"``). A short window hardly sees the flow respond to lambda, so the
default closes the rule with the quadratic (Manning) resistance law instead, f ~ V^2 at a
given layout, i.e. df/dlambda = 2 f (``closure="manning"``):

    dn/dtheta = n (df/dtheta) / (2 f),

which is also exactly the sensitivity of the calibrator's friction n, R^(2/3) S_f^(1/2)/V,
at the current velocity. The windows give (f, df/dtheta):
``bed_drag`` maps controls (e, s, D, lambda) to the window's mean drag f (N/m; per unit
width in 2D), from the wall impulse, exact for the leapfrog. The window is a scan of
``jax.checkpoint``-ed chunks: the reverse pass stores the state once per chunk and
recomputes inside a chunk, so its memory grows with K / c + c for K steps in chunks of c,
not with K. Several windows started from different steady states are averaged (ratio of
the means) to beat the turbulence's noise. With B replicas (``calibration.replicas``)
each replica's windows give its own gradient (``GradientEstimator.over_replicas``: the
replicas' windows at each sample run as one vmapped reverse pass); the estimate is their
mean, with a 95 % interval from their spread (Student t at B - 1 degrees of freedom).

The window must be long enough for the near-bed flow to respond: on the quick cell a
window sees the impulsive response of a frozen fluid (the opposite sign) for ~50 steps,
overshoots at 100-200 steps and agrees with finite differences of the steady n from ~400
steps (~2 h / V) on; beyond ~800 steps the chaotic growth makes some windows' sensitivities
blow up (docs/gradients.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax_md import dataclasses

from ..batch import member_of, stack
from ..calibration_settings import CLOSURES
from ..case import Params, State
from ..geometry.cell import LayoutCell
from ..geometry.roughness import RoughnessLayout
from ..step import Simulation
from .ensemble import Ensemble, between_replicas


@dataclasses.dataclass
class Controls:
    """The differentiable inputs of a window: row elevation e (m), row spacing s (m),
    Lennard-Jones strength D (m^2/s^2) and the initial-velocity scale lambda (1)."""

    elevation: jax.Array
    spacing: jax.Array
    wall_strength: jax.Array
    velocity_scale: jax.Array

    @property
    def layout(self) -> RoughnessLayout:
        return RoughnessLayout(self.elevation, self.spacing)


def controls_at(layout: RoughnessLayout, params: Params) -> Controls:
    """Controls at ``layout`` with the case's D and lambda = 0."""
    dtype = params.box.dtype
    return Controls(jnp.asarray(layout.elevation, dtype), jnp.asarray(layout.spacing, dtype),
                    jnp.asarray(params.wall_strength, dtype), jnp.zeros((), dtype))


def checkpointed_advance(sim: Simulation, n_steps: int, checkpoint_steps: int):
    """(state, nbrs, params) -> (state, nbrs) over ``n_steps`` steps, rematerialised per chunk.

    ``n_steps`` must be a multiple of ``checkpoint_steps``. Reverse-mode memory: one state
    per chunk plus one chunk's steps.
    """
    if n_steps % checkpoint_steps:
        raise ValueError(f"window of {n_steps} steps is not a multiple of the checkpoint "
                         f"interval {checkpoint_steps}")

    def advance(state, nbrs, params):
        @jax.checkpoint
        def chunk(carry):
            def body(c, _):
                return sim.step(*c, params), None

            carry, _ = lax.scan(body, carry, None, length=checkpoint_steps)
            return carry

        def outer(carry, _):
            return chunk(carry), None

        (state, nbrs), _ = lax.scan(outer, (state, nbrs), None,
                                    length=n_steps // checkpoint_steps)
        return state, nbrs

    return advance


def bed_drag_fn(sim: Simulation, cell: LayoutCell, n_steps: int, checkpoint_steps: int):
    """f(controls, state0, layout0, nbrs, base) -> (mean wall drag per unit length, N/m; nbrs).

    ``state0`` is a state of the cell at layout ``layout0``; it is carried to the
    controls' layout (stretch), its velocities scaled by (1 + lambda), its derivatives
    recomputed, and advanced ``n_steps``. ``base`` supplies the other parameters.
    """
    advance = checkpointed_advance(sim, n_steps, checkpoint_steps)

    def bed_drag(controls: Controls, state0: State, layout0: RoughnessLayout, nbrs,
                 base: Params):
        params = cell.params(controls.layout, base).set(wall_strength=controls.wall_strength)
        state = cell.restretch(state0, layout0, controls.layout)
        state = state.set(velocity=state.velocity * (1.0 + controls.velocity_scale))
        state = sim.init(state, nbrs, params)
        start = state.wall_impulse[0]
        state, nbrs = advance(state, nbrs, params)
        duration = n_steps * params.dt
        drag = -(state.wall_impulse[0] - start) / (duration * params.box[0])
        return drag, nbrs

    return bed_drag


class SteadyGradient(NamedTuple):
    """dn/d(e, s, D) at steady state from the force balance, with the window statistics.

    dn_de (1/m), dn_ds (1/m), dn_dD (s^2/m^2). drag: mean window drag f (N/m).
    ddrag: the mean of df/d(controls) over the windows (a ``Controls``). spread: the
    standard error of the mean of each partial derivative, same layout. n_windows: windows
    averaged; dropped: windows left out because their sensitivities overflowed (chaotic
    growth beyond the float range).
    """

    dn_de: float
    dn_ds: float
    dn_dD: float
    drag: float
    ddrag: Controls
    spread: Controls
    n_windows: int
    window_steps: int
    dropped: int = 0


class ReplicaGradient(NamedTuple):
    """The adjoint gradient averaged over B replicas: per partial derivative the
    ``Ensemble`` of the replicas' values (``ensemble.between_replicas``: their mean, its
    standard error and 95 % half-width, t at B - 1 degrees of freedom; each replica's value
    in ``values``): elevation dn/de (1/m), spacing dn/ds (1/m), wall_strength dn/dD
    (s^2/m^2). replicas: each replica's ``SteadyGradient`` (the replicas whose windows all
    overflowed left out, counted in ``dropped_replicas``)."""

    elevation: Ensemble
    spacing: Ensemble
    wall_strength: Ensemble
    replicas: tuple
    dropped_replicas: int = 0

    @property
    def dn_de(self) -> float:
        return self.elevation.mean

    @property
    def dn_ds(self) -> float:
        return self.spacing.mean

    @property
    def dn_dD(self) -> float:
        return self.wall_strength.mean


def _finite(grads) -> bool:
    return all(bool(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(grads))


class GradientEstimator:
    """Compiles the windowed value-and-gradient once, alone and vmapped; ``__call__``
    averages it over one trajectory's samples, ``over_replicas`` over each replica's."""

    def __init__(self, sim: Simulation, cell: LayoutCell, *, window_steps: int = 400,
                 checkpoint_steps: int = 20, closure: str = "manning"):
        if closure not in CLOSURES:
            raise ValueError(f"closure = {closure!r}: one of {list(CLOSURES)}")
        self.sim, self.cell, self.closure = sim, cell, closure
        self.window_steps, self.checkpoint_steps = window_steps, checkpoint_steps
        drag = jax.value_and_grad(bed_drag_fn(sim, cell, window_steps, checkpoint_steps),
                                  has_aux=True)
        self.value_and_grad = jax.jit(drag)
        # the windows of several samples at once: stacked controls, states, lists (of one
        # capacity) and parameters (the layout the states are at shared)
        self.batched = jax.jit(jax.vmap(drag, in_axes=(0, 0, None, 0, 0)))

    def window(self, controls, state, layout, nbrs, base):
        """(f, df/dcontrols) of one window; reallocates the list if the window overflowed."""
        for _ in range(4):
            (drag, out), grads = self.value_and_grad(controls, state, layout, nbrs, base)
            if not bool(out.did_buffer_overflow):
                return float(drag), grads
            nbrs = self.sim.allocate(state, self.cell.params(layout, base),
                                     extra_capacity=max(nbrs.max_occupancy // 2, 1))
        raise RuntimeError("the neighbour list keeps overflowing inside a gradient window")

    def windows(self, controls, samples, layout, base) -> list:
        """(f, df/dcontrols) of the windows started at ``samples`` ((state, nbrs) pairs),
        as one vmapped reverse pass when their lists stack (one capacity) and none
        overflows; else window by window (``window``: a list that overflowed reallocated)."""
        shapes = {tuple(x.shape for x in jax.tree_util.tree_leaves(nbrs)) for _, nbrs in samples}
        if len(samples) > 1 and len(shapes) == 1:
            states, lists = (stack(part) for part in zip(*samples))
            count = len(samples)
            (drags, out), grads = self.batched(stack([controls] * count), states, layout,
                                               lists, stack([base] * count))
            if not bool(jnp.any(out.did_buffer_overflow)):
                return [(float(drags[k]), member_of(grads, k)) for k in range(len(samples))]
        return [self.window(controls, state, layout, nbrs, base) for state, nbrs in samples]

    def __call__(self, samples, layout: RoughnessLayout, base: Params,
                 manning: float) -> SteadyGradient:
        """The steady-state gradient of Manning n from windows started at ``samples``."""
        controls = controls_at(layout, base)
        return steady_gradient([self.window(controls, state, layout, nbrs, base)
                                for state, nbrs in samples], manning, closure=self.closure,
                               window_steps=self.window_steps)

    def over_replicas(self, samples: Sequence, layout: RoughnessLayout, base: Params,
                      manning: float) -> ReplicaGradient:
        """The gradient averaged over replicas: ``samples`` holds each replica's (state,
        nbrs) pairs (one batch's: their lists share one capacity), as many for each. The
        replicas' windows at each sample run as one vmapped pass (``windows``); each
        replica's gradient is the ratio of its windows' means at the n ``manning``
        (``__call__``'s), the estimate their mean with its 95 % interval."""
        counts = {len(s) for s in samples}
        if len(counts) != 1:
            raise ValueError(f"the replicas hold {sorted(counts)} samples: as many each")
        controls = controls_at(layout, base)
        each = [[] for _ in samples]
        for at in zip(*samples):   # the replicas' k-th samples, one pass
            for windows, result in zip(each, self.windows(controls, list(at), layout, base)):
                windows.append(result)
        return replica_gradient(each, manning, closure=self.closure,
                                window_steps=self.window_steps)


def steady_gradient(windows: list, manning: float, *, closure: str = "manning",
                    window_steps: int = 0) -> SteadyGradient:
    """The ``SteadyGradient`` of windows' (f, df/dcontrols) at the n ``manning``: the ratio
    of their means, dn/dtheta = n mean(df/dtheta) / df/dlambda with df/dlambda = 2 mean(f)
    (``closure`` "manning") or the windows' mean df/dlambda ("measured"); the windows whose
    sensitivities overflowed are left out and counted (FloatingPointError when all did).
    ``window_steps``: the windows' length, recorded."""
    drags = [f for f, g in windows if _finite(g)]
    grads = [g for f, g in windows if _finite(g)]
    dropped = len(windows) - len(grads)   # outgrew the float range: no information
    if not grads:
        raise FloatingPointError(f"all {dropped} gradient windows overflowed: shorten "
                                 "calibration.window_steps")
    stacked = stack(grads)
    mean = jax.tree_util.tree_map(lambda x: float(jnp.mean(x)), stacked)
    count = len(grads)
    sem = jax.tree_util.tree_map(
        lambda x: float(jnp.std(x, ddof=1) / jnp.sqrt(count)) if count > 1 else float("nan"),
        stacked)
    drag = float(sum(drags) / count)
    df_dlambda = 2.0 * drag if closure == "manning" else mean.velocity_scale
    scale = manning / df_dlambda
    return SteadyGradient(
        dn_de=scale * mean.elevation, dn_ds=scale * mean.spacing,
        dn_dD=scale * mean.wall_strength, drag=drag, ddrag=mean,
        spread=sem, n_windows=count, window_steps=window_steps, dropped=dropped)


def replica_gradient(windows: Sequence[list], manning: float, *, closure: str = "manning",
                     window_steps: int = 0) -> ReplicaGradient:
    """The ``ReplicaGradient`` of each replica's windows' (f, df/dcontrols): each replica's
    ``steady_gradient``, their mean and 95 % interval (``ensemble.between_replicas``); a
    replica whose windows all overflowed is left out and counted."""
    gradients = [steady_gradient(w, manning, closure=closure, window_steps=window_steps)
                 for w in windows if any(_finite(g) for _, g in w)]
    if not gradients:
        raise FloatingPointError(f"every gradient window of all {len(windows)} replicas "
                                 "overflowed: shorten calibration.window_steps")
    return ReplicaGradient(*(between_replicas([getattr(g, name) for g in gradients])
                             for name in ("dn_de", "dn_ds", "dn_dD")),
                           replicas=tuple(gradients),
                           dropped_replicas=len(windows) - len(gradients))
