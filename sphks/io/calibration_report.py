"""The calibration report file (``sphks calibrate``, STEM.h5).

    attrs: format = "sphks-calibration", status ("in progress: K iterates finished" while
           it runs, then the calibration's status), target_n, achieved_n, converged,
           elevation, spacing (m), wall_seconds, confirmed_n, confirmation_error,
           reachable_low/high (if unreachable), settings (JSON), config (TOML text),
           overrides (JSON list of --set strings), versions (JSON), commit, command,
           written (``io.provenance.origin``: the code's commit, the command line, the
           UTC time written)
    /history/<field>      one dataset per field of ``Iterate.flat`` (several conditions:
                          condition_slope ... condition_verdict, one row per iterate),
                          one entry per finished iterate
    /confirmation         attrs: the independent forward run's measurements (several
                          conditions: the condition furthest from its target's)
    /conditions/<k>       several conditions (calibration.slopes, depths): attrs: condition
                          k's confirmation, with its condition_depth (m), slope and
                          target_n
    /final/state          the last iterate's steady state (``pytree.save_pytree``); with
                          several depths /final/depth_<k>/state, attrs depth (m), per depth
    /resume               while in progress: what ``sphks calibrate --resume`` continues
                          from: attrs calls (JSON: every measurement the optimiser asked
                          for, in order, with its answer), iterates, list_capacities
                          (JSON: per depth, the batch runner's neighbour-list capacity
                          per batch size, {"members": slots}); /resume/<warm start>
                          (current, calm): attrs elevation, spacing; /state, /neighbors
                          (an ensemble: the B replicas' stacked states, no list); with
                          several depths (calibration.depths) /resume/depth_<k>/<warm
                          start>, attrs depth (m): each depth's cell has its own shapes

The file is rewritten atomically after every finished iterate, so a killed calibration
leaves the last finished iterate on disk.
"""

from __future__ import annotations

import json
import warnings

import h5py
import numpy as np

from .atomic import replacing
from .checks import SHEAR_ACCUMULATORS, BadFile, FileNote, reading
from .pytree import load_neighbors, load_pytree, save_neighbors, save_pytree

FORMAT = "sphks-calibration"
REPORT_FILE = "an sphks calibration report (from sphks calibrate)"
IN_PROGRESS = "in progress"


def write_report_file(path: str, attrs: dict, history: dict, *, confirmation: dict | None = None,
                      final_state=None, resume: dict | None = None,
                      conditions: list | None = None) -> None:
    """Write the report atomically. ``history``: field -> list of values; ``resume``:
    {"calls": JSON text, "iterates": K, "warm": {name: (elevation, spacing, state, nbrs)},
    "capacities": [{batch size: list capacity}, one per depth]} (several depths: "warm" is
    {"depth_<k>": {name: ...}}, and ``final_state`` {"depth_<k>": (depth, state)})."""
    with replacing(path) as partial, h5py.File(partial, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs.update(attrs)
        if confirmation:
            f.create_group("confirmation").attrs.update(confirmation)
        for k, condition in enumerate(conditions or ()):
            f.require_group("conditions").create_group(str(k)).attrs.update(condition)
        group = f.create_group("history")
        for name, values in history.items():
            group[name] = np.asarray(values, dtype="S" if values and isinstance(values[0], str)
                                     else None)
        if isinstance(final_state, dict):   # several depths
            for name, (depth, state) in final_state.items():
                g = f.require_group("final").create_group(name)
                g.attrs["depth"] = depth
                save_pytree(g.create_group("state"), state)
        elif final_state is not None:
            save_pytree(f.create_group("final").create_group("state"), final_state)
        if resume is not None:
            g = f.create_group("resume")
            g.attrs["calls"] = resume["calls"]
            g.attrs["iterates"] = resume["iterates"]
            if "devices" in resume:   # the host devices the batches were split over
                g.attrs["devices"] = int(resume["devices"])
            if "capacities" in resume:
                g.attrs["list_capacities"] = json.dumps(
                    [{str(int(size)): int(c) for size, c in sorted(per_depth.items())}
                     for per_depth in resume["capacities"]])
            depths = resume.get("depths")
            if depths is None:
                _write_warm(g, resume["warm"])
            for k, depth in enumerate(depths or ()):
                d = g.create_group(f"depth_{k}")
                d.attrs["depth"] = depth
                _write_warm(d, resume["warm"][f"depth_{k}"])


def _write_warm(g, warm: dict) -> None:
    """One cell's warm starts under ``g``: name -> (elevation, spacing, state, nbrs)."""
    for name, (elevation, spacing, state, nbrs) in warm.items():
        w = g.create_group(name)
        w.attrs["elevation"], w.attrs["spacing"] = elevation, spacing
        save_pytree(w.create_group("state"), state)
        if nbrs is not None:   # an ensemble's stacked states carry no list
            save_neighbors(w.create_group("neighbors"), nbrs)


def _check_in_progress(path: str, f) -> None:
    status = str(f.attrs.get("status", ""))
    if not status.startswith(IN_PROGRESS) or "resume" not in f:
        raise BadFile(path, f"is a finished calibration ({status}); nothing to resume")


def read_progress_header(path: str) -> dict:
    """An unfinished report's config (TOML text) and overrides (the list of --set
    strings), its arrays not read: a report of another config is refused by them before
    its warm starts are shaped. ``checks.BadFile`` as ``read_progress``."""
    with reading(path, REPORT_FILE, FORMAT, ("history",)) as f:
        _check_in_progress(path, f)
        return dict(config=str(f.attrs.get("config", "")),
                    overrides=json.loads(f.attrs.get("overrides", "[]")))


def read_progress(path: str, state_template, allocate, depths=None) -> dict:
    """What an unfinished report holds: config, overrides, history (field -> list), calls
    (the recorded measurements, a list), iterates, warm: name -> (elevation, spacing, state,
    nbrs) with the states shaped like ``state_template`` and the lists rebuilt by
    ``allocate(state)``, and capacities: per depth the batch runner's list capacity per
    batch size ({members: slots}; None for a file written before it held them: the
    caller says so with ``checks.capacities_note``), devices: the host devices its batches
    were split over (None: not recorded; ``checks.devices_note``).
    ``depths`` (m, a calibration over several depths): ``state_template`` and ``allocate``
    are then one per depth, and warm is {"depth_<k>": {name: ...}}, each depth's read with
    its own (a file of other depths, or of one depth, is refused).
    ``checks.BadFile`` for a finished report or one that is not a report."""
    with reading(path, REPORT_FILE, FORMAT, ("history",)) as f:
        _check_in_progress(path, f)
        g = f["resume"]
        absent = set()
        stored = sorted(float(g[name].attrs["depth"]) for name in g if "depth" in g[name].attrs)
        if depths is None and stored:
            raise BadFile(path, f"holds a calibration over the depths {stored} m; resume with "
                          "the same calibration.depths")
        if depths is None:
            warm = _read_warm(g, state_template, allocate, absent)
        else:
            mine = [float(g[f"depth_{k}"].attrs["depth"]) if f"depth_{k}" in g else None
                    for k in range(len(depths))]
            if mine != [float(h) for h in depths] or len(stored) != len(depths):
                held = f"the depths {stored} m" if stored else "one depth (no depth list)"
                raise BadFile(path, f"holds the warm starts of {held}, not of calibration."
                              f"depths = {list(depths)}; resume with the same calibration.depths")
            warm = {f"depth_{k}": _read_warm(g[f"depth_{k}"], template, make, absent)
                    for k, (template, make) in enumerate(zip(state_template, allocate))}
        history = {}
        for name in f["history"]:
            values = f["history"][name][()].tolist()
            history[name] = [v.decode() if isinstance(v, bytes) else v for v in values]
        if absent:
            warnings.warn(f"{path} predates State.{' and State.'.join(sorted(absent))}: "
                          "its warm starts resume with them at zero (the calibrator measures "
                          "each window's own wall impulses)", FileNote, stacklevel=2)
        capacities = _capacities(path, g, len(depths) if depths is not None else 1)
        calls = json.loads(g.attrs["calls"])
        if not isinstance(calls, list) or not all(
                isinstance(c, list) and len(c) == 3 and isinstance(c[0], str) for c in calls):
            raise BadFile(path, "its /resume calls are not a list of [kind, arguments, answer]")
        return dict(config=str(f.attrs.get("config", "")),
                    overrides=json.loads(f.attrs.get("overrides", "[]")), history=history,
                    calls=calls, iterates=int(g.attrs["iterates"]), warm=warm,
                    capacities=capacities, devices=_devices(path, g))


def _devices(path: str, g) -> int | None:
    """/resume's devices: how many host devices the batches were split over (None: a file
    written before it held them)."""
    if "devices" not in g.attrs:
        return None
    value = g.attrs["devices"]
    if not isinstance(value, (int, np.integer)) or value < 1:
        shown = value.item() if isinstance(value, np.generic) else value
        raise BadFile(path, f"its /resume devices = {shown!r} is not a positive whole number")
    return int(value)


def _capacities(path: str, g, depths: int) -> list | None:
    """/resume's list_capacities: one {batch size: capacity} per depth (None: absent)."""
    if "list_capacities" not in g.attrs:
        return None
    try:
        stored = json.loads(g.attrs["list_capacities"])
        capacities = [{int(size): int(c) for size, c in per_depth.items()}
                      for per_depth in stored]
    except (TypeError, ValueError, AttributeError):
        capacities = None
    if capacities is None or len(capacities) != depths or any(
            size < 1 or c < 1 for per_depth in capacities for size, c in per_depth.items()):
        raise BadFile(path, "its /resume list_capacities are not one {batch size: capacity} "
                      f"of positive integers per depth ({depths})")
    return capacities


def _read_warm(g, state_template, allocate, absent: set) -> dict:
    """One cell's warm starts under ``g`` (``_write_warm``): name -> (elevation, spacing,
    state, nbrs); the shear accumulators a file lacks go into ``absent``."""
    warm = {}
    for name in g:
        # a file written before State had the shear accumulators: they resume at zero,
        # exact for what the calibrator measures (each window's own differences)
        absent.update(n for n in SHEAR_ACCUMULATORS if n not in g[name]["state"])
        state = load_pytree(g[name]["state"], state_template, absent_ok=SHEAR_ACCUMULATORS)
        nbrs = (load_neighbors(g[name]["neighbors"], allocate(state))
                if "neighbors" in g[name] else None)
        warm[name] = (float(g[name].attrs["elevation"]), float(g[name].attrs["spacing"]),
                      state, nbrs)
    return warm
