"""The transfer block and the layout's particle file (``sphks.io.transfer``, ``sphks
transfer``, the calibration report's "transfer"): the block's numbers are the case's, the
CSV's particles are the rows the case (or the calibrated cell) holds, and the command
refuses a bed without rows. No simulation runs: cases are only built."""

import json
import math

import numpy as np
import pytest

from sphks.calibration.records import Confirmation, Iterate, Result
from sphks.calibration.report import result_transfer, write_report
from sphks.calibration_settings import Settings
from sphks.cli import QUICK_CONFIG, main
from sphks.config import build_case, load
from sphks.geometry.cell import layout_cell, layout_params
from sphks.geometry.roughness import RoughnessLayout
from sphks.io.table import read_csv
from sphks.io.transfer import RESOLUTION, transfer_block

ROOT = QUICK_CONFIG.rsplit("/", 1)[0]
WALL_CONFIG, CONFIG_3D = f"{ROOT}/quick_wall.toml", f"{ROOT}/study/R4_S001_3d.toml"


@pytest.fixture(scope="module")
def quick():
    cfg, _ = load(QUICK_CONFIG)
    return cfg, build_case(cfg)


@pytest.fixture(scope="module")
def cell():
    cfg, _ = load(QUICK_CONFIG)
    return layout_cell(build_case(cfg, variable_box=True))


def _rows_of_case(case):
    """The case's roughness particles in the physical frame (the bed at z = 0), m."""
    n = case.info.n_roughness_particles
    return np.asarray(case.params.boundary.position)[-n:] - np.asarray(case.info.origin_offset)


def _csv_points(path, dimension):
    rows = read_csv(path)
    axes = ("x", "z") if dimension == 2 else ("x", "y", "z")
    return np.array([[float(r[a]) for a in axes] for r in rows]), [int(r["row"]) for r in rows]


def test_the_blocks_numbers_are_the_configs(quick):
    cfg, case = quick
    block = transfer_block(case)
    geo, phys, h_f = cfg["geometry"], cfg["physics"], cfg["case"]["spacing"]
    e, s, r0 = geo["roughness_elevation"], geo["roughness_spacing"], phys["wall_range"]
    rows = block["rows"]
    assert rows["elevation"] == pytest.approx(e, rel=1e-6)
    assert rows["spacing"] == pytest.approx(s, rel=1e-6)
    assert rows["elevation_per_fluid_spacing"] == pytest.approx(e / h_f, rel=1e-6)
    assert rows["spacing_per_fluid_spacing"] == pytest.approx(s / h_f, rel=1e-6)
    assert rows["elevation_per_wall_range"] == pytest.approx(e / r0, rel=1e-6)
    assert rows["spacing_per_wall_range"] == pytest.approx(s / r0, rel=1e-6)
    assert rows["rows_per_cell"] == round(geo["length"] / s) == 4
    assert rows["particles_per_row"] == 1
    assert block["cell"]["length"] == pytest.approx(geo["length"], rel=1e-6)
    res = block["resolution"]
    assert res["fluid_spacing"] == pytest.approx(h_f, rel=1e-6)
    assert res["boundary_spacing"] == pytest.approx(cfg["case"]["boundary_spacing"], rel=1e-6)
    assert res["smoothing_length"] == pytest.approx(phys["smoothing_ratio"] * h_f, rel=1e-6)
    wall = block["wall"]
    assert wall["model"] == cfg["model"]["wall"] == "lennard_jones"
    for key, name in (("strength", "wall_strength"), ("range", "wall_range"),
                      ("p1", "wall_p1"), ("p2", "wall_p2")):
        assert wall[key] == pytest.approx(phys[name], rel=1e-6)
    assert block["fluid"]["sound_speed"] == pytest.approx(phys["sound_speed"], rel=1e-6)
    assert block["fluid"]["rest_density"] == pytest.approx(phys["rest_density"], rel=1e-6)
    assert block["fluid"]["kinematic_viscosity"] == pytest.approx(phys["kinematic_viscosity"])
    assert block["turbulence"]["closure"] == "sps"
    assert block["turbulence"]["smagorinsky"] == pytest.approx(phys["smagorinsky"], rel=1e-6)
    assert block["conditions"] == [dict(depth=pytest.approx(geo["depth"]),
                                        slope=pytest.approx(geo["slope"]))]
    assert block["resolution_caveat"] == [RESOLUTION["rows"]]
    assert "-42 %" in RESOLUTION["rows"] and "2026-12-15" in RESOLUTION["rows"]


def test_the_log_law_walls_block_gives_its_ks_and_constants():
    cfg, _ = load(WALL_CONFIG)
    block = transfer_block(build_case(cfg), RoughnessLayout(0.0, 0.0), wall_roughness=0.002)
    assert block["rows"] is None
    wall = block["wall"]
    assert wall["model"] == "lennard_jones+log_law" and wall["roughness"] == 0.002
    assert (wall["kappa"], wall["smooth_E"], wall["roughness_per_z0"]) == (0.41, 9.0, 30.0)
    assert wall["strength"] == pytest.approx(cfg["physics"]["wall_strength"])
    assert block["turbulence"]["closure"] == "mixing_length"
    assert block["resolution_caveat"] == [RESOLUTION["log_law_wall"]]
    assert "-0.7 %" in RESOLUTION["log_law_wall"]


def test_the_csv_holds_the_cases_row_particles_2d_and_3d(quick, tmp_path):
    cfg3, _ = load(CONFIG_3D)
    for case in (quick[1], build_case(cfg3)):
        path = tmp_path / f"{case.model.dimension}d.csv"
        assert main(["transfer", QUICK_CONFIG if case is quick[1] else CONFIG_3D,
                     "-o", str(path)]) == 0
        points, rows = _csv_points(path, case.model.dimension)
        np.testing.assert_allclose(points, _rows_of_case(case), atol=1e-6)
        block = transfer_block(case)["rows"]
        assert rows == list(np.repeat(np.arange(block["rows_per_cell"]),
                                      block["particles_per_row"]))
    assert block["particles_per_row"] == round(cfg3["geometry"]["breadth"] / 0.01) == 50
    assert path.read_text().splitlines()[0] == "x [m],y [m],z [m],row"


def test_a_bed_without_rows_asked_for_a_csv_exits_2_with_one_line(tmp_path, capsys):
    smooth = tmp_path / "smooth.toml"   # the quick cell without rows
    smooth.write_text("".join(line for line in open(QUICK_CONFIG, encoding="utf-8")
                              if not line.startswith("roughness")))
    out = tmp_path / "rows.csv"
    for command in ([str(smooth)], [QUICK_CONFIG, "--set", "geometry.roughness_elevation=0.0"]):
        assert main(["transfer", *command, "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--output" in err[0] and "no raised rows" in err[0], err
        assert not out.exists() and not list(tmp_path.glob("*.partial"))
    assert main(["transfer", str(smooth)]) == 0   # the block itself, printed
    assert "rows: none (no raised rows)" in capsys.readouterr().out


def test_a_missing_file_or_json_without_the_block_exits_2(tmp_path, capsys):
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"status": "converged"}))
    for path in (tmp_path / "missing.json", other):
        assert main(["transfer", str(path), "-o", str(tmp_path / "x.csv")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0] and "input file error" in err[0], err
    assert not (tmp_path / "x.csv").exists()


def _result(layout, control="rows", wall_roughness=0.0):
    it = Iterate(0, float(layout.elevation), float(layout.spacing), 0.035, 0.0, 0.01, 0.035,
                 0.6, 0.1, 0.01, True, False, math.nan, math.nan, "none", 1.0, 1.0)
    settings = Settings(target_n=0.035, elevation_bounds=(0.0, 0.012),
                        spacing_bounds=(0.035, 0.05))
    confirmation = Confirmation.of(dict(manning_n=0.0349, relative_error=-0.003))
    return Result(settings, [it], layout, 0.035, True, "converged", confirmation,
                  control=control, wall_roughness=wall_roughness)


def test_the_calibration_report_carries_the_block_and_the_calibrated_rows(quick, cell,
                                                                         tmp_path):
    """A stretched layout (s = 45 mm, the cell's 4 rows): the JSON's block and the CSV
    are the calibrated cell's (``layout_params``), and ``sphks transfer`` reads them back."""
    layout = RoughnessLayout(0.009, 0.045)
    paths = write_report(_result(layout), str(tmp_path / "cal.h5"), case=quick[1])
    assert paths[-1] == str(tmp_path / "cal_layout.csv")
    data = json.loads((tmp_path / "cal.json").read_text())
    block = data["transfer"]
    assert block == json.loads(json.dumps(result_transfer(_result(layout), quick[1])))
    assert block["rows"]["spacing"] == 0.045 and block["cell"]["length"] == pytest.approx(0.18)
    assert block["conditions"][0]["target_n"] == 0.035
    position = np.asarray(layout_params(cell, RoughnessLayout(np.float32(0.009),
                                                              np.float32(0.045))).boundary.position)
    expected = position[-cell.n_row_particles:] - np.asarray(cell.case.info.origin_offset)
    points, _ = _csv_points(paths[-1], 2)
    np.testing.assert_allclose(points, expected, atol=1e-6)
    md = (tmp_path / "cal.md").read_text()
    assert "## Use the result elsewhere" in md and "`cal_layout.csv`" in md
    again = tmp_path / "again.csv"
    assert main(["transfer", str(tmp_path / "cal.json"), "-o", str(again)]) == 0
    assert again.read_text() == (tmp_path / "cal_layout.csv").read_text()


def test_a_wall_calibrations_report_has_the_block_and_no_layout_file(tmp_path, capsys):
    cfg, _ = load(WALL_CONFIG)
    result = _result(RoughnessLayout(0.008, 0.04), control="wall_roughness",
                     wall_roughness=0.0021)
    paths = write_report(result, str(tmp_path / "wall.h5"), case=build_case(cfg))
    assert not any(p.endswith("_layout.csv") for p in paths)
    assert not (tmp_path / "wall_layout.csv").exists()
    block = json.loads((tmp_path / "wall.json").read_text())["transfer"]
    assert block["rows"] is None and block["cell"]["length"] == pytest.approx(0.16)
    assert block["wall"]["roughness"] == 0.0021
    assert "No layout file" in (tmp_path / "wall.md").read_text()
    assert main(["transfer", str(tmp_path / "wall.json"), "-o", str(tmp_path / "w.csv")]) == 2
    assert "no raised rows" in capsys.readouterr().err
    assert not (tmp_path / "w.csv").exists()


def test_rows_calibrated_down_to_the_bed_write_no_layout_file(quick, tmp_path):
    stale = tmp_path / "flat_layout.csv"
    stale.write_text("an earlier report's\n")
    paths = write_report(_result(RoughnessLayout(0.0, 0.04)), str(tmp_path / "flat.h5"),
                         case=quick[1])
    assert not stale.exists() and str(stale) not in paths
    assert json.loads((tmp_path / "flat.json").read_text())["transfer"]["rows"] is None
    assert "calibrated down to e = 0" in (tmp_path / "flat.md").read_text()
