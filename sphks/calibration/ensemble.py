"""An ensemble of replicas: B copies of one layout's flow, started a little apart.

One trajectory of a small 2D cell is chaotic: the block means of one window underestimate
how far independent trajectories of the same layout spread. The calibrator therefore
measures every steady n over B replicas run as one batch (``SteadyRunner.measure_batch``).
Replica 0 is the unperturbed start; replica k > 0 has its fluid positions moved by
``POSITION_NOISE`` spacings and its velocities by ``VELOCITY_NOISE`` of the bulk speed
(Gaussian, per component, seeded by (seed, k): reproducible).

``Ensemble`` is the mean, its standard error and its 95 % interval: the between-replica
standard error s / sqrt(B) with Student's t at B - 1 degrees of freedom, or the replicas'
within-window (batch-means) error where that is larger (t at B x 3 degrees of freedom:
each window's 4 blocks). ``regime_verdict`` says whether the replicas settled in one
cavity regime with one mode of n, or are "ambiguous".
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from ..case import State

POSITION_NOISE = 0.02
"""Standard deviation of a replica's position perturbation, in fluid spacings (0.2 mm on
the quick cell: far inside the particles' 10 mm spacing, no particle is pushed into a wall)."""

VELOCITY_NOISE = 0.01
"""Standard deviation of a replica's velocity perturbation, fraction of the fluid's bulk
speed (at least 1 cm/s where the fluid is at rest)."""

WINDOW_BLOCKS = 4
"""Blocks of one averaging window (``SteadyRunner``'s batch means): 3 degrees of freedom."""

GAP_FACTOR = 4.0
"""Bimodality: the replica n split at their largest gap are two modes when the gap exceeds
this many times (at least; ``gap_factor``: more for a few replicas) the larger of the
groups' pooled standard deviation and the replicas' typical within-window standard
deviation (``bimodal``)."""

FALSE_ALARM = 0.01
"""The chance that B replicas of one mode (normal scatter) are called bimodal: ``gap_factor``
sets the gap's threshold so. With a fixed factor of 4 it was 10 % at B = 4, 6 % at 6 and
2.5 % at 8 (a 2 + 2 split of four values is common, and two pairs give a pooled standard
deviation of two degrees of freedom only)."""


def _gap_statistic(samples: np.ndarray) -> np.ndarray:
    """Per row of ``samples`` (draws x B): the largest gap of the sorted row over the two
    groups' pooled standard deviation where both groups hold >= 2 values, else 0."""
    x = np.sort(samples, axis=1)
    count = x.shape[1]
    gaps = np.diff(x, axis=1)
    cut = np.argmax(gaps, axis=1) + 1
    s1 = np.concatenate([np.zeros((len(x), 1)), np.cumsum(x, axis=1)], axis=1)
    s2 = np.concatenate([np.zeros((len(x), 1)), np.cumsum(x * x, axis=1)], axis=1)
    rows = np.arange(len(x))
    low_sum, low_sq = s1[rows, cut], s2[rows, cut]
    high_sum, high_sq = s1[:, -1] - low_sum, s2[:, -1] - low_sq
    ss = (low_sq - low_sum ** 2 / cut) + (high_sq - high_sum ** 2 / (count - cut))
    pooled = np.sqrt(np.maximum(ss, 0.0) / (count - 2))
    valid = (cut >= 2) & (count - cut >= 2) & (pooled > 0)
    return np.where(valid, gaps[rows, cut - 1] / np.where(pooled > 0, pooled, 1.0), 0.0)


@functools.cache
def gap_factor(count: int) -> float:
    """The gap threshold for ``count`` replicas, in pooled standard deviations: the larger
    of ``GAP_FACTOR`` and the (1 - ``FALSE_ALARM``) quantile of ``_gap_statistic`` over
    20 000 seeded draws of ``count`` normal values (16.1 at B = 4, 10.0 at 5, 7.4 at 6, 5.1
    at 8, ``GAP_FACTOR`` from B = 10 on); computed once per count (0.1 s)."""
    draws = np.random.default_rng(20261221).normal(size=(20000, count))
    return max(GAP_FACTOR, float(np.quantile(_gap_statistic(draws), 1.0 - FALSE_ALARM)))


def perturb(state: State, replica: int, *, seed: int, spacing: float, length: float) -> State:
    """Replica ``replica`` of ``state`` (0: ``state`` itself): positions moved by
    N(0, (POSITION_NOISE spacing)^2) per component (x wrapped into the periodic ``length``,
    m), velocities by N(0, (VELOCITY_NOISE max(|V|, 1 cm/s))^2), from the key (seed, replica)."""
    if replica == 0:
        return state
    key = jax.random.fold_in(jax.random.PRNGKey(seed), replica)
    k_x, k_v = jax.random.split(key)
    x, v = state.position, state.velocity
    speed = jnp.maximum(jnp.abs(jnp.sum(state.mass * v[:, 0]) / jnp.sum(state.mass)), 0.01)
    dx = POSITION_NOISE * spacing * jax.random.normal(k_x, x.shape, x.dtype)
    dv = VELOCITY_NOISE * speed * jax.random.normal(k_v, v.shape, v.dtype)
    x = (x + dx).at[:, 0].set(jnp.mod(x[:, 0] + dx[:, 0], length))
    return state.set(position=x, velocity=v + dv)


def replicas(state: State, count: int, *, seed: int, spacing: float, length: float,
             first: int = 0) -> State:
    """Replicas ``first`` .. ``first + count - 1`` of ``state`` (``perturb``), stacked
    along a leading axis."""
    members = [perturb(state, k, seed=seed, spacing=spacing, length=length)
               for k in range(first, first + count)]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *members)


class EnsembleFlow(NamedTuple):
    """The ``SteadyFlow``s of one layout's replicas (one batch); what the calibrator reads
    of a flow between iterates: ``state``, the replicas' stacked final states (no lists:
    every batch allocates its own)."""

    flows: tuple

    @property
    def state(self) -> State:
        return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[f.state for f in self.flows])

    nbrs = None
    samples = ()


def t_quantile(dof: int) -> float:
    """Student's t at 97.5 % (a two-sided 95 % interval) with ``dof`` degrees of freedom."""
    return float(stats.t.ppf(0.975, dof))


class Ensemble(NamedTuple):
    """An ensemble's mean of a quantity with its uncertainty (the quantity's units).

    mean; standard_error: of the mean; half_width: of its 95 % interval; dof: the t's
    degrees of freedom; source: "replicas" (the spread between replicas) or "window" (the
    within-window error, where larger); values: each replica's value."""

    mean: float
    standard_error: float
    half_width: float
    dof: int
    source: str
    values: tuple

    @property
    def relative_half_width(self) -> float:
        return self.half_width / abs(self.mean) if self.mean else math.inf

    @property
    def interval(self) -> tuple[float, float]:
        return self.mean - self.half_width, self.mean + self.half_width


def between_replicas(values) -> Ensemble:
    """The ``Ensemble`` of replica ``values`` from their spread alone: the mean, s / sqrt(B)
    and its 95 % half-width with Student's t at B - 1 degrees of freedom (NaN for one)."""
    x = np.asarray(values, float)
    b = len(x)
    se = float(np.std(x, ddof=1) / math.sqrt(b)) if b > 1 else math.nan
    half = t_quantile(b - 1) * se if b > 1 else math.nan
    return Ensemble(float(np.mean(x)), se, half, b - 1, "replicas", tuple(x))


def summarise(values, relative_errors) -> Ensemble:
    """The ``Ensemble`` of replica ``values`` with their within-window relative standard
    errors (NaN: unknown). Between replicas: s / sqrt(B), t at B - 1; within windows:
    sqrt(sum (e_k x_k)^2) / B, t at 3 B; the larger standard error is taken."""
    x = np.asarray(values, float)
    b = len(x)
    mean = float(np.mean(x))
    within = np.asarray(relative_errors, float) * np.abs(x)
    se_w = float(np.sqrt(np.sum(within**2)) / b) if np.all(np.isfinite(within)) else math.nan
    spread = between_replicas(x)
    if b > 1 and not se_w > spread.standard_error:
        return spread
    if math.isfinite(se_w):
        dof = (WINDOW_BLOCKS - 1) * b
        return Ensemble(mean, se_w, t_quantile(dof) * se_w, dof, "window", tuple(x))
    return Ensemble(mean, math.nan, math.nan, 0, "none", tuple(x))


def bimodal(values, relative_errors) -> bool:
    """Whether replica ``values`` fall into two modes: sorted and split at their largest
    gap, each side holds at least 2 replicas and the gap exceeds ``gap_factor(B)`` times the
    larger of (the two groups' pooled standard deviation, the median within-window standard
    deviation of one replica's n: its relative standard error x sqrt(WINDOW_BLOCKS) x n).
    A single replica apart is an outlier, not a mode; so fewer than 4 replicas are never
    bimodal."""
    x = np.sort(np.asarray(values, float))
    if len(x) < 4:
        return False
    gaps = np.diff(x)
    cut = int(np.argmax(gaps)) + 1
    if cut < 2 or len(x) - cut < 2:
        return False
    low, high = x[:cut], x[cut:]
    pooled_ss = np.sum((low - low.mean())**2) + np.sum((high - high.mean())**2)
    pooled = math.sqrt(pooled_ss / (len(x) - 2))
    errors = np.asarray(relative_errors, float)
    window = float(np.median(errors[np.isfinite(errors)])) * math.sqrt(WINDOW_BLOCKS) * \
        float(np.mean(np.abs(x))) if np.any(np.isfinite(errors)) else 0.0
    scale = max(pooled, window)
    factor = gap_factor(len(x))
    return bool(gaps[cut - 1] > factor * scale) if scale > 0 else bool(gaps[cut - 1] > 0)


def regime_verdict(regimes, values, relative_errors) -> str:
    """What the replicas' n and cavity regimes say about the flow at one layout:

    - "single": one regime, and their n have one mode;
    - "mixed regimes: 2 confined, 4 flushing (n unimodal: one flow)": the labels differ but
      the n do not split: one flow near the regime threshold, reported, not a reason to
      retreat (the label is a count of exchanges per window against a threshold, and
      replicas straddle it while their n agree);
    - "ambiguous: n bimodal: ..." (with the regimes when they differ too): two flows, their
      n in two modes (``bimodal``)."""
    found = sorted(set(regimes))
    counts = ", ".join(f"{sum(r == f for r in regimes)} {f}" for f in found)
    if bimodal(values, relative_errors):
        x = np.sort(np.asarray(values, float))
        cut = int(np.argmax(np.diff(x))) + 1
        modes = (f"n bimodal: {cut} near {x[:cut].mean():.4g}, {len(x) - cut} near "
                 f"{x[cut:].mean():.4g}")
        return f"ambiguous: {counts}; {modes}" if len(found) > 1 else f"ambiguous: {modes}"
    if len(found) > 1:
        return f"mixed regimes: {counts} (n unimodal: one flow)"
    return "single"
