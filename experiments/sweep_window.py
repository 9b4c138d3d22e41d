"""Re-analyse a sweep file over a window that ends before its last snapshot.

    python experiments/sweep_window.py SWEEP.h5 --end 140 [--end 120 ...] [--window 30]

Prints, per member and per window end, the channel table's H, H / H_vol (the surface's
dilation over the depth the mass fills), V, n (with H and with H_vol), S_f, drift and fit
qualities over [end - window, end] s, and the first time a fluid particle is below the
bed (more than 5 mm under the lowest boundary layer). Used to read a run up to the
moment it stopped being valid (e.g. particles crossing the bed).
"""

from __future__ import annotations

import argparse

import numpy as np

import sphks
from sphks.sweep import read_sweep, sweep_table, until

sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, before any JAX computation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep")
    parser.add_argument("--end", type=float, action="append", required=True,
                        help="window end, s (repeatable)")
    parser.add_argument("--window", type=float, default=30.0, help="window length, s")
    args = parser.parse_args()
    cell, whole = read_sweep(args.sweep)
    lowest = float(np.asarray(cell.case.params.boundary.position)[:, -1].min())
    under = (whole.positions[..., -1] < lowest - 0.005).any(axis=2)          # (T_s, B)
    for k, m in enumerate(whole.members):
        first = (f"{whole.snapshot_time[np.argmax(under[:, k])]:.1f} s" if under[:, k].any()
                 else "never")
        print(f"member {k} (S = {m.slope:g}, e = {m.elevation:g} m, s = {m.spacing:g} m): "
              f"first particle below the bed at t = {first}")
    print("| member | S | e (m) | s (m) | window (s) | H (m) | H / H_vol | V (m/s) | n | "
          "n (H_vol) | S_f | V drift | R² log / parabola |\n" + "|---" * 13 + "|")
    for end in args.end:
        result = until(whole, end)
        rows = sweep_table(cell, result, window=args.window, depth="surface")   # as recorded
        for k, (m, r) in enumerate(zip(result.members, rows)):
            print(f"| {k} | {m.slope:g} | {m.elevation:g} | {m.spacing:g} | {end - args.window:g}"
                  f"-{end:g} | {r['depth']:.3f} | {r['dilation']:.3f} | {r['bulk_velocity']:.3f} | "
                  f"{r['manning_n']:.4f} | {r['manning_n_volume']:.4f} | {r['energy_slope']:.4f} | "
                  f"{r['velocity_drift']:.1%} | "
                  f"{r['loglaw_r_squared']:.2f} / {r['parabola_r_squared']:.2f} |")


if __name__ == "__main__":
    main()
