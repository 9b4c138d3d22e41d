"""Calibrate a cell to a list of target Manning n, each by the ensemble and by one trajectory.

    nice -n 10 python3 experiments/calibration.py --config configs/quick_wall.toml \\
        --targets 0.016 0.020 0.025 0.030 --slope 0.01 --name quick
    nice -n 10 python3 experiments/calibration.py --config configs/quick_wall.toml \\
        --targets 0.020 --slope 0.005,0.01,0.02 --name quick_slopes --modes ensemble
    nice -n 10 python3 experiments/calibration.py --preset wall_study \\
        --targets 0.014 0.016 0.020 --name study --set calibration.replicas=2

For each target it runs, one after the other in this process (``sphks.calibration``'s
``job_from_config`` and ``run``, what
``sphks calibrate CONFIG --target-n N --slope S -o STEM.h5 [--set KEY=VALUE ...]`` does),
twice: the **ensemble** calibration (the config's ``calibration.replicas``, or what ``--set``
gives) and the **single**-trajectory calibration (the same command with
``--set calibration.replicas=1`` last, everything else the same). ``--modes`` picks one or
both. Reports (STEM.json, .md, _convergence.png; the .h5 is not committed) and each run's
output (STEM.log: the equivalent command with the repository's relative paths on its first
line, the command's lines, ``exit N`` last) go to experiments/results/calibration_ensemble/, STEM =
NAME_nXXXX_MODE (XXXX = target x 10^4). The table, one row per target (the ensemble's
exit/status, confirmed mean +- 95 % half-width, relative error, replicas, each replica's
regime, final k_s (k_s/H) or layout, iterations, wall time; beside it the single
trajectory's confirmed n, error, wall time), goes to NAME.md and NAME.json in that folder,
rewritten after every run. A comma list of slopes (several conditions, one layout) adds one
row per condition to the table.

``--preset wall_study``: the study's 2D cell with the wall control, the settings of
experiments/wall_calibration.py (configs/study/R1_S001.toml, rows parked, the log-law wall,
the mixing-length closure on the layer-mean shear, the start at the k_s where 0.97 x the
log law's n is the target, the fluid at the law's velocity, c0 = max(10 V0, 10 sqrt(g H)),
D = 40, 6 s first spin-up and 15 s confirmation); ``--set`` comes after these.
``--reuse`` keeps a run whose log already ends with its exit status (only the table is
rebuilt for it).

Run from the repository root (the commands name relative paths).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings

from sphks.process import setup_process

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RESULTS = os.path.join("experiments", "results", "calibration_ensemble")
STUDY_CONFIG = os.path.join("configs", "study", "R1_S001.toml")


def wall_study_sets(target: float, slope: float) -> list[str]:
    """The --set overrides of experiments/wall_calibration.py for ``target`` at ``slope``
    (its ``REPLICAS`` left out: the ensemble's replicas come from --set)."""
    sys.path.insert(0, HERE)
    from scipy.optimize import brentq
    from wall_calibration import law_n
    from wall_shear import DEPTH, G, predicted_velocity
    ks = brentq(lambda k: 0.97 * law_n(k, slope) - target, 1e-7, 0.19)
    v0 = predicted_velocity(ks, slope)
    c0 = max(10.0 * v0, 10.0 * math.sqrt(G * DEPTH))
    return ["model.wall=\"lennard_jones+log_law\"", "model.turbulence=\"mixing_length\"",
            "model.mixing_length_strain=\"layer\"", "calibration.control=\"wall_roughness\"",
            f"physics.wall_roughness={ks:.6g}",
            f"geometry.initial_velocity={v0:.4f}", f"geometry.expected_velocity={v0:.4f}",
            f"physics.sound_speed={c0:.4f}", "run.steps_per_chunk=500",
            "physics.wall_strength=40.0", "calibration.initial_spin_up=6.0",
            "calibration.confirm_spin_up=15.0"]


def command(config: str, target: float, slope: str, stem: str, sets: list[str]) -> list[str]:
    """The words after ``python3`` of the command the calibration equals (relative paths;
    the first line of its log)."""
    words = ["-m", "sphks.cli", "calibrate", config, "--target-n", f"{target:g}",
             "--slope", slope, "-o", stem + ".h5", "--overwrite"]
    for item in sets:
        words += ["--set", item]
    return words


def finished(log: str) -> int | None:
    """The exit status on the last line of ``log`` (None while it runs or when absent)."""
    if not os.path.exists(log):
        return None
    with open(log) as f:
        lines = f.read().splitlines()
    if lines and lines[-1].startswith("exit "):
        return int(lines[-1].split()[1])
    return None


def calibrate_once(config: str, target: float, slope: str, stem: str,
                   sets: list[str], write) -> int:
    """One calibration in this process (``sphks.calibration.job``), its lines (the
    command's: progress, warnings, errors, the result) to ``write``; returns the exit
    status ``sphks calibrate`` gives."""
    from sphks.calibration import job_from_config, run
    from sphks.calibration.job import final_lines
    from sphks.cli import EXIT_CONFIG, EXIT_NOT_CONVERGED, EXIT_UNREACHABLE, EXIT_UNSTABLE
    from sphks.config import ConfigError, PhysicsWarning
    from sphks.driver import SimulationUnstable
    from sphks.io.checks import BadFile, FileNote
    from sphks.io.paths import OutputError

    def warning(message, category, *rest, **kw):
        kind = ("warning" if issubclass(category, PhysicsWarning) else
                "note" if issubclass(category, FileNote) else category.__name__)
        write(f"sphks: {kind}: {message}")

    slopes = tuple(float(v) for v in slope.split(",")) if "," in slope else float(slope)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = warning
        try:
            job = job_from_config(os.path.join(ROOT, config), sets, target_n=target,
                                  slope=slopes, output=os.path.join(ROOT, stem + ".h5"),
                                  overwrite=True)
            done = run(job, log=write)
        except (ConfigError, OutputError, BadFile) as err:
            kind = ("config" if isinstance(err, ConfigError) else
                    "output" if isinstance(err, OutputError) else "input file")
            write(f"sphks: {kind} error: {err}")
            return EXIT_CONFIG
        except SimulationUnstable as err:
            write(f"sphks: calibration stopped, a run went unstable: {err}")
            return EXIT_UNSTABLE
    if done.unreachable is not None:
        write(f"sphks: calibration stopped: {done.unreachable}; history in {done.written[0]}")
        return EXIT_UNREACHABLE
    for line in final_lines(done):
        write(line)
    return 0 if done.converged else EXIT_NOT_CONVERGED


def run(words: list[str], stem: str, reuse: bool, calibration) -> tuple[int, float]:
    """Run one calibration (``calibration(write)``, the one ``python3 WORDS`` runs) writing
    STEM.log; returns (exit, wall s)."""
    log = stem + ".log"
    if reuse and finished(log) is not None:
        with open(log) as f:
            walls = [ln.split()[1] for ln in f.read().splitlines() if ln.startswith("wall ")]
        return finished(log), float(walls[-1]) if walls else None
    for old in (stem + ".json", stem + ".md", stem + "_convergence.png"):
        if os.path.exists(old):     # a run that writes no report leaves none behind
            os.remove(old)
    t0 = time.perf_counter()
    with open(log, "w") as f:
        f.write("python3 " + " ".join(w if " " not in w and '"' not in w else f"'{w}'"
                                      for w in words) + "\n")
        f.flush()

        def write(line: str) -> None:
            f.write(line + "\n")
            f.flush()

        code = calibration(write)
        seconds = time.perf_counter() - t0
        f.write(f"wall {seconds:.1f} s\nexit {code}\n")
    import jax

    jax.clear_caches()   # the next calibration's programs are its own, as in a new process
    return code, seconds


def summary(stem: str, code: int | None, seconds: float, depth: float | None) -> dict:
    """One calibration's row: what its JSON report says (or its log's last line)."""
    path = os.path.join(ROOT, stem + ".json")
    row = dict(stem=os.path.basename(stem), exit=code)
    if code is None or not os.path.exists(path):
        lines = open(os.path.join(ROOT, stem + ".log")).read().splitlines() \
            if os.path.exists(os.path.join(ROOT, stem + ".log")) else []
        said = [ln for ln in lines if not ln.startswith(("exit ", "wall "))]
        row.update(status=said[-1] if said else "not run", wall_seconds=seconds)
        return row
    with open(path) as f:
        r = json.load(f)
    c = r.get("confirmation") or {}
    ks = r.get("wall_roughness")
    hist = r.get("history") or []
    row.update(
        status=r["status"], converged=r.get("converged"), target_n=r.get("target_n"),
        confirmed_n=c.get("manning_n"), half_width=c.get("half_width"),
        relative_half_width=c.get("relative_half_width"),
        relative_error=c.get("relative_error"), replicas=c.get("replicas",
                                                              r["settings"]["replicas"]),
        replica_n=c.get("replica_n"), replica_regimes=c.get("replica_regimes"),
        regime_verdict=c.get("regime_verdict"), steady=c.get("steady"),
        friction_n=c.get("friction_n"), control=r.get("control"),
        wall_roughness=ks, ks_over_depth=None if (ks is None or not depth) else ks / depth,
        elevation=r["layout"].get("elevation"), spacing=r["layout"].get("spacing"),
        iterations=len(hist), achieved_n=r.get("achieved_n"),
        iterate_ks=[h.get("wall_roughness") for h in hist],
        iterate_n=[h.get("manning_n") for h in hist],
        wall_seconds=r.get("wall_seconds") or seconds, process_seconds=seconds,
        conditions=[dict(slope=k["slope"], target_n=k["target_n"], confirmed_n=k["confirmed_n"],
                         relative_error=k["relative_error"],
                         relative_half_width=k["relative_half_width"],
                         replica_n=[m["manning_n"] for m in k["confirmed_replicas"]],
                         replica_regimes=[m["cavity_regime"] for m in k["confirmed_replicas"]],
                         regime_verdict=k["regime_verdict"])
                    for k in r.get("conditions") or []])
    return row


def _regimes(regimes) -> str:
    short = {"confined": "confined", "flushing": "flushing"}
    return "/".join(short.get(g, "—") for g in regimes) if regimes else "—"


def _n(row: dict) -> str:
    if row.get("confirmed_n") is None:
        return "—"
    return f"{row['confirmed_n']:.5f} ± {row['half_width']:.5f}"


def _err(value) -> str:
    return "—" if value is None else f"{value:+.2%}"


def _wall(row: dict) -> str:
    s = row.get("wall_seconds")
    return "—" if s is None or s != s else f"{s:.0f}"


def _control(row: dict) -> str:
    if row.get("control") == "wall_roughness" and row.get("wall_roughness") is not None:
        ratio = row.get("ks_over_depth")
        return f"k_s {row['wall_roughness'] * 1e3:.2f} mm" + \
            ("" if ratio is None else f" (k_s/H {ratio:.3f})")
    if row.get("elevation") is None:
        return "—"
    return f"e {row['elevation'] * 1e3:.2f} mm, s {row['spacing'] * 1e3:.1f} mm"


def _status(row: dict) -> str:
    status = str(row.get("status", "—"))
    if "converged" not in row:          # no report: the command's last line, whole
        return f"{row['exit']} / {status.replace('|', '/')}"
    return f"{row['exit']} / {status.split(':')[0]}"


def table(cell: str, rows: list[dict]) -> str:
    """The markdown table of ``rows`` (one per target: ``ensemble`` and ``single``)."""
    lines = ["| cell | control | target n | slope | exit / status | confirmed n ± 95 % | error | "
             "replicas | regimes | final k_s or layout | iterations | wall (s) | "
             "single: exit / confirmed n ± 95 % | single: error | single: wall (s) |",
             "|" + "---|" * 15]
    for r in rows:
        e, s = r.get("ensemble") or {}, r.get("single") or {}
        single = (f"{s['exit']} / {_n(s)}" if s else "not run")
        lines.append(
            f"| {cell} | {e.get('control') or s.get('control') or '—'} | {r['target']:.3f} | "
            f"{r['slope']} | {_status(e) if e else 'not run'} | {_n(e)} | "
            f"{_err(e.get('relative_error'))} | {e.get('replicas', '—')} | "
            f"{_regimes(e.get('replica_regimes'))} | {_control(e)} | "
            f"{e.get('iterations', '—')} | {_wall(e)} | {single} | "
            f"{_err(s.get('relative_error'))} | {_wall(s) if s else '—'} |")
    conditions = [(r, k) for r in rows for k in (r.get("ensemble") or {}).get("conditions", [])]
    if conditions:
        lines += ["", "| target n | condition slope | its target n | confirmed n ± 95 % | "
                  "error | replicas' n | regimes | verdict |", "|" + "---|" * 8]
        for r, k in conditions:
            half = k["relative_half_width"] * k["confirmed_n"]
            lines.append(
                f"| {r['target']:.3f} | {k['slope']:g} | {k['target_n']:.5f} | "
                f"{k['confirmed_n']:.5f} ± {half:.5f} | {_err(k['relative_error'])} | "
                f"{', '.join(f'{n:.5f}' for n in k['replica_n'])} | "
                f"{_regimes(k['replica_regimes'])} | {k['regime_verdict']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=None,
                        help="default configs/quick_wall.toml (configs/study/R1_S001.toml "
                             "with --preset wall_study)")
    parser.add_argument("--targets", type=float, nargs="+", default=[0.016, 0.020, 0.025, 0.030])
    parser.add_argument("--slope", default="0.01", help="S or a comma list S1,S2,...")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--name", default="quick", help="stem of the reports and the table")
    parser.add_argument("--modes", nargs="+", choices=["ensemble", "single"],
                        default=["ensemble", "single"])
    parser.add_argument("--preset", choices=["wall_study"], default=None)
    parser.add_argument("--reuse", action="store_true",
                        help="keep runs whose log already ends with 'exit N'")
    args = parser.parse_args(argv)
    setup_process()   # XLA's CPU settings, as the command applies them, before JAX starts
    config = args.config or (STUDY_CONFIG if args.preset else os.path.join("configs",
                                                                           "quick_wall.toml"))
    cell = "study" if args.preset == "wall_study" else os.path.basename(config)
    depth = None
    try:
        import tomllib
        with open(os.path.join(ROOT, config), "rb") as f:
            depth = tomllib.load(f).get("geometry", {}).get("depth")
    except (OSError, ValueError):
        pass
    os.makedirs(os.path.join(ROOT, RESULTS), exist_ok=True)
    rows = []
    for target in args.targets:
        row = dict(target=target, slope=args.slope)
        rows.append(row)
        first_slope = float(args.slope.split(",")[0])
        base = (wall_study_sets(target, first_slope) if args.preset else []) + args.overrides
        for mode in args.modes:
            stem = os.path.join(RESULTS, f"{args.name}_n{round(target * 1e4):04d}_{mode}")
            sets = base + (["calibration.replicas=1"] if mode == "single" else [])
            code, seconds = run(
                command(config, target, args.slope, stem, sets), os.path.join(ROOT, stem),
                args.reuse, lambda write, t=target, st=stem, se=sets:
                calibrate_once(config, t, args.slope, st, se, write))
            row[mode] = summary(stem, code, seconds, depth)
            print(json.dumps({k: v for k, v in row[mode].items() if k != "conditions"}),
                  flush=True)
            with open(os.path.join(ROOT, RESULTS, f"{args.name}.json"), "w") as f:
                json.dump(dict(cell=cell, config=config, slope=args.slope,
                               overrides=args.overrides, preset=args.preset, rows=rows),
                          f, indent=2)
            with open(os.path.join(ROOT, RESULTS, f"{args.name}.md"), "w") as f:
                f.write(table(cell, rows))
    print(table(cell, rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
