"""Turbulence closures: SPS Smagorinsky (Dalrymple & Rogers 2006) and a mixing-length eddy viscosity.

Both start from the SPH velocity gradient of each fluid particle,
    G_i[a, b] = d v_a / d x_b = sum_j V_j (v_j - v_i)_a (grad_i W_ij)_b,
its strain rate S = (G + G^T)/2 and |S| = sqrt(2 S:S) (1/s). Tensors are (d, d, n).

- SPS: nu_t = (Cs Delta)^2 |S| and the sub-particle stress
  tau/rho = 2 nu_t S - (2/3) C_I Delta^2 |S|^2 I, enters the momentum equation in the
  symmetric form sum_j m_j (tau_i/rho_i^2 + tau_j/rho_j^2) . grad_i W_ij (momentum
  conserving). The SPS kinetic energy k is absorbed into the pressure, as is usual in
  WCSPH. Cs = 0.12, C_I = 0.0066, Delta = the particle spacing.
- Mixing length: nu_t = l_m^2 |S| with l_m = min(kappa (z - z_bed), l_cap): growing with
  the distance from the bed and capped in the outer layer (the closure 2D depth-resolved
  SPH models of rough open channels use to obtain the log law, Kazemi et al. 2017). It
  enters through the laminar viscous term with nu + (nu_t,i + nu_t,j)/2.
"""

from __future__ import annotations

import jax.numpy as jnp

KARMAN = 0.41


def velocity_gradient(volume_j, v_ji, grad_w, mask):
    """G[a, b, i] = sum_j V_j (v_j - v_i)_a (grad_i W)_b over the masked pairs ((d, d, n), 1/s)."""
    weight = jnp.where(mask, volume_j, 0.0)
    d = v_ji.shape[0]
    return jnp.stack([jnp.stack([jnp.sum(weight * v_ji[a] * grad_w[b], axis=-1)
                                 for b in range(d)]) for a in range(d)])


def strain_rate(gradient):
    """S = (G + G^T) / 2 and |S| = sqrt(2 S:S)."""
    s = 0.5 * (gradient + jnp.swapaxes(gradient, 0, 1))
    d = s.shape[0]
    contraction = sum(s[a, b] ** 2 for a in range(d) for b in range(d))
    # sqrt'(0) is infinite: at exactly zero strain (a uniform flow) the gradient of |S|
    # would be inf * 0 = NaN; the double where keeps |S| = 0 there with a zero derivative.
    positive = contraction > 0.0
    return s, jnp.where(positive, jnp.sqrt(2.0 * jnp.where(positive, contraction, 1.0)), 0.0)


def smagorinsky_viscosity(strain_magnitude, smagorinsky, filter_width):
    """nu_t = (Cs Delta)^2 |S| (m^2/s)."""
    return (smagorinsky * filter_width) ** 2 * strain_magnitude


def mixing_length_viscosity(strain_magnitude, height_above_bed, cap, kappa=KARMAN):
    """nu_t = min(kappa z, l_cap)^2 |S| (m^2/s), z the height above the bed (m)."""
    length = jnp.minimum(kappa * jnp.maximum(height_above_bed, 0.0), cap)
    return length**2 * strain_magnitude


def sps_stress_over_density(strain, strain_magnitude, eddy_viscosity, blin, filter_width):
    """tau / rho = 2 nu_t S - (2/3) C_I Delta^2 |S|^2 I ((d, d, n), m^2/s^2)."""
    d = strain.shape[0]
    isotropic = (2.0 / 3.0) * blin * filter_width**2 * strain_magnitude**2
    eye = jnp.eye(d, dtype=strain.dtype)[:, :, None]
    return 2.0 * eddy_viscosity * strain - isotropic * eye
