"""`sphks validate`: its ok line (particles, memory, the chunks a run takes) and its
suggestions (sphks/advice.py) on the template channel and the tuned quick configs."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sphks import advice
from sphks.cli import main

ROOT = Path(__file__).resolve().parent.parent
TEMPLATE = ROOT / "configs" / "template_channel.toml"
KEYS = ("calibration.spin_up", "calibration.confirm_spin_up", "calibration.average",
        "physics.sound_speed")


@pytest.fixture(scope="module")
def template_output():
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["validate", str(TEMPLATE)])
    return code, out.getvalue(), err.getvalue()


def test_template_validates_with_every_suggestion_met(template_output):
    code, out, err = template_output
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert lines[0].startswith(f"{TEMPLATE}: ok (channel, 2D, ")
    assert lines[1] == "suggestions (rules of thumb; docs/your_channel.md):"
    for key, line in zip(KEYS, lines[2:6]):
        assert line.startswith(f"  {key} = ") and ": ok; suggested " in line, line
    assert "suggested >= 19.5 s = V/(2 g S), V = 0.765 m/s" in lines[2]
    assert "suggested about 14 m/s = 10 max(U, sqrt(g H))" in lines[5]
    assert lines[6].startswith("  cost at 5e+05 particle-steps/s (stored: ")


def test_ok_line_names_the_chunks_and_where_the_run_ends(template_output):
    _, out, _ = template_output
    # 50 s at dt = 4.022e-4 s is 124,317 steps; whole chunks of 500: 249 chunks
    first = out.splitlines()[0]
    assert "run.end_time = 50 s takes 124500 steps = 249 chunks of 500, ending at 50.07 s" in first


def test_cost_line_is_the_cost_formula_at_the_stored_rate(template_output):
    _, out, _ = template_output
    cost = out.splitlines()[6]
    # (20 + 10) + 2 x (20 + 10) + 2 x (40 + 10) = 190 s of 188 particles x 2 replicas
    assert "188 particles x 2 members x 190 s simulated" in cost
    seconds = advice.cost_seconds(190.0, 4.022e-4, 188, 2, advice.STORED_RATE)
    assert f"calibration about {seconds / 60:.0f} min" in cost, (cost, seconds)


@pytest.mark.parametrize("overrides, key, verdict", [
    (["calibration.spin_up=1.5"], "calibration.spin_up", "1.5 s: below the suggestion"),
    (["calibration.average=1.5"], "calibration.average", "1.5 s: below the suggestion"),
    (["physics.sound_speed=40"], "physics.sound_speed", "40 m/s: over 2 x the suggestion"),
])
def test_a_setting_off_its_rule_is_advised_not_refused(capsys, overrides, key, verdict):
    argv = ["validate", str(TEMPLATE)] + [a for o in overrides for a in ("--set", o)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"  {key} = {verdict}" in out, out


def test_the_default_sound_speed_does_not_warn_against_itself(tmp_path, capsys):
    # c0 left to its default, 10 x the default expected velocity 2 sqrt(g H): its float32
    # value sits a rounding below that product
    config = tmp_path / "channel.toml"
    config.write_text('[case]\ngeometry = "channel"\n[geometry]\nlength = 0.32\ndepth = 0.2\n'
                      "slope = 0.002\n")
    assert main(["validate", str(config)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    assert f"c0 = {10 * 2 * math.sqrt(9.81 * 0.2):.3g} m/s" in captured.out
    assert "suggestions: none (no calibration.target_n or target_ks" in captured.out


def test_cost_flag_prices_at_the_probed_rate(monkeypatch, capsys):
    from sphks import throughput

    calls = []

    def probe(case, steps_per_chunk):
        calls.append(steps_per_chunk)
        return throughput.Rate(1.0e5, 2.0, 1000)

    monkeypatch.setattr(throughput, "measure_rate", probe)
    assert main(["validate", str(TEMPLATE), "--cost"]) == 0
    cost = capsys.readouterr().out.splitlines()[6]
    assert calls == [500]   # the config's own chunks
    assert cost.startswith("  cost at 1e+05 particle-steps/s (measured now: 1000 steps after "
                           "2 s of compilation)")
    seconds = advice.cost_seconds(190.0, 4.022e-4, 188, 2, 1.0e5)
    assert f"calibration about {seconds / 60:.0f} min" in cost


def test_the_probe_times_whole_chunks_after_the_first():
    from sphks.config import build_case, loads
    from sphks.throughput import measure_rate

    box = ROOT / "configs" / "validation" / "periodic_box.toml"
    case = build_case(loads(box.read_text(), ["geometry.side=0.05"]))
    rate = measure_rate(case, 5, seconds=0.05)
    assert rate.steps > 0 and rate.steps % 5 == 0
    assert rate.particle_steps_per_second > 0 and rate.compile_seconds > 0


@pytest.mark.parametrize("setting, key", [
    ("atlas.spacing=[0.07]", "atlas.spacing"),       # does not divide the 0.16 m cell
    ("atlas.elevation=[0.006, 0.2]", "atlas.elevation"),   # above half the depth
])
def test_an_atlas_grid_the_cell_cannot_hold_is_refused(capsys, setting, key):
    """A config's [atlas] grid is checked as sphks atlas checks it: one line, exit 2."""
    assert main(["validate", str(ROOT / "configs" / "quick.toml"), "--set", setting]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"sphks: config error: {key} = ") and \
        not captured.out, err
