"""dn/de and dn/ds of one cell by the calibrator's gradient routes, against a long reference.

On the cell of CONFIG (its layout, bounds, fd_step and replicas, after --set overrides),
from one steady flow measured as the calibrator measures an iterate (B replicas, fresh
start, calibration.initial_spin_up, then calibration.average):

a. central finite differences of the steady n at the calibration's fd_step, every side
   warm-started from that flow and measured over the B replicas (the calibrator's
   ``differences``, its sides as one batch); the interval combines the two sides' 95 %
   half-widths;
b. the adjoint averaged over the replicas (``GradientEstimator.over_replicas``: each
   replica's calibration.gradient_windows windows of calibration.window_steps steps, their
   gradients' mean, t at B - 1 on their spread);
c. with --atlas, the bilinear interpolant of a finished atlas of the same cell
   (``AtlasMap.gradient``) at the layout;

each with its wall time (a: the four sides' runs; b: the reverse passes with their
compilation; c: the file's lookup), against a reference: (a) again with a long spin-up and
average and more replicas (--reference-*), from its own fresh flow.

    PYTHONPATH=. python experiments/gradient_methods.py CONFIG [--set KEY=VALUE ...]
        [--reference-replicas 12] [--reference-spin-up 6] [--reference-average 12]
        [--atlas ATLAS.h5] [--name NAME]

Writes experiments/results/gradient_methods/NAME.json and NAME.md (NAME default: the
config's stem) and prints the table.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import sphks

sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, before any JAX computation

from _tables import write_json, write_markdown  # noqa: E402
from sphks.calibration.differences import differences  # noqa: E402
from sphks.calibration.job import job_from_config  # noqa: E402
from sphks.calibration.measure import DepthBatch  # noqa: E402
from sphks.calibration.warm import WarmStarts, adjoint_gradient  # noqa: E402
from sphks.calibration_settings import WALL_CONTROL, log_roughness  # noqa: E402
from sphks.config import ConfigError  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
NAMES = ("elevation", "spacing")


def measurements(job):
    """(WarmStarts, the layout's values, its Measured, seconds) of ``job``'s cell: one
    steady flow from a fresh start, as the calibrator's first iterate."""
    cell, settings = job.cells[0], job.settings
    group = DepthBatch(cell, settings, (job.slope,), slope=job.slope, guards=job.guards,
                       smooth=False)
    warm = WarmStarts([group], settings, cell.reference, (settings.target_n,))
    values = {"elevation": float(cell.reference.elevation),
              "spacing": float(cell.reference.spacing),
              WALL_CONTROL: log_roughness(float(cell.case.params.wall_roughness))}
    t0 = time.perf_counter()
    centre = warm.evaluate(values, "iterate")
    return warm, values, centre, time.perf_counter() - t0


def central_differences(warm: WarmStarts, values: dict, centre) -> dict:
    """The calibrator's central differences at ``values`` (sides warm-started from the
    current flow, one batch): {p: (dn/dp, its 95 % half-width)}, seconds, the sides' n."""
    settings = warm.settings
    sides = []

    def many(points, purpose):
        answers = warm.evaluate_many(points, purpose)
        sides.extend(answers)
        return answers

    lo = {p: settings.bounds(p)[0] for p in NAMES}
    span = {p: settings.bounds(p)[1] - settings.bounds(p)[0] for p in NAMES}
    t0 = time.perf_counter()
    found, _ = differences(None, many, settings, NAMES, values, [centre.manning_n], None, None,
                           lo, span, log=print)
    seconds = time.perf_counter() - t0
    out = {}
    for k, p in enumerate(NAMES):
        low, high = sides[2 * k], sides[2 * k + 1]
        step = min(values[p] + settings.fd_step * span[p], lo[p] + span[p]) - max(
            values[p] - settings.fd_step * span[p], lo[p])
        half = math.hypot(low.half_width * low.manning_n, high.half_width * high.manning_n)
        out[p] = (found[0][p], half / step)
    return dict(gradient=out, seconds=seconds,
                sides=[dict(n=s.manning_n, half_width=s.half_width) for s in sides])


def replica_adjoint(warm: WarmStarts, values: dict, centre) -> dict:
    """The adjoint over the replicas at the current flow: {p: (dn/dp, 95 % half-width)}."""
    adjoint = adjoint_gradient(warm, warm.groups[0].cell, warm.settings)
    t0 = time.perf_counter()
    g = adjoint(values, centre.manning_n)
    seconds = time.perf_counter() - t0
    half = g.get("half_width", {})
    return dict(gradient={p: (g[p], half.get(p, math.nan)) for p in NAMES}, seconds=seconds)


def atlas_gradient(path: str, job, values: dict) -> dict:
    """The atlas's interpolant at the layout (``AtlasMap.gradient``; no interval)."""
    from sphks.analysis.atlas_map import AtlasMap
    from sphks.io.atlas_file import read_atlas_file

    t0 = time.perf_counter()
    atlas = AtlasMap(read_atlas_file(path)["points"])
    geo = job.config["geometry"]
    sheet = atlas.sheet(float(geo["depth"]), float(geo["slope"]))
    g = atlas.gradient(sheet, values["elevation"], values["spacing"])
    return dict(gradient={p: (g[p], math.nan) for p in NAMES},
                seconds=time.perf_counter() - t0, file=path)


def table(result: dict) -> list[str]:
    """The markdown table: each route's dn/de and dn/ds with their 95 % half-widths, its
    wall time, and its distance from the reference in combined half-widths."""
    ref = result["reference"]["gradient"]
    lines = ["| route | dn/de (1/m) | dn/ds (1/m) | wall (s) | off the reference (e, s) |",
             "|---|---|---|---|---|"]
    for name, route in result["routes"].items():
        cells, off = [], []
        for p in NAMES:   # NaN: the atlas's cell is not one flow at both ends
            v, h = route["gradient"][p]
            cells.append(f"{v:.3g} ± {h:.2g}" if math.isfinite(h) else
                         f"{v:.3g}" if math.isfinite(v) else "-")
            r, rh = ref[p]
            both = math.hypot(h if math.isfinite(h) else 0.0, rh)
            off.append(f"{(v - r) / both:+.1f}" if both > 0 and math.isfinite(v) else "-")
        lines.append(f"| {name} | {cells[0]} | {cells[1]} | {route['seconds']:.0f} | "
                     f"{', '.join(off)} |")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="config override (repeatable)")
    parser.add_argument("--reference-replicas", type=int, default=12)
    parser.add_argument("--reference-spin-up", type=float, default=6.0,
                        help="the reference's initial and warm-start spin-ups, s")
    parser.add_argument("--reference-average", type=float, default=12.0,
                        help="the reference's averaging window, s")
    parser.add_argument("--atlas", help="a finished atlas of the same cell")
    parser.add_argument("--name", help="the outputs' stem (default: the config's)")
    args = parser.parse_args()
    overrides = [*args.overrides, 'calibration.gradient="adjoint"']   # its windows checked
    reference_overrides = [*args.overrides, f"calibration.replicas={args.reference_replicas}",
                           f"calibration.initial_spin_up={args.reference_spin_up!r}",
                           f"calibration.spin_up={args.reference_spin_up!r}",
                           f"calibration.average={args.reference_average!r}"]
    try:
        # nothing is written but this script's tables: no report path is held against it
        job = job_from_config(args.config, overrides, overwrite=True)
        reference_job = job_from_config(args.config, reference_overrides, overwrite=True)
    except (ConfigError, ValueError) as err:
        print(f"gradient_methods: {err}", file=sys.stderr)
        return 2
    if job.settings.moved(job.cells[0].case.model.wall) == (WALL_CONTROL,):
        print("gradient_methods: calibration.control: the rows' gradients (this config "
              "moves the wall roughness)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    warm, values, centre, centre_seconds = measurements(job)
    print(f"centre: n = {centre.manning_n:.5f} ± {centre.half_width:.1%} ({centre_seconds:.0f} s)",
          flush=True)
    routes = {f"central FD, {job.settings.replicas} replicas":
              central_differences(warm, values, centre)}
    routes[f"adjoint over {job.settings.replicas} replicas x {job.settings.gradient_windows} "
           f"windows of {job.settings.window_steps} steps"] = replica_adjoint(warm, values,
                                                                               centre)
    if args.atlas:
        routes["atlas interpolant"] = atlas_gradient(args.atlas, job, values)
    ref_warm, _, ref_centre, ref_seconds = measurements(reference_job)
    reference = central_differences(ref_warm, values, ref_centre)
    reference["seconds"] += ref_seconds
    s = job.settings
    result = dict(config=args.config, overrides=args.overrides, layout=values,
                  settings=dict(replicas=s.replicas, fd_step=s.fd_step, spin_up=s.spin_up,
                                initial_spin_up=s.initial_spin_up, average=s.average,
                                gradient_windows=s.gradient_windows,
                                window_steps=s.window_steps,
                                checkpoint_steps=s.checkpoint_steps),
                  centre=dict(n=centre.manning_n, half_width=centre.half_width,
                              seconds=centre_seconds),
                  routes=routes,
                  reference=dict(reference, replicas=args.reference_replicas,
                                 spin_up=args.reference_spin_up,
                                 average=args.reference_average, n=ref_centre.manning_n,
                                 half_width=ref_centre.half_width),
                  wall_seconds=time.perf_counter() - t0)
    name = args.name or os.path.splitext(os.path.basename(args.config))[0]
    folder = os.path.join(HERE, "results", "gradient_methods")
    os.makedirs(folder, exist_ok=True)
    write_json(os.path.join(folder, name + ".json"), result, indent=2)
    ref = f"central FD, {args.reference_replicas} replicas, spin-up {args.reference_spin_up:g} s, " \
          f"average {args.reference_average:g} s"
    r = reference["gradient"]
    write_markdown(os.path.join(folder, name + ".md"), [
        f"# Gradient routes on {args.config} {' '.join(args.overrides)}", "",
        f"Layout e = {values['elevation'] * 1e3:.3g} mm, s = {values['spacing'] * 1e3:.3g} mm; "
        f"n = {centre.manning_n:.5f} ± {centre.half_width:.1%} (95 %, {s.replicas} replicas); "
        f"± are 95 % half-widths. Reference ({ref}, {reference['seconds']:.0f} s): dn/de = "
        f"{r['elevation'][0]:.3g} ± {r['elevation'][1]:.2g}, dn/ds = {r['spacing'][0]:.3g} ± "
        f"{r['spacing'][1]:.2g} per m. Off the reference: the difference over the combined "
        f"half-widths. Wall time {result['wall_seconds']:.0f} s in all.", "",
        *table(result)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
