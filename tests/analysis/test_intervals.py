"""The 95 % intervals cover the truth at their nominal rate in a seeded Monte Carlo.

Margin: 3 binomial standard deviations of the observed rate over the trials,
3 sqrt(0.95 x 0.05 / n): 4.6 % for 200 trials. A rate outside it would happen by
chance once in 370 runs of a correct interval; an interval a third too narrow (81 %
coverage) or twice too wide (99.99 %) falls outside it.
"""

import numpy as np
import pytest

from sphks.analysis.channel_run import analyze_channel
from sphks.analysis.intervals import Interval, block_interval, loglaw_fit_intervals, student_t
from sphks.analysis.loglaw import fit_log_law

KAPPA, G = 0.41, 9.81
H, S = 0.3, 0.01
U_STAR = np.sqrt(G * H * S)
KS, D = 0.004, 0.02
Z = np.linspace(D + 0.02, 0.9 * H, 27)
TRIALS = 200
MARGIN = 3.0 * np.sqrt(0.95 * 0.05 / TRIALS)


def log_law(z):
    return U_STAR / KAPPA * np.log((z - D) / KS) + 8.5 * U_STAR


@pytest.mark.parametrize("fitted", [False, True])
def test_fit_intervals_cover_at_their_nominal_rate(fitted):
    rng = np.random.default_rng(2026)
    truth = {"ks": KS, "zero_plane_displacement": D, "friction_velocity": U_STAR}
    covered = {}
    for _ in range(TRIALS):
        u = log_law(Z) + 0.02 * rng.standard_normal(Z.size)   # 2 cm/s on 1.3-2.3 m/s
        fit = fit_log_law(Z, u, friction_velocity=None if fitted else U_STAR)
        intervals = loglaw_fit_intervals(Z, u, fit, friction_velocity_fitted=fitted)
        for name, interval in intervals.items():
            covered[name] = covered.get(name, 0) + interval.covers(truth[name])
    assert set(covered) == ({"ks", "zero_plane_displacement", "friction_velocity"} if fitted
                            else {"ks", "zero_plane_displacement"})
    for name, count in covered.items():
        assert abs(count / TRIALS - 0.95) <= MARGIN, (name, count / TRIALS)


def test_block_intervals_cover_at_their_nominal_rate():
    """Four blocks of Gaussian values: the batch-means t interval (3 degrees of freedom)."""
    rng = np.random.default_rng(18)
    linear = logarithmic = 0
    for _ in range(TRIALS):
        blocks = 0.013 + 0.001 * rng.standard_normal(4)
        linear += block_interval(blocks.mean(), blocks).covers(0.013)
        ks_blocks = KS * np.exp(0.3 * rng.standard_normal(4))
        estimate = float(np.exp(np.log(ks_blocks).mean()))
        logarithmic += block_interval(estimate, ks_blocks, logarithmic=True).covers(KS)
    assert abs(linear / TRIALS - 0.95) <= MARGIN
    assert abs(logarithmic / TRIALS - 0.95) <= MARGIN


def test_channel_table_block_intervals_cover_the_imposed_flow():
    """Snapshots of a log-law channel with particle noise: the table's block intervals
    on ks, d and n cover the imposed ks, d and the noise-free n at the nominal rate."""
    rng = np.random.default_rng(7)
    dx, length, n_snap = 0.01, 0.16, 8
    xs = (np.arange(round(length / dx)) + 0.5) * dx
    zs = np.arange(D + 0.005, H, dx)
    grid = np.stack(np.meshgrid(xs, zs, indexing="ij"), -1).reshape(-1, 2)
    surface = grid[:, 1].max() + 0.5 * dx
    # the table sets u* = sqrt(g R S), R = H in 2D: H the surface depth (depth="surface")
    u_star = np.sqrt(G * surface * S)
    u_true = u_star / KAPPA * np.log((grid[:, 1] - D) / KS) + 8.5 * u_star
    n_true = surface ** (2 / 3) * np.sqrt(S) / u_true.mean()
    mass = np.full(len(grid), 1000.0 * dx**2)
    position = np.repeat(grid[None], n_snap, axis=0)
    wall_force = np.tile([-mass.sum() * G * S, mass.sum() * G], (n_snap, 1))
    time = np.linspace(10.0, 11.0, n_snap)
    covered = {"ks_fit": 0, "zero_plane_displacement": 0, "manning_n": 0}
    truth = {"ks_fit": KS, "zero_plane_displacement": D, "manning_n": n_true}
    trials = 120
    for _ in range(trials):
        velocity = np.zeros_like(position)
        velocity[..., 0] = u_true + 0.1 * rng.standard_normal((n_snap, len(grid)))
        table = analyze_channel(time, position, velocity, mass, wall_force, slope=S,
                                length=length, spacing=dx, window=1.0, depth="surface")
        assert table["profile_shape"] == "log-law"
        for key in covered:
            covered[key] += table[f"{key}_blocks_low"] <= truth[key] <= table[f"{key}_blocks_high"]
    margin = 3.0 * np.sqrt(0.95 * 0.05 / trials)
    for key, count in covered.items():
        assert abs(count / trials - 0.95) <= margin, (key, count / trials)


def test_interval_helpers():
    assert student_t(0.95, 1000) == pytest.approx(1.962, abs=1e-3)
    assert student_t(0.95, 3) == pytest.approx(3.182, abs=1e-3)
    assert block_interval(1.0, [1.0]) is None                       # one block: none
    assert block_interval(1.0, [1.0, -1.0], logarithmic=True) is None
    # two blocks 1 and 3: s_B = sqrt(2), half-width t(1) s_B / sqrt(2) = 12.706
    iv = block_interval(2.0, [1.0, 3.0])
    assert iv.high - 2.0 == pytest.approx(12.706, abs=1e-3)
    assert iv.low == pytest.approx(2.0 - 12.706, abs=1e-3)
    assert isinstance(iv, Interval) and iv.level == 0.95
