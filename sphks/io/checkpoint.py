"""The restart checkpoint of a run (``STEM.ckpt.h5``): the run file so far plus the state,
the parameters, the neighbour list and the chunk reached."""

from __future__ import annotations

import warnings

import h5py
import numpy as np

from .atomic import replacing
from .checks import BadFile, FileNote, absent_accumulators, absent_note, reading
from .pytree import load_neighbors, load_pytree, save_neighbors, save_pytree

CHECKPOINT = "an sphks checkpoint (STEM.ckpt.h5, from sphks run)"


class CheckpointMismatch(ValueError):
    """A checkpoint does not belong to the config being resumed."""


def write_checkpoint(path: str, run_file: h5py.File, state, params, nbrs, chunk: int) -> None:
    """Write a restart point atomically: ``run_file``'s header and snapshots so far, the
    state, the parameters and the neighbour list."""
    with replacing(path) as partial, h5py.File(partial, "w") as out:
        for key, value in run_file.attrs.items():
            out.attrs[key] = value
        for group in ("boundary", "snapshots"):
            run_file.copy(run_file[group], out, name=group)
        save_pytree(out.create_group("state"), state)
        save_pytree(out.create_group("params"), params)
        save_neighbors(out.create_group("neighbors"), nbrs)
        out.attrs["chunk"] = chunk


RESTART_AFRESH = "start the run afresh (without --resume, with --overwrite)"


def check_checkpoint(path: str, config_text: str, overrides, wall: str | None = None) -> None:
    """Before a resume: ``checks.BadFile`` unless ``path`` is a readable checkpoint (with
    the wall model ``wall``, when given: of a version that recorded the shear accumulators,
    or of a wall without a shear law, ``checks.absent_accumulators``),
    ``CheckpointMismatch`` unless it was written with this config text and overrides."""
    with reading(path, CHECKPOINT, "sphks-run", ("state", "neighbors", "snapshots")) as f:
        if "chunk" not in f.attrs:
            raise BadFile(path, f"has no chunk attribute (expected {CHECKPOINT})")
        if wall is not None:
            absent_accumulators(path, f["state"], wall, RESTART_AFRESH)
        stored = {key: np.asarray(f.attrs[key]) for key in ("config", "overrides")
                  if key in f.attrs}
    given = {"config": np.asarray(config_text), "overrides": np.asarray(list(overrides),
                                                                        dtype=object)}
    for key, value in stored.items():
        if not np.array_equal(value, given[key]):
            raise CheckpointMismatch(f"{path} was written with a different {key}; resume "
                                     "with the same config and --set overrides")


def load_checkpoint(path: str, case, sim, writer) -> dict:
    """Restore a checkpoint (``check_checkpoint`` first) into ``writer`` and return run()'s
    restart arguments; a file that is not a readable checkpoint of this case raises
    ``checks.BadFile``. A checkpoint written before ``State`` had the shear accumulators
    resumes with them at zero (a ``checks.FileNote`` says so) when the case's wall has no
    shear law, and is refused (``BadFile``) when it has one (``checks.absent_accumulators``)."""
    with reading(path, CHECKPOINT, "sphks-run", ("state", "neighbors", "snapshots")) as f:
        absent = absent_accumulators(path, f["state"], case.model.wall, RESTART_AFRESH)
        state = load_pytree(f["state"], case.state, absent_ok=absent)
        nbrs = load_neighbors(f["neighbors"], sim.allocate(state, case.params))
        chunk = int(f.attrs["chunk"])
        if writer is not None:
            writer.restore_snapshots(f)
    if absent:
        warnings.warn(absent_note(path, absent, case.model.wall), FileNote, stacklevel=2)
    return dict(state=state, nbrs=nbrs, first_chunk=chunk)
