"""How the windowed adjoint's per-window sensitivities are distributed, in float64, as the
window grows: is there a window length at which their mean (or a robust centre) settles on
the finite-difference gradient of the steady n?

    python experiments/adjoint_windows.py [--windows 256] [--steps 1 10 40 100 200 400 800]
                                          [--average 8] [--chunk 100] [--tag _long]

On the quick calibration cell (configs/quick.toml, e = 8 mm, s = 40 mm, S = 0.01) in
float64: one steady flow (4 s spin-up, ``--average`` s window), ``--windows`` states spread
over it, and for each window length K the reverse pass of every window
(``sphks.calibration.gradient``), kept one by one: df/de and df/ds (N/m per m), turned
into dn/dtheta with the Manning closure n / (2 f). Reports per K the mean with its
standard error, the median with a bootstrap 90 % interval, the 10 % trimmed mean, the
share of windows whose |df/de| exceeds 100 times the median |df/de| (the tail) and the
windows that overflowed even float64. Reference: central finite differences of the steady
friction n on the same cell, experiments/results/gradient_check.json (1.57 +- 0.09 per m
for e, 1.17 +- 0.04 for s).

Writes experiments/results/adjoint_windows{TAG}.json and .png.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import sphks
import numpy as np

from sphks.calibration import GradientEstimator, layout_cell
from sphks.calibration.gradient import controls_at
from sphks.calibration.steady import SteadyRunner
from sphks.config import build_case, load
from _tables import write_json

sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, before any JAX computation

HERE = os.path.dirname(os.path.abspath(__file__))
QUICK = os.path.join(HERE, "..", "configs", "quick.toml")


def robust(values: np.ndarray, rng: np.random.Generator) -> dict:
    """Mean +- standard error, median with a bootstrap 90 % interval, 10 % trimmed mean."""
    finite = values[np.isfinite(values)]
    boot = np.median(rng.choice(finite, (2000, len(finite))), axis=1)
    cut = int(0.1 * len(finite))
    trimmed = np.sort(finite)[cut:len(finite) - cut]
    median = float(np.median(finite))
    return dict(mean=float(finite.mean()),
                sem=float(finite.std(ddof=1) / np.sqrt(len(finite))),
                median=median, median_low=float(np.percentile(boot, 5)),
                median_high=float(np.percentile(boot, 95)),
                trimmed_mean=float(trimmed.mean()),
                tail_share=float(np.mean(np.abs(finite) > 100 * abs(median))),
                largest=float(np.abs(finite).max()))


def scaled(stats: dict, scale: float) -> dict:
    """``robust``'s statistics of df/dtheta as dn/dtheta = scale df/dtheta."""
    out = {k: v * scale for k, v in stats.items()}
    out.update(sem=abs(out["sem"]), largest=abs(out["largest"]),
               tail_share=stats["tail_share"],
               median_low=min(out["median_low"], out["median_high"]),
               median_high=max(out["median_low"], out["median_high"]))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--windows", type=int, default=256)
    parser.add_argument("--steps", type=int, nargs="+", default=[1, 10, 40, 100, 200, 400, 800])
    parser.add_argument("--average", type=float, default=8.0, help="steady window, s")
    parser.add_argument("--chunk", type=int, default=100, help="steps between samples")
    parser.add_argument("--tag", default="", help="suffix of the output files")
    args = parser.parse_args()

    cfg, _ = load(QUICK, ["case.dtype=float64"])
    case = build_case(cfg, variable_box=True)
    cell = layout_cell(case)
    slope = cfg["geometry"]["slope"]
    runner = SteadyRunner(cell, slope=slope, n_samples=args.windows,
                          steps_per_chunk=args.chunk, max_extensions=0)
    t0 = time.perf_counter()
    centre = runner.measure(case.state, cell.params(cell.reference), spin_up=4.0,
                            average=args.average)
    base = cell.params(cell.reference)
    n = centre.manning_n
    print(f"steady flow: n = {n:.5f}, friction n = {centre.friction_n:.5f}, V = "
          f"{centre.bulk_velocity:.3f} m/s ({time.perf_counter() - t0:.0f} s)", flush=True)
    rng = np.random.default_rng(0)
    controls = controls_at(cell.reference, base)
    out = []
    for steps in args.steps:
        estimator = GradientEstimator(runner.sim, cell, window_steps=steps,
                                      checkpoint_steps=math.gcd(steps, 20))
        t1 = time.perf_counter()
        drags, de, ds = [], [], []
        for state, nbrs in centre.samples:
            f, g = estimator.window(controls, state, cell.reference, nbrs, base)
            drags.append(f)
            de.append(float(g.elevation))
            ds.append(float(g.spacing))
        drags, de, ds = map(np.asarray, (drags, de, ds))
        scale = n / (2.0 * np.mean(drags))                # the Manning closure
        row = dict(window_steps=steps, window_seconds=steps * float(base.dt),
                   windows=len(de), overflowed=int(np.sum(~np.isfinite(de))),
                   drag=float(np.mean(drags)), seconds=time.perf_counter() - t1,
                   dn_de=scaled(robust(de, rng), scale), dn_ds=scaled(robust(ds, rng), scale),
                   df_de_windows=de.tolist(), df_ds_windows=ds.tolist())
        out.append(row)
        e = row["dn_de"]
        print(f"K = {steps:4d} ({row['window_seconds'] * 1e3:.1f} ms, {row['seconds']:.0f} s): "
              f"dn/de mean {e['mean']:.3g} +- {e['sem']:.2g}, median {e['median']:.3g} "
              f"[{e['median_low']:.3g}, {e['median_high']:.3g}], trimmed {e['trimmed_mean']:.3g}, "
              f"tail {e['tail_share']:.1%}, overflowed {row['overflowed']}", flush=True)
    result = dict(case="configs/quick.toml (float64)", manning_n=n,
                  friction_n=centre.friction_n, bulk_velocity=centre.bulk_velocity,
                  average=args.average, windows=args.windows, rows=out,
                  wall_seconds=time.perf_counter() - t0)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    stem = os.path.join(HERE, "results", f"adjoint_windows{args.tag}")
    write_json(stem + ".json", result, indent=1)
    plot(result, stem + ".png")
    print(table(result))


def table(result: dict) -> str:
    lines = ["| K (steps) | window (ms) | windows (overflowed) | dn/de mean ± s.e. | "
             "dn/de median [90 %] | dn/de trimmed | tail | dn/ds mean ± s.e. | "
             "dn/ds median [90 %] |", "|---" * 9 + "|"]
    for r in result["rows"]:
        e, s = r["dn_de"], r["dn_ds"]
        lines.append(
            f"| {r['window_steps']} | {r['window_seconds'] * 1e3:.1f} | {r['windows']} "
            f"({r['overflowed']}) | {e['mean']:.3g} ± {e['sem']:.2g} | {e['median']:.3g} "
            f"[{e['median_low']:.3g}, {e['median_high']:.3g}] | {e['trimmed_mean']:.3g} | "
            f"{e['tail_share']:.1%} | {s['mean']:.3g} ± {s['sem']:.2g} | {s['median']:.3g} "
            f"[{s['median_low']:.3g}, {s['median_high']:.3g}] |")
    return "\n".join(lines)


def plot(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    k = np.array([r["window_steps"] for r in rows], float)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, fd, label in ((axes[0], "dn_de", (1.57, 0.09), "dn/de (1/m)"),
                               (axes[1], "dn_ds", (1.17, 0.04), "dn/ds (1/m)")):
        mean = np.array([r[key]["mean"] for r in rows])
        sem = np.array([r[key]["sem"] for r in rows])
        median = np.array([r[key]["median"] for r in rows])
        low = np.array([r[key]["median_low"] for r in rows])
        high = np.array([r[key]["median_high"] for r in rows])
        ax.errorbar(k, mean, yerr=sem, fmt="o-", label="mean ± s.e.")
        spread = [np.maximum(median - low, 0.0), np.maximum(high - median, 0.0)]
        ax.errorbar(k * 1.05, median, yerr=spread, fmt="s--",
                    label="median, bootstrap 90 %")
        ax.axhspan(fd[0] - fd[1], fd[0] + fd[1], color="0.8",
                   label="central FD of the steady friction n")
        ax.set_xscale("log")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_xlabel("window K (steps)")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    fig.suptitle("windowed adjoint, Manning closure, quick cell in float64")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
