"""Repulsive walls hold a violent impact: no fluid particle crosses the bed or side walls."""

import numpy as np
import pytest

import sphks
from sphks.driver import run, steps_for

WIDTH, BLOCK, DROP, DX = 0.3, 0.06, 0.2, 0.01
END = 0.45  # s: impact at sqrt(2 DROP / g) = 0.2 s at 2 m/s, then the splash


@pytest.fixture(scope="module", params=["lennard_jones", "monaghan_kos"])
def impact(request):
    case = sphks.falling_block(width=WIDTH, block_width=BLOCK, block_height=BLOCK,
                               drop_height=DROP, spacing=DX,
                               model=sphks.Model(wall=request.param, viscosity="artificial"),
                               options=sphks.PhysicsOptions(alpha=0.05))
    offset = np.asarray(dict(case.info)["origin_offset"])
    history = []

    def record(report):
        history.append((float(report.state.time), np.asarray(report.state.position) - offset,
                        np.asarray(report.state.velocity)))

    n_chunks, per_chunk = steps_for(case, END, 20)
    run(case, n_chunks, per_chunk, on_chunk=record)
    return request.param, history


def test_no_particle_crosses_a_wall(impact):
    wall, history = impact
    crossings = sum(int(np.sum((x[:, 1] < 0.0) | (x[:, 0] < 0.0) | (x[:, 0] > WIDTH)))
                    for _, x, _ in history)
    assert crossings == 0, f"{wall}: {crossings} particle-snapshots beyond a wall"


def test_the_block_really_hits_the_bed(impact):
    wall, history = impact
    fastest = max(np.abs(v[:, 1]).max() for _, _, v in history)
    lowest = min(x[:, 1].min() for _, x, _ in history)
    assert fastest > 0.8 * np.sqrt(2 * 9.81 * DROP)   # it fell at the free-fall speed
    assert lowest < 1.5 * DX                           # and reached the wall's range
    t, x, v = history[-1]
    assert np.mean(v[:, 1]) > -0.5                     # and was stopped
