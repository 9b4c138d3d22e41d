"""The sweep file (``sphks sweep``): every member's series, snapshots, analysis and final
state, member axis first after time.

STEM.h5: attrs format = "sphks-sweep", config (the TOML text), overrides (its --set
strings, JSON), info (the cell case's info, JSON), members (JSON); /members/<key> (B,);
/series/time (T,), /series/bulk_velocity (T, B), /series/wall_impulse (T, B, d);
/snapshots/time (T_s,), /snapshots/position and /velocity (T_s, B, N, d); /mass (B, N);
/analysis/<column> (B,); /final/<State field> (B, ...): every member's full final state.
STEM.csv: the analysis table.
"""

from __future__ import annotations

import json
import warnings

import h5py
import numpy as np

from .atomic import replacing
from .checks import FileNote, absent_accumulators, absent_note, open_hdf5, reading
from .provenance import origin
from .pytree import load_pytree, save_pytree
from .table import write_csv

FORMAT = "sphks-sweep"
SWEEP_FILE = "an sphks sweep file (from sphks sweep)"
MEMBER_FIELDS = ("slope", "elevation", "spacing", "wall_strength", "wall_range", "wall_roughness")
"""The members' fields a resumed sweep matches on (files written before k_s hold 0 for it)."""
SERIES = ("series/time", "series/bulk_velocity", "series/wall_impulse", "snapshots/time",
          "snapshots/position", "snapshots/velocity", "mass")


def write_sweep_file(stem: str, info: dict, result, rows: list[dict], config_text: str = "",
                     overrides=()) -> list[str]:
    """STEM.h5 and STEM.csv, each atomically; returns their paths. ``result``: a
    ``sweep.SweepResult``; ``rows``: one analysis row per member."""
    h5_path, csv_path = stem + ".h5", stem + ".csv"
    columns = list(rows[0])
    with replacing(h5_path) as partial, h5py.File(partial, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["provenance"] = json.dumps(origin())   # the code's commit and the command
        f.attrs["config"] = config_text
        f.attrs["overrides"] = json.dumps(list(overrides))
        f.attrs["info"] = json.dumps(info, default=list)
        f.attrs["members"] = json.dumps([m._asdict() for m in result.members])
        for key in result.members[0]._fields:
            f[f"members/{key}"] = np.asarray([getattr(m, key) for m in result.members])
        f["series/time"] = result.time
        f["series/bulk_velocity"] = result.bulk_velocity
        f["series/wall_impulse"] = result.wall_impulse
        f["snapshots/time"] = result.snapshot_time
        f["snapshots/position"] = result.positions
        f["snapshots/velocity"] = result.velocities
        f["mass"] = result.masses
        save_pytree(f.create_group("final"), result.final)
        for key in columns:
            values = [r[key] for r in rows]
            text = any(isinstance(v, str) for v in values)
            absent = "" if text else np.nan   # an absent number (None)
            f[f"analysis/{key}"] = np.asarray([absent if v is None else v for v in values],
                                              dtype="S" if text else None)
    write_csv(csv_path, columns, rows)
    return [h5_path, csv_path]


def read_sweep_file(path: str) -> dict:
    """A sweep file's config text, overrides (list), members (dicts) and series arrays."""
    with reading(path, SWEEP_FILE, FORMAT, SERIES) as f:
        out = {name: f[name][()] for name in SERIES}
        out["config"] = str(f.attrs["config"])
        out["overrides"] = json.loads(f.attrs.get("overrides", "[]"))
        out["members"] = json.loads(f.attrs["members"])
    return out


def read_analysis(path: str) -> dict:
    """A sweep file's /analysis table: column name -> (B,) array."""
    with reading(path, SWEEP_FILE, FORMAT, ("analysis",)) as f:
        return {k: f["analysis"][k][()] for k in f["analysis"]}


def read_resume_data(path: str, template_of, n_fluid: int, wall: str | None = None) -> dict:
    """What continuing a sweep of ``n_fluid`` fluid particles per member needs: members
    (B, 6) (``MEMBER_FIELDS``), the file's fluid count per member ("n_fluid"; when it
    differs from ``n_fluid`` nothing else is read) and either ``final`` (the stacked final states, shaped like
    ``template_of(B)``) or, for files written before /final existed, the last snapshot's
    positions, velocities and time, the wall impulse then, and the masses. With the wall
    model ``wall``, a /final written before ``State`` had the shear accumulators is read
    with them at zero (a ``checks.FileNote`` says so) for a wall without a shear law, and
    refused (``checks.BadFile``) for a wall with one (``checks.absent_accumulators``)."""
    with reading(path, SWEEP_FILE, FORMAT, ("mass", "snapshots/position")) as f:
        count = len(f["members/slope"])
        stored = np.stack([f[f"members/{k}"][()] if f"members/{k}" in f else np.zeros(count)
                           for k in MEMBER_FIELDS], axis=1)
        out = {"members": stored, "n_fluid": f["mass"].shape[1]}
        if out["n_fluid"] != n_fluid:
            return out
        if "final" in f:
            absent = () if wall is None else absent_accumulators(
                path, f["final"], wall, "run the sweep afresh (without --resume)")
            out["final"] = load_pytree(f["final"], template_of(len(stored)), absent_ok=absent)
            if absent:
                warnings.warn(absent_note(path, absent, wall), FileNote, stacklevel=2)
            return out
        time = float(f["snapshots/time"][-1])
        series_time = f["series/time"][()]
        out.update(position=f["snapshots/position"][-1], velocity=f["snapshots/velocity"][-1],
                   time=time, mass=f["mass"][()],
                   impulse=f["series/wall_impulse"][int(np.argmin(abs(series_time - time)))])
    return out


def is_sweep_file(path: str) -> bool:
    """Whether ``path`` is a readable HDF5 file marked as a sweep file."""
    with open_hdf5(path, "an sphks run or sweep file") as f:
        return f.attrs.get("format") == FORMAT
