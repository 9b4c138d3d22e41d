"""Why the log-law wall gives no uniform flow with the SPS closure: the shear stress each
closure carries near the wall, layer by layer, against what uniform flow needs.

    python experiments/wall_shear.py --one ks0.5 --end-time 3          # SPS
    python experiments/wall_shear_3d.py --end-time 3 --window 1.5      # ks0.5_ml_2d (mixing length)
    python experiments/wall_shear_sps.py [--runs ks0.5 ks0.5_ml_2d] [--window 1.5]

Both runs: the study's 2D cell (S = 0.01, H = 0.3 m, h_f = 0.02 m) with wall
"lennard_jones+log_law", k_s = 0.5 mm, 3 s from the law's log profile (the first with the
study's SPS closure, the second with the mixing length on the layer-mean shear). Over the
last ``--window`` seconds, for each fluid layer (bins h_f thick centred on the particle
rows; z above the bed row):

- U, the layer's mean u (m/s), and dU/dz (centred differences, 1/s);
- nu_t of SPS, (C_s Delta)^2 |S| with |S| from each particle's own SPH velocity gradient
  G_i = sum_j V_j (v_j - v_i) (x) grad_i W_ij over its fluid neighbours (as the closure
  forms it, in numpy), the layer's mean; and the stress it carries, 2 nu_t S_xz;
- nu_t of the mixing length on the same profile, min(kappa z, 0.09 H)^2 |dU/dz|, and its
  stress nu_t dU/dz;
- the particles' resolved momentum flux -<u' w'> (u' = u - U, w' = w - W of the layer);
- what uniform flow needs, g S (H - z) (m^2/s^2, stress over rho0), and the wall's:
  the law's stress from /snapshots/shear_impulse over the window over rho0.

Writes wall_shear_sps.csv / .md and wall_shear_sps.png to experiments/results/wall_shear/.
"""

from __future__ import annotations

import argparse
import json
import os

import h5py
import numpy as np

from _tables import commit_label, write_tables

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results", "wall_shear")
G, SLOPE, KAPPA, CS, RHO0 = 9.81, 0.01, 0.41, 0.12, 1000.0
COLUMNS = ("run", "z", "particles", "U", "dUdz", "nu_t_sps", "stress_sps", "nu_t_ml",
           "stress_ml", "resolved", "needed")


def wendland_gradient(r, h):
    """dW/dr of the 2D Wendland C2 kernel, W = 7/(4 pi h^2) (1 - q/2)^4 (2 q + 1), q = r/h."""
    q = r / h
    sigma = 7.0 / (4.0 * np.pi * h * h)
    return np.where(q < 2.0, sigma * (-5.0 * q) * (1.0 - 0.5 * q) ** 3 / h, 0.0)


def velocity_gradients(x, v, mass, density, length, h):
    """(N, 2, 2) SPH velocity gradients G_i[a, b] = sum_j V_j (v_j - v_i)_a d_b W_ij."""
    d = x[:, None, :] - x[None, :, :]
    d[..., 0] -= length * np.round(d[..., 0] / length)
    r = np.linalg.norm(d, axis=-1)
    np.fill_diagonal(r, np.inf)
    grad = (wendland_gradient(r, h) / r)[..., None] * d          # grad_i W_ij (N, N, 2)
    volume = mass / density
    dv = v[None, :, :] - v[:, None, :]                            # v_j - v_i
    return np.einsum("j,ija,ijb->iab", volume, dv, grad)


def analyse(name: str, window: float):
    path = os.path.join(RESULTS, f"{name}.h5")
    with h5py.File(path, "r") as f:
        t = f["snapshots/time"][()]
        x, v = f["snapshots/position"][()], f["snapshots/velocity"][()]
        rho = f["snapshots/density"][()]
        law = f["snapshots/shear_impulse"][()][:, 0]
        mass = f["state/mass"][()]
        info = json.loads(f.attrs["info"])
        model = json.loads(f.attrs["model"])
        h = float(f["params/smoothing_length"][()])
        delta = float(np.max(f["params/filter_width"][()]))
        cap = float(f["params/mixing_length_cap"][()])
    length, spacing = float(info["length"]), float(info["spacing"])
    late = np.flatnonzero(t >= t[-1] - window - 1e-9)
    depth = float(mass.sum() / (RHO0 * length))
    z_all = x[late][..., 1] - float(info["origin_offset"][-1])
    base = z_all.min() % spacing          # the rows' phase: bins centred on them
    edges = base - 0.5 * spacing + spacing * np.arange(int((z_all.max() + spacing) / spacing) + 2)
    k_bins = len(edges) - 1
    sums = {key: np.zeros(k_bins) for key in ("m", "mz", "mu", "mw", "nu", "tau", "uw")}
    for k in late:
        z = x[k][:, 1] - float(info["origin_offset"][-1])
        gradient = velocity_gradients(x[k], v[k], mass, rho[k], length, h)
        strain = 0.5 * (gradient + np.swapaxes(gradient, 1, 2))
        magnitude = np.sqrt(2.0 * (strain ** 2).sum(axis=(1, 2)))
        nu_t = (CS * delta) ** 2 * magnitude
        b = np.clip(np.digitize(z, edges) - 1, 0, k_bins - 1)
        for key, values in (("m", mass), ("mz", mass * z), ("mu", mass * v[k][:, 0]),
                            ("mw", mass * v[k][:, 1]), ("nu", mass * nu_t),
                            ("tau", mass * 2.0 * nu_t * strain[:, 0, 1])):
            sums[key] += np.bincount(b, values, k_bins)
    count = sums["m"] / (mass.mean() * len(late))
    full = count > 0.5 * length / spacing        # layers at least half filled
    m = np.where(full, sums["m"], np.nan)
    z_mid, u_mean, w_mean = sums["mz"] / m, sums["mu"] / m, sums["mw"] / m
    for k in late:                                # the layers' resolved flux -<u'w'>
        z = x[k][:, 1] - float(info["origin_offset"][-1])
        b = np.clip(np.digitize(z, edges) - 1, 0, k_bins - 1)
        sums["uw"] += np.bincount(b, mass * (v[k][:, 0] - u_mean[b]) * (v[k][:, 1] - w_mean[b]),
                                  k_bins)
    shear = np.gradient(u_mean, z_mid)
    nu_ml = np.minimum(KAPPA * np.maximum(z_mid, 0.0), cap) ** 2 * np.abs(shear)
    rows = [dict(run=name, z=z_mid[i], particles=count[i], U=u_mean[i], dUdz=shear[i],
                 nu_t_sps=sums["nu"][i] / m[i], stress_sps=sums["tau"][i] / m[i],
                 nu_t_ml=nu_ml[i], stress_ml=nu_ml[i] * shear[i], resolved=-sums["uw"][i] / m[i],
                 needed=G * SLOPE * (depth - z_mid[i])) for i in np.flatnonzero(full)]
    wall = -(law[late[-1]] - law[late[0]]) / (t[late[-1]] - t[late[0]]) / length / RHO0
    bulk = (v[late][..., 0] * mass).sum(axis=1) / mass.sum()
    summary = dict(run=name, turbulence=model.get("turbulence"), wall_stress=wall,
                   needed_at_bed=G * SLOPE * depth, depth=depth, bulk_first=bulk[0],
                   bulk_last=bulk[-1], window=(t[late[0]], t[late[-1]]), filter_width=delta)
    return rows, summary


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", default=["ks0.5", "ks0.5_ml_2d"])
    parser.add_argument("--window", type=float, default=1.5)
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    fig, (ax, bx, cx) = plt.subplots(1, 3, figsize=(14, 4.6), sharey=True)
    for name, style in zip(args.runs, ("o-", "s--", "^:")):
        layers, summary = analyse(name, args.window)
        rows += layers
        print(json.dumps(summary, default=float))
        z = [r["z"] for r in layers]
        label = f"{name} ({summary['turbulence']})"
        ax.plot([r["U"] for r in layers], z, style, ms=3, label=label)
        bx.plot([r["nu_t_sps"] for r in layers], z, style, ms=3, label=f"{label}: SPS nu_t")
        bx.plot([r["nu_t_ml"] for r in layers], z, style, ms=3, alpha=0.5,
                label=f"{label}: mixing-length nu_t on its profile")
        own = "stress_sps" if summary["turbulence"] == "sps" else "stress_ml"
        cx.plot([r[own] for r in layers], z, style, ms=3, label=f"{label}: closure's stress")
        cx.plot([r["resolved"] for r in layers], z, style, ms=3, alpha=0.4,
                label=f"{label}: -<u'w'>")
        cx.plot([summary["wall_stress"]], [0.0], "k" + style[0], ms=7,
                label=f"{name}: the law's wall stress / rho0")
    cx.plot([r["needed"] for r in rows if r["run"] == args.runs[0]],
            [r["z"] for r in rows if r["run"] == args.runs[0]], "k-", lw=1,
            label="uniform flow: g S (H - z)")
    ax.set_xlabel("layer-mean u (m/s)")
    ax.set_ylabel("z above the bed row (m)")
    bx.set_xlabel("eddy viscosity (m^2/s)")
    bx.set_xscale("log")
    cx.set_xlabel("shear stress / rho0 (m^2/s^2)")
    for axis in (ax, bx, cx):
        axis.legend(fontsize=6)
    fig.suptitle(f"log-law wall k_s = 0.5 mm, study 2D cell, last {args.window:g} s of 3 s: "
                 f"SPS against the mixing length ({commit_label()})", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, "wall_shear_sps.png"), dpi=110)
    plt.close(fig)
    print(write_tables(rows, COLUMNS, os.path.join(RESULTS, "wall_shear_sps")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
