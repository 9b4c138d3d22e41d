"""``calibrate --resume`` restores the batch runners' neighbour-list capacities: a runner
keeps the largest capacity each batch size has had, the capacity changes the neighbour
sums' float32 round-off, and a resume with fresh (smaller) lists drifted 1e-5 in n from
the uninterrupted calibration. The progress file holds them; a runner restored from it
allocates the lists the saved runner would; an older file resumes with a note."""

import json

import h5py
import pytest

from sphks.cli import EXIT_CONFIG, QUICK_CONFIG, main


@pytest.fixture(scope="module")
def quick_cell():
    from sphks.calibration import layout_cell
    from sphks.config import build_case, load

    cfg, _ = load(QUICK_CONFIG, ["geometry.depth=0.08"])   # 120 fluid particles
    return layout_cell(build_case(cfg, variable_box=True))


def test_a_runner_restored_from_the_progress_file_allocates_the_saved_runners_lists(
        quick_cell, tmp_path):
    import numpy as np

    from sphks.batch import BatchRunner, Member, member_params, member_state, stack
    from sphks.calibration.report import write_progress
    from sphks.calibration_settings import Settings
    from sphks.io.calibration_report import read_progress
    from sphks.io.checks import BadFile

    cell = quick_cell
    p = cell.case.params
    members = [Member(0.01, 0.008, 0.04, float(p.wall_strength), float(p.wall_range))] * 2
    states = stack([member_state(cell, m) for m in members])
    params = stack([member_params(cell, m) for m in members])
    saved = BatchRunner(cell)
    own = saved.allocate(states, params, 2).idx.shape
    saved.allocate(states, params, 2, extra=5)     # an overflow's regrowth: kept from now on
    kept = saved.allocate(states, params, 2)
    assert kept.idx.shape == own[:2] + (own[2] + 5,)
    assert saved.capacities == {2: own[2] + 5}

    settings = Settings(target_n=0.02, elevation_bounds=(0.0, 0.01), spacing_bounds=(0.03, 0.05))
    path = write_progress(str(tmp_path / "cal.h5"), settings, [], {
        "calls": "[]", "iterates": 1, "warm": {}, "capacities": [saved.capacities]})
    back = read_progress(path, cell.case.state, allocate=None)
    assert back["capacities"] == [{2: own[2] + 5}]

    assert BatchRunner(cell).allocate(states, params, 2).idx.shape == own   # fresh: smaller
    restored = BatchRunner(cell)
    restored.remember_capacities(back["capacities"][0])
    lists = restored.allocate(states, params, 2)
    assert lists.idx.shape == kept.idx.shape
    np.testing.assert_array_equal(lists.idx, kept.idx)

    with h5py.File(path, "a") as f:
        f["resume"].attrs["list_capacities"] = json.dumps([{"2": -1}])
    with pytest.raises(BadFile, match="list_capacities are not one"):
        read_progress(path, cell.case.state, allocate=None)


@pytest.mark.parametrize("capacities", [[{4: 61, 12: 70}], None])
def test_the_command_restores_the_saved_capacities_or_notes_their_absence(
        tmp_path, monkeypatch, capsys, capacities):
    """The recorded calls do not match (the resume stops at the first measurement, before
    anything runs), which is far enough to see what the command restored."""
    from sphks.batch import BatchRunner
    from sphks.calibration.report import write_progress
    from sphks.config import calibration_settings, load

    restored = []
    monkeypatch.setattr(BatchRunner, "remember_capacities",
                        lambda self, c: restored.append(dict(c)))
    cfg, text = load(QUICK_CONFIG)
    report = tmp_path / "cal.h5"
    data = {"calls": json.dumps([["evaluate", [{"elevation": -1.0}], []]]), "iterates": 0,
            "warm": {}}
    if capacities is not None:
        data["capacities"] = capacities
    write_progress(str(report), calibration_settings(cfg), [], data, config_text=text,
                   overrides=[])
    assert main(["calibrate", QUICK_CONFIG, "--resume", str(report), "--quiet"]) == EXIT_CONFIG
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"sphks: input file error: {report}: its iterates do not follow")
    if capacities is None:
        assert restored == [] and err[:-1] == [
            f"sphks: note: {report} predates the saved neighbour-list capacities: the resumed "
            "calibration allocates its batches' lists afresh, so its numbers may differ from "
            "an uninterrupted run's in the last digits (round-off)"]
    else:
        assert restored == capacities and len(err) == 1


def test_a_resume_on_another_number_of_host_devices_says_so(tmp_path, capsys):
    """The progress file records how many host devices the batches were split over; a
    resume with another count (run.cores, another machine) notes that its numbers may
    then differ, and a malformed count is refused."""
    from sphks.batch import default_devices
    from sphks.calibration.report import write_progress
    from sphks.config import calibration_settings, load

    cfg, text = load(QUICK_CONFIG)
    now = len(default_devices())
    report = tmp_path / "cal.h5"
    data = {"calls": json.dumps([["evaluate", [{"elevation": -1.0}], []]]), "iterates": 0,
            "warm": {}, "capacities": [{}]}
    for saved, notes in ((now, 0), (now + 3, 1)):
        write_progress(str(report), calibration_settings(cfg), [], dict(data, devices=saved),
                       config_text=text, overrides=[])
        with h5py.File(report) as f:
            assert f["resume"].attrs["devices"] == saved
        assert main(["calibrate", QUICK_CONFIG, "--resume", str(report), "--quiet"]) == (
            EXIT_CONFIG)   # the recorded calls do not match: stops before anything runs
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 + notes
        if notes:
            assert err[0] == (
                f"sphks: note: {report} was run with its batches split over {now + 3} host "
                f"devices, this run has {now}: the resumed calibration's numbers may differ "
                "from an uninterrupted run's beyond the last digits (round-off grown by the "
                f"flow); for the same answer resume with run.cores = {now + 3} on a machine "
                "with as many cores")
    with h5py.File(report, "a") as f:
        f["resume"].attrs["devices"] = 0
    assert main(["calibrate", QUICK_CONFIG, "--resume", str(report), "--quiet"]) == EXIT_CONFIG
    assert "its /resume devices = 0 is not a positive whole number" in capsys.readouterr().err
