"""What a config will need before anything is allocated: particles, memory and steps.

The estimate comes from the config alone (the fluid's volume over dx^d and the walls'
extent over the boundary spacing), so a config that asks for 10^9 particles is refused
with the estimate and the machine's limit instead of failing inside an allocation.
Memory per particle counts the state and the neighbour list (capacity: the particles
within the cutoff plus the skin, with jax-md's 25 % headroom) and the per-pair
temporaries of the force loop; it is an estimate to within a factor of about two.
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

NO_SLIP_LAYERS = 3
STEP_COUNTER_LIMIT = 2**31 - 1   # State.step is int32
FAST_RATE = 1e8                  # particle-steps per second of a fast accelerator
LONG_RUN_SECONDS = 7 * 86400.0   # warn beyond a week even at FAST_RATE


class Estimate(NamedTuple):
    """Particles and bytes a config needs (estimated before building it)."""

    fluid: float
    boundary: float
    bytes: float

    @property
    def particles(self) -> float:
        return self.fluid + self.boundary

    def line(self) -> str:
        return f"about {self.particles:.3g} particles, {_size(self.bytes)}"


def _size(n_bytes: float) -> str:
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes / 2**10:.3g} KiB"


def _extents(cfg: dict) -> tuple[list[float], float]:
    """(sizes of the fluid region per axis, m; the walls' height, m) of a config."""
    geo, dim = cfg["geometry"], cfg["case"]["dimension"]
    kind = cfg["case"]["geometry"]
    across = [geo.get("breadth", 0.0)] if dim == 3 else []
    if kind == "channel":
        return [geo["length"], *across, geo["depth"]], 2.0 * geo["depth"]
    if kind == "poiseuille":
        return [geo["length"], *across, geo["channel_width"]], geo["channel_width"]
    if kind == "hydrostatic_tank":
        return [geo["width"], *across, geo["fluid_depth"]], 1.5 * geo["fluid_depth"]
    if kind == "falling_block":
        block = [geo["block_width"]] * (dim - 1) + [geo["block_height"]]
        return block, geo["drop_height"] + 2.0 * geo["block_height"]
    if kind == "dam_break":
        return [geo["column_width"], *across, geo["column_height"]], 1.5 * geo["column_height"]
    if kind == "periodic_box":
        return [geo["side"]] * dim, 0.0
    raise ValueError(f"no particle estimate for geometry {kind!r}")


def _wall_extent(cfg: dict, sizes: list[float], height: float) -> float:
    """The walls' length (2D, m) or area (3D, m^2): the bed and the side walls."""
    geo, kind, dim = cfg["geometry"], cfg["case"]["geometry"], cfg["case"]["dimension"]
    if kind == "periodic_box":
        return 0.0
    width = geo.get("width", geo.get("tank_length", sizes[0]))
    if dim == 2:
        return 2.0 * width + 2.0 * height
    breadth = geo.get("breadth", sizes[1])
    return 2.0 * width * breadth + 2.0 * (width + breadth) * height


def _boundary_spacing(cfg: dict) -> float:
    """h_c (m): case.boundary_spacing, else dx/2 for repulsive walls and dx for no-slip."""
    dx = cfg["case"]["spacing"]
    return cfg["case"]["boundary_spacing"] or (0.5 * dx if cfg["model"]["wall"] != "no_slip"
                                               else dx)


def estimate(cfg: dict) -> Estimate:
    """Particles and memory of a validated config, before it is built."""
    dim, dx = cfg["case"]["dimension"], cfg["case"]["spacing"]
    hc = _boundary_spacing(cfg)
    sizes, height = _extents(cfg)
    fluid = math.prod(s / dx for s in sizes)
    layers = 1 if cfg["model"]["wall"] != "no_slip" else NO_SLIP_LAYERS
    boundary = _wall_extent(cfg, sizes, height) / hc ** (dim - 1) * layers
    return Estimate(fluid, boundary, (fluid + boundary) * bytes_per_particle(cfg))


def bytes_per_particle(cfg: dict) -> float:
    """Memory per particle of a validated config (bytes): its state, its neighbour list's
    row (the particles within the cutoff plus the skin, with 25 % headroom) and the force
    loop's per-pair temporaries."""
    case, phys, run = cfg["case"], cfg["physics"], cfg["run"]
    dim, dx, hc = case["dimension"], case["spacing"], _boundary_spacing(cfg)
    reach = 2.0 * phys["smoothing_ratio"] + run["neighbor_skin"]   # in units of dx
    ball = math.pi * reach**2 if dim == 2 else 4.0 / 3.0 * math.pi * reach**3
    capacity = 1.25 * ball * (1.0 + (dx / hc) ** dim)
    itemsize = 8 if case["dtype"] == "float64" else 4
    return capacity * (4 + itemsize * (2 * dim + 4)) + 48 * itemsize


def memory_text(cfg: dict, particles: int) -> str:
    """"about 1.4 MiB": the memory of ``particles`` particles of a validated config."""
    return f"about {_size(particles * bytes_per_particle(cfg))}"


def memory_limit() -> tuple[float, str]:
    """(bytes the run may use, what that limit is): the memory available now."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024, "available memory"
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")), "physical memory"
    except (ValueError, OSError, AttributeError):
        return math.inf, "unknown memory"


def too_large(cfg: dict) -> str | None:
    """Why a config will not fit this machine (None when it fits)."""
    need = estimate(cfg)
    limit, what = memory_limit()
    if not math.isfinite(need.particles):
        return ("the particle count overflows (the spacing is far too small for the "
                "geometry); raise case.spacing / case.boundary_spacing")
    if need.particles > STEP_COUNTER_LIMIT:
        return (f"{need.line()}: more particles than sphks indexes (at most "
                f"{STEP_COUNTER_LIMIT}); raise case.spacing / case.boundary_spacing")
    if need.bytes > limit:
        return (f"needs {need.line()}, more than the {what} of this machine ({_size(limit)}); "
                "raise case.spacing / case.boundary_spacing or shrink the geometry")
    return None


def steps_needed(end_time: float, dt: float) -> float:
    """Time steps covering ``end_time`` s at ``dt`` s."""
    return math.ceil(end_time / dt) if dt > 0 and math.isfinite(end_time / dt) else math.inf


def too_long(end_time: float, dt: float, particles: int) -> tuple[str | None, str | None]:
    """(why a run of ``end_time`` s cannot be made, why it would be absurdly long), each
    None when it is not so."""
    steps = steps_needed(end_time, dt)
    if steps > STEP_COUNTER_LIMIT:
        return (f"{steps:.3g} steps of {dt:.3g} s; the step counter holds at most "
                f"{STEP_COUNTER_LIMIT} steps (int32)"), None
    seconds = steps * particles / FAST_RATE
    if seconds > LONG_RUN_SECONDS:
        return None, (f"{steps:.3g} steps of {particles} particles: about {seconds / 86400:.0f} "
                      f"days even at {FAST_RATE:.0e} particle-steps/s")
    return None, None


def replicas_limit(cfg: dict, replicas: int) -> str | None:
    """Why ``replicas`` copies of a config's case, run as one batch (a calibration's
    ensemble, ``calibration.replicas``), will not fit this machine's memory (None when
    they fit): each replica holds its own state and neighbour list (``estimate``), and a
    finite difference batches its four sides, 4 x ``replicas`` members."""
    need = estimate(cfg)
    limit, what = memory_limit()
    members = 4 * replicas
    if members * need.bytes <= limit:
        return None
    most = max(int(limit // (4 * need.bytes)), 0)
    return (f"at most {most} on this machine: each replica needs {_size(need.bytes)} "
            f"({need.line()}) and a finite difference runs 4 x replicas of them at once, "
            f"{_size(members * need.bytes)} in all, more than the {what} ({_size(limit)})")
