"""Find the log-law wall roughness k_s of a target n in the study's 2D cell by a secant
over short runs, and confirm it by two independent fresh runs.

    python experiments/wall_targets.py n012_S001 [n010_S001 ...] [--end-time 3]

NAME = n<target x 1000>_S<slope digits> (S0005, S001, S002). The cell and start are
experiments/wall_shear.py's mixing-length runs (configs/study/smooth_S<slope>.toml with
wall = "lennard_jones+log_law", the mixing length on the layer-mean shear, each run from
the law's own log profile at c0 = max(10 V0, 10 sqrt(g H))). The secant runs start from the
log profile itself (replica 0); the first k_s is where the log law gives 0.97 x the target
(the measured n was 2-6 % below the law's), the second moves by the law's own
d ln n / d ln k_s, then the secant in ln k_s until |n - target| / target < 1 % (n: the
bed-slope n over the last half of each run). The confirmation: two fresh runs at the final
k_s from the log profile perturbed as the calibrator's replicas are
(``calibration.ensemble.perturb``, seed 21, replicas 1 and 2: different positions and
velocities), each analysed over its last half, with its regime (Froude number) and
velocity profile (NAME_profiles.png). Tables: experiments/results/wall_targets/.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time as wallclock

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import wall_shear as ws  # noqa: E402  (sets up the process)

import jax.numpy as jnp  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

import sphks  # noqa: E402
from _tables import write_json  # noqa: E402

RESULTS = os.path.join(HERE, "results", "wall_targets")
SLOPES = {"S0005": 0.005, "S001": 0.01, "S002": 0.02}
ML = ["model.turbulence=mixing_length", "model.mixing_length_strain=layer"]
SEED = 21


def law_n(ks, slope):
    return ws.DEPTH ** (2 / 3) * slope ** 0.5 / ws.predicted_velocity(ks, slope)


def one_run(ks, slope, end_time, replica, out):
    """Run the cell at k_s from the log profile (perturbed as replica ``replica``);
    return its analysis table and the wall time."""
    from sphks import config
    from sphks.calibration.ensemble import perturb
    from sphks.driver import simulate

    started = wallclock.perf_counter()
    v0 = ws.predicted_velocity(ks, slope)
    c0 = max(10.0 * v0, 10.0 * math.sqrt(ws.G * ws.DEPTH))
    sets = ["model.wall=lennard_jones+log_law", f"physics.wall_roughness={ks:.6g}",
            f"geometry.slope={slope}", f"geometry.initial_velocity={v0:.4f}",
            f"geometry.expected_velocity={v0:.4f}", f"physics.sound_speed={c0:.4f}",
            "run.steps_per_chunk=1000", "run.snapshot_every=2", *ML]
    cfg, text = config.load(ws.CONFIG, sets)
    case = config.build_case(cfg)
    u_star = math.sqrt(ws.G * ws.DEPTH * slope)
    z0 = ks / ws.NIKURADSE + ws.NU / (ws.SMOOTH_E * u_star)
    r0 = float(case.params.wall_range)
    height = np.maximum(np.asarray(case.state.position)[:, -1] - float(case.params.bed_level), r0)
    velocity = np.zeros(case.state.velocity.shape)
    velocity[:, 0] = u_star / ws.KAPPA * np.log(height / z0)
    state = case.state.set(velocity=jnp.asarray(velocity, case.dtype))
    state = perturb(state, replica, seed=SEED, spacing=float(case.info.spacing),
                    length=float(case.domain.box[0]))
    case = case.set(state=state)
    simulate(case, end_time, steps_per_chunk=1000, output=out, snapshot_every=2,
             config_text=text, overrides=tuple(sets))
    table = sphks.analyze(out, window=0.5 * end_time, depth="surface")  # as recorded
    return table, wallclock.perf_counter() - started


def row_of(name, ks, replica, table, seconds, purpose):
    keep = ("bulk_velocity", "manning_n", "energy_slope", "froude", "regime", "steady",
            "velocity_drift", "profile_shape", "wall_law_shear_stress", "bed_shear_stress",
            "depth")
    row = dict(name=name, purpose=purpose, replica=replica, wall_roughness_mm=ks * 1e3,
               wall_seconds=round(seconds, 1))
    row.update({k: table.get(k) for k in keep})
    s = table["bed_slope"]
    row["friction_n"] = (table["hydraulic_radius"] ** (2 / 3)
                         * max(table["energy_slope"], 0.0) ** 0.5 / table["bulk_velocity"])
    row["bed_slope"] = s
    return row


def find(name, end_time, log):
    target_part, slope_part = name.split("_")
    target, slope = int(target_part[1:]) / 1000.0, SLOPES[slope_part]
    rows, points = [], []
    ks = brentq(lambda k: 0.97 * law_n(k, slope) - target, 1e-7, 0.19)
    for k in range(6):
        out = os.path.join(RESULTS, f"{name}_it{k}.h5")
        table, seconds = one_run(ks, slope, end_time, 0, out)
        rows.append(row_of(name, ks, 0, table, seconds, f"secant {k}"))
        n = table["manning_n"]
        log(f"{name} iterate {k}: k_s = {ks * 1e3:.4g} mm -> n = {n:.5f} "
            f"({(n - target) / target:+.2%}), steady {table['steady']} [{seconds:.0f} s]")
        points.append((math.log(ks), math.log(n)))
        if abs(n - target) / target < 0.01:
            break
        if len(points) == 1:   # the law's own slope d ln n / d ln k_s
            eps = 0.05
            g = (math.log(law_n(ks * math.exp(eps), slope))
                 - math.log(law_n(ks * math.exp(-eps), slope))) / (2 * eps)
        else:
            (a, fa), (b, fb) = points[-2], points[-1]
            g = (fb - fa) / (b - a) if b != a else g
        step = (math.log(target) - points[-1][1]) / g
        ks = min(max(math.exp(points[-1][0] + max(min(step, 2.0), -2.0)), 1e-7), 0.2)
    final = ks if abs(n - target) / target < 0.01 else None
    return target, slope, final, rows


def confirm(name, ks, slope, end_time, log):
    rows, profiles = [], []
    for replica in (1, 2):
        out = os.path.join(RESULTS, f"{name}_confirm{replica}.h5")
        table, seconds = one_run(ks, slope, end_time, replica, out)
        rows.append(row_of(name, ks, replica, table, seconds, "confirmation"))
        profiles.append((replica, np.asarray(table["profile"].z),
                         np.asarray(table["profile"].velocity)))
        log(f"{name} confirmation {replica}: n = {table['manning_n']:.5f}, V = "
            f"{table['bulk_velocity']:.3f} m/s, Fr = {table['froude']:.2f} "
            f"({table['regime']}), steady {table['steady']} [{seconds:.0f} s]")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 4))
    for replica, z, u in profiles:
        ax.plot(u, z, "o-", ms=3, label=f"fresh run {replica}")
    u_star = math.sqrt(ws.G * ws.DEPTH * slope)
    z0 = ks / ws.NIKURADSE + ws.NU / (ws.SMOOTH_E * u_star)
    zz = np.linspace(0.02, 0.3, 50)
    ax.plot(u_star / ws.KAPPA * np.log(zz / z0), zz, "k--", lw=1, label="log law, u* = sqrt(gHS)")
    ax.set_xlabel("time-averaged u (m/s)")
    ax.set_ylabel("z above the bed row (m)")
    ax.set_title(f"{name}: k_s = {ks * 1e3:.3g} mm", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, f"{name}_profiles.png"), dpi=110)
    plt.close(fig)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="+")
    parser.add_argument("--end-time", type=float, default=3.0)
    args = parser.parse_args(argv)
    os.makedirs(RESULTS, exist_ok=True)
    for name in args.names:
        with open(os.path.join(RESULTS, f"{name}.log"), "w") as f:
            def log(line):
                print(line, flush=True)
                f.write(line + "\n")
                f.flush()
            target, slope, ks, rows = find(name, args.end_time, log)
            if ks is not None:
                rows += confirm(name, ks, slope, args.end_time, log)
            write_json(os.path.join(RESULTS, f"{name}.json"),
                       dict(target=target, slope=slope, wall_roughness=ks, rows=rows), indent=1,
                       default=str)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
