"""The ``sphks`` command line: ``sphks run CONFIG``, ``sphks validate CONFIG``, ...

Bad input (a config value, a flag, an output location, a file read) prints one line
naming the key, flag or file, the value and what is wrong, and exits with status 2 before
any work starts and before any output file is created. Ctrl-C prints one line (what was
saved, how to resume) and exits with status 130.
"""

from __future__ import annotations

import _thread
import argparse
import math
import os
import signal
import sys
import threading
import time
import warnings
from contextlib import contextmanager

from . import _xla_cpu
from .analysis.cavity import CAVITY_COLUMNS
from .analysis.channel_run import DEPTHS, INTERVAL_COLUMNS
from .analysis.run_file import analyze_run
from .config import ConfigError, PhysicsWarning
from .hydraulic_laws import DEPTH
from .io.checks import BadFile, FileNote
from .io.provenance import code_commit, set_options
from .io.paths import (OutputError, check_given_output, check_output, check_outputs, derived,
                        derived_files, resumed_output)
from .process import setup_process

EXIT_CONFIG = 2
EXIT_UNSTABLE = 3
EXIT_UNREACHABLE = 4
EXIT_NOT_CONVERGED = 5
EXIT_INTERRUPTED = 130
# the quick 2D case (tests, benchmarks and the tutorial use it; no command defaults to it:
# a missing CONFIG is argparse's one-line error, exit 2)
QUICK_CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                            "configs", "quick.toml")
MAIN_JOB = "configs/quick_wall.toml"   # what a bare `sphks calibrate` is pointed to


class _LiveLine:
    """One line on a stream rewritten in place with "\\r" (a sweep's chunks, a calibration's
    measurement), erased before any other line is written (``clear``) or ended with a
    newline (``end``)."""

    def __init__(self, stream):
        self.stream, self.width = stream, 0

    def show(self, text: str) -> None:
        self.stream.write("\r" + text + " " * max(0, self.width - len(text)))
        self.stream.flush()
        self.width = len(text)

    def clear(self) -> None:
        if self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()
            self.width = 0

    def end(self) -> None:
        if self.width:
            self.stream.write("\n")
            self.stream.flush()
            self.width = 0


def _eta(started: float, first: float | None, done: float, first_done: float,
         total: float) -> str:
    """"ETA 12 s": the wall time left at the rate since the first chunk (its compilation
    left out) or, after one chunk only, since ``started``."""
    now = time.perf_counter()
    if first is not None and done > first_done:
        rate = (now - first) / (done - first_done)
    else:
        rate = (now - started) / max(done, 1e-12)
    return f"ETA {max(total - done, 0.0) * rate:.0f} s"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2)."""

    def error(self, message):
        if "required: CONFIG" in message:
            # a command typed bare, to see what it does: name the argument and a real one
            example = (f"{MAIN_JOB}, the main job" if self.prog.endswith(" calibrate")
                       else "configs/quick.toml")
            message += f" (e.g. {self.prog} {example})"
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _number(allowed: str, check):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not check(value):
            raise argparse.ArgumentTypeError(f"{text!r}: {allowed}")
        return value

    return parse


_POSITIVE = _number("a number > 0", lambda v: 0 < v < float("inf"))
_FRACTION = _number("a number in (0, 1)", lambda v: 0 < v < 1)
_HEIGHT = _number("a number >= 0, m", lambda v: 0 <= v < float("inf"))
OVERWRITE_HELP = "replace existing output files (default: refuse to overwrite them)"


def _number_list(what: str, allowed: str, check, outside: str):
    """A parser of one number (a float) or a comma list of at least 2 distinct ones (a
    tuple): ``check(value)`` each; ``outside`` says what a refused value is not."""
    def parse(text: str):
        values = []
        for item in text.split(","):
            try:
                value = float(item)
            except ValueError:
                why = "an empty item" if not item.strip() else f"{item!r} is not a number"
                raise argparse.ArgumentTypeError(f"{text!r}: {why}; {allowed}") from None
            if not check(value):
                raise argparse.ArgumentTypeError(
                    f"{text!r}: {item.strip()} is not {outside}; {allowed}")
            values.append(value)
        if len(set(values)) < len(values):
            raise argparse.ArgumentTypeError(f"{text!r}: a {what} given twice; {allowed}")
        return values[0] if len(values) == 1 else tuple(values)

    return parse


# --slope: one bed slope in (0, 1), or a comma list of at least 2 distinct ones (a tuple:
# the conditions calibrated together, calibration.slopes)
_slopes = _number_list("slope", "a slope in (0, 1), or a comma list of distinct slopes in "
                       "(0, 1), e.g. 0.005,0.01", lambda v: 0 < v < 1, "in (0, 1)")
# --depth: one flow depth > 0 (m), or a comma list of at least 2 distinct ones (a tuple:
# calibration.depths, each depth its own cell and batch)
_depths = _number_list("depth", "a depth > 0 in m, or a comma list of distinct depths > 0, "
                       "e.g. 0.08,0.1", lambda v: 0 < v < float("inf"),
                       "a finite number > 0")


def _add_overrides(parser, help_text: str) -> None:
    """The repeatable ``--set SECTION.KEY=VALUE`` of a command that reads a config."""
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="SECTION.KEY=VALUE", help=help_text)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="sphks",
        description="Differentiable SPH for open-channel roughness calibration. Config keys, "
        "their units, defaults and ranges: docs/config.md.",
        epilog=f"Exit status: 0 done, {EXIT_CONFIG} bad input (config, flag, output location "
        f"or input file; nothing is written), {EXIT_UNSTABLE} unstable run, {EXIT_UNREACHABLE} "
        f"calibration target out of reach, {EXIT_NOT_CONVERGED} calibration not converged or "
        f"not confirmed, {EXIT_INTERRUPTED} interrupted (Ctrl-C).")
    parser.add_argument("--cpu-threads", type=_thread_count, default=None, metavar="N",
                        help="CPU threads for XLA, at most the machine's cores (default: "
                        "$SPHKS_CPU_THREADS, else all cores; 0: all). One thread can be faster for 2D cases of a few "
                        "thousand particles on small machines; see docs/performance.md.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a case from a TOML config and write an HDF5 file",
                         description="Run a case and write its snapshots and metadata to HDF5.")
    run.add_argument("config", metavar="CONFIG", help="TOML config file (keys: docs/config.md)")
    _add_overrides(run, "override a config value, e.g. --set run.end_time=0.5 (repeatable)")
    run.add_argument("--output", "-o", default=None,
                     help="HDF5 output file (default: the config's run.output)")
    run.add_argument("--quiet", action="store_true", help="no progress bar (default: shown on stderr)")
    run.add_argument("--resume", metavar="RUN.h5", default=None,
                     help="continue the interrupted run RUN.h5 from its checkpoint RUN.ckpt.h5 "
                     "(same config and --set overrides); RUN.h5 is the output (another "
                     "--output is refused)")
    run.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)

    ana = sub.add_parser("analyze", help="the channel table of a run: H, R, V, q, Fr, u*, d, ks, n",
                         description="Analyse a channel run: time-averaged profile in the control "
                         "volume, steady-state check, log-law and parabola fits, Manning n "
                         "(with the volume depth, as the calibration, and with the surface "
                         "depth beside it), ks. Prints the table, writes RUN.csv and an "
                         "/analysis group into RUN.h5.")
    ana.add_argument("run", help="HDF5 run file of a channel case (what sphks run writes; "
                     "not its RUN.csv)")
    ana.add_argument("--window", type=_POSITIVE, default=None,
                     help="averaging window at the end of the run, s (default: last half)")
    ana.add_argument("--band", type=_HEIGHT, nargs=2, default=None, metavar=("ZMIN", "ZMAX"),
                     help="heights of the log-law and parabola fits, m above the bed (default: "
                          "from the top of the roughness layer, the rows' crest plus the wall "
                          "range r0, to 0.9 H)")
    ana.add_argument("--tolerance", type=_FRACTION, default=0.02,
                     help="steady when V and kinetic energy drift less than this over the window "
                     "(relative, default 0.02)")
    ana.add_argument("--depth", choices=DEPTHS, default=DEPTH,
                     help="the depth of R, n, u*, Fr and the ks-n relations: the depth the "
                     f"fluid's mass fills at rest density (volume; default {DEPTH}, as "
                     "calibration.depth: the n of a calibrated layout's run is the "
                     "calibration's) or the free surface's level (surface, as the study "
                     "measured it); the table gives n with both depths either way")

    plo = sub.add_parser("plot", help="draw the profile with its log law and a particle snapshot",
                         description="Draw RUN_profile.png (velocity profile, fitted log law at the "
                         "pseudo-bottom) and RUN_snapshot.png (particles coloured by speed).")
    plo.add_argument("run", help="HDF5 run file")
    plo.add_argument("--pdf", action="store_true", help="also write PDF files (default: PNG only)")
    plo.add_argument("--window", type=_POSITIVE, default=None,
                     help="averaging window at the end of the run, s (default: last half)")

    exp = sub.add_parser("export", help="write particle files ParaView opens (XDMF or VTK)",
                         description="Export a run's particles: XDMF beside the HDF5 file "
                         "(RUN.xdmf, referencing its datasets) or legacy binary VTK, one file per "
                         "snapshot (RUN_vtk/). Fields: position, velocity, density, pressure, type.")
    exp.add_argument("run", help="HDF5 run file")
    exp.add_argument("--format", choices=("xdmf", "vtk"), default="xdmf",
                     help="output format (default: xdmf)")

    cal = sub.add_parser(
        "calibrate", help="find the roughness layout (e, s), or the log-law wall's k_s, that gives a "
        "target Manning n",
        description="Calibrate a channel case's wall roughness: optax moves what calibration.control "
        "names, the raised rows' elevation e and spacing s (within calibration.elevation_bounds "
        "/ spacing_bounds) or the log-law wall's k_s (calibration.wall_roughness_bounds; "
        f"{MAIN_JOB} moves it), until "
        "the steady-state Manning n, the mean over calibration.replicas replicas run as one "
        "batch, is within calibration.tolerance of the target, warm-starting each iterate from "
        "the last steady flows; an ensemble of as many fresh starts from the initial state then "
        "measures what it found (the rows' layout, or k_s). Every n uses calibration.depth "
        "(the volume depth by default, as sphks analyze). Writes STEM.h5, STEM.json, STEM.md, "
        "STEM_convergence.png and (rows) STEM_layout.csv, with what another code needs "
        "(sphks transfer). "
        f"Exit status: 0 converged and confirmed, {EXIT_CONFIG} bad input (a config key, a flag, "
        f"an output or input file), {EXIT_UNSTABLE} "
        f"unstable run, {EXIT_UNREACHABLE} target outside the reachable range, "
        f"{EXIT_NOT_CONVERGED} not converged within calibration.max_iterations, stopped at "
        "layouts whose replicas' n split into two flows, or not confirmed (the fresh starts' "
        "mean off the target by more than the tolerance, or their 95 % half-width above it). "
        "With several slopes (--slope S1,S2,...) or depths (--depth H1,H2,...) one layout is "
        "calibrated for all: each depth x slope a condition (a depth's slopes in one batch, "
        "the depths' batches in turn), the misfit the least squares over all of "
        "them, converged and confirmed only when every condition is; where no layout meets "
        "every condition the report says by how much each misses (exit "
        f"{EXIT_NOT_CONVERGED}).")
    cal.add_argument("config", metavar="CONFIG",
                     help="TOML config of a channel with evenly spaced rows and a [calibration] "
                     f"section, e.g. {MAIN_JOB} (the quick cell's log-law wall)")
    cal.add_argument("--target-n", type=_POSITIVE, default=None, metavar="N",
                     help="target Manning n, s/m^(1/3) (default: calibration.target_n)")
    cal.add_argument("--target-ks", type=_POSITIVE, default=None, metavar="KS",
                     help="the wall's equivalent sand roughness ks, m: the target n of every "
                     "condition from the study's eq. 7 at its flow depth (instead of "
                     "--target-n; sets calibration.target_ks)")
    cal.add_argument("--slope", type=_slopes, default=None, metavar="S[,S...]",
                     help="bed slope S, dimensionless (default: geometry.slope); a comma list "
                     "(0.005,0.01,0.02) calibrates one layout for all of them, each slope a "
                     "condition of the same batch with calibration.replicas replicas "
                     "(calibration.slopes); converged when every condition is within the "
                     "tolerance")
    cal.add_argument("--start-from", metavar="ATLAS.h5", default=None,
                     help="start from a finished atlas of the same cell (sphks atlas): the "
                     "layout its lookup gives for the target, bounds inside its one-flow "
                     "region, its interpolant's gradient as the first (exit 4 with the "
                     "atlas's one-flow range when no layout meets the target)")
    cal.add_argument("--depth", type=_depths, default=None, metavar="H[,H...]",
                     help="flow depth, m (default: geometry.depth); a comma list (0.08,0.1) "
                     "calibrates one layout for every depth x slope: each depth its own cell "
                     "(geometry.depth set to it) and batch of its slopes x replicas, the "
                     "batches run in turn (calibration.depths)")
    _add_overrides(cal, "override a config value (repeatable)")
    cal.add_argument("--output", "-o", default=None,
                     help="report file STEM.h5 (default: calibration.output)")
    cal.add_argument("--quiet", action="store_true", help="no progress lines (default: on stderr)")
    cal.add_argument("--pdf", action="store_true",
                     help="also write STEM_convergence.pdf (default: PNG only)")
    cal.add_argument("--resume", metavar="REPORT.h5", default=None,
                     help="continue the interrupted calibration whose report is REPORT.h5 "
                     "from its last finished iterate (same config, flags and --set "
                     "overrides); the answer equals an uninterrupted calibration's, and "
                     "REPORT.h5 is the output (another --output is refused)")
    cal.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)

    swp = sub.add_parser(
        "sweep", help="run a batch of channel members (slopes, layouts, D, r0, k_s, V0) in one "
        "vmapped run",
        description="Run every combination of the [sweep] lists (slope, elevation, spacing, "
        "wall_strength, wall_range, wall_roughness: the log-law wall's k_s, layout: presets "
        "such as [\"smooth\", \"R4\"] instead of elevation and spacing, initial_velocity: "
        "each member's starting V0) of a channel cell with evenly spaced rows as one batched "
        "simulation (the member axis vmapped, and sharded over all visible devices), then "
        "analyse each member (n with the volume depth, as the calibration; the surface "
        "depth's beside it). Writes STEM.h5 (member axis) and STEM.csv (H, V, q, Fr, u*, d, "
        "ks, n, ... per member).")
    swp.add_argument("config", metavar="CONFIG", help="TOML config of a channel with evenly spaced rows and a "
                     "[sweep] section")
    _add_overrides(swp, "override a config value (repeatable)")
    swp.add_argument("--output", "-o", default=None,
                     help="sweep file STEM.h5 (default: sweep.output)")
    swp.add_argument("--quiet", action="store_true", help="no progress line (default: shown)")
    swp.add_argument("--resume", metavar="SWEEP.h5", default=None,
                     help="continue each member from its final state in a previous sweep file "
                     "for sweep.end_time more seconds (the members are the config's; each must "
                     "be in that file)")
    swp.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)

    atl = sub.add_parser(
        "atlas", help="map n and the flow state over a grid of row layouts and slopes, or look "
        "up the layouts of a target n in an atlas",
        description="sphks atlas CONFIG: run every point of the [atlas] grid (row elevation x "
        "spacing x slope x depth) from each start (atlas.start_n's or atlas.initial_velocity's "
        "uniform velocities) with calibration.replicas seeded replicas, as vmapped batches; "
        "each point gets n and n_f with 95 % intervals, its regimes, profile verdict, ks and a "
        "flow state: one flow, two flows (the starts or the replicas disagree in n) or no "
        "uniform flow (still speeding up at the limit). Writes STEM.h5 (after every batch: "
        "--resume continues it), STEM.csv, STEM.md and the charts STEM_map.png, "
        "STEM_discharge.png (figure 10), STEM_ks.png (figure 9). sphks atlas ATLAS.h5 "
        "--target-n N: the layouts inside the one-flow region whose interpolated n meets N.")
    atl.add_argument("source", metavar="CONFIG|ATLAS.h5",
                     help="a TOML config with an [atlas] section, or a finished atlas file")
    _add_overrides(atl, "override a config value (repeatable)")
    atl.add_argument("--output", "-o", default=None, help="atlas file STEM.h5 (default: "
                     "atlas.output)")
    atl.add_argument("--resume", metavar="ATLAS.h5", default=None,
                     help="continue an interrupted atlas (same config and --set values); it "
                     "is the output")
    atl.add_argument("--quiet", action="store_true", help="no progress line (default: shown)")
    atl.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    atl.add_argument("--pdf", action="store_true", help="also write the charts as PDF")
    atl.add_argument("--target-n", type=_POSITIVE, default=None, metavar="N",
                     help="lookup: the target Manning n, s/m^(1/3)")
    atl.add_argument("--target-ks", type=_POSITIVE, default=None, metavar="K",
                     help="lookup: a target sand roughness k_s, m (n from the study's eq. 7 "
                     "at each point's depth)")
    atl.add_argument("--slope", type=_FRACTION, default=None, metavar="S",
                     help="lookup: the bed slope (one of the atlas's, or between two of them: "
                     "n interpolated in ln S; default: every slope of the atlas)")
    tra = sub.add_parser(
        "transfer", help="what another SPH code must reproduce to use a layout or a k_s",
        description="Print the transfer block of a channel config or of a finished "
        "calibration (its STEM.json): e and s in m and in units of h_f and r0, the rows per "
        "periodic cell, h_f, h_c, the smoothing length, the wall law and its parameters, "
        "the viscosity and turbulence closure, c0, the rest density, the depth and slope, "
        "and how far n moved when h_f was halved (docs/transfer.md). With --output, write "
        "one periodic cell's row particles as CSV (x, z or x, y, z in m, the bed at z = 0).")
    tra.add_argument("source", metavar="CONFIG_OR_CALIBRATION.json",
                     help="TOML config of a channel, or a calibration's STEM.json")
    _add_overrides(tra, "override a config value (repeatable; a config only)")
    tra.add_argument("--output", "-o", default=None, metavar="OUT.csv",
                     help="write the rows' particles of one periodic cell to OUT.csv "
                     "(default: none written)")
    tra.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)

    val = sub.add_parser("validate", help="check a config without running it",
                         description="Check a config (and build its particles) without running.")
    val.add_argument("config", metavar="CONFIG", help="TOML config file")
    _add_overrides(val, "override a config value (repeatable)")
    val.add_argument("--cost", action="store_true",
                     help="price the run and the calibration at this machine's speed, "
                     "measured by running the config's case for about 1.5 s after compiling it "
                     "(default: a stored figure, printed with its date and machine)")
    return parser


def _thread_count(text: str) -> int:
    try:
        return _xla_cpu.thread_count(text, most=_xla_cpu.cores())
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


LIST_FLAGS = ("--slope", "--depth")   # number lists whose refused values may start with "-"


def _joined_lists(argv: list[str]) -> list[str]:
    """``--depth -1,0.05`` as ``--depth=-1,0.05``: argparse reads a value that starts with
    "-" and is not one plain negative number as the next option (and says only "expected
    one argument"); joined to its flag, the list's own check names the value and what is
    allowed."""
    out, k = [], 0
    while k < len(argv):
        value = argv[k + 1] if k + 1 < len(argv) else ""
        if argv[k] in LIST_FLAGS and value[:1] == "-" and value[1:2] in tuple("0123456789."):
            out.append(f"{argv[k]}={value}")
            k += 2
        else:
            out.append(argv[k])
            k += 1
    return out


_INTERRUPT_PENDING = threading.Event()


def _on_interrupt(signum, frame):
    """Ctrl-C: raise KeyboardInterrupt, and raise it again every half second until the
    command has honoured it. Python drops an exception raised while it runs a finalizer or
    a weakref callback (JAX frees arrays in them), so a single raise can land there and the
    command would run on to its end."""
    _INTERRUPT_PENDING.set()

    def again():
        if _INTERRUPT_PENDING.is_set():
            _thread.interrupt_main(signal.SIGINT)   # this handler once more, in the main thread

    timer = threading.Timer(0.5, again)
    timer.daemon = True
    timer.start()
    raise KeyboardInterrupt


@contextmanager
def _interrupts_delivered():
    """``_on_interrupt`` as the SIGINT handler while a command runs (where Python handles
    SIGINT at all: not when it was ignored, nor off the main thread), the previous one
    restored after."""
    previous = signal.getsignal(signal.SIGINT)
    ours = (threading.current_thread() is threading.main_thread()
            and previous is signal.default_int_handler)
    unraisable = sys.unraisablehook

    def quiet_dropped_interrupt(info):
        """A KeyboardInterrupt Python dropped (in a finalizer or weakref callback) prints
        no "Exception ignored" traceback: ``_on_interrupt`` raises it again."""
        if not (ours and issubclass(info.exc_type, KeyboardInterrupt)):
            unraisable(info)

    if ours:
        signal.signal(signal.SIGINT, _on_interrupt)
        sys.unraisablehook = quiet_dropped_interrupt
    try:
        yield
    finally:
        if ours:
            signal.signal(signal.SIGINT, previous)
            sys.unraisablehook = unraisable
        _INTERRUPT_PENDING.clear()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(_joined_lists(sys.argv[1:] if argv is None else list(argv)))
    threads = os.environ.get(_xla_cpu.THREADS, "").strip()
    if threads:   # refused as the flag is (the library's setup_process warns and ignores it)
        try:
            _xla_cpu.thread_count(threads, most=_xla_cpu.cores())
        except ValueError as err:
            print(f"sphks: error: ${_xla_cpu.THREADS}: {err}", file=sys.stderr)
            return EXIT_CONFIG
    setup_process(args.cpu_threads)  # before JAX starts its backends
    code_commit()   # the commit of the code this process runs, asked before any work
    args.saved = lambda: "nothing was written"   # what an interrupted command leaves
    try:
        with warnings.catch_warnings(), _interrupts_delivered():
            warnings.showwarning = _one_line_warning
            return {"run": _run, "validate": _validate, "analyze": _analyze, "plot": _plot,
                    "export": _export, "calibrate": _calibrate,
                    "sweep": _sweep, "atlas": _atlas,
                    "transfer": _transfer}[args.command](args)
    except ConfigError as err:
        print(f"sphks: config error: {err}", file=sys.stderr)
    except OutputError as err:
        print(f"sphks: output error: {err}", file=sys.stderr)
    except BadFile as err:
        print(f"sphks: input file error: {err}", file=sys.stderr)
    except KeyboardInterrupt:
        _INTERRUPT_PENDING.clear()   # honoured: no more raises
        bar_shown = not getattr(args, "quiet", True)   # end the progress line first
        print(f"{chr(10) if bar_shown else ''}sphks: interrupted; {args.saved()}",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_CONFIG


_SHOW_WARNING = warnings.showwarning


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """sphks's own warnings (``PhysicsWarning``) as one line on stderr, ``sphks: warning:
    ...``, its notes on input files (``io.checks.FileNote``) as ``sphks: note: ...``; any
    other warning as Python shows it."""
    if issubclass(category, PhysicsWarning):
        print(f"sphks: warning: {message}", file=sys.stderr)
    elif issubclass(category, FileNote):
        print(f"sphks: note: {message}", file=sys.stderr)
    else:
        _SHOW_WARNING(message, category, filename, lineno, file, line)


def _load_checked(path: str, overrides):
    """(config, text) of ``path``, refused before anything is built when it will not fit
    the machine (``resources.too_large``)."""
    from .config import load
    from .resources import too_large

    cfg, text = load(path, overrides)
    why = too_large(cfg)
    if why is not None:
        raise ConfigError("case.spacing", cfg["case"]["spacing"], why)
    return cfg, text


def _check_duration(key: str, end_time: float, case) -> None:
    """Refuse a run longer than the step counter holds; warn about an absurdly long one."""
    from .resources import too_long

    impossible, absurd = too_long(end_time, float(case.params.dt),
                                  case.n_fluid + case.n_boundary)
    if impossible:
        raise ConfigError(key, end_time, impossible)
    if absurd:
        warnings.warn(f"{key} = {end_time:g} s: {absurd}", PhysicsWarning, stacklevel=2)


TABLE_KEYS = ("depth", "bed_offset", "bed_origin", "volume_depth", "dilation", "reference_depth",
              "hydraulic_radius", "bulk_velocity", "unit_discharge", "froude", "regime",
              "friction_velocity",
              "friction_velocity_source", "bed_shear_stress", "wall_law_shear_stress",
              "rows_and_repulsion_shear_stress", "energy_slope", "bed_slope",
              "manning_n", "manning_n_volume", "manning_n_surface", "ks_fit",
              "zero_plane_displacement", "ks_loglaw_from_n", "ks_strickler_from_n", "ks_plus",
              "laminar_viscosity", "loglaw_r_squared", "parabola_r_squared", "loglaw_aic",
              "parabola_aic", "profile_shape", "profile_verdict_reasons", "ks_absent_reason",
              *CAVITY_COLUMNS, "steady", "velocity_drift", "energy_drift", "window", "intervals_note",
              "warnings") + INTERVAL_COLUMNS


def _number_text(value: float, spec: str) -> str:
    """``value`` formatted with ``spec``, a negative zero (-0.0, or a number that rounds
    to it) as 0."""
    text = format(value, spec)
    return text[1:] if text.startswith("-") and float(text) == 0 else text


# what the table's lines of n say beside their numbers: which depth each uses
N_LABELS = {"manning_n_volume": "n (volume depth)", "manning_n_surface": "n (surface depth)"}


def _analyze(args) -> int:
    from .io.checks import reading
    from .io.run_file import FORMAT, SNAPSHOTS, write_analysis
    from .io.table import unit_of, write_csv

    # a CSV table or another file is refused as the input it is, before RUN.csv is checked
    with reading(args.run, "an sphks run file, RUN.h5 from sphks run (analyze writes "
                 "RUN.csv from it)", FORMAT, SNAPSHOTS):
        pass
    (csv_path,) = derived_files("analyze", args.run)
    check_output("run", csv_path, inputs=(args.run,))   # RUN.csv is replaced: it is derived
    _, _, result = analyze_run(args.run, args.window, args.band, args.tolerance, args.depth)
    check_output("run", args.run)                       # /analysis is written into RUN.h5
    shown = TABLE_KEYS[:TABLE_KEYS.index("intervals_note")]
    width = max(map(len, shown))
    for key in shown:
        value = result[key]
        if value is None:
            text = "absent"
        elif isinstance(value, float):
            text = _number_text(value, ".6g") + "".join(
                f"  [{method} {_number_text(result[lo], '.4g')}, "
                f"{_number_text(result[hi], '.4g')}]"
                for method, lo, hi in ((m, f"{key}_{m}_low", f"{key}_{m}_high")
                                       for m in ("fit", "blocks"))
                if result.get(lo) is not None)
        else:
            text = str(value)
        label = (f"n ({result['reference_depth']} depth)" if key == "manning_n"
                 else N_LABELS.get(key))
        text += f"  {label}" if label and value is not None else ""
        print(f"{key:>{width}s}  {unit_of(key) or '':<9s}  {text}")
    print(f"{'':>{width}s}  {'':<9s}  {result['intervals_note']}")
    for warning in filter(None, result["warnings"].split(" | ")):
        print(f"note: {warning}")
    write_csv(csv_path, TABLE_KEYS, [result])   # an absent number is an empty cell
    write_analysis(args.run, {key: result[key] for key in TABLE_KEYS   # absent numbers are
                              if result[key] is not None}, result["profile"])  # absent attributes
    print(csv_path)
    return 0


def _plot(args) -> int:
    import numpy as np

    from .io.sweep_file import is_sweep_file
    from .plots import plot_profile, plot_snapshot

    pdf = [".pdf"] if args.pdf else []
    sweep = is_sweep_file(args.run)
    figures = derived_files("plot sweep" if sweep else "plot", args.run)
    check_outputs("run", [os.path.splitext(f)[0] + ext for f in figures
                          for ext in [".png"] + pdf], inputs=(args.run,))
    if sweep:
        return _plot_sweep(args.run, args.pdf)
    data, info, result = analyze_run(args.run, args.window)
    offset = np.asarray(info["origin_offset"])
    profile_png, snapshot_png = figures
    written = plot_profile(result, profile_png, args.pdf)
    written += plot_snapshot(data["position"][-1] - offset, data["velocity"][-1],
                             data["boundary_position"] - offset, snapshot_png, args.pdf,
                             title=f"t = {data['time'][-1]:.2f} s")
    print("\n".join(written))
    return 0


def _plot_sweep(path: str, pdf: bool) -> int:
    """Figures 9 and 10 of the study from a sweep file's analysis table."""
    from .io.sweep_file import read_analysis
    from .plots import plot_against_discharge, plot_ks_against_n

    a = read_analysis(path)
    rows = []
    for k in range(len(a["manning_n"])):
        row = {key: (v[k].decode() if isinstance(v[k], bytes) else float(v[k]))
               for key, v in a.items()}
        row["layout"] = (f"e = {row['elevation'] * 1e3:g} mm, s = {row['spacing'] * 1e3:g} mm, "
                         f"D = {row['wall_strength']:g}")
        rows.append(row)
    fig9, fig10 = derived_files("plot sweep", path)
    written = plot_ks_against_n(rows, fig9, pdf)
    written += plot_against_discharge(rows, fig10, pdf)
    print("\n".join(written))
    return 0


def _export(args) -> int:
    from .io import write_vtk, write_xdmf
    from .io.run_file import check_run_file

    if args.format == "xdmf":
        check_output("run", derived_files("export", args.run)[0], inputs=(args.run,))
    else:
        folder = derived(args.run, "_vtk")
        if os.path.exists(folder) and not os.path.isdir(folder):
            raise OutputError("run", folder, "is a file; the VTK files go into a folder there")
        check_output("run", os.path.join(folder, "boundary.vtk"), inputs=(args.run,))
    check_run_file(args.run)    # read whole before anything is written
    if args.format == "xdmf":
        print(write_xdmf(args.run))
    else:
        written = write_vtk(args.run)
        print(f"{len(written)} files in {os.path.dirname(written[0])}")
    return 0


def _validate(args) -> int:
    import numpy as np

    from . import advice
    from .calibration.job import checked_cells, checked_settings
    from .config import build_case
    from .driver import steps_for
    from .resources import memory_text

    cfg, _ = _load_checked(args.config, args.overrides)
    cal = cfg["calibration"]
    targeted = cal["target_n"] is not None or cal["target_ks"] is not None
    settings = None
    if targeted:   # the checks sphks calibrate makes before it runs (its outputs aside)
        settings, cfgs = checked_settings(args.config, args.overrides, cfg)
        checked_cells(settings, cfgs)
    if cfg["atlas"]["elevation"] is not None or cfg["atlas"]["spacing"] is not None:
        from .atlas.grid import check_grid
        from .config import atlas_settings

        check_grid(cfg, atlas_settings(cfg))   # the grid against the cell, as sphks atlas
    case = build_case(cfg)
    run = cfg["run"]
    _check_duration("run.end_time", run["end_time"], case)
    dt, particles = float(case.params.dt), case.n_fluid + case.n_boundary
    chunks, per_chunk = steps_for(case, run["end_time"], run["steps_per_chunk"])
    print(f"{args.config}: ok ({cfg['case']['geometry']}, {case.model.dimension}D, "
          f"{case.n_fluid} fluid + {case.n_boundary} boundary particles, "
          f"dt = {dt:.3e} s, c0 = {float(case.params.sound_speed):.3g} m/s, memory "
          f"{memory_text(cfg, particles)}; run.end_time = {run['end_time']:g} s takes "
          f"{chunks * per_chunk} steps = {chunks} chunks of {per_chunk}, ending at "
          f"{chunks * per_chunk * dt:.4g} s)")
    g = float(np.linalg.norm(np.asarray(case.params.gravity)))
    lines = advice.suggestions(cfg, float(case.params.sound_speed), g)
    if lines:
        print("suggestions (rules of thumb; docs/your_channel.md):")
        print("\n".join(s.line() for s in lines))
    elif cfg["case"]["geometry"] == "channel":
        print("suggestions: none (no calibration.target_n or target_ks, whose uniform flow "
              "the rules of thumb start from)")
    if args.cost:
        from .driver import SimulationUnstable
        from .throughput import measure_rate

        try:
            probe = measure_rate(case, run["steps_per_chunk"])
        except SimulationUnstable as err:
            raise ConfigError("--cost", True, f"the probe's run went unstable ({err})") from None
        rate = probe.particle_steps_per_second
        source = (f"measured now: {probe.steps} steps after {probe.compile_seconds:.0f} s "
                  "of compilation")
    else:
        rate = advice.STORED_RATE
        source = f"stored: {advice.STORED_RATE_SOURCE}; --cost measures this machine"
    moved = settings.moved(cfg["model"]["wall"]) if settings is not None else None
    print(advice.cost_line(cfg, moved, dt, particles, chunks * per_chunk, rate, source))
    return 0


def _transfer(args) -> int:
    from .io.transfer import no_rows_reason, read_transfer, transfer_text, write_layout_csv

    if args.output is not None:
        check_output("--output", args.output, inputs=(args.source,), overwrite=args.overwrite)
    if args.source.endswith(".json"):
        if args.overrides:
            raise ConfigError("--set", args.overrides[0], "only with a config: a "
                              "calibration's JSON holds the block it was calibrated with")
        block = read_transfer(args.source)
    else:
        from .config import build_case
        from .io.transfer import transfer_block

        cfg, _ = _load_checked(args.source, args.overrides)
        if cfg["case"]["geometry"] != "channel":
            raise ConfigError("case.geometry", cfg["case"]["geometry"], "a channel (the "
                              "transfer block describes a channel's bed and walls)")
        block = transfer_block(build_case(cfg))
    if args.output is not None and block["rows"] is None:
        raise ConfigError("--output", args.output, f"{args.source} has no raised rows "
                          f"({no_rows_reason(block)}): no layout file to write; leave "
                          "--output out to print the transfer block")
    print(transfer_text(block), end="")
    if args.output is not None:
        write_layout_csv(args.output, block)
        print(args.output)
    return 0


def _guards(cfg: dict):
    """The driver's run guards from a config's [run] section."""
    from .driver import Guards

    run = cfg["run"]
    return Guards(run["max_speed"], run["max_escaped"], run["max_courant"])


def _output_of(args, configured: str, key: str, resume_is_output: bool = True
               ) -> tuple[str, str]:
    """(output path, the flag or key it came from): --resume (for run, which continues
    that file; another --output is refused), else --output, else the config's ``key``."""
    if resume_is_output:
        return resumed_output(args.resume, args.output, configured, key)
    if args.output is not None:
        return args.output, "--output"
    return configured, key


def _run(args) -> int:
    from .config import build_case
    from .driver import SimulationUnstable, simulate
    from .io import CheckpointMismatch
    from .io.checkpoint import check_checkpoint

    cfg, text = _load_checked(args.config, args.overrides)
    output, flag = _output_of(args, cfg["run"]["output"], "run.output")
    checkpoint, kept = derived(output, ".ckpt.h5"), derived(output, ".unstable.h5")
    inputs = (args.config,)
    if args.resume:
        check_outputs(flag, [output, checkpoint], inputs=inputs)
        if not os.path.isfile(checkpoint):
            raise ConfigError("--resume", args.resume, f"no checkpoint {checkpoint} to resume "
                              "from")
        try:
            check_checkpoint(checkpoint, text, args.overrides, wall=cfg["model"]["wall"])
        except CheckpointMismatch as err:
            raise ConfigError("--resume", args.resume, str(err)) from None
    else:
        check_output(flag, output, inputs=inputs, overwrite=args.overwrite)
        if os.path.exists(checkpoint) and not args.overwrite:
            raise OutputError(flag, output, f"{checkpoint} exists: an interrupted run; continue "
                              f"it with --resume {output}, or give --overwrite to start afresh")
        check_output(flag, checkpoint, inputs=inputs)
    check_output(flag, kept, inputs=inputs)   # replaced: written only when a run goes unstable
    case = build_case(cfg)
    _check_duration("run.end_time", cfg["run"]["end_time"], case)
    every = cfg["run"]["checkpoint_every"]
    args.saved = lambda: (
        f"the last checkpoint is {checkpoint}; continue with: sphks run {args.config} "
        f"{set_options(args.overrides)}--resume {output}" if os.path.isfile(checkpoint) else
        "nothing was written (no checkpoint yet: run.checkpoint_every = "
        f"{every} chunk(s))")
    print(f"sphks run: {case.n_fluid} fluid + {case.n_boundary} boundary particles, "
          f"dt = {float(case.params.dt):.3e} s, writing {output}", file=sys.stderr)
    try:
        simulate(case, cfg["run"]["end_time"], steps_per_chunk=cfg["run"]["steps_per_chunk"],
                 output=output, snapshot_every=cfg["run"]["snapshot_every"], config_text=text,
                 overrides=tuple(args.overrides),
                 guards=_guards(cfg),
                 checkpoint_every=every, resume=bool(args.resume),
                 progress=None if args.quiet else sys.stderr)
    except CheckpointMismatch as err:
        raise ConfigError("--resume", args.resume, str(err)) from None
    except SimulationUnstable as err:
        print(f"sphks: run stopped: {err}; snapshots and the last good state kept in {kept}",
              file=sys.stderr)
        return EXIT_UNSTABLE
    print(output)
    return 0


def _sweep(args) -> int:
    from .calibration import layout_cell
    from .config import build_case
    from .driver import SimulationUnstable
    from .batch import set_cores
    from .sweep import (SWEEP_KEYS, BatchRunner, ResumeError, fits_cell, members_of,
                        resume_states, sweep_table, with_initial_velocities, write_sweep)

    cfg, text = _load_checked(args.config, args.overrides)
    set_cores(cfg["run"]["cores"])
    sw, geo = cfg["sweep"], cfg["geometry"]
    output, flag = _output_of(args, sw["output"], "sweep.output", resume_is_output=False)
    check_given_output(flag, output)   # a folder is no sweep file's stem
    inputs = (args.config, args.resume)
    check_outputs(flag, derived_files("sweep", output), inputs=inputs,
                  overwrite=args.overwrite)
    kept = derived(output, ".unstable.h5")
    check_output(flag, kept, inputs=inputs)
    if cfg["case"]["geometry"] != "channel" or geo["roughness"] != "custom":
        raise ConfigError("geometry.roughness", geo.get("roughness"), "a sweep needs a channel "
                          "with roughness = \"custom\" (evenly spaced rows)")
    for e in sw["elevation"] or []:
        if e > 0.5 * geo["depth"]:
            raise ConfigError("sweep.elevation", sw["elevation"], f"values <= depth / 2 = "
                              f"{0.5 * geo['depth']:g} m")
    if sw["wall_roughness"] and cfg["model"]["wall"] != "lennard_jones+log_law":
        raise ConfigError("sweep.wall_roughness", sw["wall_roughness"], "a sweep of the wall "
                          "roughness needs model.wall = \"lennard_jones+log_law\" (it is "
                          f"\"{cfg['model']['wall']}\")")
    cell = layout_cell(build_case(cfg, variable_box=True))
    members = members_of(cell, geo["slope"], layouts=sw["layout"],
                         **{k: sw[k] for k in SWEEP_KEYS if sw[k]})
    if sw["initial_velocity"]:
        try:
            members = with_initial_velocities(members, sw["initial_velocity"])
        except ValueError as err:
            raise ConfigError("sweep.initial_velocity", sw["initial_velocity"], str(err)) from None
    s0 = geo["roughness_spacing"]
    for m in members:
        if not fits_cell(cell, m.spacing) and not 0.5 * s0 <= m.spacing <= 2.0 * s0:
            key = "sweep.layout" if sw["layout"] else "sweep.spacing"
            raise ConfigError(key, sw["layout"] or sw["spacing"], f"spacings that divide the "
                              f"cell length {cell.reference_length:g} m into at most "
                              f"{cell.n_rows} rows, or within [s0/2, 2 s0] = [{0.5 * s0:g}, "
                              f"{2 * s0:g}] m (the cell stretches from s0)")
    end_time = sw["end_time"] or cfg["run"]["end_time"]
    _check_duration("sweep.end_time" if sw["end_time"] else "run.end_time", end_time,
                    cell.case)
    start = None
    if args.resume is not None:
        if not os.path.isfile(args.resume):
            raise ConfigError("--resume", args.resume, "no such sweep file")
        try:
            start = resume_states(args.resume, cell, members)
        except ResumeError as err:
            raise ConfigError(err.key, args.resume, str(err)) from None
    runner = BatchRunner(cell, steps_per_chunk=cfg["run"]["steps_per_chunk"])
    resumed = "" if start is None else f" more from t = {float(start.time[0]):g} s"
    print(f"sphks sweep: {len(members)} members x {cell.case.n_fluid + cell.case.n_boundary} "
          f"particles on {len(runner.devices)} device(s), {end_time:g} s each{resumed}",
          file=sys.stderr)

    live, chunk_s = _LiveLine(sys.stderr), runner.steps_per_chunk * float(cell.case.params.dt)
    started, first = time.perf_counter(), [None]

    def progress(chunk, n_chunks):
        if args.quiet:
            return
        eta = _eta(started, first[0], chunk, 1, n_chunks)
        if chunk == 1:
            first[0] = time.perf_counter()
        live.show(f"chunk {chunk}/{n_chunks}: t = {chunk * chunk_s:.3f} of "
                  f"{n_chunks * chunk_s:.3f} s simulated, {len(members)} members, {eta}")
        if chunk == n_chunks:
            live.end()

    guards = _guards(cfg)
    try:
        result = runner.run(members, end_time, ramp_time=sw["ramp_time"],
                            snapshot_every=cfg["run"]["snapshot_every"], on_chunk=progress,
                            start=start, guards=guards)
    except SimulationUnstable as err:
        live.end()   # the chunk line stays, the message below it
        partial = getattr(err, "partial", None)
        if partial is None:
            print(f"sphks: sweep stopped: {err}", file=sys.stderr)
            return EXIT_UNSTABLE
        # the series so far and every member's last good state, resumable with --resume
        kept = write_sweep(kept, cell, partial, [m._asdict() for m in members],
                           config_text=text, overrides=args.overrides)[0]
        print(f"sphks: sweep stopped: {err}; the last good states are kept in {kept}",
              file=sys.stderr)
        return EXIT_UNSTABLE
    try:
        rows = sweep_table(cell, result, window=sw["window"])
    except ValueError as err:
        raise ConfigError("sweep.window", sw["window"], f"{err} (snapshots every "
                          f"{cfg['run']['snapshot_every']} chunk(s) of "
                          f"{cfg['run']['steps_per_chunk']} steps)") from None
    paths = write_sweep(output, cell, result, rows, config_text=text, overrides=args.overrides)
    for r in rows:
        print(f"S = {r['slope']:<6g} e = {r['elevation'] * 1e3:6.2f} mm  s = "
              f"{r['spacing'] * 1e3:6.2f} mm  D = {r['wall_strength']:<5g} r0 = "
              f"{r['wall_range']:<6g}  V = {r['bulk_velocity']:.4f} m/s  n = "
              f"{r['manning_n']:.5f}  {r['profile_shape']}{'' if r['steady'] else ' (drifting)'}")
    print("\n".join(paths))
    return 0


def _atlas(args) -> int:
    from .atlas import job_from_config, run
    from .batch import default_devices
    from .driver import SimulationUnstable
    from .io.atlas_file import is_hdf5_file

    lookup = args.target_n is not None or args.target_ks is not None
    missing = not os.path.isfile(args.source)
    if is_hdf5_file(args.source) or (missing and (lookup or args.source.endswith(".h5"))):
        return _atlas_lookup(args)   # an atlas file, or what is wrong with it
    if lookup:
        raise ConfigError("--target-n", args.target_n, "a lookup reads a finished atlas file "
                          "(sphks atlas ATLAS.h5 --target-n N), not a config")
    job = job_from_config(args.source, args.overrides, output=args.output, resume=args.resume,
                          overwrite=args.overwrite, devices=len(default_devices()),
                          pdf=args.pdf)
    done = [0 if job.resumed is None else job.resumed["done"]]
    args.saved = lambda: (f"{done[0]} of {len(job.batches)} batches are in {job.output}; "
                          f"continue with: sphks atlas {args.source} "
                          f"{set_options(args.overrides)}--resume {job.output}"
                          if done[0] else "no batch had finished; nothing was written")
    live, started = _LiveLine(sys.stderr), time.perf_counter()
    first = [None]
    print(f"sphks atlas: {len(job.points)} points x {len(job.members) // len(job.points)} "
          f"members ({len(job.members)}), {len(job.batches)} batches of {job.batch_size}; "
          f"each member at most {job.settings.ramp_time + job.settings.limit:g} s"
          + (f"; resumed after {done[0]} batches" if done[0] else ""), file=sys.stderr)

    def progress(p):
        if args.quiet:
            return
        if first[0] is None:
            first[0] = (time.perf_counter(), p.fraction)
        eta = _eta(started, first[0][0], p.fraction, first[0][1], 1.0)
        live.show(f"batch {p.batch}/{p.batches} ({p.members} members): t = {p.simulated:.2f} "
                  f"of {p.planned:.2f} s simulated, {eta}")

    try:
        result = run(job, on_progress=progress,
                     on_batch=lambda k, _records: done.__setitem__(0, k + 1))
    except SimulationUnstable as err:
        live.end()
        print(f"sphks: atlas stopped, a batch went unstable: {err}; the finished batches "
              f"({done[0]}) are in {job.output}", file=sys.stderr)
        return EXIT_UNSTABLE
    live.end()
    from .atlas.report import reachable
    for depth, slope, low, high, count in reachable(result.points):
        span = (f"one flow at n {low:.4f} - {high:.4f} ({count} points)" if count else
                "no point with one flow")
        print(f"H = {depth:g} m, S = {slope:g}: {span}")
    print("\n".join(result.paths))
    return 0


def _atlas_lookup(args) -> int:
    from .analysis.atlas_map import AtlasMap
    from .hydraulic_laws import n_from_ks_loglaw
    from .io.atlas_file import read_finished_atlas

    data = read_finished_atlas(args.source)
    if args.target_n is None and args.target_ks is None:
        raise ConfigError("--target-n", "missing", "a lookup in an atlas file takes "
                          "--target-n N or --target-ks K")
    if args.target_n is not None and args.target_ks is not None:
        raise ConfigError("--target-ks", args.target_ks, "a lookup takes --target-n N or "
                          "--target-ks K, not both")
    atlas = AtlasMap(data["points"])
    lo, hi = float(atlas.slopes[0]), float(atlas.slopes[-1])
    if args.slope is not None and not lo * (1 - 1e-9) <= args.slope <= hi * (1 + 1e-9):
        raise ConfigError("--slope", args.slope, f"the atlas's slope {lo:g}" if lo == hi else
                          f"a slope within the atlas's [{lo:g}, {hi:g}]")
    found = atlas.candidates(args.target_n, slope=args.slope, target_ks=args.target_ks)
    flag, target = (("--target-n", args.target_n) if args.target_ks is None
                    else ("--target-ks", args.target_ks))
    if not found:
        ranges = "; ".join(
            f"H = {h:g} m, S = {s:g}: " + ("none" if math.isnan(a) else f"{a:.4f} - {b:.4f}")
            for h in atlas.depths for s in ([args.slope] if args.slope else atlas.slopes)
            for a, b in [atlas.reachable(float(h), float(s))])
        meant = "" if args.target_ks is None else " (n " + ", ".join(
            f"{n_from_ks_loglaw(args.target_ks, float(h)):.4f} at H = {h:g} m"
            for h in atlas.depths) + " by eq. 7)"
        raise ConfigError(flag, target, f"no one-flow layout of the atlas meets it{meant}; "
                          f"its n with one flow: {ranges}")
    print(f"{len(found)} layouts of {args.source} inside the one-flow region meet {flag} "
          f"{target:g} (interpolated; 95 % half-width):")
    for c in sorted(found, key=lambda c: (c.depth, c.slope)):   # stable: best first in each
        (e0, s0), (e1, s1) = c.edge
        where = ("a grid point, the target within its 95 % interval" if c.edge[0] == c.edge[1]
                 else f"between e/s = {e0 * 1e3:.3g}/{s0 * 1e3:.3g} and "
                 f"{e1 * 1e3:.3g}/{s1 * 1e3:.3g} mm")
        print(f"  H = {c.depth:g} m  S = {c.slope:<6g} e = {c.elevation * 1e3:6.2f} mm  "
              f"s = {c.spacing * 1e3:6.2f} mm  n = {c.manning_n:.4f} +- {c.half_width:.4f}  "
              f"({where})")
    return 0


def _calibration_overrides(args) -> list[str]:
    """The --set overrides with the --target-n, --target-ks, --slope and --depth flags
    appended (a list of slopes as calibration.slopes, of depths as calibration.depths)."""
    from .calibration.job import calibration_overrides

    return calibration_overrides(args.overrides, target_n=args.target_n,
                                 target_ks=args.target_ks, slope=args.slope, depth=args.depth)


def _calibrate(args) -> int:
    from .calibration.job import OutsideAtlas, final_lines, job_from_config, run
    from .driver import SimulationUnstable

    try:
        return _calibrate_job(args, job_from_config, run, final_lines, SimulationUnstable)
    except OutsideAtlas as err:
        print(f"sphks: calibration not started: {err.allowed}", file=sys.stderr)
        return EXIT_UNREACHABLE


def _calibrate_job(args, job_from_config, run, final_lines, SimulationUnstable) -> int:
    job = job_from_config(args.config, args.overrides, target_n=args.target_n,
                          target_ks=args.target_ks, slope=args.slope, depth=args.depth,
                          output=args.output, resume=args.resume, pdf=args.pdf,
                          overwrite=args.overwrite, start_from=args.start_from)
    finished = [0]
    args.saved = lambda: (
        f"{finished[0]} finished iterates are in {job.paths[0]}; continue with: sphks "
        f"calibrate {' '.join(_argv_of(args))} --resume {job.paths[0]}" if finished[0] else
        "no iterate had finished; nothing was written")
    live = _LiveLine(sys.stderr)

    def log(line):
        if not args.quiet:
            live.clear()   # the live line erased, the log line in its place
            print(line, file=sys.stderr, flush=True)

    try:
        try:
            done = run(job, log=log, on_progress=lambda count: finished.__setitem__(0, count),
                       on_chunk=None if args.quiet else _measuring(live, finished))
        except KeyboardInterrupt:
            raise   # the live line stays; the interruption's line follows it
        except BaseException:
            live.clear()
            raise
        live.clear()
    except SimulationUnstable as err:
        print(f"sphks: calibration stopped, a run went unstable: {err}", file=sys.stderr)
        return EXIT_UNSTABLE
    if done.unreachable is not None:
        print(f"sphks: calibration stopped: {done.unreachable}; history in {done.written[0]}",
              file=sys.stderr)
        return EXIT_UNREACHABLE
    print("\n".join(final_lines(done)))
    return 0 if done.converged else EXIT_NOT_CONVERGED


def _measuring(live: _LiveLine, finished: list):
    """The calibration's ``on_chunk``: the live line of the measurement under way, e.g.
    "iterate 3: 4 members, t = 1.25 of 4.50 s simulated, ETA 40 s" (iterates counted from
    0 as the "iter  3" log lines: the one after the ``finished[0]`` saved ones; "iterate 3
    difference sides", "confirmation")."""
    at = dict(what=None, simulated=float("inf"), started=0.0, first=None, first_done=0.0,
              last=time.perf_counter())   # the last chunk's end: the next measurement's start

    def on_chunk(what, members, simulated, planned):
        now = time.perf_counter()
        if what != at["what"] or simulated <= at["simulated"]:   # a new measurement
            at.update(what=what, started=at["last"], first=None, planned=planned)
        eta = _eta(at["started"], at["first"], simulated, at["first_done"], planned)
        if at["first"] is None:
            at.update(first=now, first_done=simulated)
        at.update(simulated=simulated, last=now)
        k = finished[0]
        label = {"confirmation": "confirmation", "iterate": f"iterate {k}",
                 "difference": f"iterate {k} difference sides"}.get(what, f"iterate {k} ({what})")
        # a window extended while the flow drifts plans more seconds: say so
        longer = ", window extended: the flow still drifts" if planned > at["planned"] else ""
        live.show(f"{label}: {members} member{'s' * (members != 1)}, t = {simulated:.2f} of "
                  f"{planned:.2f} s simulated{longer}, {eta}")

    return on_chunk


def _argv_of(args) -> list[str]:
    """The calibrate arguments that fix the calibration (config, flags, --set overrides)."""
    words = [args.config]
    for flag, value in (("--target-n", args.target_n), ("--target-ks", args.target_ks),
                        ("--slope", args.slope), ("--depth", args.depth),
                        ("--start-from", args.start_from)):
        if value is not None:
            words += [flag, ",".join(map(repr, value)) if isinstance(value, tuple)
                      else repr(value)]
    return words + [f"--set '{o}'" for o in args.overrides]


if __name__ == "__main__":
    sys.exit(main())
