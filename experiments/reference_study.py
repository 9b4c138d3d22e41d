"""The reference study in 2D: the smooth channel and R1-R4 at slopes 0.005, 0.01, 0.02.

    python experiments/reference_study.py [--end-time 150] [--window 30] [--separate --jobs 2]
                                          [--cases smooth_S001 R4_S001 ...] [--no-sensitivity]
                                          [--set SECTION.KEY=VALUE ...]
                                          [--resume-from PREVIOUS/reference_study_sweep.h5]

By default the 15 cases run as ONE batched ``sphks sweep`` (configs/study/R4_S001.toml's
cell, 0.32 m long with 4 row slots; ``sweep.layout`` = smooth, R1-R4, ``sweep.slope`` =
0.005, 0.01, 0.02: R2/R3 use 2 slots, the smooth bed none, the unused slots are parked
below the bed). With ``--separate`` each configs/study/<case>.toml runs with ``sphks run``
in its own process (``--jobs`` at a time; the 2026-12-15 results were made this way).
Either way the last ``--window`` seconds are analysed and experiments/results/ receives:

- reference_study.csv / .md: case, layout, slope, H, V, q, Fr, u*, d, ks (fit, eq. 7,
  eq. 8), n, S_f, fit qualities (log law and parabola), profile shape, steadiness;
- reference_study_fig9.png: ks against n for every run with the two theoretical relations
  (the log law at the runs' mean depth, eq. 7 written from the Manning and depth-averaged
  log-law relations, docs/calibration.md, and Manning-Strickler, eq. 8): the study's
  figure 9;
- reference_study_fig10.png: ks and n against the unit discharge q, per layout (figure 10);
- the sensitivity check on R4, S = 0.01: n with alpha = 0.002 and 0.001 (halved) and with
  c0 raised by 50 %, against the base run.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import json
import os
import subprocess
import sys

import sphks

from sphks.analysis.hydraulics import manning_n
from sphks.geometry.roughness import PRESETS
from _tables import millimetres, write_json
from sphks.plots import plot_against_discharge, plot_ks_against_n

sphks.setup_process(compilation_cache=False)  # XLA's CPU flags, before any JAX computation

HERE = os.path.dirname(os.path.abspath(__file__))
STUDY = os.path.join(HERE, "..", "configs", "study")
RESULTS = os.path.join(HERE, "results", "reference_study")
LAYOUTS = ("smooth", "R1", "R2", "R3", "R4")
SLOPES = {"S0005": 0.005, "S001": 0.01, "S002": 0.02}
COLUMNS = ("case", "layout", "slope", "depth", "hydraulic_radius", "dilation", "bulk_velocity",
           "unit_discharge", "froude", "friction_velocity", "zero_plane_displacement", "ks_fit",
           "ks_loglaw_from_n", "ks_strickler_from_n", "manning_n", "manning_n_volume",
           "energy_slope", "loglaw_r_squared", "parabola_r_squared", "profile_shape", "steady",
           "velocity_drift", "end_time")


def case_name(row) -> str:
    """The study case of a sweep member's row ((elevation, spacing) -> layout, slope -> key)."""
    layouts = {(0.0, 0.0): "smooth", **{layout: name for name, layout in PRESETS.items()}}
    slopes = {slope: key for key, slope in SLOPES.items()}
    layout = layouts[(round(row["elevation"], 6), round(row["spacing"], 6))]
    return f"{layout}_{slopes[round(row['slope'], 6)]}"


def run_case(name: str, end_time: float, overrides=(), tag: str = "") -> str:
    """Run one study config; returns the run file (kept if it exists: rerun by deleting it)."""
    out = os.path.join(RESULTS, f"{name}{tag}.h5")
    if os.path.exists(out):
        return out
    cmd = [sys.executable, "-m", "sphks.cli", "run", os.path.join(STUDY, f"{name}.toml"),
           "--quiet", "-o", out, "--set", f"run.end_time={end_time}",
           "--set", "run.steps_per_chunk=1000", "--set", "run.snapshot_every=1",
           "--set", "run.checkpoint_every=0"]
    for item in overrides:
        cmd += ["--set", item]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{name}{tag} failed ({proc.returncode}): {proc.stderr[-500:]}")
    return out


def analyse(path: str, name: str, window: float) -> dict:
    table = sphks.analyze(path, window=window, depth="surface")  # as recorded
    layout, slope_key = name.split("_")
    row = {k: table.get(k) for k in COLUMNS if k in table}
    row.update(case=name, layout=layout, slope=SLOPES[slope_key])
    import h5py

    with h5py.File(path) as f:
        row["end_time"] = float(f["snapshots/time"][-1])
    return row


def run_sweep(names, end_time: float, window: float, overrides=(),
              initial_velocity=None, resume=None, tag: str = "") -> list[dict]:
    """The cases ``names`` as one batched sweep (every layout among them at every slope
    among them); rows in the table's layout. ``initial_velocity``: {case: m/s}; ``resume``:
    a previous sweep file whose members' final states the cases continue from; the sweep
    file is RESULTS/reference_study_sweep{tag}.h5 (kept: rerun by deleting it)."""
    layouts = [lay for lay in LAYOUTS if any(n.startswith(lay + "_") for n in names)]
    slopes = [key for key in SLOPES if any(n.endswith("_" + key) for n in names)]
    out = os.path.join(RESULTS, f"reference_study_sweep{tag}.h5")
    cmd = [sys.executable, "-m", "sphks.cli", "sweep", os.path.join(STUDY, "R4_S001.toml"),
           "--quiet", "-o", out, "--set", "geometry.roughness=\"custom\"",
           "--set", "geometry.roughness_elevation=0.02", "--set", "geometry.roughness_spacing=0.08",
           "--set", "sweep.layout=" + json.dumps(layouts),
           "--set", "sweep.slope=" + json.dumps([SLOPES[k] for k in slopes]),
           "--set", f"sweep.end_time={end_time}",
           "--set", f"sweep.window={window}", "--set", "run.steps_per_chunk=1000",
           "--set", "run.snapshot_every=1"]
    if initial_velocity:
        # members run slope-major, then layout (sphks.sweep.members_of)
        order = [f"{lay}_{key}" for key in slopes for lay in layouts]
        cmd += ["--set", "sweep.initial_velocity=" + json.dumps(
            [round(initial_velocity[c], 4) for c in order])]
    if resume:
        cmd += ["--resume", resume]
    for item in overrides:
        cmd += ["--set", item]
    if not os.path.exists(out):
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"sweep failed ({proc.returncode}): {proc.stderr[-800:]}")
    import h5py

    with h5py.File(out) as f:
        a = {k: f["analysis"][k][()] for k in f["analysis"]}
        end = float(f["snapshots/time"][-1])
    rows = []
    for k in range(len(a["manning_n"])):
        row = {key: (v[k].decode() if isinstance(v[k], bytes) else v[k].item())
               for key, v in a.items()}
        row["case"] = case_name(row)
        row.update(layout=row["case"].split("_")[0], end_time=end)
        rows.append(row)
    order = {f"{lay}_{s}": i for i, (lay, s) in enumerate(
        (lay, s) for lay in LAYOUTS for s in SLOPES)}
    return sorted(rows, key=lambda r: order[r["case"]])


def steady_sensitivity(resume: str, end_time: float, window: float, overrides, variants):
    """The sensitivity check from a developed flow: R4_S001's final state in ``resume``
    continued ``end_time`` s unchanged (the base) and with each variant's physics, each a
    one-member sweep; n over the last ``window`` s. Writes
    RESULTS/reference_study_sensitivity_steady.json."""
    keys = ("manning_n", "friction_n", "bulk_velocity", "energy_slope", "velocity_drift",
            "steady")
    out = {}
    for case, extra, tag in [("R4_S001", (), "_base")] + list(variants):
        row = run_sweep([case], end_time, window, tuple(overrides) + tuple(extra),
                        resume=resume, tag=f"_sensitivity{tag}")[0]
        # the friction n: Manning's law with the energy slope (from the walls' drag)
        row["friction_n"] = float(manning_n(row["hydraulic_radius"],
                                            max(row["energy_slope"], 0.0), row["bulk_velocity"]))
        out[tag.strip("_")] = {k: row.get(k) for k in keys}
        out[tag.strip("_")]["overrides"] = list(extra)
        print(tag, json.dumps(out[tag.strip("_")]), flush=True)
    base = out["base"]
    for tag, row in out.items():
        row["n_change_vs_base"] = row["manning_n"] / base["manning_n"] - 1.0
    out["halving_alpha"] = out["alpha0.001"]["manning_n"] / out["alpha0.002"]["manning_n"] - 1.0
    out["start"] = dict(file=os.path.relpath(resume, HERE), continued_s=end_time,
                        window_s=window)
    write_json(os.path.join(RESULTS, "reference_study_sensitivity_steady.json"), out, indent=2)
    print(json.dumps(out, indent=2))


def write_table(rows, stem):
    with open(stem + ".csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: r.get(k) for k in COLUMNS})
    head = ("| case | S | H (m) | H / H_vol | V (m/s) | q (m²/s) | Fr | u* (m/s) | d (mm) | "
            "ks fit (mm) | ks eq.7 (mm) | ks eq.8 (mm) | n | n (H_vol) | S_f | R² log / parabola | "
            "profile | steady | t (s) |")
    lines = [head, "|" + "---|" * 19]
    nan = float("nan")
    for r in rows:
        lines.append(
            f"| {r['case']} | {r['slope']:g} | {r['depth']:.3f} | {r.get('dilation', nan):.3f} | "
            f"{r['bulk_velocity']:.3f} | "
            f"{r['unit_discharge']:.3f} | {r['froude']:.2f} | {r['friction_velocity']:.3f} | "
            f"{millimetres(r['zero_plane_displacement'], '.1f')} | {millimetres(r['ks_fit'])} | "
            f"{millimetres(r['ks_loglaw_from_n'])} | {millimetres(r['ks_strickler_from_n'])} | "
            f"{r['manning_n']:.4f} | {r.get('manning_n_volume', nan):.4f} | "
            f"{r['energy_slope']:.4f} | {r['loglaw_r_squared']:.2f} / "
            f"{r['parabola_r_squared']:.2f} | {r['profile_shape']} | {r['steady']} "
            f"({r['velocity_drift']:.1%}) | {r['end_time']:.0f} |")
    with open(stem + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    return "\n".join(lines)


def main() -> None:
    global RESULTS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--end-time", type=float, default=150.0, help="simulated time, s")
    parser.add_argument("--window", type=float, default=30.0, help="averaging window, s")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time")
    parser.add_argument("--cases", nargs="+", default=None, help="subset, e.g. R4_S001")
    parser.add_argument("--no-sensitivity", action="store_true")
    parser.add_argument("--separate", action="store_true",
                        help="one sphks run per case instead of one batched sweep")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        help="a config override for every run, e.g. geometry.expected_velocity=4")
    parser.add_argument("--initial-velocity-from", metavar="CSV", default=None,
                        help="start each case at the bulk velocity of a previous table "
                             "(reference_study.csv), closer to its uniform flow")
    parser.add_argument("--resume-from", metavar="SWEEP.h5", default=None,
                        help="continue the cases from their final states in a previous "
                             "reference_study_sweep.h5 for --end-time more seconds")
    parser.add_argument("--sensitivity-from", metavar="SWEEP.h5", default=None,
                        help="run the sensitivity check from R4_S001's final state in this "
                             "sweep file (each variant continued --end-time s) instead of "
                             "from rest")
    parser.add_argument("--results", default=RESULTS, help="output folder")
    args = parser.parse_args()
    RESULTS = args.results
    os.makedirs(RESULTS, exist_ok=True)
    names = args.cases or [f"{lay}_{s}" for lay in LAYOUTS for s in SLOPES]
    common = tuple(args.overrides)
    jobs = [(n, common, "") for n in names] if args.separate else []
    sensitivity = [("R4_S001", ("physics.alpha=0.002", "model.viscosity=\"artificial+laminar\""),
                    "_alpha0.002"),
                   ("R4_S001", ("physics.alpha=0.001", "model.viscosity=\"artificial+laminar\""),
                    "_alpha0.001"),
                   ("R4_S001", ("physics.sound_speed=60.0",), "_c0x1.5")]
    if args.sensitivity_from:
        steady_sensitivity(args.sensitivity_from, args.end_time, args.window, common,
                           sensitivity)
        return
    if not args.no_sensitivity:
        jobs += [(n, common + o, t) for n, o, t in sensitivity]
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        futures = {pool.submit(run_case, n, args.end_time, o, t): (n, t) for n, o, t in jobs}
        for future in concurrent.futures.as_completed(futures):
            n, t = futures[future]
            try:
                print(f"done {n}{t}: {future.result()}", flush=True)
            except RuntimeError as err:
                print(f"FAILED {n}{t}: {err}", flush=True)
    if args.separate:
        rows = []
        for n in names:
            path = os.path.join(RESULTS, f"{n}.h5")
            if os.path.exists(path):
                rows.append(analyse(path, n, args.window))
    else:
        start = None
        if args.initial_velocity_from:
            with open(args.initial_velocity_from) as f:
                start = {r["case"]: float(r["bulk_velocity"]) for r in csv.DictReader(f)}
        rows = [r for r in run_sweep(names, args.end_time, args.window, common, start,
                                     args.resume_from) if r["case"] in names]
    stem = os.path.join(RESULTS, "reference_study")
    print(write_table(rows, stem))
    plot_ks_against_n(rows, stem + "_fig9.png")
    plot_against_discharge(rows, stem + "_fig10.png")
    if not args.no_sensitivity and os.path.exists(os.path.join(RESULTS, "R4_S001.h5")):
        base = analyse(os.path.join(RESULTS, "R4_S001.h5"), "R4_S001", args.window)
        out = {"base (alpha = 0, c0 = 40 m/s)": base["manning_n"]}
        for n, _, t in sensitivity:
            path = os.path.join(RESULTS, f"{n}{t}.h5")
            if os.path.exists(path):
                out[t.strip("_")] = analyse(path, n, args.window)["manning_n"]
        write_json(stem + "_sensitivity.json", out, indent=2)
        print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
