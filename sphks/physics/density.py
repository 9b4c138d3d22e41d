"""Density evolution: the continuity equation, density diffusion, density summation.

All per-pair functions take arrays over (neighbour slot k, particle i), shape (K, n),
and return the contribution of neighbour k to particle i; the caller masks and sums over
k. A particle's own values (density_i, ...) are (n,) arrays, which broadcast against
them. Vectors carry their component axis first, shape (d, K, n) (structure of arrays,
which XLA vectorises best). Conventions: r_ij = x_i - x_j (m), v_ij = v_i - v_j (m/s),
grad_w = grad_i W(r_ij) (1/m^(d+1)).
"""

from __future__ import annotations

from .vectors import dot


def continuity_rate(density_i, volume_j, v_ij, grad_w):
    """drho_i/dt = rho_i sum_j V_j v_ij . grad_i W_ij (kg/m^3/s), per pair."""
    return density_i * volume_j * dot(v_ij, grad_w)


def hydrostatic_density_difference(r_ij, hydrostatic_gravity, rest_density, sound_speed):
    """rho^H_j - rho^H_i of a still column under ``hydrostatic_gravity`` (Fourtakas et al. 2019).

    p^H_j - p^H_i = -rho0 g . r_ij, and the Tait law to first order in p/B gives
    rho^H_j - rho^H_i = (p^H_j - p^H_i) / c0^2 (the exact power law differs by a fraction
    (gamma - 1)/(2 gamma) dp/B of this, under 1e-3 for any pair at Mach 0.1, and costs a
    log and an exp per pair). ``hydrostatic_gravity`` has shape (d,).
    """
    g_dot_r = sum(hydrostatic_gravity[k] * r_ij[k] for k in range(r_ij.shape[0]))
    return -(rest_density / sound_speed**2) * g_dot_r


def diffusion_rate(density_i, density_j, volume_j, r_dot_grad_over_r2, delta, h, sound_speed,
                   hydrostatic_difference=None):
    """delta h c0 sum_j V_j 2 psi_ij (r_ij . grad W)/(r^2 + eta^2), per pair (kg/m^3/s).

    psi_ij = rho_i - rho_j (Molteni & Colagrossi 2009); with ``hydrostatic_difference``
    (rho^H_j - rho^H_i) only the dynamic part diffuses (Fourtakas et al. 2019), so a still
    column stays still.
    """
    psi = density_i - density_j
    if hydrostatic_difference is not None:
        psi = psi + hydrostatic_difference
    return delta * h * sound_speed * 2.0 * psi * volume_j * r_dot_grad_over_r2


def summation_density(neighbour_sum, self_mass, self_w):
    """rho_i = m_i W(0) + sum_j m_j W_ij (kg/m^3), given the neighbours' sum_j m_j W_ij."""
    return self_mass * self_w + neighbour_sum
