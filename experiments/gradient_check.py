"""Steady-state gradient check: the adjoint force-balance rule against finite differences.

On the quick calibration cell (configs/quick.toml, layout e = 8 mm, s = 40 mm):

1. central finite differences of the steady-state Manning n in e and s: each side is
   warm-started from the centre's steady flow, spun up and averaged over a long window;
   the centre itself is measured over the same window, so the noise of n is known;
2. the adjoint estimate (sphks.calibration.gradient) from reverse-mode windows of K steps
   started at states spread over the centre's steady window, for several K, with the
   windows' standard errors, closed two ways: dn/dtheta = n (df/dtheta) / (df/dlambda)
   with df/dlambda from the windows ("measured"), and dn/dtheta = n (df/dtheta) / (2 f)
   with the Manning law ("manning", the default).

Both the bed-slope n and the friction n (energy slope from the drag) are differenced.

    python experiments/gradient_check.py [--average 6] [--windows 16] [--steps 20 100 400]
                                         [--chunk 250]

Writes experiments/results/gradient_check.json and prints a markdown table (docs/gradients.md
holds the last one).
"""

from __future__ import annotations

import argparse
import math
import os
import time

import sphks
import numpy as np

from sphks.calibration import GradientEstimator, layout_cell
from sphks.calibration.steady import SteadyRunner
from sphks.config import build_case, load
from sphks.geometry.roughness import RoughnessLayout
from _tables import write_json

sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, before any JAX computation

HERE = os.path.dirname(os.path.abspath(__file__))
QUICK = os.path.join(HERE, "..", "configs", "quick.toml")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--average", type=float, default=6.0, help="averaging window, s")
    parser.add_argument("--spin-up", type=float, default=2.0, help="spin-up of each side, s")
    parser.add_argument("--windows", type=int, default=16, help="adjoint windows")
    parser.add_argument("--steps", type=int, nargs="+", default=[20, 100, 400],
                        help="adjoint window lengths (steps)")
    parser.add_argument("--chunk", type=int, default=250,
                        help="steps per chunk: the adjoint windows start at chunk ends")
    parser.add_argument("--de", type=float, default=0.0018, help="FD step in e, m")
    parser.add_argument("--ds", type=float, default=0.0045, help="FD step in s, m")
    args = parser.parse_args()

    cfg, _ = load(QUICK)
    case = build_case(cfg, variable_box=True)
    cell = layout_cell(case)
    slope = cfg["geometry"]["slope"]
    runner = SteadyRunner(cell, slope=slope, n_samples=args.windows,
                          steps_per_chunk=args.chunk, max_extensions=0)
    dtype = case.dtype
    e0, s0 = float(cell.reference.elevation), float(cell.reference.spacing)

    def layout(e, s):
        return RoughnessLayout(np.asarray(e, dtype), np.asarray(s, dtype))

    t0 = time.perf_counter()
    centre = runner.measure(case.state, cell.params(cell.reference), spin_up=4.0,
                            average=args.average)
    # a second centre window: the run-to-run scatter of a steady n
    again = runner.measure(centre.state, cell.params(cell.reference), centre.nbrs, spin_up=0.0,
                           average=args.average)
    print(f"centre n = {centre.manning_n:.5f}, again {again.manning_n:.5f} "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)

    fd = {}
    for name, step in (("elevation", args.de), ("spacing", args.ds)):
        sides = []
        for sign in (-1, 1):
            e = e0 + sign * step if name == "elevation" else e0
            s = s0 + sign * step if name == "spacing" else s0
            new = layout(e, s)
            state = cell.restretch(centre.state, cell.reference, new)
            flow = runner.measure(state, cell.params(new), centre.nbrs, spin_up=args.spin_up,
                                  average=args.average)
            sides.append((flow.manning_n, flow.friction_n))
            print(f"  {name} {sign:+d}: n = {flow.manning_n:.5f}, n_f = {flow.friction_n:.5f}",
                  flush=True)
        noise = abs(centre.manning_n - again.manning_n)
        noise_f = abs(centre.friction_n - again.friction_n)
        fd[name] = dict(value=(sides[1][0] - sides[0][0]) / (2 * step), step=step, sides=sides,
                        uncertainty=np.sqrt(2) * noise / (2 * step),
                        friction_value=(sides[1][1] - sides[0][1]) / (2 * step),
                        friction_uncertainty=np.sqrt(2) * noise_f / (2 * step))

    adjoint = []
    for steps in args.steps:
        estimator = GradientEstimator(runner.sim, cell, window_steps=steps,
                                      checkpoint_steps=math.gcd(steps, 20))
        t1 = time.perf_counter()
        g = estimator(centre.samples, cell.reference, cell.params(cell.reference),
                      centre.manning_n)
        seconds = time.perf_counter() - t1
        scale = centre.manning_n / g.ddrag.velocity_scale
        manning = centre.manning_n / (2.0 * g.drag)   # the default closure
        adjoint.append(dict(
            window_steps=steps, window_seconds=steps * float(case.params.dt), windows=g.n_windows,
            dn_de_manning=manning * g.ddrag.elevation, dn_ds_manning=manning * g.ddrag.spacing,
            dn_de_manning_sem=manning * g.spread.elevation,
            dn_ds_manning_sem=manning * g.spread.spacing,
            dn_de=scale * g.ddrag.elevation, dn_ds=scale * g.ddrag.spacing,
            df_de=g.ddrag.elevation, df_de_sem=g.spread.elevation,
            df_ds=g.ddrag.spacing, df_ds_sem=g.spread.spacing,
            df_dlambda=g.ddrag.velocity_scale, df_dlambda_sem=g.spread.velocity_scale,
            dn_de_sem=abs(scale) * g.spread.elevation, dn_ds_sem=abs(scale) * g.spread.spacing,
            drag=g.drag, dropped=g.dropped, seconds=seconds))
        print(f"  adjoint K = {steps}: Manning closure dn/de = {adjoint[-1]['dn_de_manning']:.4g}"
              f", dn/ds = {adjoint[-1]['dn_ds_manning']:.4g}; measured closure dn/de = "
              f"{adjoint[-1]['dn_de']:.4g}, dn/ds = {adjoint[-1]['dn_ds']:.4g} ({seconds:.0f} s)",
              flush=True)

    result = dict(case="configs/quick.toml", layout=dict(elevation=e0, spacing=s0),
                  centre=centre.summary(), again=again.summary(), finite_difference=fd,
                  adjoint=adjoint, average=args.average, spin_up=args.spin_up,
                  weight_per_length=float(np.sum(np.asarray(case.state.mass))
                                          * float(case.params.gravity[0]) / cell.reference_length),
                  wall_seconds=time.perf_counter() - t0)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    write_json(os.path.join(HERE, "results", "gradient_check.json"), result, indent=2)
    print(table(result))


def table(r: dict) -> str:
    fd = r["finite_difference"]
    lines = ["| method | window | dn/de (1/m) | dn/ds (1/m) |", "|---|---|---|---|",
             f"| central FD of steady n | {r['average']:g} s average per side, steps "
             f"{fd['elevation']['step'] * 1e3:g} / {fd['spacing']['step'] * 1e3:g} mm | "
             f"{fd['elevation']['value']:.3g} ± {fd['elevation']['uncertainty']:.2g} | "
             f"{fd['spacing']['value']:.3g} ± {fd['spacing']['uncertainty']:.2g} |",
             f"| central FD of steady friction n | same runs | "
             f"{fd['elevation']['friction_value']:.3g} ± "
             f"{fd['elevation']['friction_uncertainty']:.2g} | "
             f"{fd['spacing']['friction_value']:.3g} ± "
             f"{fd['spacing']['friction_uncertainty']:.2g} |"]
    for a in r["adjoint"]:
        window = (f"{a['windows']} windows x {a['window_steps']} steps "
                  f"({a['window_seconds'] * 1e3:.1f} ms; {a.get('dropped', 0)} overflowed)")
        lines.append(f"| adjoint, Manning closure n f_θ/(2f) | {window} | "
                     f"{a['dn_de_manning']:.3g} ± {a['dn_de_manning_sem']:.2g} | "
                     f"{a['dn_ds_manning']:.3g} ± {a['dn_ds_manning_sem']:.2g} |")
        lines.append(f"| adjoint, measured closure n f_θ/f_λ | {window} | {a['dn_de']:.3g} ± "
                     f"{a['dn_de_sem']:.2g} | {a['dn_ds']:.3g} ± {a['dn_ds_sem']:.2g} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
