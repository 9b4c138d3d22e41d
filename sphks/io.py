"""HDF5 output: run files, snapshots and pytree round trips.

Schema of a run file (all SI units; N fluid particles, Nb boundary particles, d axes,
T snapshots):

    /                       attrs: format = "sphks-run", format_version, sphks_version,
                            jax_version, jax_md_version, dtype, device, created (UTC ISO),
                            config (the TOML text), overrides (strings: the
                            --set SECTION.KEY=VALUE applied to it, in order), n_fluid, n_boundary, dimension,
                            box (d,), periodic (d,), cutoff, dt, model (JSON of the Model),
                            info (JSON of the builder's numbers, e.g. origin_offset),
                            status ("complete", or "unstable: ..." in STEM.unstable.h5)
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
    /state/...              the final State, one dataset per field (restart)
    /params/...             the Params used, one dataset per leaf (restart)

Physical coordinates are box-frame positions minus ``info["origin_offset"]``.
Files are written to ``PATH.partial`` and renamed to ``PATH`` only when complete, so an
interrupted or failed run leaves no file that looks finished.
"""

from __future__ import annotations

import datetime
import json
import os
from importlib import metadata

import h5py
import jax
import numpy as np

from .physics.eos import tait_pressure

FORMAT_VERSION = 1


def versions() -> dict:
    """Package versions and the device of this process (for reports)."""
    import jax

    return {"sphks": _version("sphks"), "jax": jax.__version__, "jax_md": _version("jax-md"),
            "optax": _version("optax"), "device": str(jax.devices()[0])}


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "unknown"


def _leaves_with_names(tree):
    flat, treedef = jax.tree_util.tree_flatten_with_path(tree)
    names = ["/".join(_key_name(k) for k in path) for path, _ in flat]
    return names, [leaf for _, leaf in flat], treedef


def _key_name(key) -> str:
    for attr in ("name", "key", "idx"):
        if hasattr(key, attr):
            return str(getattr(key, attr))
    return str(key)


def save_pytree(group: h5py.Group, tree) -> None:
    """Write every leaf of ``tree`` as a dataset named by its path."""
    names, leaves, _ = _leaves_with_names(tree)
    for name, leaf in zip(names, leaves):
        group.create_dataset(name, data=np.asarray(leaf))


def load_pytree(group: h5py.Group, template):
    """A pytree shaped like ``template`` with the leaves stored in ``group``."""
    names, leaves, treedef = _leaves_with_names(template)
    loaded = []
    for name, leaf in zip(names, leaves):
        if name not in group:
            raise KeyError(f"{group.name}/{name} missing from {group.file.filename}")
        data = group[name][()]
        loaded.append(jax.numpy.asarray(data, dtype=np.asarray(leaf).dtype))
    return jax.tree_util.tree_unflatten(treedef, loaded)


class RunWriter:
    """Writes one run file atomically: ``with RunWriter(path, case, config_text) as w: ...``."""

    def __init__(self, path: str, case, config_text: str = "", extra_attrs: dict | None = None,
                 overrides: tuple[str, ...] = ()):
        self.path = path
        self.partial = path + ".partial"
        self.case = case
        self.config_text = config_text
        self.extra_attrs = extra_attrs or {}
        self.overrides = list(overrides)
        self.file: h5py.File | None = None

    def __enter__(self):
        directory = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(directory, exist_ok=True)
        self.file = h5py.File(self.partial, "w")
        try:
            self._write_header()
        except BaseException:
            self._discard()
            raise
        return self

    def keep_as(self, path: str, status: str) -> None:
        """On failure, keep what was written under ``path`` instead of discarding it."""
        self.file.attrs["status"] = status
        self.kept = path

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None and getattr(self, "kept", None):
            self.file.close()
            os.replace(self.partial, self.kept)
            return False
        if exc_type is not None:
            self._discard()
            return False
        self.file.attrs["status"] = "complete"
        self.file.close()
        try:
            os.replace(self.partial, self.path)
        except OSError:
            os.remove(self.partial)
            raise
        return False

    def _discard(self) -> None:
        self.file.close()
        if os.path.exists(self.partial):
            os.remove(self.partial)

    def _write_header(self) -> None:
        case, f = self.case, self.file
        attrs = f.attrs
        attrs["format"] = "sphks-run"
        attrs["format_version"] = FORMAT_VERSION
        attrs["sphks_version"] = _version("sphks")
        attrs["jax_version"] = jax.__version__
        attrs["jax_md_version"] = _version("jax-md")
        attrs["dtype"] = str(case.dtype)
        attrs["device"] = str(jax.devices()[0])
        attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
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
                            ("pressure", (n,)), ("wall_force", (d,)), ("wall_impulse", (d,))):
            s.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                             chunks=(1,) + shape)
        s.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8")
        s.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8")

    def snapshot(self, state, params) -> None:
        """Append the fluid's state as one snapshot."""
        s = self.file["snapshots"]
        pressure = tait_pressure(state.density, params.rest_density, params.sound_speed)
        wall_force = (state.mass[:, None] * state.wall_acceleration).sum(axis=0)
        values = dict(position=state.position, velocity=state.velocity, density=state.density,
                      pressure=pressure, wall_force=wall_force, wall_impulse=state.wall_impulse,
                      time=state.time, step=state.step)
        for name, value in values.items():
            ds = s[name]
            ds.resize(ds.shape[0] + 1, axis=0)
            ds[-1] = np.asarray(value)

    def checkpoint(self, path: str, state, params, nbrs, chunk: int) -> None:
        """Write a restart point atomically: header, snapshots so far, state, params, list."""
        self.file.flush()
        partial = path + ".partial"
        with h5py.File(partial, "w") as out:
            for key, value in self.file.attrs.items():
                out.attrs[key] = value
            for group in ("boundary", "snapshots"):
                self.file.copy(self.file[group], out, name=group)
            save_pytree(out.create_group("state"), state)
            save_pytree(out.create_group("params"), params)
            g = out.create_group("neighbors")
            g["idx"] = np.asarray(nbrs.idx)
            g["reference_position"] = np.asarray(nbrs.reference_position)
            g.attrs["max_occupancy"] = nbrs.max_occupancy
            g.attrs["cell_list_capacity"] = -1 if nbrs.cell_list_capacity is None else int(
                nbrs.cell_list_capacity)
            out.attrs["chunk"] = chunk
        os.replace(partial, path)

    def restore_snapshots(self, source: h5py.File) -> None:
        """Replace this file's snapshots by ``source``'s (resuming from a checkpoint)."""
        del self.file["snapshots"]
        source.copy(source["snapshots"], self.file, name="snapshots")

    def final(self, state, params) -> None:
        """Store the final state and parameters (for restart and analysis)."""
        for name, tree in (("state", state), ("params", params)):
            if name in self.file:
                del self.file[name]
            save_pytree(self.file.create_group(name), tree)


def read_snapshots(path: str) -> dict:
    """All snapshot arrays and the root attributes of a run file, as NumPy."""
    with h5py.File(path, "r") as f:
        out = {name: f["snapshots"][name][()] for name in f["snapshots"]}
        out["attrs"] = {k: f.attrs[k] for k in f.attrs}
        out["boundary_position"] = f["boundary/position"][()]
    return out


def write_xdmf(path: str, xdmf_path: str | None = None) -> str:
    """An XDMF 3 file beside the run file that ParaView opens directly (no extra dependency).

    A temporal collection of the fluid snapshots (position, velocity components and speed,
    density, pressure, type) referencing the HDF5 datasets by hyperslab, and a static grid
    of the boundary particles. Returns the XDMF path.
    """
    xdmf_path = xdmf_path or path.rsplit(".", 1)[0] + ".xdmf"
    name = os.path.basename(path)
    with h5py.File(path, "r") as f:
        t, n, d = f["snapshots/position"].shape
        times = f["snapshots/time"][()]
        nb = f["boundary/position"].shape[0]
        precision = f["snapshots/position"].dtype.itemsize
    geometry = "XYZ" if d == 3 else "XY"
    axes = "xyz" if d == 3 else "xz"

    def slab(dataset, k, shape):
        rank = len(shape)
        start = " ".join([str(k)] + ["0"] * rank)
        stride = " ".join(["1"] * (rank + 1))
        count = " ".join(["1"] + [str(s) for s in shape])
        dims = " ".join(str(s) for s in shape)
        return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" Type="HyperSlab">'
                f'<DataItem Dimensions="3 {rank + 1}" Format="XML">{start} {stride} {count}</DataItem>'
                f'<DataItem Dimensions="{t} {dims}" NumberType="Float" Precision="{precision}" '
                f'Format="HDF">{name}:/snapshots/{dataset}</DataItem></DataItem>')

    def component(k, c):
        return (f'<DataItem ItemType="HyperSlab" Dimensions="{n}" Type="HyperSlab">'
                f'<DataItem Dimensions="3 3" Format="XML">{k} 0 {c} 1 1 1 1 {n} 1</DataItem>'
                f'<DataItem Dimensions="{t} {n} {d}" NumberType="Float" Precision="{precision}" '
                f'Format="HDF">{name}:/snapshots/velocity</DataItem></DataItem>')

    grids = []
    for k in range(t):
        attributes = [
            f'<Attribute Name="velocity_{axes[c]}" AttributeType="Scalar" Center="Node">'
            f'{component(k, c)}</Attribute>' for c in range(d)]
        if d == 3:
            attributes.append('<Attribute Name="velocity" AttributeType="Vector" Center="Node">'
                              f'{slab("velocity", k, (n, d))}</Attribute>')
        for field in ("density", "pressure"):
            attributes.append(f'<Attribute Name="{field}" AttributeType="Scalar" Center="Node">'
                              f'{slab(field, k, (n,))}</Attribute>')
        attributes.append('<Attribute Name="type" AttributeType="Scalar" Center="Node">'
                          f'<DataItem Dimensions="{n}" NumberType="Int" Precision="1" '
                          f'Format="HDF">{name}:/fluid_type</DataItem></Attribute>')
        grids.append(
            f'<Grid Name="fluid_{k}" GridType="Uniform"><Time Value="{times[k]:.9g}"/>'
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
            f'<Geometry GeometryType="{geometry}">{slab("position", k, (n, d))}</Geometry>'
            + "".join(attributes) + "</Grid>")
    boundary = (
        f'<Grid Name="boundary" GridType="Uniform">'
        f'<Topology TopologyType="Polyvertex" NumberOfElements="{nb}"/>'
        f'<Geometry GeometryType="{geometry}"><DataItem Dimensions="{nb} {d}" NumberType="Float" '
        f'Precision="{precision}" Format="HDF">{name}:/boundary/position</DataItem></Geometry>'
        f'<Attribute Name="type" AttributeType="Scalar" Center="Node"><DataItem Dimensions="{nb}" '
        f'NumberType="Int" Precision="1" Format="HDF">{name}:/boundary/type</DataItem></Attribute>'
        "</Grid>")
    text = ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="fluid" GridType="Collection" CollectionType="Temporal">'
            + "".join(grids) + "</Grid>" + boundary + "</Domain></Xdmf>\n")
    _write_atomically(xdmf_path, text.encode())
    return xdmf_path


def write_vtk(path: str, directory: str | None = None) -> list[str]:
    """Legacy binary VTK polydata, one file per snapshot (fluid) plus one for the boundary.

    Point data: velocity (3 components; 2D vectors get a zero y), density, pressure, type.
    Returns the paths written.
    """
    directory = directory or path.rsplit(".", 1)[0] + "_vtk"
    os.makedirs(directory, exist_ok=True)
    written = []
    with h5py.File(path, "r") as f:
        s = f["snapshots"]
        frames = [(s["position"][k], s["velocity"][k], {"density": s["density"][k],
                   "pressure": s["pressure"][k]}, 0) for k in range(s["time"].shape[0])]
        boundary = (f["boundary/position"][()], None, {}, 1)
    for k, (position, velocity, scalars, kind) in enumerate(frames + [boundary]):
        name = f"fluid_{k:05d}.vtk" if kind == 0 else "boundary.vtk"
        out = os.path.join(directory, name)
        _write_atomically(out, _vtk_polydata(position, velocity, scalars, kind))
        written.append(out)
    return written


def _as_xyz(array):
    """(n, 3) big-endian float32 (legacy VTK's byte order); 2D (x, z) becomes (x, 0, z)."""
    array = np.asarray(array, dtype=np.float32)
    if array.shape[1] == 2:
        array = np.stack([array[:, 0], np.zeros(len(array), np.float32), array[:, 1]], axis=1)
    return array.astype(">f4")


def _vtk_polydata(position, velocity, scalars, kind) -> bytes:
    n = len(position)
    parts = [b"# vtk DataFile Version 3.0\nsphks particles\nBINARY\nDATASET POLYDATA\n",
             f"POINTS {n} float\n".encode(), _as_xyz(position).tobytes(), b"\n",
             f"VERTICES {n} {2 * n}\n".encode(),
             np.stack([np.ones(n, ">i4"), np.arange(n, dtype=">i4")], axis=1).tobytes(), b"\n",
             f"POINT_DATA {n}\n".encode()]
    if velocity is not None:
        parts += [b"VECTORS velocity float\n", _as_xyz(velocity).tobytes(), b"\n"]
    for field, values in scalars.items():
        parts += [f"SCALARS {field} float 1\nLOOKUP_TABLE default\n".encode(),
                  np.asarray(values, ">f4").tobytes(), b"\n"]
    parts += [b"SCALARS type int 1\nLOOKUP_TABLE default\n",
              np.full(n, kind, ">i4").tobytes(), b"\n"]
    return b"".join(parts)


def _write_atomically(path: str, data: bytes) -> None:
    with open(path + ".partial", "wb") as f:
        f.write(data)
    os.replace(path + ".partial", path)


class CheckpointMismatch(ValueError):
    """A checkpoint does not belong to the config being resumed."""


def load_checkpoint(path: str, case, sim, writer) -> dict:
    """Restore a checkpoint into ``writer`` and return run()'s restart arguments.

    The config text and overrides must match the ones the checkpoint was written with.
    """
    import dataclasses

    with h5py.File(path, "r") as f:
        for key in ("config", "overrides"):
            if key in f.attrs and key in writer.file.attrs and not np.array_equal(
                    np.asarray(f.attrs[key]), np.asarray(writer.file.attrs[key])):
                raise CheckpointMismatch(f"{path} was written with a different {key}; resume "
                                         "with the same config and --set overrides")
        state = load_pytree(f["state"], case.state)
        g = f["neighbors"]
        nbrs = sim.allocate(state, case.params)
        capacity = int(g.attrs["cell_list_capacity"])
        nbrs = dataclasses.replace(
            nbrs, idx=jax.numpy.asarray(g["idx"][()]),
            reference_position=jax.numpy.asarray(g["reference_position"][()]),
            max_occupancy=int(g.attrs["max_occupancy"]),
            cell_list_capacity=None if capacity < 0 else capacity)
        chunk = int(f.attrs["chunk"])
        if writer is not None:
            writer.restore_snapshots(f)
    return dict(state=state, nbrs=nbrs, first_chunk=chunk)
