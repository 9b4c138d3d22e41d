"""Calibrate the quick cell to a list of target Manning n at slope 0.01 and tabulate.

    python experiments/calibration.py [--targets 0.010 0.012 0.014 0.026 0.030 0.034]
                                      [--config configs/quick.toml] [--set KEY=VALUE ...]
                                      [--name calibration]

Each target runs ``sphks calibrate CONFIG --target-n N --slope 0.01`` in its own process
(reports in experiments/results/calibration_nXXXX.*, its progress lines in
calibration_nXXXX.log while it runs) and the table (target, status,
achieved and confirmed n, layout, iterations, wall time, reachable range) goes to
experiments/results/calibration.md and .json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", type=float, nargs="+",
                        default=[0.010, 0.012, 0.014, 0.026, 0.030, 0.034])
    parser.add_argument("--config", default=os.path.join(HERE, "..", "configs", "quick.toml"))
    parser.add_argument("--slope", type=float, default=0.01)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--name", default="calibration",
                        help="stem of the reports and the table (e.g. calibration_study)")
    args = parser.parse_args()
    os.makedirs(RESULTS, exist_ok=True)
    rows = []
    for target in args.targets:
        stem = os.path.join(RESULTS, f"{args.name}_n{round(target * 1e4):04d}")
        cmd = [sys.executable, "-m", "sphks.cli", "calibrate", args.config, "--target-n",
               str(target), "--slope", str(args.slope), "-o", stem + ".h5"]
        for item in args.overrides:
            cmd += ["--set", item]
        t0 = time.perf_counter()
        with open(stem + ".log", "w") as progress:   # the iterates' lines, as they come
            proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=progress, text=True)
        seconds = time.perf_counter() - t0
        with open(stem + ".json") as f:
            report = json.load(f)
        confirmation = report.get("confirmation") or {}
        rows.append(dict(
            target=target, exit=proc.returncode, status=report["status"],
            achieved_n=report["achieved_n"], confirmed_n=confirmation.get("manning_n"),
            confirmed_error=confirmation.get("relative_error"),
            confirmed_friction_n=confirmation.get("friction_n"),
            confirmed_steady=confirmation.get("steady"),
            elevation=report["layout"]["elevation"], spacing=report["layout"]["spacing"],
            iterations=len(report["history"]), seconds=seconds,
            reachable=report.get("reachable")))
        print(json.dumps(rows[-1]), flush=True)
    with open(os.path.join(RESULTS, f"{args.name}.json"), "w") as f:
        json.dump(rows, f, indent=2)
    lines = ["| target n | exit | status | achieved n | confirmed n (from scratch) | "
             "confirmed n_f | e (mm) | s (mm) | iterations | wall (s) | reachable n |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        confirmed = ("—" if r["confirmed_n"] is None else
                     f"{r['confirmed_n']:.5f} ({r['confirmed_error']:+.1%}"
                     f"{'' if r['confirmed_steady'] else ', drifting'})")
        friction = "—" if r["confirmed_n"] is None else f"{r['confirmed_friction_n']:.5f}"
        reach = "—" if not r["reachable"] else f"{r['reachable'][0]:.4f}–{r['reachable'][1]:.4f}"
        lines.append(f"| {r['target']:.3f} | {r['exit']} | {r['status'].split(':')[0]} | "
                     f"{r['achieved_n']:.5f} | {confirmed} | {friction} | "
                     f"{r['elevation'] * 1e3:.2f} | "
                     f"{r['spacing'] * 1e3:.2f} | {r['iterations']} | {r['seconds']:.0f} | {reach} |")
    with open(os.path.join(RESULTS, f"{args.name}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
