"""A calibration job: what ``sphks calibrate`` does, as two library calls.

    from sphks.calibration import job_from_config, run
    from sphks.calibration.job import final_lines

    job = job_from_config("configs/quick.toml", ["calibration.replicas=2"], target_n=0.03,
                          output="runs/cal.h5", overwrite=True)
    done = run(job, log=print)          # the report files written, the result
    print("\\n".join(final_lines(done)))

``job_from_config`` checks everything that can be checked before any work starts and
writes nothing: the config (``config.ConfigError`` naming the key or flag, its value and
what is allowed, as the command prints it), the machine's memory for the replicas, the
output files (``io.paths.OutputError``), and for ``resume`` the report's config and
overrides (``io.checks.BadFile``); it builds one layout cell per depth. ``run`` reads the
warm starts of a resumed report, logs the header, saves every finished iterate to the
report, runs ``calibrator.calibrate`` and writes the report (also when the target is out of
reach). The flags of the command (``--target-n``, ``--slope``, ``--output``, ``--resume``,
...) are keyword arguments here, and messages name them as the command does.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import jax

from ..batch import default_devices, set_cores
from ..calibration_settings import WALL_CONTROL, Settings
from ..config import ConfigError, build_case, calibration_settings, load
from ..driver import Guards
from ..geometry.cell import LayoutCell, layout_cell
from ..io import versions as package_versions
from ..io.calibration_report import read_progress, read_progress_header
from ..io.checks import BadFile, FileNote, capacities_note, devices_note
from ..io.paths import check_given_output, check_outputs, resumed_output
from ..resources import replicas_limit, too_large
from ..step import make_simulation
from .calibrator import TargetUnreachable, calibrate, check_settings
from .confirm import confirmation_problems
from .lines import condition_label
from .records import Result
from .report import control_text, report_paths, write_progress, write_report
from .resume import ResumeMismatch
from .start import OutsideAtlas, atlas_start  # noqa: F401 (OutsideAtlas: the command's exit 4)


class SettingsError(ConfigError):
    """A calibration setting refused once the cells are built (``check_settings``: what
    needs the case's time step, its wall model); the message is the check's own."""

    def __init__(self, message: str):
        ValueError.__init__(self, message)
        self.key, self.value, self.allowed = message.partition(" = ")[0], None, message


@dataclass(frozen=True)
class Job:
    """A checked calibration, ready to ``run``."""

    config_path: str
    config_text: str              # the config file's text, as the report records it
    overrides: tuple[str, ...]    # the --set overrides, the flags' appended (the report's)
    config: dict                  # the loaded config
    settings: Settings
    cells: tuple[LayoutCell, ...]  # one per depth (geometry.depth set to it)
    depths: tuple[float, ...]     # calibration.depths, else (geometry.depth,)
    slope: float                  # geometry.slope (for n)
    guards: Guards                # the run guards of the config's [run]
    output: str                   # the report STEM.h5
    paths: tuple[str, ...]        # the report's files (report.report_paths)
    pdf: bool = False
    resume: str | None = None     # the report continued (it is ``output``)
    started_from: tuple[str, ...] = ()   # what --start-from ATLAS.h5 chose (log lines)

    @property
    def conditions(self) -> int:
        """A depth's conditions: its batch's slopes (1: one slope)."""
        return len(self.settings.slopes or ()) or 1


@dataclass(frozen=True)
class Done:
    """What ``run`` gives: the result, the report's files, and the ``TargetUnreachable``
    that stopped the calibration (None: it ran to its end)."""

    result: Result
    written: tuple[str, ...]
    unreachable: TargetUnreachable | None = None

    @property
    def converged(self) -> bool:
        return self.unreachable is None and self.result.converged


def calibration_overrides(overrides: Sequence[str] = (), *, target_n=None, target_ks=None,
                          slope=None, depth=None) -> list[str]:
    """``overrides`` with the flags --target-n, --target-ks, --slope and --depth appended
    (a tuple of slopes as calibration.slopes, of depths as calibration.depths)."""
    overrides = list(overrides)
    for flag, key in ((target_n, "calibration.target_n"),
                      (target_ks, "calibration.target_ks"),
                      (slope, "calibration.slopes" if isinstance(slope, tuple)
                       else "geometry.slope"),
                      (depth, "calibration.depths" if isinstance(depth, tuple)
                       else "geometry.depth")):
        if flag is not None:
            value = list(flag) if isinstance(flag, tuple) else flag
            overrides.append(f"{key}={value!r}")
    return overrides


def _load_checked(path: str, overrides) -> tuple[dict, str]:
    """(config, text), refused when the case will not fit the machine."""
    cfg, text = load(path, overrides)
    why = too_large(cfg)
    if why is not None:
        raise ConfigError("case.spacing", cfg["case"]["spacing"], why)
    return cfg, text


def checked_settings(config: str, overrides: Sequence[str], cfg: dict
                     ) -> tuple[Settings, list[dict]]:
    """(the calibration's ``Settings``, each depth's config) of ``cfg``, the TOML file
    ``config`` loaded with ``overrides`` (the flags' appended): each depth's config is
    ``cfg`` with geometry.depth set to it (calibration.depths; else ``cfg`` alone), and the
    members of the largest depth's batch must fit the machine. ``ConfigError``; nothing is
    built or written (``sphks validate`` checks a calibration with it too)."""
    settings = calibration_settings(cfg)
    conditions = len(settings.slopes or ()) or 1   # per depth: its batch's slopes
    depths = tuple(settings.depths or (cfg["geometry"]["depth"],))
    cfgs = [cfg] if settings.depths is None else [
        _load_checked(config, list(overrides) + [f"geometry.depth={h!r}"])[0] for h in depths]
    deepest = max(range(len(depths)), key=lambda k: depths[k])   # the largest batch
    too_many = replicas_limit(cfgs[deepest], settings.replicas * conditions)
    if too_many is not None:
        raise ConfigError("calibration.replicas", settings.replicas, too_many + (
            f" (with {conditions} slopes every layout runs slopes x replicas = "
            f"{conditions * settings.replicas} members: the limit is on that product)"
            if conditions > 1 else "") + (
            f" (counted for the largest depth's batch, H = {depths[deepest]:g} m: the "
            "depths' batches run in turn)" if settings.depths else ""))
    return settings, cfgs


def checked_cells(settings: Settings, cfgs: Sequence[dict]) -> tuple[LayoutCell, ...]:
    """Each depth's layout cell of ``cfgs`` (``checked_settings``), ``settings`` checked
    against every one (``calibrator.check_settings``: what needs the built case, its time
    step and wall model, e.g. the adjoint's one replica); ``SettingsError``."""
    cells = tuple(layout_cell(build_case(c, variable_box=True)) for c in cfgs)
    try:
        for c in cells:
            check_settings(settings, c)
    except ValueError as err:
        raise SettingsError(str(err)) from None
    return cells


def job_from_config(config: str, overrides: Sequence[str] = (), *, target_n=None,
                    target_ks=None, slope=None, depth=None, output: str | None = None,
                    resume: str | None = None, pdf: bool = False,
                    overwrite: bool = False, start_from: str | None = None) -> Job:
    """The checked calibration of the TOML file ``config`` with ``overrides``
    ("SECTION.KEY=VALUE") and the command's flags: ``target_n``, ``target_ks``, ``slope``
    (a float, or a tuple of slopes), ``depth`` (likewise), ``output`` (STEM.h5, default
    calibration.output), ``resume`` (an unfinished report to continue: the output),
    ``pdf``, ``overwrite``, ``start_from`` (a finished atlas of the same cell: the layout,
    bounds and first gradient from it, ``calibration.start``; appended to the overrides).
    Nothing is written."""
    if target_n is not None and target_ks is not None:
        raise ConfigError("--target-ks", target_ks, "give --target-n or --target-ks, "
                          "not both (--target-ks sets every condition's target n by eq. 7)")
    overrides = calibration_overrides(overrides, target_n=target_n, target_ks=target_ks,
                                      slope=slope, depth=depth)
    cfg, text = _load_checked(config, overrides)
    if target_n is not None and cfg["calibration"]["target_ks"] is not None:
        raise ConfigError("--target-n", target_n, "the config sets calibration.target_ks "
                          f"= {cfg['calibration']['target_ks']!r}, which sets the target n; "
                          "give one of them")
    settings = calibration_settings(cfg)
    started_from = ()
    if start_from is not None:
        extra, started_from = atlas_start(start_from, cfg, settings.target_n,
                                          several=bool(settings.slopes or settings.depths))
        overrides += extra
        cfg, text = _load_checked(config, overrides)
    settings, cfgs = checked_settings(config, overrides, cfg)
    depths = tuple(settings.depths or (cfg["geometry"]["depth"],))
    output, flag = resumed_output(resume, output, cfg["calibration"]["output"],
                                  "calibration.output")
    check_given_output(flag, output)   # a folder is no report's stem
    rows_move = settings.moved(cfg["model"]["wall"]) != (WALL_CONTROL,)   # a layout file
    paths = tuple(report_paths(output, pdf, layout=rows_move))
    # a resumed report is continued in place
    check_outputs(flag, paths, inputs=(config,), overwrite=overwrite or resume is not None)
    if resume is not None:
        _check_written_with(resume, text, overrides)
    cells = checked_cells(settings, cfgs)
    return Job(config_path=config, config_text=text, overrides=tuple(overrides), config=cfg,
               settings=settings, cells=cells, depths=depths, slope=cfg["geometry"]["slope"],
               guards=Guards(cfg["run"]["max_speed"], cfg["run"]["max_escaped"],
                             cfg["run"]["max_courant"]),
               output=output, paths=paths, pdf=pdf, resume=resume,
               started_from=tuple(started_from))


def _check_written_with(path: str, text: str, overrides) -> None:
    """Refuse an unfinished report of another config or overrides, before its arrays are
    read (their shapes are another config's)."""
    header = read_progress_header(path)
    for what, mine, theirs in (("config", text, header["config"]),
                               ("--set overrides and flags", list(overrides),
                                header["overrides"])):
        if mine != theirs:
            raise BadFile(path, f"was written with a different {what}; resume with "
                          "the same config, flags and --set overrides")


def _allocate(cell: LayoutCell, state):
    """A neighbour list for ``state`` in ``cell`` (the template a stored list fills)."""
    return make_simulation(cell.case).allocate(state, cell.case.params)


def _read_resume(job: Job) -> dict:
    """The warm starts and recorded calls of ``job.resume``, with its notes (FileNote)."""
    members = job.settings.replicas * job.conditions

    def template(c):
        """A warm start's state at ``c`` (several members: their stacked states)."""
        if members == 1:
            return c.case.state
        return jax.tree_util.tree_map(lambda x: jax.numpy.stack([x] * members), c.case.state)

    _check_written_with(job.resume, job.config_text, job.overrides)
    if job.settings.depths:   # each depth's warm starts under its own group
        resume = read_progress(job.resume, [template(c) for c in job.cells],
                               [lambda state, c=c: _allocate(c, state) for c in job.cells],
                               depths=job.settings.depths)
    else:
        cell = job.cells[0]
        resume = read_progress(job.resume, template(cell), lambda state: _allocate(cell, state))
    if resume["capacities"] is None:
        warnings.warn(capacities_note(job.resume), FileNote, stacklevel=2)
    devices = len(default_devices())
    if resume["devices"] is not None and resume["devices"] != devices:
        warnings.warn(devices_note(job.resume, resume["devices"], devices), FileNote,
                      stacklevel=2)
    return resume


def header_lines(job: Job) -> list[str]:
    """The two lines a calibration starts with: the targets, slopes, depths, particles and
    bounds; where each iterate is saved and how to continue."""
    settings, cfg = job.settings, job.config
    slopes = ", ".join(f"{v:g}" for v in settings.slopes or (cfg["geometry"]["slope"],))
    wall = job.cells[0].case.model.wall
    moved = WALL_CONTROL if settings.moved(wall) == (WALL_CONTROL,) else "rows"
    ks = (f" (ks = {settings.target_ks:g} m by eq. 7)" if settings.target_ks is not None
          else "")
    targets = sorted({(k.depth, k.target_n) for k in settings.conditions(
        cfg["geometry"]["depth"], cfg["geometry"]["slope"])})
    target = (f"target n = {settings.target_n:.5g}" if len({t for _, t in targets}) == 1 else
              "targets n = " + ", ".join(f"{t:.5g} (H = {h:g} m)" for h, t in targets))
    particles = "; ".join(
        f"{'' if len(job.cells) == 1 else f'H = {h:g} m: '}{c.case.n_fluid} fluid + "
        f"{c.case.n_boundary} boundary particles, dt = {float(c.case.params.dt):.3e} s"
        for h, c in zip(job.depths, job.cells))
    return [*job.started_from, f"sphks calibrate: {target}{ks}, slope{'s' * (job.conditions > 1)} {slopes}, "
            f"depth{'s' * (len(job.depths) > 1)} {', '.join(f'{h:g}' for h in job.depths)} m; "
            f"{particles}; {settings.bounds_text(moved)}",
            f"  each finished iterate is saved to {job.paths[0]}; after an interruption "
            f"continue with --resume {job.paths[0]}"]


def run(job: Job, *, log: Callable[[str], None] = lambda line: None,
        on_progress: Callable[[int], None] | None = None,
        on_chunk: Callable | None = None) -> Done:
    """Calibrate ``job``: continue its ``resume`` report (its warm starts read, a note when
    it lacks the list capacities or was split over other devices), log ``header_lines``,
    then every event of the calibration, save each finished iterate to ``job.paths[0]``
    and call ``on_progress(finished iterates)`` (first with a resumed report's count), and
    write the report. A target out of reach is a ``Done`` with ``unreachable`` (its
    history in the report); ``driver.SimulationUnstable`` is raised (nothing more
    written); a resumed report whose iterates do not follow from the config is
    ``BadFile``. ``on_chunk(what, members, simulated, planned)``: after every chunk of a
    measurement (``calibrator.calibrate``'s; the command's live line)."""
    set_cores(job.config["run"]["cores"])   # the batched sides' devices
    resume = _read_resume(job) if job.resume else None
    for line in header_lines(job):
        log(line)
    provenance = dict(config_text=job.config_text, overrides=list(job.overrides),
                      versions=package_versions())
    if resume and on_progress is not None:
        on_progress(resume["iterates"])

    def saved(history, data):
        write_progress(job.output, job.settings, history, data, **provenance)
        if on_progress is not None:
            on_progress(len(history))

    try:
        result = calibrate(list(job.cells) if job.settings.depths else job.cells[0],
                           job.settings, slope=job.slope, log=log, guards=job.guards,
                           on_progress=saved, resume=resume, on_chunk=on_chunk)
    except ResumeMismatch as err:
        raise BadFile(job.resume, f"its iterates do not follow from this config ({err})"
                      ) from None
    except TargetUnreachable as err:
        written = write_report(err.result, job.output, case=job.cells[0].case, pdf=job.pdf,
                               **provenance)
        return Done(err.result, tuple(written), err)
    return Done(result, tuple(write_report(result, job.output, case=job.cells[0].case,
                                           pdf=job.pdf, **provenance)))


def final_lines(done: Done) -> list[str]:
    """The lines a finished calibration ends with: its status, the layout (or k_s), the
    last iterate's n and the confirmation's (each condition's with several), then the
    report's files."""
    result = done.result
    if result.conditions:
        return _condition_lines(result) + list(done.written)
    c = result.confirmation
    return [result.status,
            f"{control_text(result)}; n = {result.achieved_n:.5f} (target "
            f"{result.settings.target_n:.5f}, last iterate); confirmation ({c.replicas} "
            f"fresh start{'s' * (c.replicas > 1)}): n = {c.manning_n:.5f} "
            f"[{c.interval_low:.5f}, {c.interval_high:.5f}] "
            f"({c.relative_error:+.2%}; "
            f"{'confirmed' if result.converged else 'not confirmed'}; replicas "
            f"{c.regime_verdict})", *done.written]


def _condition_lines(result: Result) -> list[str]:
    """With several conditions: the status, the layout, and each condition's last iterate
    and confirmation (n with its 95 % interval)."""
    last = result.history[-1]
    lines = [result.status, control_text(result)]
    for k, n in zip(result.conditions, [c.manning_n for c in last.conditions]):
        problems = confirmation_problems(k, result.settings.tolerance)
        state = ("confirmed" if result.converged else "not confirmed" if problems else
                 "this condition within the tolerance")
        label = condition_label(k.slope, k.condition_depth if result.settings.depths
                                else None)
        lines.append(f"{label}: target {k.target_n:.5f}; last iterate n = {n:.5f}; "
                     f"confirmation ({k.replicas} fresh start{'s' * (k.replicas > 1)})"
                     f": n = {k.manning_n:.5f} [{k.interval_low:.5f}, "
                     f"{k.interval_high:.5f}] ({k.relative_error:+.2%}; {state}; "
                     f"replicas {k.regime_verdict})")
    return lines
