"""What an atlas says beyond its own report: the regime threshold against n, and (for the
study cell's atlas) the study's layouts R1-R4 side by side with its ranking.

    python experiments/atlas_summary.py ATLAS.h5 [--study]

Writes ATLAS_summary.md beside the atlas file. Seconds (reads the file only).

- **Regimes and n**: for every point whose members are not all in one cavity regime, or
  whose starts differ in n, the members' exchanges per window (the regime threshold
  FLUSHING_EXCHANGES = 0.4, chosen on one cell) beside their n; per slope, whether the
  confined and the flushing members' n are apart (the threshold separates two flows) or not
  (a label split of one flow).
- **The study's points** (``--study``): R1 (e = 0.01, s = 0.08), R2 (0.01, 0.16), R3 (0.02,
  0.16), R4 (0.02, 0.08) at each slope: n with its interval, the flow state, regimes, and the
  ranking by n against the study's (R4, R1, R3, R2 at S = 0.005 and 0.02; R4, R2, R3, R1 at
  0.01, where the study called R1 anomalous; and R2 at 0.02).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import sphks  # noqa: E402
from sphks.analysis.cavity import FLUSHING_EXCHANGES  # noqa: E402
from sphks.atlas.grid import Point  # noqa: E402
from sphks.atlas.points import point_rows  # noqa: E402
from sphks.config import build_case, loads  # noqa: E402
from sphks.io.atlas_file import read_atlas_file  # noqa: E402

sphks.setup_process(compilation_cache=False)

STUDY = {"R1": (0.01, 0.08), "R2": (0.01, 0.16), "R3": (0.02, 0.16), "R4": (0.02, 0.08)}
STUDY_RANKING = {0.005: ("R4", "R1", "R3", "R2"), 0.01: ("R4", "R2", "R3", "R1"),
                 0.02: ("R4", "R1", "R3", "R2")}
ANOMALIES = {(0.01, "R1"), (0.02, "R2")}


def _rows(table: dict) -> list[dict]:
    count = len(next(iter(table.values())))
    return [{k: v[i] for k, v in table.items()} for i in range(count)]


def points_section(points: list[dict]) -> list[str]:
    lines = ["## Every point", "", "| S | e (mm) | s (mm) | state | starts' n | reason |",
             "|---|---|---|---|---|---|"]
    for p in points:
        starts = ", ".join(f"{v:.4f}" for v in np.atleast_1d(p["start_n"]))
        lines.append(f"| {p['slope']:g} | {1e3 * p['elevation']:.3g} | "
                     f"{1e3 * p['spacing']:.3g} | {p['flow_state']} | {starts} | "
                     f"{p['flow_state_reason']} |")
    return lines + [""]


def regimes_section(points: list[dict], members: list[dict]) -> list[str]:
    lines = ["## Regimes and n", "",
             f"The threshold: a member is flushing at >= {FLUSHING_EXCHANGES} exchanges per "
             "cavity particle over its window. Points with more than one regime among their "
             "members, or whose flow state is not one flow:", "",
             "| S | e (mm) | s (mm) | state | members: start, exchanges, regime, n |",
             "|---|---|---|---|---|"]
    split_apart, split_together = [], []
    index = {(p["slope"], p["elevation"], p["spacing"], p["depth_nominal"]): k
             for k, p in enumerate(points)}
    for p in points:
        own = [m for m in members if not m["unstable"] and (m["slope"], m["elevation"],
               m["spacing"], m["depth_nominal"]) in index and index[(
                   m["slope"], m["elevation"], m["spacing"], m["depth_nominal"])] ==
               index[(p["slope"], p["elevation"], p["spacing"], p["depth_nominal"])]]
        regimes = {m["cavity_regime"] for m in own}
        if len(regimes) < 2 and p["flow_state"] == "one flow":
            continue
        text = "; ".join(f"{int(m['start']) + 1}: {m['cavity_exchanges']:.2f} "
                         f"{m['cavity_regime']} {m['manning_n']:.4f}" for m in own)
        lines.append(f"| {p['slope']:g} | {1e3 * p['elevation']:.3g} | "
                     f"{1e3 * p['spacing']:.3g} | {p['flow_state']} | {text} |")
        if {"confined", "flushing"} <= regimes:
            confined = [m["manning_n"] for m in own if m["cavity_regime"] == "confined"]
            flushing = [m["manning_n"] for m in own if m["cavity_regime"] == "flushing"]
            gap = abs(np.mean(confined) - np.mean(flushing)) / np.mean(
                [m["manning_n"] for m in own])
            (split_apart if gap > 0.03 else split_together).append((p, gap))
    lines += ["", f"Points whose members split between confined and flushing: "
              f"{len(split_apart) + len(split_together)}; their confined and flushing n more "
              f"than 3 % apart (the threshold separates two flows there): "
              + (", ".join(f"S = {p['slope']:g} e = {1e3 * p['elevation']:.3g} mm s = "
                           f"{1e3 * p['spacing']:.3g} mm ({100 * g:.0f} %)"
                           for p, g in split_apart) or "none")
              + "; within 3 % (a label split of one flow): "
              + (", ".join(f"S = {p['slope']:g} e = {1e3 * p['elevation']:.3g} mm s = "
                           f"{1e3 * p['spacing']:.3g} mm ({100 * g:.1f} %)"
                           for p, g in split_together) or "none") + ".", ""]
    return lines


def study_section(points: list[dict]) -> list[str]:
    lines = ["## The study's layouts", "",
             "| S | layout | n | +- | state | regimes | starts' n |", "|---|---|---|---|---|---|---|"]
    ranking_lines = []
    for slope in sorted({p["slope"] for p in points}):
        found = {}
        for name, (e, s) in STUDY.items():
            hit = [p for p in points if math.isclose(p["slope"], slope) and
                   math.isclose(p["elevation"], e) and math.isclose(p["spacing"], s)]
            if hit:
                found[name] = hit[0]
        for name, p in found.items():
            mark = " (the study's anomaly)" if (round(slope, 4), name) in ANOMALIES else ""
            starts = ", ".join(f"{v:.4f}" for v in np.atleast_1d(p["start_n"]))
            one = p["flow_state"] == "one flow"   # else the starts' mean is no flow's n
            n = f"{p['manning_n']:.4f} | {p['manning_half_width']:.4f}" if one else "- | -"
            lines.append(f"| {slope:g} | {name}{mark} | {n} | {p['flow_state']}: "
                         f"{p['flow_state_reason']} | {p['regimes']} | {starts} |")
        theirs = STUDY_RANKING.get(round(slope, 4))
        if not theirs or not found:
            continue
        count = len(np.atleast_1d(next(iter(found.values()))["start_n"]))
        for k in range(count):   # each start's own ranking (one flow or not)
            ours = tuple(sorted(found, key=lambda m: -np.atleast_1d(found[m]["start_n"])[k]))
            ranking_lines.append(f"- S = {slope:g}, start {k + 1}: here {', '.join(ours)}; "
                                 f"the study {', '.join(theirs)}"
                                 + (" (the same)" if ours == theirs else ""))
    return lines + ["", "Ranking by each start's n, most resistant first (start 1 the slow "
                    "one; n and its interval are given only where the point is one flow):",
                    ""] + ranking_lines + [""]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("atlas")
    parser.add_argument("--study", action="store_true")
    args = parser.parse_args()
    data = read_atlas_file(args.atlas)
    members = _rows(data["members"])
    for m in members:   # the records as the atlas's points take them
        m.update(point=int(m["point"]), start=int(m["start"]), steady=bool(m["steady"]),
                 speeding_up=bool(m["speeding_up"]))
    if data["complete"]:
        points, note = _rows(data["points"]), ""
    else:   # the points of the finished batches, as the atlas would give them
        grid = [Point(**p) for p in data["grid"]]
        settings = data["settings"]
        cfg = loads(data["config"], data["overrides"])
        case = build_case(cfg)
        points = point_rows(grid, members, agreement=settings["agreement"],
                            wall_range=float(case.params.wall_range),
                            spacing=float(case.info.spacing))
        note = (f" Unfinished: {data['done']} of {len(data['batches'])} batches, "
                f"{len(points)} of {len(grid)} points; their rows computed here as the "
                "atlas computes them.")
    lines = [f"# {os.path.basename(args.atlas)}: regimes and n"
             + (", the study's layouts" if args.study else ""), "",
             f"From {args.atlas} (commit {data['provenance'].get('commit', '?')}, "
             f"{data.get('wall_seconds', 0.0) / 60:.0f} min recorded).{note}", ""]
    lines += points_section(points)
    lines += regimes_section(points, members)
    if args.study:
        lines += study_section(points)
    out = os.path.splitext(args.atlas)[0] + "_summary.md"
    with open(out, "w") as f:
        f.write("\n".join(lines))
    print(out)


if __name__ == "__main__":
    main()
