"""analyze_channel on synthetic uniform flow with a known log-law profile and force balance."""

import numpy as np
import pytest

from sphks.analysis.channel_run import analyze_channel, steady_state
from sphks.analysis.hydraulics import manning_n

KAPPA, G, RHO = 0.41, 9.81, 1000.0
DX, LENGTH, H, S = 0.01, 0.32, 0.2, 0.01
KS, D = 0.003, 0.02


def synthetic_run(n_snapshots=10, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    xs = (np.arange(round(LENGTH / DX)) + 0.5) * DX
    zs = D + 0.01 + np.arange(round((H - D - 0.01) / DX)) * DX + 0.5 * DX
    zs = zs[zs < H]
    grid = np.stack(np.meshgrid(xs, zs, indexing="ij"), -1).reshape(-1, 2)
    u_star = np.sqrt(G * H * S)
    u = u_star / KAPPA * np.log((grid[:, 1] - D) / KS) + 8.5 * u_star
    mass = np.full(len(grid), RHO * DX**2)
    position = np.repeat(grid[None], n_snapshots, axis=0)
    velocity = np.zeros_like(position)
    velocity[..., 0] = u * (1 + noise * rng.standard_normal((n_snapshots, len(grid))))
    weight = mass.sum() * G
    wall_force = np.tile([-weight * S, weight], (n_snapshots, 1))  # uniform-flow balance
    time = np.linspace(10.0, 11.0, n_snapshots)
    return time, position, velocity, mass, wall_force, u_star


def test_recovers_the_imposed_flow():
    time, position, velocity, mass, wall_force, u_star = synthetic_run()
    top = position[0, :, 1].max() + 0.5 * DX
    # the imposed log law's u* is sqrt(g H S) with the surface depth H: measured with it
    r = analyze_channel(time, position, velocity, mass, wall_force, slope=S, length=LENGTH,
                        spacing=DX, window=1.0, depth="surface")
    assert r["depth"] == pytest.approx(top, abs=1e-9)
    # the lattice holds one particle per DX^2 of its rows, from z = D + 0.01 up
    rows = position.shape[1] / round(LENGTH / DX)
    assert r["volume_depth"] == pytest.approx(rows * DX, rel=1e-9)
    assert r["dilation"] == pytest.approx(top / (rows * DX), rel=1e-9)
    v = float(np.mean(velocity[0, :, 0]))
    assert r["manning_n_volume"] == pytest.approx(float(manning_n(rows * DX, S, v)))
    # the unit discharge is the volume flux: sum(m u) / (rho0 L), whatever the surface does
    flux = float((mass * velocity[:, :, 0]).sum(axis=1).mean()) / (RHO * LENGTH)
    assert r["unit_discharge"] == pytest.approx(flux, rel=1e-9)
    assert r["bulk_velocity"] == pytest.approx(v)
    assert r["manning_n"] == pytest.approx(float(manning_n(top, S, v)))
    assert r["friction_velocity"] == pytest.approx(np.sqrt(G * top * S))
    # the fluid's weight component balanced by the bed: S_f = S, whatever the surface does
    assert r["energy_slope"] == pytest.approx(S, rel=1e-9)
    assert r["zero_plane_displacement"] == pytest.approx(D, abs=2e-3)
    assert r["profile_shape"] == "log-law"
    assert r["steady"] and r["velocity_drift"] < 1e-12
    assert r["froude"] == pytest.approx(v / np.sqrt(G * top))
    assert r["regime"] == "supercritical"  # V/u* = 16 at u* = 0.14 m/s: V = 2.2 m/s, Fr = 1.6


def test_noisy_profile_still_fits_and_drift_detects_acceleration():
    time, position, velocity, mass, wall_force, _ = synthetic_run(noise=0.06)
    r = analyze_channel(time, position, velocity, mass, wall_force, slope=S, length=LENGTH,
                        spacing=DX)
    assert r["profile_shape"] == "log-law"
    assert abs(r["zero_plane_displacement"] - D) < 0.01
    accelerating = steady_state(time, 1.0 + 0.1 * (time - time[0]), np.ones_like(time))
    assert not accelerating.steady and accelerating.velocity_drift == pytest.approx(0.1 / 1.05, rel=0.01)


def test_bed_shear_comes_from_the_impulse_when_given():
    time, position, velocity, mass, wall_force, _ = synthetic_run()
    impulse = np.outer(time - time[0], wall_force[0])        # a constant force, integrated
    garbage = np.zeros_like(wall_force)                       # instantaneous values ignored
    r = analyze_channel(time, position, velocity, mass, garbage, slope=S, length=LENGTH,
                        spacing=DX, window=1.0, wall_impulse=impulse + 5.0)
    assert r["energy_slope"] == pytest.approx(S, rel=1e-9)


def test_the_wall_laws_share_of_the_bed_shear_is_reported_beside_the_rest():
    time, position, velocity, mass, wall_force, _ = synthetic_run()
    impulse = np.outer(time - time[0], wall_force[0])
    r = analyze_channel(time, position, velocity, mass, wall_force, slope=S, length=LENGTH,
                        spacing=DX, window=1.0, wall_impulse=impulse,
                        shear_impulse=0.25 * impulse + 1.0)   # the law: a quarter of it
    assert r["wall_law_shear_stress"] == pytest.approx(0.25 * r["bed_shear_stress"], rel=1e-9)
    assert (r["wall_law_shear_stress"] + r["rows_and_repulsion_shear_stress"]
            == pytest.approx(r["bed_shear_stress"], rel=1e-12))
    alone = analyze_channel(time, position, velocity, mass, wall_force, slope=S,
                            length=LENGTH, spacing=DX, window=1.0, wall_impulse=impulse)
    assert alone["wall_law_shear_stress"] is None
    assert alone["rows_and_repulsion_shear_stress"] is None


def test_volume_depth_mode_uses_the_depth_the_mass_fills():
    """The volume depth is the default (the calibration's); the surface depth on request."""
    time, position, velocity, mass, wall_force, _ = synthetic_run()
    surface = analyze_channel(time, position, velocity, mass, wall_force, slope=S,
                              length=LENGTH, spacing=DX, window=1.0, depth="surface")
    volume = analyze_channel(time, position, velocity, mass, wall_force, slope=S,
                             length=LENGTH, spacing=DX, window=1.0)
    h_vol = mass.sum() / (RHO * LENGTH)
    v = surface["bulk_velocity"]
    assert volume["reference_depth"] == "volume" and surface["reference_depth"] == "surface"
    # the surface and volume depths are reported the same way in both modes
    assert volume["depth"] == surface["depth"] and volume["volume_depth"] == pytest.approx(h_vol)
    assert volume["hydraulic_radius"] == pytest.approx(h_vol, rel=1e-9)
    assert volume["manning_n"] == pytest.approx(float(manning_n(h_vol, S, v)), rel=1e-9)
    assert volume["manning_n"] == pytest.approx(surface["manning_n_volume"], rel=1e-12)
    assert volume["manning_n_surface"] == pytest.approx(surface["manning_n"], rel=1e-12)
    assert volume["friction_velocity"] == pytest.approx(np.sqrt(G * h_vol * S), rel=1e-9)
    assert volume["froude"] == pytest.approx(v / np.sqrt(G * h_vol), rel=1e-9)
    # the bed balances the whole weight: with R = H_vol the energy slope is S exactly
    assert volume["energy_slope"] == pytest.approx(S, rel=1e-9)
    with pytest.raises(ValueError, match="depth must be one of"):
        analyze_channel(time, position, velocity, mass, wall_force, slope=S, length=LENGTH,
                        spacing=DX, depth="bed")


def test_fits_start_at_the_roughness_layer_top():
    """Fluid trapped between rows (at rest below the crest) is not part of the log law: with
    the layer's top as ``fit_from`` the default band leaves it out and the imposed ks, d
    come back; fitted from the bed the same profile gives a wrong d and a poor fit."""
    time, position, velocity, mass, wall_force, _ = synthetic_run()
    xs = (np.arange(round(LENGTH / DX)) + 0.5) * DX
    trapped = np.stack([xs, np.full_like(xs, 0.5 * DX)], axis=-1)   # one layer at rest
    position = np.concatenate([np.repeat(trapped[None], len(time), axis=0), position], axis=1)
    velocity = np.concatenate([np.zeros((len(time), len(xs), 2)), velocity], axis=1)
    mass = np.concatenate([np.full(len(xs), mass[0]), mass])
    kwargs = dict(slope=S, length=LENGTH, spacing=DX, window=1.0, depth="surface")
    above = analyze_channel(time, position, velocity, mass, wall_force, fit_from=D + 0.01,
                            **kwargs)
    from_bed = analyze_channel(time, position, velocity, mass, wall_force, **kwargs)
    assert above["zero_plane_displacement"] == pytest.approx(D, abs=2e-3)
    assert above["ks_fit"] == pytest.approx(KS, rel=0.05)
    assert above["profile_shape"] == "log-law" and above["loglaw_r_squared"] > 0.999
    # from the bed, d is dragged below the trapped layer (5 mm instead of 20) and the
    # residual is 5 cm/s instead of round-off
    assert from_bed["zero_plane_displacement"] < 0.5 * D
    assert from_bed["loglaw_rms"] > 0.02 > 1e6 * above["loglaw_rms"]
