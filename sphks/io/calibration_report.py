"""The calibration report file (``sphks calibrate``, STEM.h5).

    attrs: format = "sphks-calibration", status ("in progress: K iterates finished" while
           it runs, then the calibration's status), target_n, achieved_n, converged,
           elevation, spacing (m), wall_seconds, confirmed_n, confirmation_error,
           reachable_low/high (if unreachable), settings (JSON), config (TOML text),
           overrides (JSON list of --set strings), versions (JSON)
    /history/<field>      one dataset per ``Iterate`` field, one entry per finished iterate
    /confirmation         attrs: the independent forward run's measurements (several
                          conditions: the condition furthest from its target's)
    /conditions/<k>       several conditions (calibration.slopes): attrs: condition k's
                          confirmation, with its slope and target_n
    /final/state          the last iterate's steady state (``pytree.save_pytree``)
    /resume               while in progress: what ``sphks calibrate --resume`` continues
                          from: attrs calls (JSON: every measurement the optimiser asked
                          for, in order, with its answer), iterates; /resume/<warm start>
                          (current, calm): attrs elevation, spacing; /state, /neighbors
                          (an ensemble: the B replicas' stacked states, no list)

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
    {"calls": JSON text, "iterates": K, "warm": {name: (elevation, spacing, state, nbrs)}}."""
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
        if final_state is not None:
            save_pytree(f.create_group("final").create_group("state"), final_state)
        if resume is not None:
            g = f.create_group("resume")
            g.attrs["calls"] = resume["calls"]
            g.attrs["iterates"] = resume["iterates"]
            for name, (elevation, spacing, state, nbrs) in resume["warm"].items():
                w = g.create_group(name)
                w.attrs["elevation"], w.attrs["spacing"] = elevation, spacing
                save_pytree(w.create_group("state"), state)
                if nbrs is not None:   # an ensemble's stacked states carry no list
                    save_neighbors(w.create_group("neighbors"), nbrs)


def read_progress(path: str, state_template, allocate) -> dict:
    """What an unfinished report holds: config, overrides, history (field -> list), calls
    (the recorded measurements, a list), iterates, and warm: name -> (elevation, spacing, state, nbrs) with the
    states shaped like ``state_template`` and the lists rebuilt by ``allocate(state)``.
    ``checks.BadFile`` for a finished report or one that is not a report."""
    with reading(path, REPORT_FILE, FORMAT, ("history",)) as f:
        status = str(f.attrs.get("status", ""))
        if not status.startswith(IN_PROGRESS) or "resume" not in f:
            raise BadFile(path, f"is a finished calibration ({status}); nothing to resume")
        g = f["resume"]
        warm, absent = {}, set()
        for name in g:
            # a file written before State had the shear accumulators: they resume at zero,
            # exact for what the calibrator measures (each window's own differences)
            absent.update(n for n in SHEAR_ACCUMULATORS if n not in g[name]["state"])
            state = load_pytree(g[name]["state"], state_template, absent_ok=SHEAR_ACCUMULATORS)
            nbrs = (load_neighbors(g[name]["neighbors"], allocate(state))
                    if "neighbors" in g[name] else None)
            warm[name] = (float(g[name].attrs["elevation"]), float(g[name].attrs["spacing"]),
                          state, nbrs)
        history = {}
        for name in f["history"]:
            values = f["history"][name][()].tolist()
            history[name] = [v.decode() if isinstance(v, bytes) else v for v in values]
        if absent:
            warnings.warn(f"{path} predates State.{' and State.'.join(sorted(absent))}: "
                          "its warm starts resume with them at zero (the calibrator measures "
                          "each window's own wall impulses)", FileNote, stacklevel=2)
        calls = json.loads(g.attrs["calls"])
        if not isinstance(calls, list) or not all(
                isinstance(c, list) and len(c) == 3 and isinstance(c[0], str) for c in calls):
            raise BadFile(path, "its /resume calls are not a list of [kind, arguments, answer]")
        return dict(config=str(f.attrs.get("config", "")),
                    overrides=json.loads(f.attrs.get("overrides", "[]")), history=history,
                    calls=calls, iterates=int(g.attrs["iterates"]), warm=warm)
