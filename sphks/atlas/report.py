"""The atlas's text outputs: STEM.csv (one row per point, units in the header) and STEM.md
(the grid, the reachable range of n with one flow per depth and slope, every point's row
and verdict), and its charts (``charts``)."""

from __future__ import annotations

import math

from ..io.atomic import write_text
from ..io.paths import derived
from ..io.table import write_csv
from ..io.transfer import transfer_block, transfer_text
from .charts import CHARTS
from .points import POINT_COLUMNS
from .verdict import ONE, STATES


def _cell(value) -> str:
    if isinstance(value, tuple):
        return ";".join(_cell(v) for v in value)
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def _count(k: int, noun: str) -> str:
    """"1 replica", "2 replicas"."""
    return f"{k} {noun}{'' if k == 1 else 's'}"


def reachable(points: list[dict]) -> list[tuple[float, float, float, float, int]]:
    """(depth, slope, lowest n, highest n, one-flow points) of the one-flow points of each
    depth and slope (NaN where none is one flow)."""
    out = []
    for key in sorted({(p["depth_nominal"], p["slope"]) for p in points}):
        n = [p["manning_n"] for p in points if (p["depth_nominal"], p["slope"]) == key
             and p["flow_state"] == ONE]
        out.append((*key, min(n) if n else math.nan, max(n) if n else math.nan, len(n)))
    return out


# one layout's transfer block and layout file, from the atlas's config (a preset R1-R4
# config too: "custom" lets its e and s be set)
TRANSFER = ("sphks transfer CONFIG --set geometry.roughness=custom --set "
            "geometry.roughness_elevation=e --set geometry.roughness_spacing=s -o layout.csv")


def transfer_section(job, case) -> list[str]:
    """The atlas's "use the result elsewhere": what another code must reproduce for any of
    its layouts (the transfer block of its cell, the rows left out), and how to get one
    layout's block and particle file."""
    block = transfer_block(case, conditions=[dict(depth=h, slope=s) for h in job.settings.depth
                                             for s in job.settings.slope])
    block.pop("rows")   # each point's own: e, s in the table (e / r0 there too)
    return ["## Use the result elsewhere", "",
            "A layout's n holds with everything below as the atlas ran it. For one layout's "
            f"block and its particles (CSV for another code's boundary file): `{TRANSFER}` "
            "(e, s: the point's, in m; for a point at another depth or slope than the "
            "config's add `--set geometry.depth=H --set geometry.slope=S`; the cell is the "
            "atlas's, its length below, which every spacing of the grid divides; "
            "docs/transfer.md).", "", "```", transfer_text(block).rstrip(), "```", ""]


def markdown(job, points: list[dict], case=None, wall_seconds: float | None = None) -> str:
    s = job.settings
    lines = [
        "# Roughness atlas", "",
        f"Grid: e = {', '.join(f'{1e3 * e:g}' for e in s.elevation)} mm; s = "
        f"{', '.join(f'{1e3 * v:g}' for v in s.spacing)} mm; S = "
        f"{', '.join(f'{v:g}' for v in s.slope)}; H = {', '.join(f'{v:g}' for v in s.depth)} m. "
        f"Each point: {_count(len(points[0]['start_velocities']) if points else 0, 'start')}"
        f" x {_count(job.calibration.replicas, 'replica')}; rows risen over {s.ramp_time:g} s, "
        f"spin-up {s.spin_up:g} s, window {s.average:g} s ("
        + (f"extended up to {_count(s.max_extensions, 'time')} while drifting"
           if s.max_extensions else "not extended") +
        "). n: Manning's with the bed slope and the volume depth, s/m^(1/3), "
        "mean over the members with its 95 % interval."
        + ("" if wall_seconds is None else
           f" {len(job.members)} members in {len(job.batches)} batches of {job.batch_size}: "
           f"{wall_seconds / 60:.1f} min of wall time (every run of a resumed atlas added)."),
        "", "## Where the rows give one flow", "",
        "| H (m) | S | n with one flow | one-flow points |", "|---|---|---|---|"]
    for depth, slope, low, high, count in reachable(points):
        span = f"{low:.4f} - {high:.4f}" if count else "none"
        lines.append(f"| {depth:g} | {slope:g} | {span} | {count} |")
    counts = ", ".join(f"{sum(p['flow_state'] == st for p in points)} {st}" for st in STATES)
    lines += ["", f"Points: {counts}.", "", "## Every point", "",
              "n, its 95 % half-width and n_f are given where the point is one flow; elsewhere "
              "each start's n (their mean is no flow's n).", "",
              "| H | S | e (mm) | s (mm) | e/r0 | s/e | n | +- | n_f | starts' n | state | "
              "regimes | profile | ks fit (mm) | ks eq. 7 (mm) | ks eq. 8 (mm) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p in points:
        starts = ", ".join(f"{v:.4f}" for v in p["start_n"])
        # a mean over starts that disagree is no point's n: the starts' n say what there is
        one = p["flow_state"] == ONE
        n, hw, nf = ((f"{p['manning_n']:.4f}", f"{p['manning_half_width']:.4f}",
                      f"{p['friction_n']:.4f}") if one else ("-", "-", "-"))
        lines.append(
            f"| {p['depth_nominal']:g} | {p['slope']:g} | {1e3 * p['elevation']:.3g} | "
            f"{1e3 * p['spacing']:.3g} | {p['elevation_over_range']:.2f} | "
            f"{p['spacing_over_elevation']:.3g} | {n} | {hw} | {nf} | {starts} | "
            f"{p['flow_state']}: {p['flow_state_reason']} | {p['regimes']} | "
            f"{p['profile_shapes']} | {_cell(1e3 * p['ks_fit'])} | "
            f"{1e3 * p['ks_loglaw_from_n']:.3g} | {1e3 * p['ks_strickler_from_n']:.3g} |")
    if case is not None:
        lines += [""] + transfer_section(job, case)
    return "\n".join(lines) + "\n"


def write_outputs(job, points: list[dict], records: list[dict], case=None,
                  pdf: bool = False, wall_seconds: float | None = None) -> list[str]:
    """STEM.csv, STEM.md (with the transfer block of ``case``, the atlas's cell) and the
    charts of a finished atlas; their paths."""
    csv_path, md_path = derived(job.output, ".csv"), derived(job.output, ".md")
    write_csv(csv_path, POINT_COLUMNS, [[_cell(p[k]) for k in POINT_COLUMNS] for p in points])
    write_text(md_path, markdown(job, points, case, wall_seconds))
    paths = [csv_path, md_path]
    for suffix, chart in CHARTS.items():
        paths += chart(points, derived(job.output, f"{suffix}.png"), pdf)
    return paths
