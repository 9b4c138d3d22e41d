"""The study's 2D channel with the mixing length on the layer-mean shear (finding 4: the log law).

    python experiments/mixing_length_closure.py [--cases smooth_S001 R4_S001 ...]
                                                [--end-time 60] [--window 20] [--jobs 2]
                                                [--origin crest|bed] [--results DIR]
                                                [--rerun]

Each configs/study/<case>.toml runs with ``sphks run`` in its own process with
``model.turbulence = "mixing_length"``, ``model.mixing_length_strain = "layer"`` (nu_t =
l_m^2 |dU/dz| of the layer-mean velocity, not of each particle's noisy strain) and, with
``--origin crest`` (default), the mixing length growing from the lowest level moving fluid
reaches: ``physics.mixing_length_origin`` = e + r0 above the bed (the rows' elevation plus
the wall range r0 that keeps fluid off the rows; r0 for the smooth bed). The last
``--window`` seconds are analysed twice: over the whole profile below 0.9 H ("whole", the
fit band before 3b66817) and over the default band, which starts at the
top of the roughness layer, e + r0 above the bed ("above roughness"; the study fitted its
profiles "shifted to the pseudo-bottom"). A case whose run file is already
in the results directory is analysed, not rerun (``--rerun`` runs it again). Writes
mixing_length_closure.csv / .md and mixing_length_closure_profiles.png (U against height above the origin, log scale,
with the log law of slope u*/kappa) to the results directory.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import subprocess
import sys

import sphks

import numpy as np

from sphks.analysis.loglaw import KARMAN, LOG_LAW_CONSTANT
from sphks.geometry.roughness import PRESETS

from _tables import write_tables

sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, before any JAX computation

HERE = os.path.dirname(os.path.abspath(__file__))
STUDY = os.path.join(HERE, "..", "configs", "study")
WALL_RANGE = 0.02          # r0 of the study configs, m
COLUMNS = ("case", "band", "status", "depth", "bulk_velocity", "manning_n", "manning_n_volume", "energy_slope",
           "friction_velocity", "zero_plane_displacement", "ks_fit", "ks_strickler_from_n",
           "loglaw_r_squared", "loglaw_rms", "parabola_r_squared", "parabola_rms",
           "profile_shape", "steady", "velocity_drift")


def origin_of(case: str, mode: str) -> float:
    """Height above the bed where the mixing length starts, m."""
    if mode == "bed":
        return 0.0
    layout = case.split("_")[0]
    elevation = 0.0 if layout == "smooth" else float(PRESETS[layout][0])
    return elevation + WALL_RANGE


def run_case(case: str, args) -> str:
    out = os.path.join(args.results, f"{case}.h5")
    stopped = os.path.join(args.results, f"{case}.unstable.h5")
    for existing in (out, stopped):
        if os.path.exists(existing) and not args.rerun:
            return existing
    origin = origin_of(case, args.origin)
    command = [sys.executable, "-m", "sphks.cli", "run", os.path.join(STUDY, f"{case}.toml"),
               "--quiet", "-o", out,
               "--set", "model.turbulence=mixing_length",
               "--set", "model.mixing_length_strain=layer",
               "--set", f"physics.mixing_length_origin={origin}",
               "--set", f"run.end_time={args.end_time}",
               "--set", f"geometry.initial_velocity={args.initial_velocity}"]
    if subprocess.run(command).returncode != 0:
        if not os.path.exists(stopped):
            raise RuntimeError(f"{case}: the run failed without a file of its last good state")
        return stopped   # the guard stopped it (unstable, or a particle through a wall)
    return out


def _status(path: str) -> str:
    import h5py

    with h5py.File(path, "r") as f:
        return str(f.attrs.get("status", "complete"))


def table_rows(case: str, path: str, args):
    rows = []
    # the surface depth, as its results were recorded (before the volume depth was the default)
    above = sphks.analyze(path, window=args.window, depth="surface")   # the default band
    whole = sphks.analyze(path, window=args.window, band=(0.0, 0.9 * above["depth"]),
                          depth="surface")
    status = _status(path)
    for band_name, table in (("whole", whole), ("above roughness", above)):
        row = {k: table[k] for k in COLUMNS if k in table}
        row.update(case=case, band=band_name, status=status)
        rows.append(row)
    return rows, above


def plot_profiles(results, path: str, args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    slopes = sorted({case.split("_")[1] for case, _ in results}, reverse=True)
    fig, axes = plt.subplots(1, len(slopes), figsize=(4.2 * len(slopes), 4.4), sharey=True,
                             squeeze=False)
    for case, table in results:
        ax = axes[0, slopes.index(case.split("_")[1])]
        profile = table["profile"]
        z = np.asarray(profile.z) - origin_of(case, args.origin)
        u = np.asarray(profile.velocity)
        keep = z > 0
        line, = ax.semilogx(z[keep], u[keep], "o-", ms=3, label=case)
        u_star = table["friction_velocity"]
        fit_z = np.geomspace(z[keep].min(), z[keep].max(), 50)
        # the log law's slope u*/kappa drawn through the profile's mid point
        mid = int(np.argmin(np.abs(z[keep] - np.median(z[keep]))))
        ax.semilogx(fit_z, u[keep][mid] + u_star / KARMAN * np.log(fit_z / z[keep][mid]), ":",
                    color=line.get_color())
    for ax in axes[0]:
        ax.set_xlabel("height above the mixing length's origin (m)")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("time-averaged u (m/s)")
    fig.suptitle("layer-mean mixing length; dotted: the log law's slope u*/kappa, u* = sqrt(gRS)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=[f"{layout}_{slope}" for slope in
                                                        ("S0005", "S001", "S002") for layout in
                                                        ("smooth", "R1", "R2", "R3", "R4")])
    parser.add_argument("--end-time", type=float, default=60.0)
    parser.add_argument("--window", type=float, default=20.0)
    parser.add_argument("--initial-velocity", type=float, default=1.0)
    parser.add_argument("--origin", choices=("crest", "bed"), default="crest")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--results", default=os.path.join(HERE, "results", "mixing_length_closure"))
    parser.add_argument("--rerun", action="store_true", help="rerun cases whose run file exists")
    args = parser.parse_args(argv)
    os.makedirs(args.results, exist_ok=True)
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        paths = dict(zip(args.cases, pool.map(lambda c: run_case(c, args), args.cases)))
    rows, whole = [], []
    for case in args.cases:
        case_rows, table = table_rows(case, paths[case], args)
        rows += case_rows
        whole.append((case, table))
    stem = os.path.join(args.results, "mixing_length_closure")
    table = write_tables(rows, COLUMNS, stem)
    plot_profiles([(c, t) for c, t in whole if not c.startswith("smooth")],
                  stem + "_profiles.png", args)
    print(table)
    print(f"log-law constant B = {LOG_LAW_CONSTANT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
