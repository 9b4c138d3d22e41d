"""Rules of thumb for a channel config: what ``sphks validate`` advises beside its checks.

Each rule is a pure function of numbers (SI units: m, s, m/s; n in s/m^(1/3)), and
``suggestions`` applies them to a validated config, one ``Suggestion`` per key:

- the expected flow: Manning's uniform velocity V = H^(2/3) S^(1/2) / n (a 2D slice, R = H)
  at the calibration's target n, and the log law's surface speed above it;
- spin-ups from the relaxation time tau = V / (2 g S) of the bulk velocity to uniform flow
  (Manning's friction ~ V^2 linearised about V: d(dV)/dt = -2 g S dV / V): a warm-started
  iterate at least tau, a fresh start (the confirmation) at least 2 tau;
- averaging windows of at least 3 bed-layer turnover times H / u*, u* = sqrt(g H S);
- the sound speed c0 >= 10 max(U, sqrt(g H)): Mach 0.1 for the fastest layer and about 1 %
  hydrostatic compression at the bed;
- the cost of a calibration in wall time: its particle-steps over the machine's rate.

They are advice, not errors: a rule's coefficient is a rule of thumb, so a value within
``SLACK`` of the suggestion counts as meeting it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .config import MACH_MARGIN
from .hydraulic_laws import GRAVITY, KARMAN, n_from_ks_loglaw

SPIN_UP_TIMES = 1.0
"""calibration.spin_up >= this x tau: a warm start is off by the layout change's few per
cent, and steers by the energy slope, which settles faster than V."""
CONFIRM_TIMES = 2.0
"""calibration.confirm_spin_up >= this x tau: a fresh start from a plug keeps e^(-2), 14 %,
of its offset; the study cell's log-law wall (tau = 18 s) read n +2 % after 6 s and +1 %
after 15 s from a plug (docs/wall_shear.md)."""
WINDOW_TURNOVERS = 3.0
"""calibration.average >= this x H / u*: the quick cells' tuned 3 s windows (H / u* = 1.0 s);
their 1.5 s windows measured n to about +-2 % and read transients (docs/calibration_log.md)."""
COSTLY = 2.0
"""A c0 above this x the suggestion costs that many times the steps it needs (dt ~ 1/c0)."""
SLACK = 0.1
"""A value within this fraction of its suggestion meets the rule of thumb."""
EXPECTED_ITERATES = 3
"""Iterates of a calibration, for its cost: the main job's 3 (configs/quick_wall.toml,
benchmarks/RESULTS.md, 2026-12-22); at most calibration.max_iterations."""
STORED_RATE = 5.0e5
STORED_RATE_SOURCE = ("configs/quick_wall.toml's cell, one trajectory, 2-core CPU, "
                      "2026-12-22 (benchmarks/RESULTS.md)")
"""Particle-steps per second of the 188-particle quick cell on the project's 2-core CPU:
a 250-step chunk in 0.093 s; a batch of 2 replicas took 1.96 x one trajectory, so the cost
is linear in the members."""


def uniform_velocity(n: float, depth: float, slope: float) -> float:
    """Manning's uniform bulk velocity V = H^(2/3) S^(1/2) / n (m/s) of a 2D slice (R = H)."""
    return depth ** (2.0 / 3.0) * math.sqrt(slope) / n


def surface_velocity(velocity: float, n: float, depth: float, g: float = GRAVITY) -> float:
    """The log law's speed at the surface, V (1 + u*/(kappa V)) with u*/V = n sqrt(g) /
    H^(1/6) (Manning's friction; the log profile's surface exceeds its mean by u*/kappa)."""
    return velocity * (1.0 + n * math.sqrt(g) / (KARMAN * depth ** (1.0 / 6.0)))


def relaxation_time(velocity: float, slope: float, g: float = GRAVITY) -> float:
    """tau = V / (2 g S) (s): the e-folding time of the bulk velocity towards uniform flow."""
    return velocity / (2.0 * g * slope)


def turnover_time(depth: float, slope: float, g: float = GRAVITY) -> float:
    """H / u* (s), u* = sqrt(g H S): the time of the bed layer's largest eddies."""
    return depth / math.sqrt(g * depth * slope)


def sound_speed_needed(fastest: float, depth: float, g: float = GRAVITY) -> float:
    """10 max(U, sqrt(g H)) (m/s): Mach 0.1 at the fastest speed U, and the hydrostatic
    compression g H / c0^2 at the bed under 1 %."""
    return MACH_MARGIN * max(fastest, math.sqrt(g * depth))


def simulated_time(initial_spin_up: float, spin_up: float, average: float,
                   confirm_spin_up: float, *, iterates: int, sides: int,
                   confirmations: int) -> float:
    """Simulated seconds of one member of a calibration: the first iterate from the initial
    state, ``sides`` difference runs from it, ``iterates - 1`` warm-started iterates and
    ``confirmations`` fresh starts, each its spin-up and one window (windows extended while
    the flow drifts, and settling runs, not counted)."""
    warm = spin_up + average
    return (initial_spin_up + average + sides * warm + (iterates - 1) * warm
            + confirmations * (confirm_spin_up + average))


def difference_sides(gradient: str, moved: tuple[str, ...]) -> int:
    """Difference runs of the first iterate: two per moved parameter (central differences),
    none with the log law's own gradient or the adjoint's (its reverse windows not counted)."""
    return 2 * len(moved) if gradient == "finite_difference" else 0


def cost_seconds(simulated: float, dt: float, particles: int, members: int,
                 rate: float) -> float:
    """Wall seconds of ``members`` copies of ``particles`` particles run for ``simulated``
    s at time step ``dt`` s, at ``rate`` particle-steps per second (compilation not
    counted)."""
    return math.ceil(simulated / dt) * particles * members / rate


class Suggestion(NamedTuple):
    """A config value against its rule of thumb."""

    key: str
    value: float
    suggested: float
    unit: str
    rule: str
    least: bool = True   # the suggestion is a floor (else: a value far above it is costly)

    @property
    def ok(self) -> bool:
        if self.least:
            return self.value >= (1.0 - SLACK) * self.suggested
        return (1.0 - SLACK) * self.suggested <= self.value <= COSTLY * self.suggested

    def line(self) -> str:
        if self.ok:   # compared as printed, to 3 digits
            exact = float(f"{self.value:.3g}") >= float(f"{self.suggested:.3g}")
            verdict = "ok" if exact else f"ok (within {SLACK:.0%})"
        elif self.value < self.suggested:
            verdict = "below the suggestion"
        else:
            verdict = f"over {COSTLY:g} x the suggestion (dt ~ 1/c0: as many times the steps)"
        bound = ">=" if self.least else "about"
        return (f"  {self.key} = {self.value:.3g} {self.unit}: {verdict}; suggested {bound} "
                f"{self.suggested:.3g} {self.unit} = {self.rule}")


class Flow(NamedTuple):
    """The uniform flow a channel config expects at one depth and slope."""

    depth: float
    slope: float
    n: float
    velocity: float   # Manning's V (m/s)
    surface: float    # the log law's surface speed (m/s)


def target_n(cfg: dict, depth: float) -> float | None:
    """The calibration's target n at ``depth``: calibration.target_n, or eq. 7 of
    calibration.target_ks; None when the config has neither."""
    cal = cfg["calibration"]
    if cal["target_ks"] is not None:
        return float(n_from_ks_loglaw(cal["target_ks"], depth))
    return cal["target_n"]


def expected_flows(cfg: dict, g: float = GRAVITY) -> list[Flow]:
    """The uniform flow of every condition (calibration.depths x slopes, else the
    geometry's depth and slope) at the target n; empty without a target."""
    cal, geo = cfg["calibration"], cfg["geometry"]
    flows = []
    for depth in cal["depths"] or [geo["depth"]]:
        n = target_n(cfg, depth)
        if n is None:
            return []
        for slope in cal["slopes"] or [geo["slope"]]:
            v = uniform_velocity(n, depth, slope)
            flows.append(Flow(depth, slope, n, v, surface_velocity(v, n, depth, g)))
    return flows


def suggestions(cfg: dict, sound_speed: float, g: float = GRAVITY) -> list[Suggestion]:
    """The spin-ups, window and sound speed (``sound_speed``: the built case's c0, m/s) of
    a validated channel config against their rules at the slowest-settling condition (the
    sound speed at the fastest); empty for another geometry or without a target n."""
    flows = expected_flows(cfg, g) if cfg["case"]["geometry"] == "channel" else []
    if not flows:
        return []
    cal, geo = cfg["calibration"], cfg["geometry"]
    slow = max(flows, key=lambda f: relaxation_time(f.velocity, f.slope, g))
    tau = relaxation_time(slow.velocity, slow.slope, g)
    where = (f"V = {slow.velocity:.3g} m/s (Manning at n = {slow.n:.3g}, H = {slow.depth:g} m, "
             f"S = {slow.slope:g})")
    calm = max(flows, key=lambda f: turnover_time(f.depth, f.slope, g))
    turnover = turnover_time(calm.depth, calm.slope, g)
    fast = max(flows, key=lambda f: sound_speed_needed(f.surface, f.depth, g))
    given = geo["expected_velocity"] or 0.0
    fastest = max(fast.surface, given)
    out = [
        Suggestion("calibration.spin_up", cal["spin_up"], SPIN_UP_TIMES * tau, "s",
                   f"V/(2 g S), {where}"),
        Suggestion("calibration.confirm_spin_up", cal["confirm_spin_up"], CONFIRM_TIMES * tau,
                   "s", f"{CONFIRM_TIMES:g} V/(2 g S): a fresh start keeps e^-{CONFIRM_TIMES:g} "
                   "of its offset"),
        Suggestion("calibration.average", cal["average"], WINDOW_TURNOVERS * turnover, "s",
                   f"{WINDOW_TURNOVERS:g} H/u*, u* = sqrt(g H S) = "
                   f"{math.sqrt(g * calm.depth * calm.slope):.3g} m/s (4 block means of it)"),
    ]
    source = ("geometry.expected_velocity" if given >= fast.surface
              else f"the log law's surface speed at n = {fast.n:.3g}")
    out.append(Suggestion(
        "physics.sound_speed", sound_speed, sound_speed_needed(fastest, fast.depth, g), "m/s",
        f"{MACH_MARGIN:g} max(U, sqrt(g H)), U = {fastest:.3g} m/s ({source}), "
        f"sqrt(g H) = {math.sqrt(g * fast.depth):.3g} m/s", least=False))
    return out


def members_of(cfg: dict) -> int:
    """Members a calibration runs per measurement: replicas x slopes x depths (the depths'
    batches in turn: the same particle-steps)."""
    cal = cfg["calibration"]
    return cal["replicas"] * len(cal["slopes"] or [None]) * len(cal["depths"] or [None])


def calibration_cost(cfg: dict, moved: tuple[str, ...], dt: float, particles: int,
                     rate: float) -> tuple[float, float, float]:
    """(simulated seconds per member, wall seconds at EXPECTED_ITERATES, wall seconds at
    calibration.max_iterations) of a validated config's calibration: every member (replicas x
    slopes x depths) at ``particles`` particles and time step ``dt`` s, at ``rate``
    particle-steps per second; ``moved``: what the loop moves (``Settings.moved``)."""
    cal = cfg["calibration"]
    slopes = len(cal["slopes"] or [None])
    members = members_of(cfg)
    # a second confirmation round: the wall roughness control at one slope only
    rounds = cal["confirm_rounds"] if moved == ("wall_roughness",) and slopes == 1 else 1
    kwargs = dict(sides=difference_sides(cal["gradient"], moved), confirmations=rounds)
    times = [cal["initial_spin_up"], cal["spin_up"], cal["average"], cal["confirm_spin_up"]]
    expected = simulated_time(*times, iterates=min(EXPECTED_ITERATES, cal["max_iterations"]),
                              **kwargs)
    most = simulated_time(*times, iterates=cal["max_iterations"], **kwargs)
    return (expected, cost_seconds(expected, dt, particles, members, rate),
            cost_seconds(most, dt, particles, members, rate))


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def cost_line(cfg: dict, moved: tuple[str, ...] | None, dt: float, particles: int,
              run_steps: int, rate: float, source: str) -> str:
    """One line: the wall time of the config's run (``run_steps`` steps) and, with
    ``moved`` (a calibration's ``Settings.moved``; None: none configured), of its
    calibration, at ``rate`` particle-steps per second measured as ``source`` says."""
    text = (f"  cost at {rate:.2g} particle-steps/s ({source}), compilation not counted: "
            f"run about {_duration(run_steps * particles / rate)}")
    if moved is not None:
        cal = cfg["calibration"]
        simulated, expected, most = calibration_cost(cfg, moved, dt, particles, rate)
        members = members_of(cfg)
        text += (f"; calibration about {_duration(expected)} ({particles} particles x "
                 f"{members} members x {simulated:.3g} s simulated at dt = {dt:.3g} s, "
                 f"{min(EXPECTED_ITERATES, cal['max_iterations'])} iterates), at most "
                 f"{_duration(most)} (calibration.max_iterations = {cal['max_iterations']})")
    return text
