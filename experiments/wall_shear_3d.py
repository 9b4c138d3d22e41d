"""The log-law wall in 3D: a doubly periodic cell against the study's 2D cell, same k_s.

    nice -n 10 python experiments/wall_shear_3d.py [--ks-mm 0.5] [--end-time 4] [--window 2]
                                                   [--breadth 0.16] [--length 0.16]
                                                   [--analyse-only]

Both runs: configs/study/smooth_S001.toml (S = 0.01, depth 0.3 m, h_f = 0.02 m,
h_c = 0.01 m, Lennard-Jones D = 10, r0 = 0.02 m, no rows) with wall
"lennard_jones+log_law" of roughness k_s and the mixing-length closure on the layer-mean
shear (l_m = min(kappa z, 0.09 H)), started from the law's log profile at c0 = max(10 V0,
10 sqrt(g H)), exactly as experiments/wall_shear.py runs ``ks<mm>_ml``. The 3D cell is
``--length`` x ``--breadth`` (m), periodic in x and in y (no side walls: the wide-channel
limit the 2D slice stands for, so R = H in both), with a bed of wall particles h_c apart
in x and y; the channel builder's 3D cell has side walls, so this one is built here with
the builders' own pieces (``lattice``, ``wall_layers``, ``assemble_case``). Its width must
exceed twice the interaction cutoff (the minimum image).

Each run is analysed here the same way over its last ``--window`` seconds: V the fluid's
mean u_x, H = M / (rho0 L B) the depth its mass fills at rest density (B = 1 in 2D),
S_f = F / (M g) from the walls' impulse over the window, n = H^(2/3) S^(1/2) / V,
n_f = H^(2/3) S_f^(1/2) / V, the drift of V (a line fitted over the window, its change
over the window relative to V), and the log law's own n and V of uniform flow at that H
(``log_law.uniform_flow_velocity``). Writes wall_shear_3d.csv / .md and
wall_shear_3d_profiles.png to experiments/results/wall_shear/ (the run files stay there
too, ignored by git).
"""

from __future__ import annotations

import argparse
import math
import os

import jax.numpy as jnp
import numpy as np

import sphks
from sphks.physics.wall_models.log_law import KAPPA, NIKURADSE, SMOOTH_E, uniform_flow_velocity

from _tables import commit_label, write_tables
from wall_shear import CONFIG, DEPTH, G, NU, RESULTS, SLOPE, overrides

COLUMNS = ("run", "dimension", "wall_roughness_mm", "n_fluid", "n_boundary", "length",
           "breadth", "end_time", "window", "initial_velocity", "bulk_velocity",
           "volume_depth", "energy_slope_ratio", "manning_n", "friction_n", "law_velocity",
           "law_n", "velocity_drift", "wall_seconds")


def periodic_cell_3d(cfg: dict, length: float, breadth: float):
    """The 2D study cell's channel as a 3D cell periodic in x and y, bed only (a ``Case``
    with a ``ChannelInfo``; breadth in ``info`` is 0: no side walls, R = H)."""
    from sphks.case import Model
    from sphks.config import physics_options
    from sphks.geometry.channel import ChannelInfo, roughness_layer_top, tilted_gravity
    from sphks.geometry.common import (assemble_case, default_dtype, lattice, merge_boundaries,
                                       wall_gap, wall_layers)

    case_cfg, geo = cfg["case"], cfg["geometry"]
    model = Model(dimension=3, **cfg["model"])
    options = physics_options(cfg)
    spacing, hc, depth = case_cfg["spacing"], case_cfg["boundary_spacing"], geo["depth"]
    length = round(length / spacing) * spacing
    breadth = round(breadth / spacing) * spacing
    gap = wall_gap(model, options, spacing)
    fluid = lattice([0.0, 0.0, gap - 0.5 * spacing], [length, breadth, gap - 0.5 * spacing + depth],
                    spacing)
    bed = wall_layers([0.0, 0.0, 0.0], [length - hc, breadth - hc, 0.0], hc, 2, +1, 0)
    boundary, normals = merge_boundaries([bed], hc)
    boundary[:, 0] += 0.5 * hc
    boundary[:, 1] += 0.5 * hc
    velocity = np.zeros_like(fluid)
    velocity[:, 0] = geo["initial_velocity"]
    surface = fluid[:, -1].max() + 0.5 * spacing
    case = assemble_case(
        model=model, options=options, fluid_position=fluid, boundary_position=boundary,
        boundary_normal=normals, spacing=spacing, boundary_spacing=hc,
        periodic=(True, True, False), periodic_length=(length, breadth, 0.0),
        gravity=tilted_gravity(geo["slope"], 3), expected_velocity=geo["expected_velocity"],
        depth=depth, free_surface=np.r_[0.0, 0.0, surface], fluid_velocity=velocity,
        dtype=default_dtype(), info=dict(bed_level=0.0))
    built = dict(case.info)
    r0 = options.wall_range if options.wall_range is not None else spacing
    return case.set(info=ChannelInfo(
        slope=geo["slope"], length=length, breadth=0.0, depth=depth, spacing=built["spacing"],
        boundary_spacing=built["boundary_spacing"], origin_offset=tuple(built["origin_offset"]),
        free_surface_level=float(surface), n_roughness_particles=0,
        roughness_top=roughness_layer_top(0.0, r0, True), layout=None))


def log_profile(case, ks: float, slope: float):
    """``case`` with its fluid on the law's log profile u = (u*/kappa) ln(max(z, r0)/z0)."""
    u_star = math.sqrt(G * DEPTH * slope)
    z0 = ks / NIKURADSE + NU / (SMOOTH_E * u_star)
    r0 = float(case.params.wall_range)
    height = np.maximum(np.asarray(case.state.position)[:, -1] - float(case.params.bed_level), r0)
    velocity = np.zeros(case.state.velocity.shape)
    velocity[:, 0] = u_star / KAPPA * np.log(height / z0)
    return case.set(state=case.state.set(velocity=jnp.asarray(velocity, case.dtype)))


def run_file(name: str) -> str:
    return os.path.join(RESULTS, f"{name}.h5")


def simulate_pair(args) -> dict:
    """Run the 2D and the 3D cell (unless their files exist); {name: wall seconds}."""
    import time

    import h5py

    from sphks import config
    from sphks.driver import simulate

    ks = args.ks_mm * 1e-3
    sets = overrides(f"ks{args.ks_mm:g}_ml")[0] + [f"run.end_time={args.end_time}"]
    cfg, text = config.load(CONFIG, sets)
    seconds = {}
    for name, build in ((f"ks{args.ks_mm:g}_ml_2d", lambda: config.build_case(cfg)),
                        (f"ks{args.ks_mm:g}_ml_3d",
                         lambda: periodic_cell_3d(cfg, args.length, args.breadth))):
        seconds[name] = math.nan
        if os.path.exists(run_file(name)) and args.analyse_only:
            continue
        case = log_profile(build(), ks, SLOPE)
        print(f"{name}: {case.n_fluid} fluid + {case.n_boundary} boundary particles, "
              f"cutoff {case.cutoff:.4f} m, box {np.asarray(case.domain.box).round(4).tolist()}, "
              f"dt = {float(case.params.dt):.3e} s", flush=True)
        started = time.perf_counter()
        simulate(case, args.end_time, steps_per_chunk=cfg["run"]["steps_per_chunk"],
                 output=run_file(name), snapshot_every=cfg["run"]["snapshot_every"],
                 config_text=text, overrides=tuple(sets))
        seconds[name] = time.perf_counter() - started
        print(f"{name}: {seconds[name]:.0f} s", flush=True)
        with h5py.File(run_file(name), "a") as f:
            f.attrs["wall_seconds"] = seconds[name]   # for --analyse-only
    return seconds


def analyse(name: str, ks: float, window: float, seconds: float) -> tuple[dict, tuple]:
    """The table row of run ``name`` and its time-averaged profile (z, u) over the window."""
    import h5py

    with h5py.File(run_file(name), "r") as f:
        t = f["snapshots/time"][()]
        u = f["snapshots/velocity"][()][..., 0]
        z = f["snapshots/position"][()][..., -1]
        impulse = f["snapshots/wall_impulse"][()][:, 0]
        mass = f["state/mass"][()]
        info = dict(__import__("json").loads(f.attrs["info"]))
        dim, n_boundary = int(f.attrs["dimension"]), int(f.attrs["n_boundary"])
        box = np.asarray(f.attrs["box"])
        rho0 = 1000.0
        seconds = float(f.attrs.get("wall_seconds", seconds))
    late = t >= t[-1] - window - 1e-9
    tw = t[late]
    bulk = (u[late] * mass).sum(axis=1) / mass.sum()
    length = float(info["length"])
    breadth = float(box[1]) if dim == 3 else 1.0
    depth = float(mass.sum() / (rho0 * length * breadth))
    v = float(bulk.mean())
    drag = -(impulse[late][-1] - impulse[late][0]) / (tw[-1] - tw[0])
    ratio = float(drag / (mass.sum() * G * SLOPE))      # S_f / S
    fit = np.polyfit(tw - tw[0], bulk, 1)
    drift = float(fit[0] * (tw[-1] - tw[0]) / v)
    v_law = float(uniform_flow_velocity(ks, depth, SLOPE, NU, G))
    row = dict(run=name, dimension=dim, wall_roughness_mm=ks * 1e3, n_fluid=len(mass),
               n_boundary=n_boundary, length=length, breadth=breadth if dim == 3 else 0.0,
               end_time=float(t[-1]), window=window, initial_velocity=float(
                   (u[0] * mass).sum() / mass.sum()), bulk_velocity=v, volume_depth=depth,
               energy_slope_ratio=ratio,
               manning_n=depth ** (2 / 3) * SLOPE ** 0.5 / v,
               friction_n=depth ** (2 / 3) * (max(ratio, 0.0) * SLOPE) ** 0.5 / v,
               law_velocity=v_law, law_n=depth ** (2 / 3) * SLOPE ** 0.5 / v_law,
               velocity_drift=drift, wall_seconds=seconds)
    spacing = float(info["spacing"])
    height = z[late] - float(info.get("bed_level", 0.0)) - float(info["origin_offset"][-1])
    # layers h_f thick centred on the particle rows; each at its particles' mean height
    edges = height.min() - 0.5 * spacing + spacing * np.arange(
        int(np.ptp(height) / spacing) + 2)
    which = np.clip(np.digitize(height.ravel(), edges) - 1, 0, len(edges) - 2)
    weights = np.broadcast_to(mass, height.shape).ravel()
    counts = np.bincount(which, weights, len(edges) - 1)
    keep = counts > 0.05 * counts.max()   # layers the fluid fills (not the splashes)
    mean = lambda values: np.bincount(which, weights * values.ravel(), len(edges) - 1)[keep] \
        / counts[keep]   # noqa: E731
    return row, (mean(height), mean(u[late]), bulk, tw, t, (u * mass).sum(axis=1) / mass.sum())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ks-mm", type=float, default=0.5)
    parser.add_argument("--end-time", type=float, default=4.0)
    parser.add_argument("--window", type=float, default=2.0)
    parser.add_argument("--length", type=float, default=0.16)
    parser.add_argument("--breadth", type=float, default=0.16)
    parser.add_argument("--analyse-only", action="store_true")
    args = parser.parse_args(argv)
    os.makedirs(RESULTS, exist_ok=True)
    seconds = simulate_pair(args)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ks = args.ks_mm * 1e-3
    rows = []
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.4))
    for name, style in ((f"ks{args.ks_mm:g}_ml_2d", "o-"), (f"ks{args.ks_mm:g}_ml_3d", "s--")):
        row, (zc, uc, _, _, t, bulk) = analyse(name, ks, args.window, seconds[name])
        rows.append(row)
        ax.plot(uc, zc, style, ms=3, label=f"{row['dimension']}D: n = {row['manning_n']:.5f}, "
                f"n_f = {row['friction_n']:.5f}")
        bx.plot(t, bulk, style[1:], label=f"{row['dimension']}D")
    u_star = math.sqrt(G * rows[0]["volume_depth"] * SLOPE)
    z = np.linspace(0.01, rows[0]["volume_depth"], 100)
    z0 = ks / NIKURADSE + NU / (SMOOTH_E * u_star)
    ax.plot(u_star / KAPPA * np.log(z / z0), z, "k:", lw=1,
            label=f"log law, u* = sqrt(g H S), law n = {rows[0]['law_n']:.5f}")
    ax.set_xlabel(f"u over the last {args.window:g} s (m/s)")
    ax.set_ylabel("z above the bed row (m)")
    ax.legend(fontsize=7)
    ax.set_title(f"k_s = {args.ks_mm:g} mm, mixing length, S = {SLOPE:g}", fontsize=9)
    bx.set_xlabel("t (s)")
    bx.set_ylabel("bulk velocity V (m/s)")
    bx.legend(fontsize=7)
    bx.set_title("uniform flow: flat", fontsize=9)
    fig.suptitle(f"log-law wall, 2D slice and 3D cell periodic in x and y ({commit_label()})",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, "wall_shear_3d_profiles.png"), dpi=110)
    plt.close(fig)
    print(write_tables(rows, COLUMNS, os.path.join(RESULTS, "wall_shear_3d")))
    return 0


if __name__ == "__main__":
    sphks.setup_process(compilation_cache=False)
    raise SystemExit(main())
