"""The atlas file (``sphks atlas``): every finished member's record and, once every batch
has run, every grid point's row.

STEM.h5: attrs format = "sphks-atlas", provenance (JSON), config (the TOML text), overrides
(JSON), settings (the [atlas] settings, JSON), grid (its points, JSON), batches (the member
indices of each batch, JSON), done (batches finished), capacities (each depth's neighbour
list capacities after the last finished batch, JSON: a resumed atlas takes them, so its
lists have the shapes, and its members the digits, of an uninterrupted run), complete,
wall_seconds (the wall time of the batches so far, every run of a resumed atlas added);
/members/<column> (M,) in member order; /points/<column> (P,) or (P, starts) when complete.
The file is rewritten whole, atomically, after every batch (it holds scalars only).
"""

from __future__ import annotations

import json
import os

import h5py
import numpy as np

from .atomic import replacing
from .checks import BadFile, reading
from .provenance import origin, set_options

FORMAT = "sphks-atlas"
ATLAS_FILE = "an sphks atlas file (from sphks atlas)"


def _column(values):
    """An HDF5-ready array of one column: text as bytes, tuples as rows."""
    if any(isinstance(v, str) for v in values):
        return np.asarray([str(v).encode() for v in values], dtype="S")
    return np.asarray(values, dtype=float)


def write_atlas_file(path: str, *, config_text: str, overrides, settings: dict, grid: list,
                     batches: list, done: int, capacities: dict, members: dict,
                     points: list[dict] | None, wall_seconds: float = 0.0) -> str:
    """Write the atlas file ``path`` atomically (see the module's docstring); ``members``:
    column -> values of the finished members; ``points``: the points' rows, or None while
    batches remain."""
    with replacing(path) as partial, h5py.File(partial, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["provenance"] = json.dumps(origin())
        f.attrs["config"] = config_text
        f.attrs["overrides"] = json.dumps(list(overrides))
        f.attrs["settings"] = json.dumps(settings)
        f.attrs["grid"] = json.dumps(grid)
        f.attrs["batches"] = json.dumps(batches)
        f.attrs["done"] = int(done)
        f.attrs["capacities"] = json.dumps({str(k): v for k, v in capacities.items()})
        f.attrs["complete"] = points is not None
        f.attrs["wall_seconds"] = float(wall_seconds)
        for key, values in members.items():
            f[f"members/{key}"] = _column(list(values))
        for key in (points[0] if points else ()):
            f[f"points/{key}"] = _column([r[key] for r in points])
    return path


def _text(array) -> list:
    return [v.decode() if isinstance(v, bytes) else v for v in array.tolist()]


def read_atlas_file(path: str) -> dict:
    """An atlas file's attributes (config, overrides, settings, grid, batches, done,
    capacities, complete) and its tables: "members" and "points" (column -> array or, for
    text, list of str; points is {} until complete)."""
    with reading(path, ATLAS_FILE, FORMAT) as f:
        out = {key: json.loads(f.attrs[key]) for key in
               ("overrides", "settings", "grid", "batches", "capacities", "provenance")}
        out.update(config=str(f.attrs["config"]), done=int(f.attrs["done"]),
                   complete=bool(f.attrs["complete"]),
                   wall_seconds=float(f.attrs.get("wall_seconds", 0.0)))
        for group in ("members", "points"):
            table = {}
            if group in f:
                for key in f[group]:
                    data = f[group][key][()]
                    table[key] = _text(data) if data.dtype.kind == "S" else data
            out[group] = table
    out["capacities"] = {k: {int(c): int(v) for c, v in caps.items()}
                         for k, caps in out["capacities"].items()}
    return out


def read_finished_atlas(path: str) -> dict:
    """``read_atlas_file`` of a finished atlas; ``BadFile`` for one with batches still to
    run, with the command that continues it (its config's path is not stored: CONFIG)."""
    data = read_atlas_file(path)
    if not data["complete"]:
        raise BadFile(path, f"an unfinished atlas ({data['done']} of {len(data['batches'])} "
                      f"batches); continue it first: sphks atlas CONFIG "
                      f"{set_options(data['overrides'])}--resume {path}")
    return data


def is_hdf5_file(path: str) -> bool:
    """Whether ``path`` is a file that starts as HDF5 does: an atlas file, another program's
    or sphks's other files, or a damaged one (``read_atlas_file`` says which)."""
    try:
        return os.path.isfile(path) and h5py.is_hdf5(path)
    except (OSError, ValueError):
        return False
