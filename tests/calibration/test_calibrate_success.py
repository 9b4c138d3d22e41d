"""The success path end to end: a tiny cell calibrated by an ensemble of replicas
(converge, confirm by fresh starts, report), with short windows so that it runs in the suite.

The quick cell (152 fluid particles) with windows of 0.2 s: n is noisy at this length, so
the tolerance is wide (40 %; the first iterate reads -26 %, the fresh starts -4 %); what is asserted is the path: the iterates' n is the mean of
the replicas' n, the interval is Student's t on them, the confirmation ensemble is within
the tolerance with a half-width below it, and the report carries it all."""

import json

import h5py
import numpy as np
import pytest
from scipy import stats

from sphks.cli import QUICK_CONFIG, main

REPLICAS = 3
TARGET, TOLERANCE = 0.05, 0.4
FAST = ["--set", "calibration.initial_spin_up=0.3", "--set", "calibration.spin_up=0.1",
        "--set", "calibration.average=0.2", "--set", "calibration.confirm_spin_up=0.3",
        "--set", "run.steps_per_chunk=100", "--set", "calibration.optimise=[\"elevation\"]",
        "--set", f"calibration.replicas={REPLICAS}", "--set", "calibration.max_iterations=4",
        "--set", f"calibration.tolerance={TOLERANCE}", "--set", "calibration.seed=3",
        # the iterates steer by the bed-slope n, which the confirmation judges; no window
        # extensions (a 0.2 s window drifts)
        "--set", "calibration.objective=\"manning_n\"", "--set",
        "calibration.steady_tolerance=0.9"]


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    out = tmp_path_factory.mktemp("success") / "cal.h5"
    code = main(["calibrate", QUICK_CONFIG, "--target-n", str(TARGET), "-o", str(out),
                 "--quiet", *FAST])
    return code, out, json.loads(out.with_suffix(".json").read_text())


def test_converges_and_is_confirmed_by_fresh_starts(calibrated):
    code, _, report = calibrated
    assert code == 0, report["status"]
    assert report["converged"] and report["status"].startswith("converged and confirmed")
    c = report["confirmation"]
    assert c["replicas"] == REPLICAS == len(c["replica_n"]) == len(c["replica_regimes"])
    assert abs(c["manning_n"] - TARGET) / TARGET <= TOLERANCE
    assert c["relative_half_width"] <= TOLERANCE
    assert report["confirmed_n"] == c["manning_n"] == pytest.approx(np.mean(c["replica_n"]))
    assert report["target_n"] == TARGET
    assert report["confirmed_interval"] == [c["interval_low"], c["interval_high"]]
    assert [r["manning_n"] for r in report["confirmed_replicas"]] == c["replica_n"]
    assert all(r["cavity_regime"] in ("confined", "flushing", "no cavities")
               for r in report["confirmed_replicas"])
    assert report["regime_verdict"] == c["regime_verdict"] == "single"
    # the fresh starts are not the iterates' trajectories: their n differ from each other
    assert len(set(c["replica_n"])) == REPLICAS


def test_each_iterate_is_the_mean_of_its_replicas_with_a_t_interval(calibrated):
    _, _, report = calibrated
    last = report["history"][-1]
    assert abs(last["relative_error"]) < TOLERANCE
    for it in report["history"]:
        n = np.asarray(it["replica_n"])
        assert len(n) == REPLICAS
        assert it["manning_n"] == pytest.approx(n.mean(), rel=1e-12)
        between = stats.t.ppf(0.975, REPLICAS - 1) * n.std(ddof=1) / np.sqrt(REPLICAS)
        # the half-width is the replicas' t interval, or the windows' where larger
        assert it["n_half_width"] * it["manning_n"] >= between * (1 - 1e-9)
        assert len(it["replica_regimes"].split(",")) == REPLICAS
    c = report["confirmation"]
    x = np.asarray(c["replica_n"])
    if c["interval_source"] == "replicas":
        assert c["half_width"] == pytest.approx(
            stats.t.ppf(0.975, REPLICAS - 1) * x.std(ddof=1) / np.sqrt(REPLICAS))


def test_the_report_files_carry_the_ensemble(calibrated):
    _, out, report = calibrated
    with h5py.File(out) as f:
        assert f.attrs["converged"] and f.attrs["status"] == report["status"]
        assert f.attrs["confirmed_n"] == pytest.approx(report["confirmed_n"])
        assert f["history/replica_n"].shape == (len(report["history"]), REPLICAS)
        assert f["confirmation"].attrs["replicas"] == REPLICAS
        assert "resume" not in f
    md = out.with_suffix(".md").read_text()
    assert "converged and confirmed" in md and "its 95 % interval" in md
    assert out.with_name("cal_convergence.png").stat().st_size > 1000
    # the transfer block of the layout found, and its rows' particles beside the report
    rows = report["transfer"]["rows"]
    assert rows["elevation"] == pytest.approx(report["layout"]["elevation"], rel=1e-6)
    assert rows["spacing"] == pytest.approx(report["layout"]["spacing"], rel=1e-6)
    assert len(out.with_name("cal_layout.csv").read_text().splitlines()) == 1 + 4
    assert "## Use the result elsewhere" in md


def test_the_report_records_the_commit_and_the_command(calibrated):
    _, out, report = calibrated
    made = report["provenance"]
    assert set(made) == {"commit", "command", "written"} and made["commit"] != "unknown"
    with h5py.File(out) as f:
        assert {k: str(f.attrs[k]) for k in made} == made
