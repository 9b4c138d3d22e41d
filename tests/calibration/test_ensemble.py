"""The replica ensemble: its interval (Student t), the bimodality and regime verdicts, the
confirmation rule, and the replicas' seeded perturbations."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from sphks.calibration.confirm import confirmation_problems, judge_confirmation
from sphks.calibration.records import Confirmation, Iterate, Result, Verdict
from sphks.calibration.ensemble import (
    POSITION_NOISE, bimodal, perturb, regime_verdict, replicas, summarise, t_quantile)
from sphks.calibration_settings import Settings
from sphks.case import State
from sphks.geometry.roughness import RoughnessLayout


def test_the_interval_is_students_t_on_the_spread_between_replicas():
    x = [0.030, 0.032, 0.031, 0.035]
    s = summarise(x, [1e-4] * 4)   # within-window errors far below the spread
    sd = math.sqrt(sum((v - np.mean(x))**2 for v in x) / 3)
    assert s.mean == pytest.approx(0.032)
    assert s.standard_error == pytest.approx(sd / 2)
    assert t_quantile(3) == pytest.approx(3.182446, rel=1e-6)   # the table's t_{0.975, 3}
    assert s.half_width == pytest.approx(3.182446 * sd / 2, rel=1e-6)
    assert (s.dof, s.source) == (3, "replicas")
    assert s.interval == pytest.approx((s.mean - s.half_width, s.mean + s.half_width))


def test_the_within_window_error_is_taken_where_larger():
    x = [0.0300, 0.0301, 0.0299]
    rel = [0.05, 0.04, 0.03]        # 5 %, 4 %, 3 % of each n: far above the spread
    s = summarise(x, rel)
    expected = math.sqrt(sum((e * v)**2 for e, v in zip(rel, x))) / 3
    assert s.standard_error == pytest.approx(expected)
    assert (s.dof, s.source) == (9, "window")   # 4 blocks of 3 windows: 3 x 3
    assert s.half_width == pytest.approx(stats.t.ppf(0.975, 9) * expected)


def test_one_replica_has_the_window_interval_only():
    s = summarise([0.03], [0.02])
    assert s.source == "window" and s.dof == 3
    assert s.half_width == pytest.approx(t_quantile(3) * 0.02 * 0.03)
    assert math.isnan(summarise([0.03], [math.nan]).half_width)


def test_the_interval_covers_the_true_mean_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    draws = rng.normal(0.03, 0.002, size=(4000, 4))
    covered = [abs(summarise(d, [0.0] * 4).mean - 0.03) <= summarise(d, [0.0] * 4).half_width
               for d in draws]
    assert np.mean(covered) == pytest.approx(0.95, abs=0.01)


def test_two_groups_far_apart_are_bimodal_one_spread_is_not():
    two = [0.0300, 0.0302, 0.0301, 0.0240, 0.0242]
    assert bimodal(two, [0.002] * 5)
    verdict = regime_verdict(["confined"] * 5, two, [0.002] * 5)
    assert verdict == "ambiguous: n bimodal: 2 near 0.0241, 3 near 0.0301"
    rng = np.random.default_rng(1)
    unimodal = [bimodal(rng.normal(0.03, 0.001, 8), [0.01] * 8) for _ in range(200)]
    assert sum(unimodal) == 0
    # two far-apart groups whose windows are as noisy as the gap are not told apart
    assert not bimodal(two, [0.2] * 5)
    assert not bimodal([0.03, 0.02], [0.0, 0.0])   # two values: no spread to judge by
    # one replica apart is an outlier, not a mode
    assert not bimodal([0.0300, 0.0301, 0.0302, 0.0240], [0.002] * 4)
    assert not bimodal([0.0300, 0.0301, 0.0240], [0.0] * 3)


@pytest.mark.parametrize("count", [4, 6, 8])
def test_a_few_replicas_of_one_mode_are_rarely_called_bimodal(count):
    """Normal scatter of one mode is called bimodal in about FALSE_ALARM of ensembles at
    every B (a fixed 4 x pooled-deviation gap called 10 % of 4-replica ensembles so), while
    two modes 20 % apart with 1 % scatter are still found."""
    from sphks.calibration.ensemble import FALSE_ALARM, GAP_FACTOR, gap_factor

    rng = np.random.default_rng(7)   # other draws than gap_factor's own
    calls = [bimodal(rng.normal(0.03, 0.0003, count), [0.0] * count) for _ in range(4000)]
    assert np.mean(calls) == pytest.approx(FALSE_ALARM, abs=0.006)
    assert gap_factor(count) >= GAP_FACTOR
    half = count // 2
    modes = np.concatenate([rng.normal(0.030, 0.0003, half),
                            rng.normal(0.036, 0.00036, count - half)])
    assert bimodal(modes, [0.0] * count)


def test_a_split_in_labels_whose_n_agree_is_one_flow_a_split_in_n_is_two():
    n = [0.030, 0.0301, 0.0302, 0.0299]
    assert regime_verdict(["confined"] * 4, n, [0.01] * 4) == "single"
    mixed = regime_verdict(["confined", "flushing", "confined", "confined"], n, [0.01] * 4)
    assert mixed == "mixed regimes: 3 confined, 1 flushing (n unimodal: one flow)"
    assert not Verdict.of(mixed).ambiguous
    # the quick cell's rows at e = 7.04 mm: 2 confined and 4 flushing replicas, one spread
    regimes = ["confined", "flushing", "flushing", "confined", "flushing", "flushing"]
    quick = [0.0331, 0.0337, 0.0340, 0.0345, 0.0342, 0.0344]
    assert not Verdict.of(regime_verdict(regimes, quick, [0.01] * 6)).ambiguous
    # two modes 20 % apart are two flows, whatever the labels say
    two = [0.030, 0.0301, 0.0362, 0.0360]
    for labels in (["confined"] * 4, ["confined", "confined", "flushing", "flushing"]):
        verdict = regime_verdict(labels, two, [0.001] * 4)
        assert Verdict.of(verdict).ambiguous and "n bimodal" in verdict, verdict
    assert regime_verdict(["confined", "confined", "flushing", "flushing"], two,
                          [0.001] * 4).startswith("ambiguous: 2 confined, 2 flushing; n bimodal")


def _confirmation(mean, half, verdict="single", target=0.02):
    return Confirmation(manning_n=mean, half_width=half, relative_half_width=half / mean,
                        relative_error=(mean - target) / target, replicas=4,
                        regime_verdict=verdict, steady=True)


@pytest.mark.parametrize("mean,half,verdict,problems", [
    (0.0202, 0.0004, "single", 0),                 # 1 % off, +-2 %: confirmed
    (0.0210, 0.0004, "single", 1),                 # 5 % off
    (0.0201, 0.0010, "single", 1),                 # +-5 %: not sure enough
    (0.0215, 0.0010, "single", 2),
    (0.0201, 0.0004, "ambiguous: 2 confined, 2 flushing", 1),
])
def test_confirmed_only_within_tolerance_and_with_a_narrow_interval(mean, half, verdict, problems):
    c = _confirmation(mean, half, verdict)
    assert len(confirmation_problems(c, 0.03)) == problems
    settings = Settings(target_n=0.02, elevation_bounds=(0.0, 0.01), spacing_bounds=(0.03, 0.05),
                        tolerance=0.03)
    it = Iterate(*([0] * 3 + [0.02] + [0.0] * 12 + ["none", 0.0, 0.0]))
    result = judge_confirmation(Result(settings, [it], RoughnessLayout(0.005, 0.04), 0.02, True,
                                       "converged: |n - target| / target = 0.00% < 3%",
                                       confirmation=c))
    assert result.converged == (problems == 0)
    # a failed confirmation never reads as a plain "converged"
    assert result.status.startswith("converged and confirmed" if problems == 0 else
                                    "not confirmed: the iterates converged but")
    assert f"{mean:.5g}" in result.status


def _state(n=50):
    rng = np.random.default_rng(2)
    x = jnp.asarray(np.c_[rng.uniform(0, 0.16, n), rng.uniform(0.01, 0.1, n)])
    return State(position=x, velocity=jnp.zeros_like(x).at[:, 0].set(0.7),
                 density=jnp.full(n, 1000.0), mass=jnp.full(n, 0.1),
                 acceleration=jnp.zeros_like(x), density_rate=jnp.zeros(n),
                 wall_acceleration=jnp.zeros_like(x), wall_impulse=jnp.zeros(2),
                 time=jnp.asarray(0.0), step=jnp.asarray(0))


def test_replicas_are_seeded_small_perturbations():
    state = _state()
    a = replicas(state, 3, seed=5, spacing=0.01, length=0.16)
    b = replicas(state, 3, seed=5, spacing=0.01, length=0.16)
    c = replicas(state, 3, seed=6, spacing=0.01, length=0.16)
    np.testing.assert_array_equal(a.position, b.position)          # reproducible
    assert not np.allclose(a.position[1], c.position[1])            # the seed matters
    np.testing.assert_array_equal(a.position[0], state.position)    # replica 0: unperturbed
    moved = np.array(a.position[1:] - state.position)
    moved[..., 0] = (moved[..., 0] + 0.08) % 0.16 - 0.08            # across the period
    assert np.std(moved) == pytest.approx(POSITION_NOISE * 0.01, rel=0.2)
    assert np.all((a.position[..., 0] >= 0) & (a.position[..., 0] < 0.16))
    assert not np.allclose(a.position[1], a.position[2])
    dv = np.asarray(a.velocity[1:] - state.velocity)
    assert np.std(dv) == pytest.approx(0.01 * 0.7, rel=0.2)
    later = perturb(state, 4, seed=5, spacing=0.01, length=0.16)    # offset replicas differ
    assert not np.allclose(later.position, a.position[1])


def test_an_ensembles_warm_start_is_saved_and_read_back_for_resume(tmp_path):
    """``--resume`` of an ensemble: the warm starts are the replicas' stacked states,
    without a neighbour list (every batch allocates its own)."""
    import jax

    from sphks.calibration.report import write_progress
    from sphks.io.calibration_report import read_progress

    state = _state()
    stacked = replicas(state, 3, seed=1, spacing=0.01, length=0.16)
    settings = Settings(target_n=0.02, elevation_bounds=(0.0, 0.01), spacing_bounds=(0.03, 0.05))
    path = write_progress(str(tmp_path / "cal.h5"), settings, [], {
        "calls": "[]", "iterates": 1, "warm": {"current": (0.008, 0.04, stacked, None)}})
    template = jax.tree_util.tree_map(lambda x: jnp.stack([x] * 3), state)
    back = read_progress(path, template, allocate=lambda s: pytest.fail("no list to rebuild"))
    elevation, spacing, restored, nbrs = back["warm"]["current"]
    assert (elevation, spacing, nbrs) == (0.008, 0.04, None)
    np.testing.assert_array_equal(restored.position, stacked.position)
    np.testing.assert_array_equal(restored.velocity, stacked.velocity)


def test_the_iterate_line_shows_each_replica_and_the_verdict():
    from sphks.calibration.lines import _iterate_line

    it = Iterate(0, 0.008, 0.04, 0.0301, 0.003, 0.01, 0.03, 0.6, 0.1, 0.01, True, False,
                 math.nan, math.nan, "none", 12.0, 6.0, "confined", 0.5, 0.021,
                 (0.0300, 0.0310, 0.0295), "confined,flushing,confined",
                 "ambiguous: 2 confined, 1 flushing")
    line = _iterate_line(it, 0.03)
    assert "± 2.1% (95 %, 3 replicas: 0.0300 0.0310 0.0295; ambiguous: 2 confined, 1 flushing)" \
        in line
    single = it._replace(replica_regimes="confined,confined,confined", regime_verdict="single")
    assert "all confined" in _iterate_line(single, 0.03)


def test_the_adjoint_over_replicas_is_the_mean_of_each_replicas_ratio_of_means():
    """Synthetic windows: replica r's windows give drags f and df/de, df/ds; its gradient
    is n mean(df) / (2 mean(f)) (the Manning closure), the estimate the replicas' mean with
    t at B - 1 on their spread; a replica whose windows all overflowed is left out."""
    from sphks.calibration.gradient import Controls, replica_gradient

    windows = [   # per replica: (f, df/de, df/ds) per window
        [(10.0, 300.0, 100.0), (12.0, 500.0, 140.0)],
        [(11.0, 200.0, 90.0), (9.0, 260.0, 70.0)],
        [(10.0, 420.0, 130.0), (10.0, 380.0, 110.0)],
        [(10.0, math.inf, 1.0), (10.0, math.nan, 1.0)],   # every window overflowed
    ]
    n = 0.035
    g = replica_gradient([[(f, Controls(*map(jnp.asarray, (de, ds, 0.0, 0.0))))
                           for f, de, ds in w] for w in windows], n)
    expected = {name: [n * np.mean([x[i] for x in w]) / (2 * np.mean([x[0] for x in w]))
                       for w in windows[:3]]
                for i, name in ((1, "elevation"), (2, "spacing"))}
    assert g.dropped_replicas == 1 and len(g.replicas) == 3
    for name, values in expected.items():
        e = getattr(g, name)
        assert e.values == pytest.approx(values, rel=1e-12)
        assert e.mean == pytest.approx(np.mean(values), rel=1e-12)
        assert e.half_width == pytest.approx(
            stats.t.ppf(0.975, 2) * np.std(values, ddof=1) / math.sqrt(3), rel=1e-12)
        assert e.dof == 2 and e.source == "replicas"
    assert (g.dn_de, g.dn_ds) == (g.elevation.mean, g.spacing.mean)
