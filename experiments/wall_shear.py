"""Manning n of the log-law wall stress (wall = "lennard_jones+log_law") in the study's 2D cell.

    python experiments/wall_shear.py [--runs NAME ...] [--end-time 4] [--window 2]
                                     [--jobs 2] [--rerun]

configs/study/smooth_S001.toml (S = 0.01, depth 0.3 m, h_f = 0.02 m, SPS, Lennard-Jones
D = 10, r0 = 0.02 m; no roughness rows) with the log-law wall stress of roughness
ks_w (physics.wall_roughness) on top. Each run starts from the log-law profile of uniform flow
the law itself predicts, u(z) = (u* / kappa) ln(max(z, r0) / z0) with u* = sqrt(g H S)
(z above the bed row; its depth average is about V0 = u* [ln(H / z0) - 1] / kappa), so
that the short runs this loaded machine allows do not spend their time developing the
profile from a plug; c0 = max(10 V0, 10 sqrt(g H)); it is analysed over the last
``--window`` seconds. Besides the analysis' n
(bed slope and V), the table gives n_f = R^(2/3) S_f^(1/2) / V from the friction slope
S_f (the walls' drag over the fluid's weight): where the flow is still accelerating or
decelerating, n_f is the resistance the wall exerts at that V, n the one it would need
to be uniform there. Run files are reused unless ``--rerun``. Writes wall_shear.csv /
.md and wall_shear_profiles.png to experiments/results/wall_shear/.

The 2026-12-21 tables (docs/wall_shear.md) came from

    python experiments/wall_shear.py --jobs 7              # the default runs, 4 s each
    python experiments/wall_shear.py --one ks3_h010 --end-time 2
    python experiments/wall_shear.py --one ks3_cont --end-time 20    # (and ks100_cont)
    python experiments/wall_shear.py --one ks3_ml --end-time 4       # (and ks0_ml, ks20_ml,
                                              # ks100_ml, ks20_ml_c0, ks20_ml_D4)
    python experiments/wall_shear.py --one ks3_ml_h010 --end-time 2
    python experiments/wall_shear.py --one ks0.5_ml --end-time 4     # (_ml_S0005, _ml_S002)
    python experiments/wall_shear.py --analyse-only --window 2 --runs RUN ...   # all 20

Runs: ``ks<mm>`` at h_f = 0.02 m (``ks<mm>_cont``: that run continued from its final
state to ``--end-time``); ``ks<mm>_h010`` at h_f = 0.01 m; ``ks<mm>_alpha``
(alpha = 0.005 added), ``ks<mm>_c0`` (c0 x 1.5), ``ks<mm>_D4`` (D x 4) at h_f = 0.02 m;
``ks<mm>_ml`` (``_ml_D4``): the mixing-length closure on the layer-mean shear from the bed
row (l_m = kappa z, the log law's own) instead of SPS (``_ml_D4``, ``_ml_c0``,
``_ml_h010``, ``_ml_S0005``, ``_ml_S002``: with D x 4, c0 x 1.5, h_f = 0.01 m,
S = 0.005, S = 0.02).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import math
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np

import sphks
from sphks.physics.wall_models.log_law import (KAPPA, NIKURADSE, SMOOTH_E,
                                               uniform_flow_velocity)

from _tables import commit_label, write_tables

sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, before any JAX computation

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(HERE, "..", "configs", "study", "smooth_S001.toml")
RESULTS = os.path.join(HERE, "results", "wall_shear")
DEPTH, SLOPE, NU, G = 0.3, 0.01, 1.0e-6, 9.81
VARIANTS = {
    "": [],
    "_h010": ["case.spacing=0.01", "case.boundary_spacing=0.005"],
    "_alpha": ["model.viscosity=artificial+laminar", "physics.alpha=0.005"],
    "_c0": [],  # c0 x 1.5: set in ``overrides``
    "_D4": ["physics.wall_strength=40.0"],
    "_cont": [],  # the run without the suffix, continued from its final state
    "_ml": ["model.turbulence=mixing_length", "model.mixing_length_strain=layer"],
    "_ml_D4": ["model.turbulence=mixing_length", "model.mixing_length_strain=layer",
               "physics.wall_strength=40.0"],
    "_ml_c0": ["model.turbulence=mixing_length", "model.mixing_length_strain=layer"],
    "_ml_h010": ["model.turbulence=mixing_length", "model.mixing_length_strain=layer",
                 "case.spacing=0.01", "case.boundary_spacing=0.005"],
    "_ml_S0005": ["model.turbulence=mixing_length", "model.mixing_length_strain=layer",
                  "geometry.slope=0.005"],
    "_ml_S002": ["model.turbulence=mixing_length", "model.mixing_length_strain=layer",
                 "geometry.slope=0.02"],
    "_ml_a01": ["model.turbulence=mixing_length", "model.mixing_length_strain=layer",
                "model.viscosity=artificial+laminar", "physics.alpha=0.01"],
    "_ml_a005": ["model.turbulence=mixing_length", "model.mixing_length_strain=layer",
                 "model.viscosity=artificial+laminar", "physics.alpha=0.005"],
}


def slope_of(variant: str) -> float:
    """The bed slope of a variant (the config's 0.01 unless it sets another)."""
    return {"_ml_S0005": 0.005, "_ml_S002": 0.02}.get(variant, SLOPE)
DEFAULT_RUNS = ("ks0", "ks3", "ks20", "ks100", "ks200", "ks20_c0", "ks20_D4")
COLUMNS = ("run", "wall_roughness_mm", "spacing", "sound_speed", "end_time", "window",
           "initial_velocity", "bulk_velocity", "manning_n", "friction_n", "friction_n_1_2s",
           "energy_slope", "froude_number", "profile_shape", "steady", "velocity_drift")
EARLY = (1.0, 2.0)  # s: the window every run has, for comparing runs of different lengths


def parse(name: str) -> tuple[float, str]:
    """(ks_w in m, variant suffix) of a run name such as ``ks3_h010``."""
    base, _, rest = name.partition("_")
    return float(base[2:]) * 1e-3, ("_" + rest if rest else "")


def predicted_velocity(ks: float, slope: float = SLOPE) -> float:
    """The depth-averaged log-law velocity of uniform flow over roughness ks (m/s)."""
    return float(uniform_flow_velocity(ks, DEPTH, slope, NU, G))


def overrides(name: str) -> tuple[list[str], float, float]:
    ks, variant = parse(name)
    v0 = predicted_velocity(ks, slope_of(variant))
    c0 = max(10.0 * v0, 10.0 * math.sqrt(G * DEPTH)) * (1.5 if variant.endswith("_c0") else 1.0)
    sets = ["model.wall=lennard_jones+log_law", f"physics.wall_roughness={ks}",
            f"geometry.initial_velocity={v0:.4f}", f"geometry.expected_velocity={v0:.4f}",
            f"physics.sound_speed={c0:.4f}", "run.steps_per_chunk=1000", "run.snapshot_every=2",
            *VARIANTS[variant]]
    return sets, v0, c0


def simulate_one(name: str, end_time: float) -> None:
    """Run ``name`` from the predicted log-law profile into its run file."""
    from sphks import config
    from sphks.driver import simulate

    ks, variant = parse(name)
    u_star = math.sqrt(G * DEPTH * slope_of(variant))
    sets = overrides(name)[0] + [f"run.end_time={end_time}"]
    cfg, text = config.load(CONFIG, sets)
    case = config.build_case(cfg)
    z0 = ks / NIKURADSE + NU / (SMOOTH_E * u_star)
    r0 = float(case.params.wall_range)
    height = np.maximum(np.asarray(case.state.position)[:, -1] - float(case.params.bed_level), r0)
    velocity = np.zeros(case.state.velocity.shape)
    velocity[:, 0] = u_star / KAPPA * np.log(height / z0)
    case = case.set(state=case.state.set(velocity=jnp.asarray(velocity, case.dtype)))
    if name.endswith("_cont"):  # from the final state of the run it continues
        import h5py

        from sphks.io.pytree import load_pytree

        with h5py.File(run_file(name[:-len("_cont")]), "r") as f:
            case = case.set(state=load_pytree(f["state"], case.state))
        end_time = end_time - float(case.state.time)
    run_cfg = cfg["run"]
    simulate(case, end_time, steps_per_chunk=run_cfg["steps_per_chunk"], output=run_file(name),
             snapshot_every=run_cfg["snapshot_every"], config_text=text, overrides=tuple(sets))


def run_file(name: str) -> str:
    return os.path.join(RESULTS, f"{name}.h5")


def run(name: str, args) -> str:
    out = run_file(name)
    if os.path.exists(out) and not args.rerun:
        return out
    subprocess.run([sys.executable, __file__, "--one", name, "--end-time", str(args.end_time)],
                   check=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", default=list(DEFAULT_RUNS))
    parser.add_argument("--end-time", type=float, default=4.0)
    parser.add_argument("--window", type=float, default=2.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--rerun", action="store_true")
    parser.add_argument("--analyse-only", action="store_true",
                        help="analyse the run files there are; run nothing")
    parser.add_argument("--one", help=argparse.SUPPRESS)  # run one (a worker process)
    args = parser.parse_args(argv)
    os.makedirs(RESULTS, exist_ok=True)
    if args.one:
        simulate_one(args.one, args.end_time)
        return 0
    names = args.runs
    if args.analyse_only:
        names = [n for n in names if os.path.exists(run_file(n))]
    else:
        with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
            list(pool.map(lambda name: run(name, args), names))

    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    fig, (ax, bx, cx) = plt.subplots(1, 3, figsize=(14, 4.4))
    for name in names:
        path = run_file(name)
        ks, variant = parse(name)
        _, v0, c0 = overrides(name)
        with h5py.File(path, "r") as f:
            spacing = 0.01 if variant.endswith("_h010") else 0.02
            t = f["snapshots/time"][()]
            bulk = f["snapshots/velocity"][()][:, :, 0].mean(axis=1)
            impulse = f["snapshots/wall_impulse"][()][:, 0]
            mass = float(f["state/mass"][()].sum())
        window = min(args.window, 0.5 * float(t[-1]))
        table = sphks.analyze(path, window=window, depth="surface")  # as recorded
        radius = table["hydraulic_radius"]
        v = table["bulk_velocity"]
        friction_n = radius ** (2 / 3) * max(table["energy_slope"], 0.0) ** 0.5 / v

        def n_between(a, b):  # n_f from the wall impulse between snapshots a and b
            slope_f = -(impulse[b] - impulse[a]) / (t[b] - t[a]) / (mass * G)
            return radius ** (2 / 3) * max(slope_f, 0.0) ** 0.5 / bulk[a:b + 1].mean()

        early = [int(np.argmin(np.abs(t - edge))) for edge in EARLY]
        rows.append(dict(run=name, wall_roughness_mm=ks * 1e3, spacing=spacing, sound_speed=c0,
                         end_time=float(t[-1]), window=window, initial_velocity=v0,
                         bulk_velocity=v, manning_n=table["manning_n"], friction_n=friction_n,
                         friction_n_1_2s=n_between(*early), energy_slope=table["energy_slope"],
                         froude_number=table.get("froude_number", float("nan")),
                         profile_shape=table["profile_shape"], steady=table["steady"],
                         velocity_drift=table["velocity_drift"]))
        z = np.asarray(table["profile"].z)
        u = np.asarray(table["profile"].velocity)
        style = dict(color=plt.cm.tab20(len(rows) % 20), ls="--" if "_ml" in name else "-")
        ax.plot(u, z, marker="o", ms=3, label=f"{name}: n_f = {friction_n:.4f}", **style)
        bx.plot(t, bulk, label=name, **style)
        cx.plot(0.5 * (t[1:] + t[:-1]), [n_between(k, k + 1) for k in range(len(t) - 1)],
                label=name, **style)
    ax.set_xlabel("time-averaged u (m/s)")
    ax.set_ylabel("z above the bed row (m)")
    ax.set_title("profiles over the window (dashed: mixing-length closure)", fontsize=9)
    ax.legend(fontsize=7)
    bx.set_xlabel("t (s)")
    bx.set_ylabel("mean u of the fluid (m/s)")
    bx.set_title("bulk velocity (uniform flow: flat)", fontsize=9)
    cx.set_xlabel("t (s)")
    cx.set_ylabel("n_f = R^(2/3) S_f^(1/2) / V between snapshots")
    cx.set_title("the wall's resistance", fontsize=9)
    fig.suptitle(f"log-law wall stress, study 2D cell, S = 0.01 unless the name says ({commit_label()})", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, "wall_shear_profiles.png"), dpi=110)
    plt.close(fig)
    print(write_tables(rows, COLUMNS, os.path.join(RESULTS, "wall_shear")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
