"""The run file (``sphks run``): snapshots, metadata and the final state, in HDF5.

Schema (all SI units; N fluid particles, Nb boundary particles, d axes, T snapshots):

    /                       attrs: format = "sphks-run", format_version, sphks_version,
                            jax_version, jax_md_version, dtype, device, created (UTC ISO),
                            config (the TOML text), overrides (strings: the
                            --set SECTION.KEY=VALUE applied to it, in order), n_fluid,
                            n_boundary, dimension, box (d,), periodic (d,), cutoff, dt,
                            model (JSON of the Model), info (JSON of the builder's numbers,
                            e.g. origin_offset), status ("complete", or "unstable: ..." in
                            STEM.unstable.h5)
    /boundary/position      (Nb, d) m     boundary particles (box frame)
    /boundary/normal        (Nb, d)       their inward normals
    /boundary/mass          (Nb,)   kg
    /boundary/type          (Nb,)   int8, 1 (particle type for viewers)
    /fluid_type             (N,)    int8, 0
    /snapshots/time         (T,)    s
    /snapshots/step         (T,)
    /snapshots/position     (T, N, d) m   fluid positions in the box frame
    /snapshots/velocity     (T, N, d) m/s
    /snapshots/density      (T, N) kg/m^3
    /snapshots/pressure     (T, N) Pa
    /snapshots/wall_force   (T, d) N      force of the walls on the fluid, sum m a_wall
                                          (instantaneous; N/m in 2D)
    /snapshots/wall_impulse (T, d) N s    that force integrated since t = 0 (time averages)
    /snapshots/shear_impulse (T, d) N s   the part of it a wall-shear law exerted (the
                                          log-law wall's; zero without one; files before
                                          it lack it)
    /state/...              the final State, one dataset per field (restart)
    /params/...             the Params used, one dataset per leaf (restart)
    /analysis               attrs: the channel table of ``sphks analyze``; profile datasets

Physical coordinates are box-frame positions minus ``info["origin_offset"]``.
The file is written through ``atomic.replacing``: an interrupted or failed run leaves no
file that looks finished.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import shutil

import h5py
import jax
import numpy as np

from ..physics.eos import tait_pressure
from .atomic import replacing
from .checkpoint import write_checkpoint
from .checks import reading
from .provenance import origin, package_version
from .pytree import save_pytree

FORMAT = "sphks-run"
FORMAT_VERSION = 1
RUN_FILE = "an sphks run file (from sphks run)"
SNAPSHOTS = ("snapshots/time", "snapshots/position", "snapshots/velocity", "boundary/position")


class RunWriter:
    """Writes one run file atomically: ``with RunWriter(path, case, config_text) as w: ...``."""

    def __init__(self, path: str, case, config_text: str = "", extra_attrs: dict | None = None,
                 overrides: tuple[str, ...] = ()):
        self.path = path
        self.case = case
        self.config_text = config_text
        self.extra_attrs = extra_attrs or {}
        self.overrides = list(overrides)
        self.file: h5py.File | None = None
        self.kept: str | None = None

    def __enter__(self):
        self._stack = contextlib.ExitStack()
        self.partial = self._stack.enter_context(replacing(self.path))
        try:
            self.file = h5py.File(self.partial, "w")
            self._write_header()
        except BaseException as err:
            if self.file is not None:
                self.file.close()
            self._stack.__exit__(type(err), err, err.__traceback__)
            raise
        return self

    def keep_as(self, path: str, status: str) -> None:
        """On failure, keep what was written under ``path`` instead of discarding it."""
        self.file.attrs["status"] = status
        self.kept = path

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.file.attrs["status"] = "complete"
        self.file.close()
        if exc_type is not None and self.kept:
            os.replace(self.partial, self.kept)
        return self._stack.__exit__(exc_type, exc, tb)

    def _write_header(self) -> None:
        case, f = self.case, self.file
        attrs = f.attrs
        attrs["format"] = FORMAT
        attrs["format_version"] = FORMAT_VERSION
        attrs["sphks_version"] = package_version("sphks")
        attrs["jax_version"] = jax.__version__
        attrs["jax_md_version"] = package_version("jax-md")
        attrs["dtype"] = str(case.dtype)
        attrs["device"] = str(jax.devices()[0])
        attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
        attrs["provenance"] = json.dumps(origin())   # the code's commit and the command
        attrs["config"] = self.config_text
        attrs.create("overrides", np.array(self.overrides, dtype=object),
                     dtype=h5py.string_dtype())
        attrs["n_fluid"] = case.n_fluid
        attrs["n_boundary"] = case.n_boundary
        attrs["dimension"] = case.model.dimension
        attrs["box"] = np.asarray(case.domain.box)
        attrs["periodic"] = np.asarray(case.domain.periodic)
        attrs["cutoff"] = case.cutoff
        attrs["dt"] = float(case.params.dt)
        attrs["model"] = json.dumps(case.model.__dict__)
        attrs["info"] = json.dumps(dict(case.info), default=float)
        for key, value in self.extra_attrs.items():
            attrs[key] = value
        b = f.create_group("boundary")
        b["type"] = np.ones(case.n_boundary, dtype=np.int8)
        f["fluid_type"] = np.zeros(case.n_fluid, dtype=np.int8)
        b["position"] = np.asarray(case.params.boundary.position)
        b["normal"] = np.asarray(case.params.boundary.normal)
        b["mass"] = np.asarray(case.params.boundary.mass)
        n, d = case.n_fluid, case.model.dimension
        s = f.create_group("snapshots")
        dtype = np.dtype(str(case.dtype))
        for name, shape in (("position", (n, d)), ("velocity", (n, d)), ("density", (n,)),
                            ("pressure", (n,)), ("wall_force", (d,)), ("wall_impulse", (d,)),
                            ("shear_impulse", (d,))):
            _series(s, name, shape, dtype)
        s.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8")
        s.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8")

    def snapshot(self, state, params) -> None:
        """Append the fluid's state as one snapshot."""
        s = self.file["snapshots"]
        pressure = tait_pressure(state.density, params.rest_density, params.sound_speed)
        wall_force = (state.mass[:, None] * state.wall_acceleration).sum(axis=0)
        values = dict(position=state.position, velocity=state.velocity, density=state.density,
                      pressure=pressure, wall_force=wall_force, wall_impulse=state.wall_impulse,
                      shear_impulse=state.shear_impulse, time=state.time, step=state.step)
        for name, value in values.items():
            ds = s[name]
            ds.resize(ds.shape[0] + 1, axis=0)
            ds[-1] = np.asarray(value)

    def checkpoint(self, path: str, state, params, nbrs, chunk: int) -> None:
        """Write a restart point atomically: header, snapshots so far, state, params, list."""
        self.file.flush()
        write_checkpoint(path, self.file, state, params, nbrs, chunk)

    def restore_snapshots(self, source: h5py.File) -> None:
        """Replace this file's snapshots by ``source``'s (resuming from a checkpoint); a
        checkpoint written before /snapshots/shear_impulse gets it as zeros (it is resumed
        only for a wall without a shear law, ``checks.absent_accumulators``, whose shear
        impulse is zero)."""
        del self.file["snapshots"]
        source.copy(source["snapshots"], self.file, name="snapshots")
        s = self.file["snapshots"]
        if "shear_impulse" not in s:
            d = self.case.model.dimension
            _series(s, "shear_impulse", (d,), s["wall_impulse"].dtype, rows=len(s["time"]))

    def final(self, state, params) -> None:
        """Store the final state and parameters (for restart and analysis)."""
        for name, tree in (("state", state), ("params", params)):
            if name in self.file:
                del self.file[name]
            save_pytree(self.file.create_group(name), tree)


def _series(group: h5py.Group, name: str, shape: tuple, dtype, rows: int = 0) -> None:
    """A snapshot series ``name`` of (T,) + ``shape`` in ``group``, growable along T, with
    ``rows`` rows of zeros (the fill value)."""
    group.create_dataset(name, shape=(rows,) + shape, maxshape=(None,) + shape, dtype=dtype,
                         chunks=(1,) + shape, fillvalue=0)


def read_snapshots(path: str) -> dict:
    """All snapshot arrays, the root attributes, the boundary positions and (when stored)
    the final fluid masses of a run file, as NumPy; ``checks.BadFile`` for a file that is
    not a readable run file."""
    with reading(path, RUN_FILE, FORMAT, SNAPSHOTS) as f:
        out = {name: f["snapshots"][name][()] for name in f["snapshots"]}
        out["attrs"] = {k: f.attrs[k] for k in f.attrs}
        out["boundary_position"] = f["boundary/position"][()]
        if "state/mass" in f:
            out["mass"] = f["state/mass"][()]
    return out


def check_run_file(path: str) -> None:
    """``checks.BadFile`` unless ``path`` is a complete, readable run file (every dataset
    read once: a truncated file fails here, before anything is written)."""
    with reading(path, RUN_FILE, FORMAT, SNAPSHOTS) as f:
        f.visititems(lambda name, item: item[()] if isinstance(item, h5py.Dataset) else None)


def write_analysis(path: str, table: dict, profile) -> None:
    """Replace the /analysis group of the run file ``path`` (atomically: a copy is edited
    and renamed over it): ``table``'s scalars as attributes, the profile as datasets."""
    with replacing(path) as partial:
        shutil.copyfile(path, partial)
        with h5py.File(partial, "a") as f:
            if "analysis" in f:
                del f["analysis"]
            group = f.create_group("analysis")
            for key, value in table.items():
                group.attrs[key] = value
            group["profile_z"] = profile.z
            group["profile_velocity"] = profile.velocity
            group["profile_spread"] = profile.spread
