"""Wall laws: Lennard-Jones and Monaghan-Kos repulsion, and the Adami no-slip wall's state
(the formulas; the wall models that apply them are in ``physics.wall_models``).

Repulsive walls act on a fluid particle i from each boundary particle j in range; the
functions return accelerations (force per unit mass, m/s^2) per pair, with r_ij = x_i - x_j
pointing from the wall particle to the fluid particle. Pairs are (neighbour slot K,
particle n) arrays, vectors (d, K, n), component axis first.
"""

from __future__ import annotations

import jax.numpy as jnp

from .vectors import dot, norm2


def lennard_jones(r_ij, dist, strength, wall_range, p1, p2):
    """Monaghan (1994), the reference study's eq. 1, per unit mass (m/s^2).

    f = D [(r0/r)^p1 - (r0/r)^p2] r_ij / r^2 for r < r0, else 0. D in m^2/s^2, r0 in m.
    Pairs out of range are evaluated at r0 (zero force), so that their gradient is zero
    too: at the r of a far or coincident pair the power overflows, and the masked
    branch's inf would turn the reverse pass's zero cotangent into NaN.
    """
    in_range = dist < wall_range
    safe = jnp.where(in_range, dist, wall_range)
    log_ratio = jnp.log(wall_range / safe)
    magnitude = strength * (jnp.exp(p1 * log_ratio) - jnp.exp(p2 * log_ratio)) / safe**2
    return jnp.where(in_range, magnitude, 0.0) * r_ij


def monaghan_kos(r_ij, normal_j, velocity_i, sound_speed, h, wall_range, boundary_spacing):
    """Monaghan & Kos (1999), the reference study's eqs. 2-5, per unit mass (m/s^2).

    F = R(y) P(x) n with y = r_ij . n (normal distance), x the distance along the wall,
    q = y / (2 r0), R = A (1 - q)/sqrt(q) for 0 < q < 1, P = (1 + cos(pi x/dp))/2 for x < dp,
    A = (0.01 c0^2 + beta c0 v_n)/h with v_n = max(-v_i . n, 0) the approach speed
    (beta = 1 when approaching, 0 when separating).
    """
    y = dot(r_ij, normal_j)
    x = jnp.sqrt(norm2(r_ij - y * normal_j) + (1e-12 * wall_range) ** 2)
    q = y / (2.0 * wall_range)
    q_safe = jnp.clip(q, 1e-3, 1.0)
    approach = jnp.maximum(-dot(velocity_i, normal_j), 0.0)
    a = (0.01 * sound_speed**2 + sound_speed * approach) / h
    r_term = jnp.where((q > 0.0) & (q < 1.0), a * (1.0 - q_safe) / jnp.sqrt(q_safe), 0.0)
    p_term = jnp.where(x < boundary_spacing, 0.5 * (1.0 + jnp.cos(jnp.pi * x / boundary_spacing)), 0.0)
    return (r_term * p_term) * normal_j


def adami_wall_sums_terms(w_wf, pressure_f, density_f, velocity_f, r_wf, body_force):
    """Pair terms of the Adami et al. (2012) wall state, per wall particle w and fluid f.

    Returns the (K, n_wall)-shaped terms [W_wf, p_f W_wf + rho_f (g . r_wf) W_wf,
    v_f W_wf (d rows)] stacked on a first axis of length d + 2; their sums over the fluid
    neighbours (axis -2) are what ``adami_wall_state`` takes. Pairs with W = 0 add nothing.
    """
    head = dot(body_force, r_wf)  # g . r_wf
    return jnp.concatenate([w_wf[None], (w_wf * (pressure_f + density_f * head))[None],
                            w_wf * velocity_f])


# A wall particle whose fluid weight sum_f W_wf is below this fraction of W(0) counts as
# having no fluid neighbour. Such a sum comes from one fluid particle at the edge of the
# support (q = 2 - 1e-7 in the benchmark channel, W = 6e-26 1/m^2 in float32): the
# extrapolation's reverse pass divides by its square, which underflows to 0 in float32
# (0/0 = NaN with the fluid at rest, and NaN in every parameter the flow depends on).
# Below the floor, 1 - q/2 < 7e-4, so the wall particle's pair terms with that fluid
# particle, which grow as (1 - q/2)^3, are under 3e-10 of their peak: dropping its
# extrapolated pressure and velocity leaves the forward run as it was, well below float32
# rounding (the benchmark channel's 50-step state is bit for bit the same).
WEIGHT_FLOOR = 1e-12


def adami_wall_state(sums, self_weight):
    """Pressure (Pa) and no-slip velocity (m/s) of wall particles, Adami et al. (2012).

    From the sums over each wall particle's fluid neighbours of ``adami_wall_sums_terms``:
    p_w = [sum_f p_f W_wf + g . sum_f rho_f r_wf W_wf] / sum_f W_wf and
    v_w = -sum_f v_f W_wf / sum_f W_wf (a wall at rest: 2 v_wall - v_tilde).
    self_weight: the kernel's W(0) (1/m^d). A wall particle with no fluid neighbour, or
    with sum_f W_wf below ``WEIGHT_FLOOR`` W(0), gets p_w = 0, v_w = 0 (and a zero
    gradient). Returns p_w (n_wall,) and v_w (d, n_wall).
    """
    w_sum, pressure_sum, velocity_sum = sums[0], sums[1], sums[2:]
    has_fluid = w_sum > WEIGHT_FLOOR * self_weight
    safe = jnp.where(has_fluid, w_sum, 1.0)
    return (jnp.where(has_fluid, pressure_sum / safe, 0.0),
            jnp.where(has_fluid, -velocity_sum / safe, 0.0))
