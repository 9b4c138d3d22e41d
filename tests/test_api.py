"""The Python API mirrors the CLI: build, simulate, analyze."""

import jax.numpy as jnp

import sphks
from sphks.geometry import preset


def test_channel_simulate_analyze(tmp_path):
    case = sphks.channel(length=0.32, depth=0.1, slope=0.01, spacing=0.02, initial_velocity=0.5,
                         roughness=preset("R1"), model=sphks.Model(wall="lennard_jones"),
                         options=sphks.PhysicsOptions(alpha=0.02))
    out = tmp_path / "channel.h5"
    state = sphks.simulate(case, 0.03, steps_per_chunk=20, output=str(out))
    assert state.position.shape == case.state.position.shape
    assert state.position.dtype == jnp.float32
    result = sphks.analyze(str(out))
    assert 0.05 < result["depth"] < 0.15
    assert result["bed_slope"] == 0.01
    assert result["manning_n"] > 0 and result["bulk_velocity"] > 0
