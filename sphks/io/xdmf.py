"""XDMF 3 beside a run file: ParaView opens the run's HDF5 datasets through it."""

from __future__ import annotations

import os

from .atomic import write_text
from .checks import reading
from .paths import derived
from .run_file import FORMAT, RUN_FILE, SNAPSHOTS


def write_xdmf(path: str, xdmf_path: str | None = None) -> str:
    """An XDMF 3 file beside the run file that ParaView opens directly (no extra dependency).

    A temporal collection of the fluid snapshots (position, velocity as one Vector attribute
    of 3 components (2D: x, z and 0) and as scalar components, density, pressure, type) referencing the HDF5 datasets by hyperslab, and a static grid
    of the boundary particles. Returns the XDMF path.
    """
    xdmf_path = xdmf_path or derived(path, ".xdmf")
    name = os.path.basename(path)
    with reading(path, RUN_FILE, FORMAT, SNAPSHOTS) as f:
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
        # one Vector attribute (ParaView draws arrows of it without a Calculator): 3D the
        # (N, 3) slab; 2D its (x, z) components joined with a zero third one (ParaView's
        # vectors have 3 components), in the XY plane the geometry puts x and z in
        vector = (slab("velocity", k, (n, d)) if d == 3 else
                  f'<DataItem ItemType="Function" Function="JOIN($0, $1, 0 * $0)" '
                  f'Dimensions="{n} 3">{component(k, 0)}{component(k, 1)}</DataItem>')
        attributes.append('<Attribute Name="velocity" AttributeType="Vector" Center="Node">'
                          f'{vector}</Attribute>')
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
    write_text(xdmf_path, text)
    return xdmf_path
