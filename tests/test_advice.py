"""The rules of thumb sphks validate advises (sphks/advice.py) on known inputs, and the
template channel config's comments against them."""

import math
from pathlib import Path

import pytest

from sphks import advice
from sphks.config import load
from sphks.hydraulic_laws import GRAVITY, KARMAN, ks_from_n_loglaw

TEMPLATE = Path(__file__).parent.parent / "configs" / "template_channel.toml"
QUICK_WALL = Path(__file__).parent.parent / "configs" / "quick_wall.toml"
G = GRAVITY


def test_uniform_velocity_is_manning_in_a_slice():
    # 0.2^(2/3) = 0.34200, sqrt(0.002) = 0.044721: V = 0.015294 / 0.02
    assert advice.uniform_velocity(0.02, 0.2, 0.002) == pytest.approx(0.76472, rel=1e-4)


@pytest.mark.parametrize("n, depth, slope", [(0.02, 0.2, 0.002), (0.035, 0.1, 0.01)])
def test_surface_speed_exceeds_the_mean_by_u_star_over_kappa(n, depth, slope):
    # in uniform flow Manning's u* is sqrt(g H S), and a log profile's surface runs u*/kappa
    # faster than its depth mean
    v = advice.uniform_velocity(n, depth, slope)
    assert advice.surface_velocity(v, n, depth) - v == pytest.approx(
        math.sqrt(G * depth * slope) / KARMAN, rel=1e-12)


def test_relaxation_and_turnover_times():
    assert advice.relaxation_time(0.76472, 0.002) == pytest.approx(0.76472 / 0.03924, rel=1e-12)
    assert advice.relaxation_time(0.76472, 0.002) == pytest.approx(19.488, rel=1e-4)
    # H / sqrt(g H S) = 0.2 / 0.062642
    assert advice.turnover_time(0.2, 0.002) == pytest.approx(3.1928, rel=1e-4)


def test_sound_speed_takes_the_larger_of_the_flow_and_the_wave_speed():
    assert advice.sound_speed_needed(2.0, 0.1) == pytest.approx(20.0)        # the flow's
    assert advice.sound_speed_needed(0.9, 0.2) == pytest.approx(10 * math.sqrt(G * 0.2))


def test_simulated_time_and_cost_of_the_main_job():
    # configs/quick_wall.toml: 6 + 3 s, two warm iterates of 5 + 3 s, two confirmations of
    # 15 + 3 s, no difference runs (the log law's gradient)
    simulated = advice.simulated_time(6.0, 5.0, 3.0, 15.0, iterates=3, sides=0,
                                      confirmations=2)
    assert simulated == 61.0
    # ceil(61 / 1.84e-4) = 331522 steps x 188 particles x 2 replicas at 5e5 particle-steps/s
    assert advice.cost_seconds(simulated, 1.84e-4, 188, 2, 5e5) == pytest.approx(
        331522 * 188 * 2 / 5e5, rel=1e-12)
    assert advice.difference_sides("log_law", ("wall_roughness",)) == 0
    assert advice.difference_sides("finite_difference", ("elevation", "spacing")) == 4
    with_sides = advice.simulated_time(6.0, 5.0, 3.0, 15.0, iterates=3, sides=4, confirmations=1)
    assert with_sides == 9.0 + 4 * 8.0 + 2 * 8.0 + 18.0


def test_calibration_cost_of_a_config():
    cfg, _ = load(str(QUICK_WALL))
    simulated, expected, most = advice.calibration_cost(cfg, ("wall_roughness",), 1.84e-4,
                                                        188, 5e5)
    assert simulated == 61.0
    assert expected == pytest.approx(advice.cost_seconds(61.0, 1.84e-4, 188, 2, 5e5))
    # ten iterates: seven more warm ones
    assert most == pytest.approx(advice.cost_seconds(61.0 + 7 * 8.0, 1.84e-4, 188, 2, 5e5))
    # a rows control has one confirmation round whatever confirm_rounds says
    assert advice.calibration_cost(cfg, ("elevation",), 1.84e-4, 188, 5e5)[0] == 61.0 - 18.0


def test_suggestion_verdicts():
    below = advice.Suggestion("calibration.spin_up", 1.5, 19.5, "s", "V/(2 g S)")
    assert not below.ok
    assert below.line() == ("  calibration.spin_up = 1.5 s: below the suggestion; suggested "
                            ">= 19.5 s = V/(2 g S)")
    assert advice.Suggestion("k", 18.0, 19.5, "s", "r").line().startswith("  k = 18 s: ok (within")
    assert advice.Suggestion("k", 19.5, 19.5, "s", "r").line().startswith("  k = 19.5 s: ok;")
    costly = advice.Suggestion("physics.sound_speed", 40.0, 14.0, "m/s", "r", least=False)
    assert not costly.ok and "over 2 x the suggestion" in costly.line()
    assert not advice.Suggestion("physics.sound_speed", 10.0, 14.0, "m/s", "r", least=False).ok


@pytest.fixture(scope="module")
def template():
    cfg, text = load(str(TEMPLATE))
    return cfg, text


def test_template_meets_every_rule(template):
    cfg, _ = template
    found = advice.suggestions(cfg, cfg["physics"]["sound_speed"])
    assert [s.key for s in found] == ["calibration.spin_up", "calibration.confirm_spin_up",
                                      "calibration.average", "physics.sound_speed"]
    assert all(s.ok for s in found), [s.line() for s in found]


def test_template_comments_give_the_numbers_the_rules_compute(template):
    cfg, text = template
    geo = cfg["geometry"]
    n, depth, slope = cfg["calibration"]["target_n"], geo["depth"], geo["slope"]
    v = advice.uniform_velocity(n, depth, slope)
    u = advice.surface_velocity(v, n, depth)
    tau = advice.relaxation_time(v, slope)
    claims = {
        "V = H^(2/3) S^(1/2) / n = ": f"{v:.3g} m/s",
        "/ (0.41 H^(1/6))) = ": f"{u:.3g} m/s",
        "tau = V/(2 g S) = ": f"{tau:.3g} s",
        "H/u* = ": f"{advice.turnover_time(depth, slope):.3g} s",
        "u* = sqrt(g H S) = ": f"{math.sqrt(G * depth * slope):.3g} m/s",
        "c0 >= 10 max(U, sqrt(g H)) = ": f"{advice.sound_speed_needed(u, depth):.3g} m/s",
        "sqrt(g H) = ": f"{math.sqrt(G * depth):.3g} m/s",
        "2 tau = ": f"{2 * tau:.2g} s",
        "windows of 3 H/u* = ": f"{3 * advice.turnover_time(depth, slope):.2g} s",
        "- 8.5 x 0.41) = ": f"{float(ks_from_n_loglaw(n, depth)):.3g} m",
        "D ~ 5 g H = ": f"{5 * G * depth:.3g} m^2/s^2",
    }
    for phrase, number in claims.items():
        assert phrase + number in text, (phrase, number)
    assert geo["initial_velocity"] == float(f"{v:.3g}")
    assert geo["expected_velocity"] == float(f"{u:.3g}")
    assert cfg["physics"]["wall_roughness"] == float(f"{float(ks_from_n_loglaw(n, depth)):.3g}")
    assert cfg["case"]["boundary_spacing"] == cfg["case"]["spacing"] / 2
    assert cfg["physics"]["wall_range"] == cfg["case"]["spacing"]


def test_target_ks_and_several_conditions_pick_the_slowest(template):
    cfg, _ = template
    cal = dict(cfg["calibration"], target_n=None, target_ks=0.0161, slopes=[0.002, 0.01])
    cfg = dict(cfg, calibration=cal)
    flows = advice.expected_flows(cfg)
    assert [f.slope for f in flows] == [0.002, 0.01]
    assert flows[0].n == pytest.approx(0.02, rel=2e-3)   # eq. 7 at the template's own k_s
    spin_up = advice.suggestions(cfg, 14.0)[0]
    assert spin_up.suggested == pytest.approx(advice.relaxation_time(flows[0].velocity, 0.002))


def test_no_target_or_another_geometry_gives_no_suggestions(template):
    cfg, _ = template
    assert advice.suggestions(dict(cfg, calibration=dict(cfg["calibration"], target_n=None)),
                              14.0) == []
    assert advice.suggestions(dict(cfg, case=dict(cfg["case"], geometry="poiseuille")), 14.0) == []
