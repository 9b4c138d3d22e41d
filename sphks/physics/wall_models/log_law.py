"""A log-law wall function: the turbulent wall stress of a wall of equivalent sand roughness
k_s, applied by the boundary particles to the fluid next to them.

The law (wall at rest, y the distance from the wall, u the tangential velocity there):

    u / u* = (1 / kappa) ln(y / z0),   z0 = k_s / 30 + nu / (9 u*),   tau_w = rho u*^2,

the hydraulic roughness length z0 of Christoffersen & Jonsson (1985, Ocean Eng. 12,
387-423), the sum of Nikuradse's rough-wall length k_s / 30 (u/u* = (1/kappa)
ln(30 y / k_s)) and the smooth-wall one nu / (9 u*) (u/u* = (1/kappa) ln(9 y u* / nu),
E = 9 of Launder & Spalding 1974), a Colebrook-White style blend of the two regimes: the
smooth law as k_s -> 0, the rough one for k_s u* / nu >> 3. kappa = 0.41. u* is found by
``ITERATIONS`` fixed-point iterations of u* = kappa u / ln(y / z0(u*)) (contraction
factor about 1 / ln(y / z0) < 0.5). Two limits keep it finite: ln(y / z0) >= ``LOG_MIN``
(the law saturates for k_s > 30 y / e, about 11 y: roughness taller than the first
fluid layers), and tau_w >= rho nu u / y (the viscous sublayer's stress, the larger of
the two is taken, which is the switch of a standard wall function at y+ ~ 11).

How it acts (``LogLawShear``): each wall particle w reads the fluid within the kernel's
support, mass-weighted by W: S_w = sum_f m_f W_wf, the mean height y_w = sum_f m_f W_wf
y_f / S_w above its plane (y_f = (x_f - x_w) . n_w, n_w its unit normal) and the mean
tangential velocity u_w = sum_f m_f W_wf u_t,f / S_w (u_t = v - (v . n_w) n_w). The law
gives tau_w at (y_w, |u_w|); the wall particle stands for an area dA = dp^(d-1) of wall
(dp: ``Params.boundary_spacing``; a length in 2D, per unit depth), so it exerts the force
-tau_w dA u_w / |u_w| on the fluid, distributed as the acceleration

    a_fw = -k_w W_fw u_t,f,   k_w = (tau_w / |u_w|) dA / S_w  (m^d / s),

whose mass-weighted sum over the fluid is exactly that force. tau_w / |u_w| =
rho0 max(kappa^2 |u_w| / ln(y_w / z0)^2, nu / y_w) is formed without dividing by |u_w|,
so a fluid at rest feels none and the gradient stays finite. Its pairs are wall pairs,
so the force is counted in ``State.wall_impulse`` (the analysis' wall drag), and once more
on its own in ``State.shear_impulse`` (the law's share of it). It acts on
every boundary particle with fluid in reach (the bed, side walls in 3D and the roughness
rows' particles alike), with the normal ``Boundary.normal`` each one carries. A model of
its own adds no repulsion: it is meant to be combined with one
(``combined(NormalLennardJones(), LogLawShear())``, registered as "lennard_jones+log_law":
the repulsion along each wall particle's normal only, so that the law is the wall's only
shear stress and n does not depend on the Lennard-Jones D).

Params: wall_roughness k_s (m, differentiable), kinematic_viscosity nu (m^2/s),
rest_density rho0 (kg/m^3), smoothing_length h (m), boundary_spacing dp (m).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from ..kernels import kernel as make_kernel
from ..pairs import named_table
from ..vectors import dot, norm2
from .base import WallModel, WallState

KAPPA = 0.41
"""von Karman's constant."""
SMOOTH_E = 9.0
"""The smooth-wall constant E of u+ = (1/kappa) ln(E y+) (Launder & Spalding 1974)."""
NIKURADSE = 30.0
"""k_s / z0 of a fully rough wall (Nikuradse: u/u* = 8.5 + (1/kappa) ln(y/k_s))."""
ITERATIONS = 12
"""Fixed-point iterations for u* (each divides the error by ln(y/z0), about 3-10: float64 round-off)."""
LOG_MIN = 1.0
"""The smallest ln(y / z0) the law uses (there tau_w = rho (kappa u)^2)."""
HEIGHT_MIN = 0.1
"""The smallest mean height y_w the law uses, in smoothing lengths h."""
SPEED_FLOOR2 = 1e-18
"""(m/s)^2 added under |u| (a finite gradient at rest)."""


def friction_velocity(speed, height, roughness, nu):
    """u* (m/s) of the blended law at tangential speed ``speed`` (m/s, > 0) and wall
    distance ``height`` (m), roughness k_s ``roughness`` (m), viscosity ``nu`` (m^2/s);
    and the ln(y / z0) it used (at least ``LOG_MIN``). Arrays broadcast."""
    log = jnp.full(jnp.broadcast_shapes(jnp.shape(speed), jnp.shape(height)), 10.0,
                   jnp.result_type(speed, height))
    for _ in range(ITERATIONS):
        u_star = KAPPA * speed / log
        z0 = roughness / NIKURADSE + nu / (SMOOTH_E * u_star)
        log = jnp.maximum(jnp.log(height / z0), LOG_MIN)
    return KAPPA * speed / log, log


def stress_per_speed(speed, height, roughness, nu, rho):
    """tau_w / |u| (kg/m^2/s): rho max(kappa^2 |u| / ln(y/z0)^2, nu / y) (see the module)."""
    _, log = friction_velocity(speed, height, roughness, nu)
    return rho * jnp.maximum(KAPPA**2 * speed / log**2, nu / height)


def wall_stress(speed, height, roughness, nu, rho):
    """tau_w (Pa) of the law at tangential speed |u| (m/s) and wall distance y (m)."""
    return stress_per_speed(speed, height, roughness, nu, rho) * speed


def uniform_flow_velocity(roughness, depth, slope, nu, gravity=9.81):
    """The depth-averaged velocity (m/s) of uniform flow of depth ``depth`` (m) on slope
    ``slope`` over a wide channel whose profile is this law all the way up: u* = sqrt(g H S),
    U = (u* / kappa) (ln(H / z0) - 1), z0 = k_s / 30 + nu / (9 u*) (k_s ``roughness`` m,
    ``nu`` m^2/s). The n it implies is H^(2/3) S^(1/2) / U; the SPH flow on this wall
    measured 2-6 % below that n (docs/wall_shear.md)."""
    u_star = jnp.sqrt(gravity * depth * slope)
    z0 = roughness / NIKURADSE + nu / (SMOOTH_E * u_star)
    return u_star * (jnp.log(depth / z0) - 1.0) / KAPPA


def roughness_elasticity(roughness, depth, slope, nu, gravity=9.81):
    """d ln n / d k_s (1/m) of the law's uniform flow (``uniform_flow_velocity``):
    1 / (30 z0 (ln(H / z0) - 1)), n = H^(2/3) S^(1/2) / U."""
    u_star = jnp.sqrt(gravity * depth * slope)
    z0 = roughness / NIKURADSE + nu / (SMOOTH_E * u_star)
    return 1.0 / (NIKURADSE * z0 * (jnp.log(depth / z0) - 1.0))


@dataclasses.dataclass(frozen=True)
class LogLawShear(WallModel):
    """The log-law wall stress of roughness ``Params.wall_roughness`` (see the module).

    kernel, dimension: the case's (set by ``prepared``), for the weight W.
    """

    keeps_wall_rows = True
    shear_law = True
    kernel: str = "wendland_c2"
    dimension: int = 2

    def prepared(self, case) -> WallModel:
        return LogLawShear(case.model.kernel, case.model.dimension)

    def wall_state(self, flow, nbrs, passes, params) -> WallState:
        n_fluid = flow.density.shape[0]
        h = params.smoothing_length
        wall_position = params.boundary.position.T  # (d, n_wall)
        normal = params.boundary.normal.T
        fluid = named_table(dict(position=flow.position, velocity=flow.velocity,
                                 mass=flow.mass))
        kern = make_kernel(self.kernel, self.dimension)

        def wall_terms(columns):
            is_fluid = columns < n_fluid
            f = fluid(columns)
            r_wf, _, dist = passes.geometry(wall_position, f["position"], is_fluid, params)
            weight = jnp.where(is_fluid, f["mass"] * kern.value(dist, h), 0.0)
            n_w = normal[:, None, :]
            tangential = f["velocity"] - dot(f["velocity"], n_w) * n_w
            return dict(weight=weight, height=-weight * dot(r_wf, n_w),
                        velocity=weight * tangential)

        # wall rows list fluid neighbours only (boundary columns read the zero column)
        s = passes.sums(wall_terms, jnp.minimum(nbrs.idx[n_fluid:], n_fluid), n_fluid)
        has_fluid = s["weight"] > 0.0
        weight = jnp.where(has_fluid, s["weight"], 1.0)
        height = jnp.maximum(s["height"] / weight, HEIGHT_MIN * h)
        speed = jnp.sqrt(norm2(s["velocity"] / weight) + SPEED_FLOOR2)
        per_speed = stress_per_speed(speed, height, params.wall_roughness,
                                     params.kinematic_viscosity, params.rest_density)
        area = params.boundary_spacing ** (self.dimension - 1)
        coefficient = jnp.where(has_fluid, per_speed * area / weight, 0.0)
        rest = super().wall_state(flow, nbrs, passes, params)
        return rest._replace(data={"normal": normal, "coefficient": coefficient})

    def pair_acceleration(self, pairs, params):
        n_j = pairs.theirs["normal"]
        v_i = pairs.velocity_i
        tangential = v_i - dot(v_i, n_j) * n_j
        w = make_kernel(self.kernel, self.dimension).value(pairs.dist, params.smoothing_length)
        return jnp.where(pairs.from_wall, -pairs.theirs["coefficient"] * w * tangential, 0.0)

    def shear_acceleration(self, pairs, params):
        """All of it (recorded apart: ``State.shear_impulse``)."""
        return self.pair_acceleration(pairs, params)
