"""Each grid point's row of the atlas: its members' n and n_f with 95 % intervals, the
starts' means, uniformity, regimes, profile verdicts, ks and the flow-state verdict.

ks: the log-law fit's, averaged over the members whose profile verdict is "log-law" only
(NaN where none is); and from the point's n by the study's eq. 7 (log law at the point's
depth) and eq. 8 (Manning-Strickler).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from ..calibration.ensemble import summarise
from ..hydraulic_laws import ks_from_n_loglaw, ks_from_n_strickler
from .grid import Point
from .verdict import MemberFlow, flow_state

# a point's row (SI units; n in s/m^(1/3)); start_n and start_half_width list one value
# per start, joined by ";" in the CSV
POINT_COLUMNS = (
    "depth_nominal", "slope", "elevation", "spacing", "elevation_over_range",
    "spacing_over_elevation", "elevation_over_fluid_spacing", "members", "manning_n",
    "manning_half_width", "friction_n", "friction_half_width", "start_velocities", "start_n",
    "start_half_width", "hysteresis", "bulk_velocity", "depth", "hydraulic_radius",
    "unit_discharge", "froude", "velocity_drift", "steady", "flow_state", "flow_state_reason",
    "regimes", "profile_shapes", "ks_fit", "ks_loglaw_from_n", "ks_strickler_from_n")


def point_row(point: Point, records: list[dict], *, agreement: float, wall_range: float,
              spacing: float) -> dict:
    """The row of ``point`` from its members' records (``run.member_record``); wall_range
    r0 and the fluid spacing h_f (m) scale e and s."""
    flows = [MemberFlow(r["start"], r["manning_n"], r["manning_error"], r["cavity_regime"],
                        r["steady"], r["speeding_up"], bool(r["unstable"])) for r in records]
    state = flow_state(flows, agreement)
    starts = sorted({(r["start"], r["initial_velocity"]) for r in records})
    records = [r for r in records if not r["unstable"]] or records
    friction = summarise([r["friction_n"] for r in records],
                         [r["friction_error"] for r in records])
    n = state.n.mean
    log_law = [r["ks_fit"] for r in records if r["profile_shape"] == "log-law"
               and math.isfinite(r["ks_fit"])]
    depth = float(np.mean([r["depth"] for r in records]))
    shapes = Counter(r["profile_shape"] for r in records)

    def mean(key):
        return float(np.mean([r[key] for r in records]))

    return dict(
        depth_nominal=point.depth, slope=point.slope, elevation=point.elevation,
        spacing=point.spacing, elevation_over_range=point.elevation / wall_range,
        spacing_over_elevation=point.spacing / point.elevation,
        elevation_over_fluid_spacing=point.elevation / spacing, members=len(records),
        manning_n=n, manning_half_width=state.n.half_width, friction_n=friction.mean,
        friction_half_width=friction.half_width,
        start_velocities=tuple(v for _, v in starts),
        start_n=tuple(s.mean for s in state.starts),
        start_half_width=tuple(s.half_width for s in state.starts),
        hysteresis=state.hysteresis, bulk_velocity=mean("bulk_velocity"), depth=depth,
        hydraulic_radius=mean("hydraulic_radius"), unit_discharge=mean("unit_discharge"),
        froude=mean("froude"),
        velocity_drift=float(max(abs(r["velocity_drift"]) for r in records)),
        steady=all(r["steady"] for r in records), flow_state=state.state,
        flow_state_reason=state.reason, regimes=state.regimes,
        profile_shapes=", ".join(f"{c} {s}" for s, c in sorted(shapes.items())),
        ks_fit=float(np.mean(log_law)) if log_law else math.nan,
        ks_loglaw_from_n=float(ks_from_n_loglaw(n, depth)) if n > 0 else math.nan,
        ks_strickler_from_n=float(ks_from_n_strickler(n)) if n > 0 else math.nan)


def point_rows(points: list[Point], records: list[dict], *, agreement: float,
               wall_range: float, spacing: float) -> list[dict]:
    """Every point's row with members among ``records`` (points without are left out)."""
    by_point: dict[int, list[dict]] = {}
    for r in records:
        by_point.setdefault(r["point"], []).append(r)
    return [point_row(points[k], by_point[k], agreement=agreement, wall_range=wall_range,
                      spacing=spacing) for k in sorted(by_point)]
