"""The ``sphks`` command line: ``sphks run CONFIG``, ``sphks validate CONFIG``.

Bad input (a config error) prints one line naming the key, the value and what is allowed,
and exits with status 2, before any output file is created.
"""

from __future__ import annotations

import argparse
import sys

from .config import ConfigError

EXIT_CONFIG = 2
EXIT_UNSTABLE = 3


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sphks",
        description="Differentiable SPH for open-channel roughness calibration.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a case from a TOML config and write an HDF5 file",
                         description="Run a case and write its snapshots and metadata to HDF5.")
    run.add_argument("config", help="TOML config file (see the README's config reference)")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="SECTION.KEY=VALUE",
                     help="override a config value, e.g. --set run.end_time=0.5 (repeatable)")
    run.add_argument("--output", "-o", default=None,
                     help="HDF5 output file (default: the config's run.output)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")

    val = sub.add_parser("validate", help="check a config without running it",
                         description="Check a config (and build its particles) without running.")
    val.add_argument("config", help="TOML config file")
    val.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="SECTION.KEY=VALUE", help="override a config value (repeatable)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return {"run": _run, "validate": _validate}[args.command](args)
    except ConfigError as err:
        print(f"sphks: config error: {err}", file=sys.stderr)
        return EXIT_CONFIG


def _validate(args) -> int:
    from .config import build_case, load

    cfg, _ = load(args.config, args.overrides)
    case = build_case(cfg)
    print(f"{args.config}: ok ({cfg['case']['geometry']}, {case.model.dimension}D, "
          f"{case.n_fluid} fluid + {case.n_boundary} boundary particles, "
          f"dt = {float(case.params.dt):.3e} s, c0 = {float(case.params.sound_speed):.3g} m/s)")
    return 0


def _run(args) -> int:
    from .config import build_case, load
    from .driver import SimulationUnstable, simulate

    cfg, text = load(args.config, args.overrides)
    output = args.output or cfg["run"]["output"]
    case = build_case(cfg)
    print(f"sphks run: {case.n_fluid} fluid + {case.n_boundary} boundary particles, "
          f"dt = {float(case.params.dt):.3e} s, writing {output}", file=sys.stderr)
    try:
        simulate(case, cfg["run"]["end_time"], steps_per_chunk=cfg["run"]["steps_per_chunk"],
                 output=output, snapshot_every=cfg["run"]["snapshot_every"], config_text=text,
                 overrides=tuple(args.overrides),
                 progress=None if args.quiet else sys.stderr)
    except SimulationUnstable as err:
        print(f"sphks: run stopped: {err}", file=sys.stderr)
        return EXIT_UNSTABLE
    print(output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
