"""sphks analyze and sphks plot on a tiny channel run; clear errors on the wrong input."""

from pathlib import Path

import h5py
import pytest

from sphks.cli import main

ROOT = Path(__file__).parent.parent


@pytest.fixture(scope="module")
def channel_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("channel") / "r4.h5"
    code = main(["run", str(ROOT / "configs/study/R4_S001.toml"), "--set", "run.end_time=0.02",
                 "--set", "run.steps_per_chunk=50", "--set", "run.snapshot_every=1",
                 "--set", "geometry.depth=0.14", "-o", str(out), "--quiet"])
    assert code == 0
    return out


def test_analyze_writes_table_csv_and_hdf5_group(channel_run, capsys):
    assert main(["analyze", str(channel_run)]) == 0
    printed = capsys.readouterr().out
    for key in ("manning_n", "ks_fit", "zero_plane_displacement", "froude", "profile_shape"):
        assert key in printed
    import csv

    from sphks.io.table import read_csv

    with open(channel_run.with_suffix(".csv"), newline="") as f:
        header, row = list(csv.reader(f))
    # every number's unit in the header, words without: "manning_n [s/m^(1/3)]"
    assert header[0] == "depth [m]" and len(row) == len(header)
    for headed in ("manning_n [s/m^(1/3)]", "bulk_velocity [m/s]", "froude [-]",
                   "bed_shear_stress [Pa]", "ks_fit [m]", "profile_shape", "steady"):
        assert headed in header
    assert "manning_n_blocks_low [s/m^(1/3)]" in header
    table = read_csv(str(channel_run.with_suffix(".csv")))[0]
    assert list(table) == [h.split(" [")[0] for h in header]
    # the printed table: name, unit, value; no negative zero
    lines = {line.split()[0]: line.split() for line in printed.splitlines() if line.strip()}
    assert lines["manning_n"][1] == "s/m^(1/3)" and lines["bulk_velocity"][1] == "m/s"
    assert lines["froude"][1] == "-" and lines["profile_shape"][1] != "-"
    assert not any(word == "-0" or word.startswith("-0,") or word == "-0]"
                   for line in lines.values() for word in line), printed
    # this 0.02 s run is no log law: its ks, d and ks-n numbers are empty, with the reason
    assert table["profile_shape"] != "log-law" and table["ks_absent_reason"]
    assert table["ks_fit"] == table["zero_plane_displacement"] == table["ks_strickler_from_n"] == ""
    assert "absent" in printed and "note: " in printed
    with h5py.File(channel_run, "r") as f:
        assert 0.05 < f["analysis"].attrs["depth"] < 0.15
        assert f["analysis/profile_z"].shape == f["analysis/profile_velocity"].shape
        assert "snapshots" in f  # the run data is still there
    assert not Path(str(channel_run) + ".partial").exists()


def test_analyze_reports_the_cavity_regime_between_the_runs_rows(channel_run):
    from sphks.analysis.cavity import REGIMES
    from sphks.analysis.run_file import analyze_run

    data, info, table = analyze_run(str(channel_run))
    assert table["cavity_regime"] in REGIMES and table["cavity_regime"] != "no cavities"
    # the cavities reach up to the roughness layer's top: e + r0 = 40 mm for R4
    assert table["cavity_top"] == pytest.approx(info["roughness_top"], rel=1e-6)
    assert table["cavity_mean_count"] > 0
    assert 0 < table["cavity_window"] <= table["window"]   # the snapshots' span in the window
    assert table["cavity_exchange_rate"] >= 0.0
    assert main(["analyze", str(channel_run)]) == 0
    with h5py.File(channel_run, "r") as f:
        assert f["analysis"].attrs["cavity_regime"] == table["cavity_regime"]


def test_analyze_uses_the_calibrations_volume_depth_and_shows_the_surface_n_beside(
        channel_run, capsys):
    """The default depth is the calibration's (calibration.depth = "volume"); the other
    depth's n stands beside it, each line labelled with its depth."""
    from sphks.calibration_settings import Settings

    assert Settings(0.03, (0.0, 0.01), (0.03, 0.05)).depth == "volume"
    for flags, depth, radius in (([], "volume", "volume_depth"),
                                 (["--depth", "surface"], "surface", "depth")):
        capsys.readouterr()
        assert main(["analyze", str(channel_run), *flags]) == 0
        printed = capsys.readouterr().out
        with h5py.File(channel_run, "r") as f:
            table = dict(f["analysis"].attrs)
        assert table["reference_depth"] == depth
        assert table["hydraulic_radius"] == pytest.approx(table[radius], rel=1e-9)
        assert table["manning_n"] == pytest.approx(table[f"manning_n_{depth}"], rel=1e-9)
        lines = {line.split()[0]: line for line in printed.splitlines() if line.strip()}
        assert lines["manning_n"].endswith(f"n ({depth} depth)")
        assert lines["manning_n_volume"].endswith("n (volume depth)")
        assert lines["manning_n_surface"].endswith("n (surface depth)")
    assert table["manning_n_volume"] != table["manning_n_surface"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(["analyze", str(channel_run), "--depth", "bed"])
    assert stop.value.code == 2 and "--depth" in capsys.readouterr().err


def test_the_fit_band_starts_at_the_roughness_layer_top(channel_run, tmp_path):
    """R4 (e = 20 mm) with r0 = 20 mm: the fits start 40 mm above the bed, read from the
    run's info, or from its config for a file written before info held it."""
    import json
    import shutil

    from sphks.analysis.run_file import analyze_run, roughness_top
    from sphks.geometry.channel import ChannelInfo

    data, info, _ = analyze_run(str(channel_run))
    assert info["roughness_top"] == pytest.approx(0.04, abs=1e-9)
    older = tmp_path / "older.h5"
    shutil.copy(channel_run, older)
    with h5py.File(older, "r+") as f:
        stripped = json.loads(f.attrs["info"])
        del stripped["roughness_top"]
        f.attrs["info"] = json.dumps(stripped)
    assert roughness_top(ChannelInfo.from_dict(stripped), data["attrs"]) == pytest.approx(0.04, abs=1e-9)
    band_new = analyze_run(str(channel_run))[2]
    band_old = analyze_run(str(older))[2]
    assert band_new["ks_fit"] == band_old["ks_fit"]
    assert band_new["loglaw_r_squared"] == band_old["loglaw_r_squared"]
    # the profile points below 40 mm are left out of the default band, kept from the bed
    z = band_new["profile"].z
    from_bed = analyze_run(str(channel_run), band=(0.0, 0.9 * band_new["depth"]))[2]
    below = int(((z >= 0.0) & (z < 0.04)).sum())
    assert below > 0
    assert from_bed["loglaw"].n_points == band_new["loglaw"].n_points + below


def test_plot_writes_png_and_pdf(channel_run):
    assert main(["plot", str(channel_run), "--pdf"]) == 0
    stem = str(channel_run).rsplit(".", 1)[0]
    for name in ("_profile.png", "_profile.pdf", "_snapshot.png", "_snapshot.pdf"):
        assert Path(stem + name).stat().st_size > 1000


def test_analyze_refuses_a_non_channel_run(tmp_path, capsys):
    out = tmp_path / "box.h5"
    assert main(["run", str(ROOT / "configs/validation/periodic_box.toml"), "--set",
                 "run.end_time=0.001", "--set", "run.steps_per_chunk=5", "--set",
                 "geometry.side=0.05", "-o", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["analyze", str(out)]) == 2
    err = capsys.readouterr().err
    assert "analyze needs a channel run" in err and len(err.strip().splitlines()) == 1
    assert main(["analyze", str(tmp_path / "missing.h5")]) == 2


def test_analyze_refuses_a_csv_table_as_the_input_it_is(tmp_path, capsys):
    """``sphks analyze r.csv``: one line saying it is not a run file and what analyze takes
    (not an output error about RUN.csv); the file is left as it was."""
    table = tmp_path / "r.csv"
    table.write_text("depth [m],manning_n [s/m^(1/3)]\n0.1,0.04\n")
    assert main(["analyze", str(table)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "output error" not in err
    assert "r.csv: is not an HDF5 file" in err and "RUN.h5 from sphks run" in err
    assert table.read_text() == "depth [m],manning_n [s/m^(1/3)]\n0.1,0.04\n"
