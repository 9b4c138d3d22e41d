"""XDMF and VTK exports reference/contain the right arrays with the right shapes."""

import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphks.cli import main

ROOT = Path(__file__).parent.parent


@pytest.fixture(scope="module")
def tank_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "tank.h5"
    assert main(["run", str(ROOT / "configs/validation/hydrostatic_tank.toml"),
                 "--set", "run.end_time=0.003", "--set", "run.steps_per_chunk=6",
                 "--set", "geometry.width=0.1", "--set", "geometry.fluid_depth=0.05",
                 "-o", str(out), "--quiet"]) == 0
    return out


def resolve(item, directory):
    """Read what an XDMF DataItem points to (plain HDF or a HyperSlab of one)."""
    if item.get("ItemType") == "HyperSlab":
        spec, source = list(item)
        rank = len(source.get("Dimensions").split())
        start, stride, count = np.array(spec.text.split(), int).reshape(3, rank)
        data = resolve(source, directory)
        index = tuple(slice(b, b + c * s, s) for b, s, c in zip(start, stride, count))
        return data[index].reshape([int(v) for v in item.get("Dimensions").split()])
    if item.get("ItemType") == "Function":   # JOIN($0, $1, 0 * $0): components side by side
        function = item.get("Function")
        assert function.startswith("JOIN(") and function.endswith(")"), function
        parts = [resolve(child, directory) for child in item]
        columns = []
        for term in function[5:-1].split(","):
            factor, _, ref = term.strip().rpartition("*")
            column = parts[int(ref.strip().lstrip("$"))]
            columns.append(column * float(factor) if factor.strip() else column)
        data = np.stack(columns, axis=-1)
        assert list(data.shape) == [int(v) for v in item.get("Dimensions").split()]
        return data
    assert item.get("Format") == "HDF"
    filename, dataset = item.text.strip().split(":")
    with h5py.File(directory / filename, "r") as f:
        data = f[dataset][()]
    assert list(data.shape) == [int(v) for v in item.get("Dimensions").split()]
    return data


def test_xdmf_references_the_snapshots(tank_run):
    assert main(["export", str(tank_run), "--format", "xdmf"]) == 0
    xdmf = tank_run.with_suffix(".xdmf")
    root = ET.parse(xdmf).getroot()
    with h5py.File(tank_run, "r") as f:
        position = f["snapshots/position"][()]
        velocity = f["snapshots/velocity"][()]
        pressure = f["snapshots/pressure"][()]
        boundary = f["boundary/position"][()]
        times = f["snapshots/time"][()]
    series = root.find("Domain/Grid[@CollectionType='Temporal']")
    grids = series.findall("Grid")
    assert len(grids) == len(times) >= 2
    for k, grid in enumerate(grids):
        assert float(grid.find("Time").get("Value")) == pytest.approx(times[k])
        assert int(grid.find("Topology").get("NumberOfElements")) == position.shape[1]
        np.testing.assert_array_equal(resolve(grid.find("Geometry/DataItem"), tank_run.parent),
                                      position[k])
        attributes = {a.get("Name"): a for a in grid.findall("Attribute")}
        assert {"velocity_x", "velocity_z", "density", "pressure", "type"} <= set(attributes)
        np.testing.assert_array_equal(resolve(attributes["velocity_z"].find("DataItem"),
                                              tank_run.parent), velocity[k, :, 1])
        # velocity as one vector of 3 components (ParaView's arrows): x, z and 0 in 2D
        vector = attributes["velocity"]
        assert vector.get("AttributeType") == "Vector"
        np.testing.assert_array_equal(resolve(vector.find("DataItem"), tank_run.parent),
                                      np.stack([velocity[k, :, 0], velocity[k, :, 1],
                                                np.zeros_like(velocity[k, :, 0])], axis=-1))
        np.testing.assert_array_equal(resolve(attributes["pressure"].find("DataItem"),
                                              tank_run.parent), pressure[k])
    wall = root.find("Domain/Grid[@Name='boundary']")
    np.testing.assert_array_equal(resolve(wall.find("Geometry/DataItem"), tank_run.parent), boundary)


def read_vtk(path):
    raw = path.read_bytes()
    head, rest = raw.split(b"POINTS ", 1)
    n = int(rest.split(b" ", 1)[0])
    points = np.frombuffer(rest.split(b"\n", 1)[1][: 12 * n], ">f4").reshape(n, 3)
    fields = {}
    for name, width in ((b"velocity", 3), (b"density", 1), (b"pressure", 1)):
        marker = (b"VECTORS " if width == 3 else b"SCALARS ") + name
        if marker in raw:
            body = raw.split(marker, 1)[1].split(b"\n", 2 if width == 1 else 1)[-1]
            fields[name.decode()] = np.frombuffer(body[: 4 * width * n], ">f4").reshape(n, width)
    return points, fields


def test_vtk_holds_the_particles(tank_run):
    assert main(["export", str(tank_run), "--format", "vtk"]) == 0
    directory = Path(str(tank_run).rsplit(".", 1)[0] + "_vtk")
    with h5py.File(tank_run, "r") as f:
        position = f["snapshots/position"][()]
        density = f["snapshots/density"][()]
        n_boundary = f["boundary/position"].shape[0]
    files = sorted(directory.glob("fluid_*.vtk"))
    assert len(files) == position.shape[0]
    points, fields = read_vtk(files[-1])
    np.testing.assert_allclose(points[:, [0, 2]], position[-1], rtol=1e-6)
    np.testing.assert_allclose(points[:, 1], 0.0)
    np.testing.assert_allclose(fields["density"][:, 0], density[-1], rtol=1e-6)
    assert fields["velocity"].shape == (position.shape[1], 3)
    wall_points, _ = read_vtk(directory / "boundary.vtk")
    assert len(wall_points) == n_boundary
