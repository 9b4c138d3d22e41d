"""Does the roughness of the 2D study cell converge with the particle spacing? R4, S = 0.01.

    python experiments/resolution.py [--spacings 0.02 0.01] [--end-time 60] [--window 20]
                                     [--jobs 2] [--rerun]

configs/study/R4_S001.toml at each fluid spacing h_f (boundary spacing h_f / 2; the rows'
geometry, the wall's D and r0 = 0.02 m and the depth stay the study's) with two closures:
SPS (the study configs' own) and the mixing length on the layer-mean shear from the
roughness layer's top (``physics.mixing_length_origin`` = e + r0, see
mixing_length_closure.py). Each run starts near its expected speed and is analysed over the
last ``--window`` seconds. Run files are reused unless ``--rerun``. Writes resolution.csv /
.md and resolution_profiles.png (the profiles against the height above the roughness
layer, log scale) to experiments/results/resolution/.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import subprocess
import sys

import sphks

import numpy as np

from sphks.analysis.loglaw import KARMAN

from _tables import write_tables

sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, before any JAX computation

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(HERE, "..", "configs", "study", "R4_S001.toml")
RESULTS = os.path.join(HERE, "results", "resolution")
ROUGHNESS_TOP = 0.02 + 0.02     # R4's elevation + r0, m
CLOSURES = {
    "sps": (["geometry.initial_velocity=2.0"]),
    "mixing_length": (["model.turbulence=mixing_length", "model.mixing_length_strain=layer",
                       f"physics.mixing_length_origin={ROUGHNESS_TOP}",
                       "geometry.initial_velocity=1.0"]),
}
COLUMNS = ("closure", "spacing", "particles", "bulk_velocity", "manning_n", "manning_n_volume",
           "energy_slope", "dilation", "zero_plane_displacement", "ks_fit", "loglaw_r_squared",
           "parabola_r_squared", "profile_shape", "steady", "velocity_drift")


def run_file(closure: str, spacing: float) -> str:
    return os.path.join(RESULTS, f"R4_S001_h{round(spacing * 1000):03d}_{closure}.h5")


def run(job, args) -> str:
    closure, spacing = job
    out = run_file(closure, spacing)
    if os.path.exists(out) and not args.rerun:
        return out
    command = [sys.executable, "-m", "sphks.cli", "run", CONFIG, "--quiet", "-o", out,
               "--set", f"case.spacing={spacing}", "--set", f"case.boundary_spacing={spacing / 2}",
               "--set", f"run.end_time={args.end_time}"]
    for item in CLOSURES[closure]:
        command += ["--set", item]
    subprocess.run(command, check=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spacings", type=float, nargs="+", default=[0.02, 0.01])
    parser.add_argument("--end-time", type=float, default=60.0)
    parser.add_argument("--window", type=float, default=20.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--rerun", action="store_true")
    args = parser.parse_args(argv)
    os.makedirs(RESULTS, exist_ok=True)
    jobs = [(closure, spacing) for closure in CLOSURES for spacing in args.spacings]
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        paths = dict(zip(jobs, pool.map(lambda job: run(job, args), jobs)))

    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for (closure, spacing), path in paths.items():
        table = sphks.analyze(path, window=args.window, depth="surface")  # as recorded
        with h5py.File(path, "r") as f:
            particles = int(f.attrs["n_fluid"])
        row = {k: table[k] for k in COLUMNS if k in table}
        row.update(closure=closure, spacing=spacing, particles=particles)
        rows.append(row)
        z = np.asarray(table["profile"].z) - ROUGHNESS_TOP
        u = np.asarray(table["profile"].velocity)
        keep = z > 0
        style = "-" if closure == "mixing_length" else "--"
        line, = ax.semilogx(z[keep], u[keep], style, marker="o", ms=3,
                            label=f"{closure}, h_f = {spacing * 100:g} cm: n = {table['manning_n']:.3f}")
        mid = int(np.argmin(np.abs(z[keep] - 0.1)))
        ax.semilogx(z[keep], u[keep][mid] + table["friction_velocity"] / KARMAN
                    * np.log(z[keep] / z[keep][mid]), ":", color=line.get_color(), lw=0.8)
    ax.set_xlabel("height above the roughness layer's top, e + r0 (m)")
    ax.set_ylabel("time-averaged u (m/s)")
    ax.set_title("R4, S = 0.01; dotted: the log law's slope u*/kappa", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, "resolution_profiles.png"), dpi=120)
    plt.close(fig)

    print(write_tables(rows, COLUMNS, os.path.join(RESULTS, "resolution")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
