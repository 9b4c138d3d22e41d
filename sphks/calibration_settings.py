"""Calibration settings: plain data, importable without JAX.

Below both the config, which reads a calibration's defaults and choices from here and
builds ``Settings`` from TOML, and ``sphks.calibration``, which runs them: the config does
not import the calibration package (nor it the config)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .hydraulic_laws import DEPTH, DEPTHS, n_from_ks_loglaw
from .parameters import (Rule, choice, increasing_pair, integer, list_of_numbers, number_range,
                         parameter, positive, subset)

CALIBRATION = "calibration"  # the config section of the settings

PARAMETERS = ("elevation", "spacing")
WALL_CONTROL = "wall_roughness"            # the log-law wall's k_s as the calibrated control
MOVABLE = PARAMETERS + (WALL_CONTROL,)     # what the loop can move (Settings.moved)
CONTROLS = ("auto", "rows", WALL_CONTROL)  # Settings.control
LOG_LAW_WALL = "lennard_jones+log_law"     # the wall model whose k_s the wall control moves

ROUGHNESS_SCALE = 1e-5
"""m: the loop moves the wall control as w = ln(1 + k_s / ROUGHNESS_SCALE) (``log_roughness``),
so that its steps and differences are relative ones (n grows about with ln k_s) and k_s = 0
stays reachable; below this k_s the study cell's wall is hydraulically smooth
(k_s u* / nu < 2 at u* = 0.17 m/s). With k_s itself, a step of 1e-4 of the [0, 0.2] m bounds
is 0.02 mm: the loop took k_s = 0.07 mm, 1.2 % from n = 0.010, for stuck on the bounds."""


def log_roughness(k_s: float) -> float:
    """w = ln(1 + k_s / ROUGHNESS_SCALE), the wall control as the loop moves it (k_s in m)."""
    return math.log1p(k_s / ROUGHNESS_SCALE)


def roughness_of(w: float) -> float:
    """k_s (m) of the loop's wall control w (``log_roughness``'s inverse)."""
    return ROUGHNESS_SCALE * math.expm1(w)
GRADIENTS = ("finite_difference", "adjoint", "log_law")  # Settings.gradient
OBJECTIVES = ("friction_n", "manning_n")     # Settings.objective
CLOSURES = ("manning", "measured")            # Settings.adjoint_closure
BATCHING = ("auto", "always", "never")        # Settings.batch_differences


class Condition(NamedTuple):
    """One flow condition of a calibration (``Settings.conditions``): depth H (m), bed slope
    S and its target Manning n (s/m^(1/3))."""

    depth: float
    slope: float
    target_n: float


@dataclass(frozen=True)
class Settings:
    """How a calibration runs (SI units).

    Each field is declared once (``sphks.parameters.parameter``): its unit, allowed values,
    default and meaning; the config's [calibration] section and its reference in
    docs/config.md are generated from them (``steps_per_chunk`` comes from [run]). What
    spans several fields:

    Spin-ups and averages: the first iterate spins up from the cell's initial state, each
    later one for ``spin_up`` after its layout changed (warm start); ``average`` is
    extended up to 3 times while the flow drifts. ``settle_spin_up`` measures again an
    iterate that reached the bounds while its flow still drifted, or that is still
    speeding up below the target, before the target is judged unreachable or the layout
    runaway. ``batch_differences`` "auto" batches the central differences' sides
    (``SteadyRunner.measure_batch``) on an accelerator only: on a CPU a batch does the same
    arithmetic as the members one by one, and rebuilds every member's list whenever one
    needs it, so it is no faster (benchmarks/RESULTS.md). The adjoint's reverse-mode
    windows start at the chunk ends of the averaging window, so there are at most
    average / (steps_per_chunk dt) of them; on the quick cell windows of 400 steps
    (~2 h / V) agree with finite differences and shorter ones do not, and 512 of them give
    dn/dtheta to about +-1 per m (docs/gradients.md). ``objective`` "friction_n" is
    R^(2/3) S_f^(1/2) / V, the layout's resistance at the current velocity; the
    confirmation always reports both n. ``depth`` "volume" times V is the unit discharge;
    the "surface" stands higher as the surface particles spread apart
    (``SteadyFlow.dilation``). ``replicas``: every steady n is the mean of that many
    seeded replicas run as one batch (``calibration.ensemble``), with a 95 % interval from
    their spread; the confirmation is as many fresh starts; the adjoint's gradient is then
    the mean of the replicas' gradients (each from its own ``gradient_windows`` windows),
    with a 95 % interval from their spread.
    ``control``: what the loop moves (``moved``): the rows' layout (``optimise``), or the
    log-law wall's roughness k_s alone on the smooth bed (the config's rows parked below
    the bed; wall = "lennard_jones+log_law"); "auto" takes the wall control with that wall
    when the target is below ``rows_floor_n``, the rows otherwise: the lowest n at which
    the rows hold a uniform flow is a property of the cell (its depth, slope, resolution,
    wall), measured there, so each config of another cell sets its own (the default's
    measurement: docs/calibration.md, "The rows' floor"). ``slopes`` and
    ``depths``: the conditions calibrated together (``conditions``: depths x slopes), each
    depth its own cell and batch; with ``target_ks`` and ``depths``, ``target_n`` is the
    smallest of the conditions' eq. 7 targets.
    """

    target_n: float = parameter(doc="target Manning n (sphks calibrate; --target-n overrides)",
                                unit="s/m^(1/3)", rule=number_range(0.0, 1.0, lo_open=True),
                                section=CALIBRATION)
    elevation_bounds: tuple[float, float] = parameter(
        doc="[low, high] of the row elevation e (default: [0, 0.1 x depth]; with "
        "calibration.depths the smallest)", unit="m",
        rule=increasing_pair(), section=CALIBRATION)
    spacing_bounds: tuple[float, float] = parameter(
        doc="[low, high] of the row spacing s (default: [0.75, 1.5] x the config's roughness "
        "spacing)", unit="m", rule=increasing_pair(), section=CALIBRATION)
    optimise: tuple[str, ...] = parameter(PARAMETERS, doc="which layout parameters move",
                                          rule=subset(PARAMETERS), section=CALIBRATION)
    tolerance: float = parameter(0.01, doc="stop when |n - target| / target is below this",
                                 rule=number_range(0.0, 0.5, lo_open=True), section=CALIBRATION)
    max_iterations: int = parameter(10, doc="iterates (steady flows) at most",
                                    rule=integer(1, 1000), section=CALIBRATION)
    initial_spin_up: float = parameter(3.0, doc="spin-up of the first iterate from the initial "
                                       "state", unit="s", rule=positive(), section=CALIBRATION)
    spin_up: float = parameter(1.5, doc="spin-up after each layout change (warm start)",
                               unit="s", rule=positive(), section=CALIBRATION)
    average: float = parameter(1.5, doc="averaging window of each iterate (extended while the "
                               "flow drifts)", unit="s", rule=positive(), section=CALIBRATION)
    confirm_spin_up: float = parameter(5.0, doc="spin-up of the independent confirmation run "
                                       "from the initial state", unit="s", rule=positive(),
                                       section=CALIBRATION)
    confirm_rounds: int = parameter(
        1, doc="confirmations at most (the wall roughness control, one slope): a confirmation more "
        "than half the tolerance from the target, in one flow and with its interval within the "
        "tolerance, is followed by a Newton step on ln n from the confirmed n and a new set "
        "of fresh starts; the last is judged", rule=integer(1, 5), section=CALIBRATION)
    settle_spin_up: float = parameter(
        20.0, doc="spin-up of an iterate on the bounds whose flow still drifted, or still "
        "speeding up below the target, measured again before the target is judged unreachable "
        "or the layout runaway (0: never)", unit="s", rule=number_range(0.0, 1e4),
        section=CALIBRATION)
    gradient: str = parameter("finite_difference", doc="how dn/d(e, s) is obtained; "
                              "\"log_law\" (the wall roughness control only): dn/dk_s = n d ln "
                              "n / d k_s of the log law's uniform flow at the iterate's k_s, "
                              "depth and slope, no extra runs",
                              rule=choice(GRADIENTS), section=CALIBRATION)
    fd_step: float = parameter(0.15, doc="finite-difference step, fraction of each bound range",
                               rule=number_range(0.0, 0.5, lo_open=True), section=CALIBRATION)
    batch_differences: str = parameter(
        "auto", doc="run the central differences' sides as one vmapped batch: always, never, "
        "or auto (on an accelerator; on a CPU the batch does the same arithmetic and is no "
        "faster)", rule=choice(BATCHING), section=CALIBRATION)
    window_steps: int = parameter(400, doc="adjoint: steps per reverse-mode window (about "
                                  "2 h / (V dt): shorter windows miss the steady response)",
                                  rule=integer(1), section=CALIBRATION)
    checkpoint_steps: int = parameter(20, doc="adjoint: steps between stored states (must "
                                      "divide window_steps)", rule=integer(1),
                                      section=CALIBRATION)
    gradient_windows: int = parameter(32, doc="adjoint: windows averaged per replica (at most "
                                      "the chunk ends in one average; ~512 in all for +-1 per "
                                      "m on the quick cell)", rule=integer(1),
                                      section=CALIBRATION)
    max_step: float = parameter(0.35, doc="largest move per iteration, fraction of each bound "
                                "range", rule=number_range(0.0, 1.0, lo_open=True),
                                section=CALIBRATION)
    steady_tolerance: float = parameter(0.02, doc="steady when V and kinetic energy drift less "
                                        "than this over the window",
                                        rule=number_range(0.0, 1.0, lo_open=True),
                                        section=CALIBRATION)
    steps_per_chunk: int = parameter(250, doc="steps between host samples (the config's "
                                     "run.steps_per_chunk)", rule=integer(1, 100000))
    objective: str = parameter(
        "friction_n", doc="the n each iterate steers by: Manning with the measured energy "
        "slope S_f (settles before V does) or with the bed slope S (right only once steady)",
        rule=choice(OBJECTIVES), section=CALIBRATION)
    adjoint_closure: str = parameter("manning", doc="adjoint: df/dlambda of the force-balance "
                                     "rule, from the Manning law (2 f) or the windows",
                                     rule=choice(CLOSURES), section=CALIBRATION)
    depth: str = parameter(
        DEPTH, doc="the depth in R and n: the depth the fluid's mass fills at rest density, "
        "or the free surface's mean height (higher where surface particles spread apart at "
        "high Froude numbers)", rule=choice(DEPTHS), section=CALIBRATION)

    # 6: the smallest B measured whose 95 % half-width of the quick cell's bed-slope n is at
    # most half its 3 % tolerance (docs/calibration_log.md, "The ensemble on the quick cell")
    replicas: int = parameter(
        6, doc="replicas B of every steady measurement, run as one batch (their mean is the "
        "n; their spread its interval; the adjoint gradient their gradients' mean, with its "
        "95 % interval); 1: one trajectory, the windows' own error only",
        rule=integer(1, 4096), section=CALIBRATION)
    seed: int = parameter(0, doc="seed of the replicas' perturbations of the initial "
                          "positions and velocities (reproducible)", rule=integer(0),
                          section=CALIBRATION)
    # several conditions: one layout for every slope (sphks calibrate --slope S1,S2,...)
    slopes: tuple[float, ...] | None = parameter(
        None, doc="bed slopes of the conditions calibrated together: one layout meeting the "
        "target at every slope, all in one batch (default: geometry.slope alone)",
        rule=Rule(list, lambda v: list_of_numbers(v, 0.0, 1.0) and len(set(v)) == len(v) >= 2,
                  "a list of at least 2 distinct slopes, each in (0, 1) (one slope: "
                  "geometry.slope)"), section=CALIBRATION)
    depths: tuple[float, ...] | None = parameter(
        None, doc="flow depths of the conditions calibrated together: one layout meeting the "
        "target at every depth x slope, each depth's cell (geometry.depth set to it) one "
        "batch of its slopes x replicas, the batches run in turn (default: geometry.depth "
        "alone)", unit="m",
        rule=Rule(list, lambda v: list_of_numbers(v, 0.0, math.inf) and len(set(v)) == len(v)
                  >= 2, "a list of at least 2 distinct depths, each > 0 (one depth: "
                  "geometry.depth)"), section=CALIBRATION)
    target_ks: float | None = parameter(
        None, doc="the wall's equivalent sand roughness ks: sets each condition's target n "
        "from the study's eq. 7 at its depth (geometry.depth, or each of calibration.depths; "
        "sphks calibrate --target-ks)", unit="m", rule=positive(), section=CALIBRATION)
    control: str = parameter(
        "auto", doc="what the calibration moves: the rows (e, s as calibration.optimise), "
        "the log-law wall roughness k_s alone on the smooth bed (the rows parked; needs "
        "model.wall = \"lennard_jones+log_law\"), or auto: the wall roughness with that wall "
        "when the target is below calibration.rows_floor_n, the rows otherwise",
        rule=choice(CONTROLS), section=CALIBRATION)
    rows_floor_n: float = parameter(
        0.0134, doc="the lowest n at which the cell's raised rows hold a uniform flow, below "
        "which control = \"auto\" takes the wall roughness: a measured property of the cell "
        "(the default: the study's 2D cell at S = 0.01, docs/calibration.md \"The rows' "
        "floor\"; measure and set it for another cell)", unit="s/m^(1/3)",
        rule=number_range(0.0, 1.0, lo_open=True), section=CALIBRATION)
    wall_roughness_bounds: tuple[float, float] = parameter(
        (0.0, 0.2), doc="[low, high] of the log-law wall roughness k_s (within [0, 0.2])",
        unit="m", rule=increasing_pair(), section=CALIBRATION)
    initial_gradient: tuple[float, float] | None = parameter(
        None, doc="[dn/de, dn/ds] the loop's first gradient takes instead of central "
        "differences (the rows, one condition; sphks calibrate --start-from ATLAS.h5 sets it "
        "from the atlas's interpolant)", unit="1/m",
        rule=Rule(list, lambda v: len(v) == 2 and list_of_numbers(v, -1e6, 1e6),
                  "a list [dn/de, dn/ds] of two finite numbers"), section=CALIBRATION)

    def conditions(self, depth: float, slope: float) -> list[Condition]:
        """The conditions calibrated together: every depth of ``depths`` (else ``depth``,
        geometry.depth, m) with every slope of ``slopes`` (else ``slope``, geometry.slope),
        depth by depth in the order given (each depth's slopes one batch). Each target:
        ``target_n``, or with ``target_ks`` and a depth list the study's eq. 7 at the
        condition's depth (one depth: ``target_n`` is already eq. 7's there)."""
        slopes = self.slopes or (slope,)
        out = []
        for h in self.depths or (depth,):
            target = (float(n_from_ks_loglaw(self.target_ks, h))
                      if self.depths and self.target_ks is not None else self.target_n)
            out += [Condition(float(h), float(s), target) for s in slopes]
        return out

    def moved(self, wall: str) -> tuple[str, ...]:
        """The parameters the loop moves with wall model ``wall`` (``control`` resolved)."""
        wall_law = wall == LOG_LAW_WALL
        if self.control == WALL_CONTROL or (self.control == "auto" and wall_law
                                              and self.target_n < self.rows_floor_n):
            return (WALL_CONTROL,)
        return tuple(self.optimise)

    def control_problem(self, wall: str, roughness: float) -> tuple[str, object, str] | None:
        """What keeps the wall control from running with wall model ``wall`` and the
        config's k_s ``roughness`` (m), as (key, value, what is allowed); None if nothing."""
        if self.control == WALL_CONTROL and wall != LOG_LAW_WALL:
            return ("calibration.control", self.control,
                    f"the wall roughness needs model.wall = \"{LOG_LAW_WALL}\" (it is "
                    f"\"{wall}\"); or \"rows\" / \"auto\"")
        if self.moved(wall) != (WALL_CONTROL,):
            if self.gradient == "log_law":
                return ("calibration.gradient", self.gradient, "\"finite_difference\" or "
                        "\"adjoint\" when the rows move (\"log_law\" is the wall roughness "
                        "control's)")
            return None
        lo, hi = self.wall_roughness_bounds
        if not 0.0 <= lo <= roughness <= hi <= 0.2:
            return ("calibration.wall_roughness_bounds", [lo, hi],
                    f"need 0 <= low <= the initial k_s physics.wall_roughness = {roughness:g} m "
                    "<= high <= 0.2 m")
        if self.gradient == "adjoint":
            return ("calibration.gradient", self.gradient, "\"finite_difference\" or "
                    "\"log_law\" with the wall roughness control (the adjoint differentiates "
                    "the rows' layout)")
        return None

    def bounds_problem(self, initial: tuple[float, float], depth: float,
                       boundary_spacing: float) -> tuple[str, list, str] | None:
        """The first bound a calibration from layout ``initial`` = (e0, s0) of a channel
        ``depth`` deep with bed particles ``boundary_spacing`` apart (m) cannot use, as
        (key, value, what is allowed); None when both bounds can be used. The elevation
        must span e0 within [0, depth / 2]; the spacing s0 within [max(2 h_c, s0 / 2),
        2 s0] (the cell stretches from s0)."""
        (e_lo, e_hi), (s_lo, s_hi) = self.elevation_bounds, self.spacing_bounds
        # the cell's float32 layout rounds e0 and s0 by up to 6e-8 of them: a bound the
        # config sets to e0 (the default high = max(0.1 depth, e0)) still holds it
        slack = 1 + 1e-6
        e0, s0 = initial
        if not (0.0 <= e_lo <= e0 * slack and e0 <= e_hi * slack and e_hi <= 0.5 * depth):
            return ("calibration.elevation_bounds", [e_lo, e_hi],
                    f"need 0 <= low <= the initial elevation {e0:g} m <= high <= depth / 2 "
                    f"= {0.5 * depth:g} m")
        low = max(2.0 * boundary_spacing, 0.5 * s0)
        if not (low <= s_lo <= s0 * slack and s0 <= s_hi * slack and s_hi <= 2.0 * s0 * slack):
            return ("calibration.spacing_bounds", [s_lo, s_hi],
                    f"need max(2 h_c, s0 / 2) = {low:g} m <= low <= the initial spacing "
                    f"s0 = {s0:g} m <= high <= 2 s0 = {2 * s0:g} m (the cell stretches from s0)")
        return None

    def bounds_text(self, control: str) -> str:
        """The bounds of what moves, in mm, for a person: k_s's when ``control`` (as
        ``Result.control``: "rows" or "wall_roughness") is the wall roughness, else e's and s's."""
        mm = lambda pair: f"[{pair[0] * 1e3:g}, {pair[1] * 1e3:g}] mm"   # noqa: E731
        if control == WALL_CONTROL:
            return f"k_s in {mm(self.wall_roughness_bounds)}"
        return f"e in {mm(self.elevation_bounds)}, s in {mm(self.spacing_bounds)}"

    def bounds(self, name: str) -> tuple[float, float]:
        if name == WALL_CONTROL:   # in the loop's variable w (``log_roughness``)
            return tuple(log_roughness(k) for k in self.wall_roughness_bounds)
        return self.elevation_bounds if name == "elevation" else self.spacing_bounds
