"""Start-up plane Poiseuille flow against the series solution (Morris, Fox & Zhu 1997)."""

import numpy as np
import pytest

import sphks
from sphks.driver import run, steps_for
from sphks.validation import poiseuille_velocity

WIDTH, LENGTH, DX = 1.0, 0.2, 0.025
NU, FORCE = 0.1, 0.8          # m^2/s, m/s^2 -> u_max = F W^2 / (8 nu) = 1 m/s, Re = 10
U_MAX = FORCE * WIDTH**2 / (8 * NU)
TIMES = (0.3, 1.0, 2.0, 4.0)  # s; the viscous time W^2/(pi^2 nu) is 1 s


@pytest.fixture(scope="module")
def profiles():
    case = sphks.poiseuille(channel_width=WIDTH, length=LENGTH, spacing=DX, body_force=FORCE,
                            model=sphks.Model(wall="no_slip", viscosity="laminar"),
                            options=sphks.PhysicsOptions(kinematic_viscosity=NU))
    offset = dict(case.info)["origin_offset"]
    snapshots = []

    def record(report):
        s = report.state
        snapshots.append((float(s.time), np.asarray(s.position)[:, -1] - offset[-1],
                          np.asarray(s.velocity)))

    n_chunks, per_chunk = steps_for(case, TIMES[-1], 50)
    run(case, n_chunks, per_chunk, on_chunk=record)
    return snapshots


@pytest.mark.parametrize("t", TIMES)
def test_profile_matches_series_solution(profiles, t):
    time, z, velocity = min(profiles, key=lambda s: abs(s[0] - t))
    exact = poiseuille_velocity(z, time, WIDTH, FORCE, NU)
    l2 = np.sqrt(np.mean((velocity[:, 0] - exact) ** 2))
    assert l2 < 0.02 * U_MAX, f"t = {time:.3f} s: L2 error {l2 / U_MAX:.4f} u_max"
    assert np.abs(velocity[:, 1]).max() < 0.01 * U_MAX  # no cross-flow


def test_series_solution_is_the_steady_parabola_at_late_times():
    z = np.linspace(0, WIDTH, 11)
    np.testing.assert_allclose(poiseuille_velocity(z, 100.0, WIDTH, FORCE, NU),
                               FORCE * z * (WIDTH - z) / (2 * NU), atol=1e-12)
    np.testing.assert_allclose(poiseuille_velocity(z, 0.0, WIDTH, FORCE, NU), 0.0, atol=2e-6)
