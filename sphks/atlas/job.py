"""What ``sphks atlas CONFIG`` does: a frozen ``AtlasJob`` made from the config with every
check done before any work (``job_from_config``), then ``run``: the batches in turn, the
file rewritten after each (resumable), and at the end the points' rows, the CSV, the
markdown summary and the charts.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import NamedTuple

from ..atlas_settings import AtlasSettings
from ..calibration_settings import Settings
from ..config import ConfigError, atlas_settings, load, loads
from ..driver import Guards
from ..io.atlas_file import read_atlas_file, write_atlas_file
from ..io.paths import check_given_output, check_outputs, derived, resumed_output
from ..resources import _size, estimate, memory_limit, too_large
from .grid import batches_of, cell_config, check_grid, members_of, points_of
from .points import point_rows
from .report import write_outputs
from .run import DepthCell, records_table, table_records

# the automatic batch: members per device, at most. On 2 CPU cores (2026-12-22,
# benchmarks/bench_atlas.py, same process) batches of 1/2/4/8/16 quick-cell members ran
# 1.00/1.22/1.56/2.46/2.20 x one member's particle-steps per second: 8 (4 per device) is best
PER_DEVICE, MOST = 4, 16
CHARTS = ("_map", "_discharge", "_ks")


def outputs_of(output: str, pdf: bool = False) -> list[str]:
    """Every file an atlas writes: STEM.h5, the CSV, the summary and the charts (PNG, and
    PDF with ``pdf``)."""
    return [derived(output, ".h5"), derived(output, ".csv"), derived(output, ".md"),
            *(derived(output, f"{c}{suffix}") for c in CHARTS
              for suffix in ((".png", ".pdf") if pdf else (".png",)))]


@dataclasses.dataclass(frozen=True)
class AtlasJob:
    """An atlas ready to run: its config (text and --set overrides), settings, the
    calibration settings it takes the replicas' count and seed and the steady tolerance
    from, the grid's points and members, the batches (member indices) and their size, the
    output file, and what a resumed file had finished (its records and capacities)."""

    config: dict
    text: str
    overrides: tuple
    settings: AtlasSettings
    calibration: Settings
    points: tuple
    members: tuple
    batches: tuple
    batch_size: int
    output: str
    guards: Guards
    resumed: dict | None = None
    pdf: bool = False

    @property
    def depths(self) -> tuple:
        return tuple(dict.fromkeys(p.depth for p in self.points))


def _calibration(cfg: dict) -> Settings:
    """The calibration defaults the atlas shares (replicas, seed, steady tolerance, chunk)."""
    cal = cfg["calibration"]
    return Settings(target_n=None, elevation_bounds=None, spacing_bounds=None,
                    replicas=cal["replicas"], seed=cal["seed"],
                    steady_tolerance=cal["steady_tolerance"],
                    steps_per_chunk=cfg["run"]["steps_per_chunk"])


def _batch_size(cfg: dict, settings: AtlasSettings, members: int, devices: int) -> int:
    """``atlas.batch``, or as many as fit (at most ``PER_DEVICE`` per device and ``MOST``),
    refused when the batch would not fit this machine's memory."""
    need = max(estimate(cell_config(cfg, settings, h)).bytes for h in settings.depth)
    limit, what = memory_limit()
    fit = int(limit // (2.0 * need))   # the chunk's temporaries: twice a member's estimate
    if settings.batch:
        if settings.batch > fit:
            raise ConfigError("atlas.batch", settings.batch, f"at most {fit} members on this "
                              f"machine (each needs about {_size(2 * need)}, the {what} is "
                              f"{_size(limit)})")
        return min(settings.batch, members)
    if fit < 1:
        raise ConfigError("case.spacing", cfg["case"]["spacing"], f"one member needs about "
                          f"{_size(2 * need)}, more than the {what} ({_size(limit)})")
    return max(1, min(members, fit, MOST, PER_DEVICE * devices))


def job_from_config(path: str, overrides=(), *, output: str | None = None,
                    resume: str | None = None, overwrite: bool = False,
                    devices: int = 1, pdf: bool = False) -> AtlasJob:
    """The ``AtlasJob`` of config ``path`` (``ConfigError``, ``OutputError`` or ``BadFile``
    before anything is written); ``resume``: an atlas file of the same config to continue
    (it is the output)."""
    cfg, text = load(path, list(overrides))
    why = too_large(cfg)
    if why is not None:
        raise ConfigError("case.spacing", cfg["case"]["spacing"], why)
    settings = atlas_settings(cfg)
    check_grid(cfg, settings)
    calibration = _calibration(cfg)
    points = points_of(settings)
    members = members_of(settings, points, calibration.replicas)
    size = _batch_size(cfg, settings, len(members), devices)
    batches = batches_of(members, points, size)
    out, flag = resumed_output(resume, output, cfg["atlas"]["output"], "atlas.output")
    check_given_output(flag, out)
    resumed = None
    if resume is not None:
        resumed = read_atlas_file(resume)
        # a resumed atlas runs the batches it was started with (the automatic batch size
        # may differ on this machine or in this version)
        stored = [list(b) for b in resumed["batches"]]
        # the same config: its values with the same --set values (its comments may differ)
        if resumed["overrides"] != list(overrides) or loads(
                resumed["config"], resumed["overrides"], source=resume) != cfg or \
                sorted(k for b in stored for k in b) != list(range(len(members))):
            raise ConfigError("--resume", resume, "an atlas of another config, --set "
                              "overrides or grid; resume with the config and --set values it "
                              "was started with")
        batches, size = stored, max(len(b) for b in stored)
    check_outputs(flag, outputs_of(out, pdf), inputs=(path,),
                  overwrite=overwrite or resume is not None)
    run = cfg["run"]
    return AtlasJob(cfg, text, tuple(overrides), settings, calibration, tuple(points),
                    tuple(members), tuple(tuple(b) for b in batches), size,
                    derived(out, ".h5"), Guards(run["max_speed"], run["max_escaped"],
                                                run["max_courant"]), resumed, pdf)


class AtlasDone(NamedTuple):
    """A finished atlas: its points' rows, its members' records and the files written."""

    points: list
    records: list
    paths: list


class Progress(NamedTuple):
    """Where an atlas stands: batch (1-based) of batches, its members, the simulated
    seconds of this batch so far and planned, and the fraction of the whole atlas done."""

    batch: int
    batches: int
    members: int
    simulated: float
    planned: float
    fraction: float


def _save(job: AtlasJob, records: list[dict], done: int, capacities: dict,
          points: list | None, wall_seconds: float) -> str:
    return write_atlas_file(
        job.output, config_text=job.text, overrides=job.overrides,
        settings={k: v for k, v in dataclasses.asdict(job.settings).items()},
        grid=[p._asdict() for p in job.points], batches=[list(b) for b in job.batches],
        done=done, capacities=capacities, members=records_table(records), points=points,
        wall_seconds=wall_seconds)


def run(job: AtlasJob, on_progress: Callable | None = None,
        on_batch: Callable | None = None) -> AtlasDone:
    """Run the batches not yet finished (each saved as it ends), then the points' rows and
    the files. ``on_progress(Progress)``: after every chunk; ``on_batch(k, records)``: after
    batch k (0-based) with its members' records."""
    records, done, capacities, before = [], 0, {}, 0.0
    if job.resumed is not None:
        records = table_records(job.resumed["members"])
        done, capacities = job.resumed["done"], dict(job.resumed["capacities"])
        before = job.resumed.get("wall_seconds", 0.0)
    started = time.perf_counter()
    cells: dict[float, DepthCell] = {}
    total = len(job.batches)
    for k in range(done, total):
        batch = [job.members[i] for i in job.batches[k]]
        depth = job.points[batch[0].point].depth
        if depth not in cells:
            cells[depth] = DepthCell(cell_config(job.config, job.settings, depth),
                                     job.settings, job.calibration, job.guards)
            cells[depth].runner.batch.remember_capacities(capacities.get(repr(depth), {}))
        cell = cells[depth]

        def timed(simulated, planned, k=k, batch=batch):
            if on_progress is not None:
                fraction = (k + min(simulated / planned, 1.0)) / total if planned else k / total
                on_progress(Progress(k + 1, total, len(batch), simulated, planned, fraction))

        new = cell.run(batch, list(job.points), job.batch_size, on_time=timed)
        records.extend(new)
        capacities[repr(depth)] = cell.runner.batch.capacities
        _save(job, records, k + 1, capacities, None, before + time.perf_counter() - started)
        if on_batch is not None:
            on_batch(k, new)
    cell = next(iter(cells.values()), None) or DepthCell(
        cell_config(job.config, job.settings, job.depths[0]), job.settings, job.calibration,
        job.guards)   # (built, not run: r0 as the case resolved it)
    points = point_rows(list(job.points), records, agreement=job.settings.agreement,
                        wall_range=float(cell.cell.case.params.wall_range),
                        spacing=cell.spacing)
    wall = before + time.perf_counter() - started
    path = _save(job, records, total, capacities, points, wall)
    return AtlasDone(points, records, [path, *write_outputs(job, points, records,
                                                            case=cell.cell.case, pdf=job.pdf,
                                                            wall_seconds=wall)])

