"""A calibration's n is what ``sphks run`` + ``sphks analyze`` of the same layout give.

The calibration measures a layout with ``DepthBatch.measure`` (its ``SteadyRunner``, the
volume depth); a user checks it with a run and ``analyze``, whose default depth is the
same. On the quick cell from its initial state (one replica, no perturbation: the
confirmation's fresh start without its seeding), measured over its first 0.5 s (no
spin-up: a spin-up ends in a second batch run, which allocates its neighbour lists anew
and so sums the pairs in another order than a run that goes on):

- run by the driver (what ``sphks run`` calls) on the calibration's own cell
  (``build_case(cfg, variable_box=True)``) the trajectory is bit for bit the batch's, and
  analyze's n is the calibration's to the float32 round-off of the two analyses' sums;
- ``sphks run`` builds the fixed periodic box, a static choice whose float32 round-off
  differs from the first chunk on (1.8e-5 m/s after 250 steps): after 0.5 s its n is the
  calibration's to 4e-6 (0.0347828 against 0.0347829, 2026-12-22; the surface depth's n
  is 0.0362, 4 % higher). The difference grows with time in this unsteady flow (1.4 %
  after 1 s that began with 0.5 s of spin-up), so the check is this short one.

analyze is given the run file's whole span as its window, the calibration's window: the
calibration times its window by chunks, the run file by the state's float32 clock, 2e-5 s
later after 15 chunks, which a window of the calibration's length would cut the first
snapshot off by.
"""

import h5py
import pytest

from sphks.calibration import layout_cell
from sphks.calibration.measure import DepthBatch
from sphks.calibration_settings import WALL_CONTROL, log_roughness
from sphks.cli import QUICK_CONFIG, main
from sphks.config import build_case, calibration_settings, load
from sphks.driver import Guards, simulate

# one replica, a short window, no window extensions (steady or not: the same seconds)
OVERRIDES = ["calibration.replicas=1", "calibration.average=0.5",
             "calibration.steady_tolerance=0.9"]
SPIN_UP = 0.0   # s


@pytest.fixture(scope="module")
def calibrated():
    """(the calibration's SteadyFlow of the quick layout from a fresh start, the config,
    the end time that gives a run the same whole chunks, s)."""
    cfg, _ = load(QUICK_CONFIG, OVERRIDES)
    cell = layout_cell(build_case(cfg, variable_box=True))
    slope = cfg["geometry"]["slope"]
    batch = DepthBatch(cell, calibration_settings(cfg), [slope], slope=slope, guards=Guards(),
                       smooth=False)
    values = {"elevation": float(cell.reference.elevation),
              "spacing": float(cell.reference.spacing),
              WALL_CONTROL: log_roughness(float(cell.case.params.wall_roughness))}
    flow, _ = batch.measure(values, batch.fresh(cell.case.state, 0), cell.reference,
                            spin_up=SPIN_UP)
    chunk = batch.runner.dt * batch.runner.steps_per_chunk
    end_time = (round(flow.simulated / chunk) - 0.5) * chunk   # those chunks, no more
    return flow, cfg, end_time


def _analyzed(path, flow) -> dict:
    """The /analysis of ``sphks analyze`` over the whole run file ``path``, the window of
    the calibration's ``flow``."""
    with h5py.File(path, "r") as f:
        time = f["snapshots/time"][()]
    window = float(time[-1] - time[0])
    assert window == pytest.approx(flow.window, abs=1e-4)
    assert main(["analyze", str(path), "--window", repr(window)]) == 0
    with h5py.File(path, "r") as f:
        return dict(f["analysis"].attrs)


def test_the_drivers_run_of_the_calibrations_cell_gives_its_n(calibrated, tmp_path, capsys):
    flow, cfg, end_time = calibrated
    out = tmp_path / "same_cell.h5"
    simulate(build_case(cfg, variable_box=True), end_time,
             steps_per_chunk=cfg["run"]["steps_per_chunk"], output=str(out), snapshot_every=1)
    table = _analyzed(out, flow)
    capsys.readouterr()
    assert table["reference_depth"] == "volume"
    assert table["volume_depth"] == pytest.approx(flow.depth, rel=1e-6)
    assert table["bulk_velocity"] == pytest.approx(flow.bulk_velocity, rel=1e-5)
    assert table["manning_n"] == pytest.approx(flow.manning_n, rel=1e-5)
    assert table["energy_slope"] == pytest.approx(flow.energy_slope, rel=1e-4)
    # the surface depth's n is another number: the old default disagreed with the calibration
    assert abs(table["manning_n_surface"] / flow.manning_n - 1.0) > 0.02


def test_sphks_run_and_analyze_reproduce_the_calibrations_n(calibrated, tmp_path, capsys):
    flow, cfg, end_time = calibrated
    out = tmp_path / "quick.h5"
    assert main(["run", QUICK_CONFIG, "--set", f"run.end_time={end_time!r}", "--set",
                 "run.snapshot_every=1", "-o", str(out), "--quiet"]) == 0
    table = _analyzed(out, flow)
    capsys.readouterr()
    assert table["reference_depth"] == "volume"
    assert table["manning_n"] == pytest.approx(flow.manning_n, rel=1e-4)
    assert table["manning_n_blocks_low"] < flow.manning_n < table["manning_n_blocks_high"]
