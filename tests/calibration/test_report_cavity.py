"""The calibration report carries the cavity regime (confirmation and iterates) and the
confirmation's profile verdict; reports written before the cavity columns still resume."""

import json
import math

from sphks.calibration.calibrator import _recorded
from sphks.calibration.records import Confirmation, Iterate, Result
from sphks.calibration.report import _clean, markdown
from sphks.calibration_settings import Settings
from sphks.geometry.roughness import RoughnessLayout


def iterate(**cavity):
    return Iterate(0, 0.008, 0.04, 0.035, 0.0, 0.01, 0.035, 0.6, 0.1, 0.01, True, False,
                   math.nan, math.nan, "none", 1.0, 1.0, **cavity)


def result():
    confirmation = Confirmation.of(dict(
        manning_n=0.034, relative_error=-0.02, friction_n=0.034, bulk_velocity=0.6, depth=0.1,
        energy_slope=0.01, steady=True, velocity_drift=0.01, dilation=1.0,
        profile_shape="parabolic", profile_verdict_reasons="log law: R^2 below 0.9",
        cavity_regime="confined", cavity_residence_time=3.0,
        cavity_residence_bound="lower bound", cavity_exchange_rate=0.0, cavity_exchanges=0.0,
        cavity_window=3.0, cavity_top=0.013))
    settings = Settings(target_n=0.035, elevation_bounds=(0.0, 0.012),
                        spacing_bounds=(0.035, 0.05))
    history = [iterate(cavity_regime="flushing", cavity_exchange_rate=0.41), iterate()]
    return Result(settings, history, RoughnessLayout(0.008, 0.04), 0.035, True, "converged", confirmation)


def test_the_markdown_reports_the_confirmations_regime_and_verdict_and_each_iterates():
    text = markdown(result())
    assert ("| depth of every n (in R) | volume: the volume depth M / (rho0 L B) (sphks "
            "analyze's default, manning_n_volume) |") in text
    assert "| confirmation profile verdict | parabolic (log law: R^2 below 0.9) |" in text
    assert "| confirmation cavity regime | confined: residence ≥ 3 s" in text
    assert "cavities below 13 mm" in text
    rows = [line for line in text.splitlines() if line.startswith("| 0 |")]
    assert "| flushing (0.41) |" in rows[0] and "| - (nan) |" in rows[1]


def test_the_json_holds_the_regime_of_each_iterate():
    data = json.loads(json.dumps(_clean(result().as_dict())))
    assert [h["cavity_regime"] for h in data["history"]] == ["flushing", ""]
    assert data["confirmation"]["cavity_regime"] == "confined"


def test_a_history_without_the_cavity_fields_resumes_with_their_defaults():
    full = iterate(cavity_regime="confined", cavity_exchange_rate=0.0)._asdict()
    old = {k: [v] for k, v in full.items() if not k.startswith("cavity_")}
    (back,) = _recorded(old, 1)
    assert back.cavity_regime == "" and math.isnan(back.cavity_exchange_rate)
    assert back.manning_n == full["manning_n"]


def test_the_written_report_records_the_commit_and_the_command(tmp_path):
    import subprocess
    import sys

    import h5py

    from sphks.calibration.report import write_report

    from sphks.cli import QUICK_CONFIG
    from sphks.config import build_case, load

    paths = write_report(result(), str(tmp_path / "cal.h5"),
                         case=build_case(load(QUICK_CONFIG)[0]))
    made = json.loads((tmp_path / "cal.json").read_text())["provenance"]
    assert set(made) == {"commit", "command", "written"}
    head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    assert made["commit"].split("+")[0] == head
    assert made["command"].split()[0] == sys.argv[0].rsplit("/", 1)[-1]
    with h5py.File(paths[0]) as f:
        assert {k: str(f.attrs[k]) for k in made} == made


def _flow(n, cavity):
    from sphks.analysis.cavity import CavityExchange
    from sphks.calibration.steady import SteadyFlow

    exchange = CavityExchange("confined", 3.0, "lower bound", 0.1, 0.2, 0.3, 10.0, 4, 1.0, 0.013)
    return SteadyFlow(manning_n=n, bulk_velocity=0.5, depth=0.1, dilation=1.0,
                      hydraulic_radius=0.08, bed_shear=1.0, energy_slope=0.01, friction_n=n,
                      manning_error=0.01, friction_error=0.01, velocity_drift=0.001,
                      energy_drift=0.002, steady=True, window=1.0, simulated=1.0, state=None,
                      nbrs=None, samples=(), cavity=exchange if cavity else None,
                      profile_shape="parabolic", profile_verdict_reasons="why")


def test_a_confirmation_record_gives_the_reports_the_numbers_they_held():
    """``Confirmation.as_dict`` is what the reports held: the flow's summary (the cavity
    columns only with cavities), then the ensemble's numbers, lists as lists."""
    from sphks.calibration.confirm import confirmation_summary
    from sphks.calibration.ensemble import EnsembleFlow
    from sphks.calibration.records import ConditionConfirmation

    for cavity in (True, False):
        flows = (_flow(0.03, cavity), _flow(0.031, cavity))
        c = confirmation_summary(EnsembleFlow(flows), 0.03)
        data = c.as_dict()
        assert list(data) == list(flows[0].summary()) + [
            "standard_error", "half_width", "relative_half_width", "interval_low",
            "interval_high", "interval_source", "replicas", "replica_n",
            "replica_friction_n", "replica_regimes", "regime_verdict", "relative_error"]
        assert data["replica_n"] == [0.03, 0.031] and data["replicas"] == 2
        assert data["manning_n"] == c.manning_n == 0.0305
        assert Confirmation.of(data) == c and Confirmation.of(data).as_dict() == data
        k = ConditionConfirmation.of(data, condition_depth=0.1, slope=0.01, target_n=0.03)
        assert list(k.as_dict()) == list(data) + ["condition_depth", "slope", "target_n"]


def test_a_history_of_several_conditions_in_the_flat_layout_resumes():
    """A report's history holds each condition's fields flat (condition_slope, ...
    condition_verdict, one list per iterate, as written before ``Iterate.conditions``):
    ``--resume`` reads it back into each iterate's ``ConditionIterate``, and writes it
    again the same."""
    from sphks.calibration.records import ConditionIterate

    base = iterate()._asdict()
    base.pop("conditions")
    after = ("wall_roughness", "dn_dks", "dn_de_half_width", "dn_ds_half_width")
    flat = {k: [v, v] for k, v in base.items() if k not in after}
    flat.update(   # as read_progress gives them: lists, the verdicts one string each
        condition_slope=[[0.005, 0.01], [0.005, 0.01]], condition_depth=[[0.08, 0.1], [0.08, 0.1]],
        condition_target_n=[[0.03, 0.031], [0.03, 0.031]],
        condition_n=[[0.0301, 0.0330], [0.0299, 0.0309]],
        condition_error=[[0.0301 / 0.03 - 1, 0.033 / 0.031 - 1], [0.0299 / 0.03 - 1, 0.0309 / 0.031 - 1]],
        condition_half_width=[[0.01, 0.02], [0.01, 0.015]],
        condition_bulk_velocity=[[0.6, 0.7], [0.61, 0.69]],
        condition_verdict=["single | ambiguous: 2 confined, 2 flushing", "single | -"],
        wall_roughness=[0.0, 0.0], dn_dks=[math.nan, math.nan],   # the fields' order as written
        dn_de_half_width=[math.nan, math.nan], dn_ds_half_width=[math.nan, math.nan])
    first, second = _recorded(flat, 2)
    assert first.conditions == (
        ConditionIterate(0.005, 0.08, 0.03, 0.0301, 0.0301 / 0.03 - 1, 0.01, 0.6, "single"),
        ConditionIterate(0.01, 0.1, 0.031, 0.0330, 0.033 / 0.031 - 1, 0.02, 0.7,
                         "ambiguous: 2 confined, 2 flushing"))
    assert second.conditions[1].verdict == "" and second.conditions[0].manning_n == 0.0299
    assert first.manning_n == base["manning_n"]
    for k, it in enumerate((first, second)):
        back = it.flat()
        assert list(back) == list(flat)   # the same fields, in the same order
        assert json.dumps({name: list(v) if isinstance(v, tuple) else v
                           for name, v in back.items()}) == json.dumps(
            {name: values[k] for name, values in flat.items()})
    # without a depth list the depths are empty, and stay so
    flat.update(condition_depth=[[], []])
    (alone, _) = _recorded(flat, 2)
    assert [c.depth for c in alone.conditions] == [None, None]
    assert alone.flat()["condition_depth"] == ()
