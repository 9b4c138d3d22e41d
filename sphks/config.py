"""TOML configuration: schema, validation and the mapping onto a ``Case``.

Every key has a type, a default, an allowed range and a unit, declared once: the physical
parameters on ``PhysicsOptions``' fields, the calibration's on ``Settings``' fields
(``sphks.parameters.parameter``; ``keys_of`` and ``sweep_keys_of`` turn them into keys),
the others here; ``SCHEMA`` gathers them, and docs/config.md is generated from it by
``reference_markdown``. Each kind of allowed range is one rule of ``sphks.parameters``. A bad
value raises ``ConfigError`` naming the key, the value and what is allowed; the CLI turns
it into one line on stderr and exit status 2.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from typing import Any

import numpy as np

from .case import (DENSITY_DIFFUSIONS, DENSITY_SCHEMES, MIXING_LENGTH_STRAINS, TURBULENCE_MODELS,
                   VISCOSITY_MODELS, WALL_MODELS, Model)
from . import _xla_cpu
from .atlas_settings import ATLAS, AtlasSettings
from .calibration_settings import CALIBRATION, Settings
from .geometry import BUILDERS, PhysicsOptions
from .geometry.roughness import PRESETS, RoughnessLayout, preset
from .hydraulic_laws import KARMAN, LOG_LAW_CONSTANT, n_from_ks_loglaw
from .parameters import (NUMBER, Key, Rule, choice, declarations, integer, keys_of,
                         finite, list_of_numbers, non_empty_path, numbers, number_range, positive,
                         sweep_keys_of)
from .physics.kernels import KERNELS


class ConfigError(ValueError):
    """A configuration value is missing, malformed or out of range."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"{key} = {value!r}: {allowed}")


def _rule(rule: Rule) -> dict:
    return dict(check=rule.check, allowed=rule.allowed)


def _positive(unit=""):
    return dict(_rule(positive()), unit=unit)


def _choice(options):
    return _rule(choice(options))


def _range(lo, hi, lo_open=False, hi_open=False):
    return _rule(number_range(lo, hi, lo_open, hi_open))


def _layouts(v) -> bool:
    return len(v) > 0 and all(
        (isinstance(x, str) and x in ("R1", "R2", "R3", "R4", "smooth"))
        or (isinstance(x, list) and len(x) == 2 and list_of_numbers(x, -1e-12, 10.0)) for x in v)


GEOMETRY_KEYS = {
    "hydrostatic_tank": {
        "width": Key(NUMBER, 0.4, "tank width along x", **_positive("m")),
        "breadth": Key(NUMBER, 0.2, "tank breadth along y (3D only)", **_positive("m")),
        "fluid_depth": Key(NUMBER, 0.3, "still-water depth", **_positive("m")),
    },
    "falling_block": {
        "width": Key(NUMBER, 0.4, "tank width along x", **_positive("m")),
        "breadth": Key(NUMBER, 0.2, "tank breadth along y (3D only)", **_positive("m")),
        "block_width": Key(NUMBER, 0.1, "width of the water block", **_positive("m")),
        "block_height": Key(NUMBER, 0.1, "height of the water block", **_positive("m")),
        "drop_height": Key(NUMBER, 0.3, "height of the block's base above the bed", **_positive("m")),
    },
    "dam_break": {
        "column_width": Key(NUMBER, 0.1, "width a of the water column", **_positive("m")),
        "column_height": Key(NUMBER, 0.2, "height n^2 a of the water column", **_positive("m")),
        "tank_length": Key(NUMBER, 0.6, "tank length along x (the column at x = 0)",
                           **_positive("m")),
        "breadth": Key(NUMBER, 0.1, "tank breadth along y (3D only)", **_positive("m")),
    },
    "poiseuille": {
        "channel_width": Key(NUMBER, 1.0, "distance between the plates", **_positive("m")),
        "length": Key(NUMBER, 0.4, "periodic length along x", **_positive("m")),
        "breadth": Key(NUMBER, 0.2, "periodic breadth along y (3D only)", **_positive("m")),
        "body_force": Key(NUMBER, 0.8, "driving body force along x", **_positive("m/s^2")),
    },
    "channel": {
        "length": Key(NUMBER, 0.32, "periodic (recirculating) length along x", **_positive("m")),
        "breadth": Key(NUMBER, 0.5, "width between the side walls (3D only)", **_positive("m")),
        "depth": Key(NUMBER, 0.3, "initial flow depth", **_positive("m")),
        "slope": Key(NUMBER, 0.01, "bed slope S (gravity tilted by asin S)",
                     **_range(0.0, 1.0, lo_open=True, hi_open=True)),
        "initial_velocity": Key(NUMBER, 0.0, "uniform initial velocity along x (start near the "
                                "expected uniform flow to shorten spin-up)", **_range(0.0, 100.0),
                                unit="m/s"),
        "expected_velocity": Key(NUMBER, None, "largest speed expected, for c0 and dt "
                                 "(default: max(u0, 2 sqrt(g H)))", **_positive("m/s")),
        "roughness": Key(str, "none", "roughness rows on the bed: a study preset, 'custom' "
                         "(roughness_elevation, roughness_spacing) or 'none'",
                         **_choice(("none", "R1", "R2", "R3", "R4", "custom"))),
        "roughness_elevation": Key(NUMBER, None, "row elevation e above the bed (custom)",
                                   unit="m", **_rule(finite("a number in [0, depth]"))),
        "roughness_spacing": Key(NUMBER, None, "row spacing s along the flow (custom)", unit="m",
                                 **_rule(finite("a number >= the boundary spacing that "
                                                "divides length"))),
    },
    "periodic_box": {
        "side": Key(NUMBER, 0.2, "side of the periodic box", **_positive("m")),
        "velocity_amplitude": Key(NUMBER, 0.5, "amplitude of the random initial velocities",
                                  **_positive("m/s")),
        "seed": Key(int, 0, "random seed of the initial velocities", **_rule(integer(0))),
    },
}

SCHEMA: dict[str, dict[str, Key]] = {
    "case": {
        "geometry": Key(str, None, "which case builder to use", **_choice(tuple(GEOMETRY_KEYS))),
        "dimension": Key(int, 2, "spatial dimension", **_choice((2, 3))),
        "spacing": Key(NUMBER, 0.02, "fluid particle spacing dx", **_positive("m")),
        "boundary_spacing": Key(NUMBER, None, "boundary particle spacing along the walls "
                                "(default: dx/2 for repulsive walls, dx for no-slip)",
                                **_positive("m")),
        "dtype": Key(str, "float32", "floating-point precision", **_choice(("float32", "float64"))),
    },
    "model": {
        "kernel": Key(str, "wendland_c2", "smoothing kernel", **_choice(tuple(KERNELS))),
        "viscosity": Key(str, "artificial", "viscosity model", **_choice(VISCOSITY_MODELS)),
        "density_scheme": Key(str, "continuity", "density evolution", **_choice(DENSITY_SCHEMES)),
        "density_diffusion": Key(str, "fourtakas", "density diffusion term (continuity only)",
                                 **_choice(DENSITY_DIFFUSIONS)),
        "wall": Key(str, "no_slip", "wall model", **_choice(WALL_MODELS)),
        "wall_viscous": Key(bool, False, "repulsive walls also enter the laminar viscous sum"),
        "turbulence": Key(str, "none", "turbulence closure: SPS Smagorinsky or mixing length",
                          **_choice(TURBULENCE_MODELS)),
        "mixing_length_strain": Key(str, "particle", "strain rate of the mixing length: each "
                                    "particle's own, or the shear of the layer-mean velocity",
                                    **_choice(MIXING_LENGTH_STRAINS)),
    },
    # declared on PhysicsOptions' fields (sphks/geometry/common.py)
    "physics": keys_of(PhysicsOptions, "physics"),
    "run": {
        "end_time": Key(NUMBER, 1.0, "simulated time (rounded up to whole chunks)", **_positive("s")),
        **keys_of(PhysicsOptions, "run"),  # cfl, dt, neighbor_skin
        "steps_per_chunk": Key(int, 100, "steps per compiled chunk (one host check per chunk)",
                               **_rule(integer(1, 100000))),
        "snapshot_every": Key(int, 1, "write a snapshot every this many chunks",
                              **_rule(integer(1))),
        "checkpoint_every": Key(int, 10, "write a restart checkpoint every this many chunks "
                                "(0: never)", **_rule(integer(0))),
        "max_speed": Key(NUMBER, None, "stop when a particle is faster (default: the sound "
                         "speed c0)", **_positive("m/s")),
        "max_courant": Key(NUMBER, 0.5, "stop when the Courant number dt (c0 + max|v|) / h "
                           "exceeds this", **_range(0.0, 2.0, lo_open=True)),
        "max_escaped": Key(int, 0, "stop when more fluid particles than this are beyond the walls",
                           **_rule(integer(0))),
        "output": Key(str, "run.h5", "HDF5 output file", **_rule(non_empty_path())),
        "cores": Key(int, 0, "CPU cores a batch's members are split over (sweeps, batched "
                     "calibration sides; one XLA host device each; single runs use device 0); "
                     "0: all", **_rule(integer(0))),
    },
    "sweep": {
        # the member's bed slope and layout: the channel's geometry.slope and its rows
        "slope": Key(list, None, "bed slopes of the members (default: geometry.slope)",
                     **_rule(numbers(0.0, 1.0, "a list of numbers in (0, 1)"))),
        "elevation": Key(list, None, "row elevations e (default: the config's)", unit="m",
                         **_rule(numbers(-1e-12, 10.0, "a list of numbers >= 0"))),
        "spacing": Key(list, None, "row spacings s (default: the config's; the cell stretches "
                       "from it, within [s0/2, 2 s0])", unit="m",
                       **_rule(numbers(0.0, 10.0, "a list of numbers > 0"))),
        # the physical parameters a sweep varies, declared on PhysicsOptions' fields
        **sweep_keys_of(PhysicsOptions),
        "layout": Key(list, None, "layouts instead of elevation x spacing: presets \"R1\".."
                      "\"R4\", \"smooth\" or [e, s] pairs (m)", check=_layouts,
                      allowed="a list of \"R1\"-\"R4\", \"smooth\" or [e, s] number pairs"),
        "initial_velocity": Key(list, None, "uniform initial velocities along x: one value "
                                "for every member or one per member, in member order (default: "
                                "geometry.initial_velocity)", unit="m/s",
                                **_rule(numbers(-1e3, 1e3, "a list of numbers in (-1000, 1000)"))),
        "end_time": Key(NUMBER, None, "simulated time of every member (default: run.end_time)",
                        **_positive("s")),
        "ramp_time": Key(NUMBER, 0.5, "the rows rise from the bed to their elevation over this",
                         **_range(0.0, 1e4), unit="s"),
        "window": Key(NUMBER, None, "averaging window of the analysis (default: last half)",
                      **_positive("s")),
        "output": Key(str, "sweep.h5", "sweep file (STEM.h5 and STEM.csv)",
                      **_rule(non_empty_path())),
    },
    # declared on Settings' fields (sphks/calibration_settings.py), and the report's file
    CALIBRATION: {
        **keys_of(Settings, CALIBRATION),
        "output": Key(str, "calibration.h5", "report file (STEM.h5, STEM.json, STEM.md, "
                      "STEM_convergence.png; rows: STEM_layout.csv)", **_rule(non_empty_path())),
    },
    # declared on AtlasSettings' fields (sphks/atlas_settings.py), and the atlas's file
    ATLAS: {
        **keys_of(AtlasSettings, ATLAS),
        "output": Key(str, "atlas.h5", "atlas file (STEM.h5, STEM.csv, STEM.md and the "
                      "charts STEM_map.png, STEM_discharge.png, STEM_ks.png)",
                      **_rule(non_empty_path())),
    },
}


def _check_value(name: str, key: Key, value: Any) -> Any:
    kinds = key.kind if isinstance(key.kind, tuple) else (key.kind,)
    if isinstance(value, bool) and bool not in kinds:
        raise ConfigError(name, value, f"expected {_type_name(key.kind)}")
    if not isinstance(value, kinds):
        raise ConfigError(name, value, f"expected {_type_name(key.kind)}")
    if key.check is not None and not key.check(value):
        raise ConfigError(name, value, key.allowed)
    return float(value) if key.kind is NUMBER else value


def _type_name(kind) -> str:
    if kind is NUMBER:
        return "a number"
    return {int: "an integer", str: "a string", bool: "true or false", list: "a list"}[kind]


def validate(raw: dict) -> dict:
    """A complete, checked config (defaults filled in) from a parsed TOML mapping."""
    if not isinstance(raw, dict):
        raise ConfigError("<config>", raw, "expected a TOML table")
    allowed_sections = set(SCHEMA) | {"geometry"}
    for section in raw:
        if section not in allowed_sections:
            close = difflib.get_close_matches(section, sorted(allowed_sections), n=1)
            guess = f" (did you mean [{close[0]}]?)" if close else ""
            raise ConfigError("<section>", section, f"unknown section{guess}; allowed: "
                              + ", ".join(f"[{name}]" for name in sorted(allowed_sections)))
        if not isinstance(raw[section], dict):
            raise ConfigError(section, raw[section], "expected a table of keys")
    case = dict(raw.get("case", {}))
    if "geometry" not in case:
        raise ConfigError("case.geometry", None, "required; " + SCHEMA["case"]["geometry"].allowed)
    out: dict[str, dict] = {}
    schemas = dict(SCHEMA)
    geometry = case["geometry"]
    _check_value("case.geometry", SCHEMA["case"]["geometry"], geometry)
    schemas["geometry"] = GEOMETRY_KEYS[geometry]
    for section, keys in schemas.items():
        given = dict(raw.get(section, {}))
        for name in given:
            if name not in keys:
                raise ConfigError(f"{section}.{name}", given[name],
                                  "unknown key; allowed: " + ", ".join(sorted(keys)))
        out[section] = {}
        for name, key in keys.items():
            if name in given:
                out[section][name] = _check_value(f"{section}.{name}", key, given[name])
            else:
                out[section][name] = key.default
    _check_consistency(out)
    return out


def _check_consistency(cfg: dict) -> None:
    phys, case, geo = cfg["physics"], cfg["case"], cfg["geometry"]
    if phys["wall_p1"] <= phys["wall_p2"]:
        raise ConfigError("physics.wall_p1", phys["wall_p1"],
                          f"must exceed physics.wall_p2 = {phys['wall_p2']}")
    g = phys["gravity"]
    if g is not None and len(g) != case["dimension"]:
        raise ConfigError("physics.gravity", g, f"expected {case['dimension']} components")
    dx = case["spacing"]
    for name, value in geo.items():
        key = GEOMETRY_KEYS[case["geometry"]][name]
        is_size = key.unit == "m" and key.allowed == "a number > 0"
        if is_size and value is not None and value < 2 * dx:
            raise ConfigError(f"geometry.{name}", value,
                              f"must be at least two particle spacings (2 dx = {2 * dx:g} m)")
    if case["geometry"] == "falling_block":
        room = min(geo["width"], geo["breadth"]) if case["dimension"] == 3 else geo["width"]
        if geo["block_width"] > room - 4 * dx:
            sides = "width and breadth" if case["dimension"] == 3 else "width"
            raise ConfigError("geometry.block_width", geo["block_width"],
                              f"the block must fit inside the tank (< tank {sides} - 4 dx = "
                              f"{room - 4 * dx:g} m): particles would lie outside the domain")
    if case["geometry"] == "dam_break" and geo["column_width"] > geo["tank_length"] - 4 * dx:
        raise ConfigError("geometry.column_width", geo["column_width"],
                          f"the column must leave the tank room to surge into (< tank_length "
                          f"- 4 dx = {geo['tank_length'] - 4 * dx:g} m)")
    if case["geometry"] == "channel":
        _check_channel(cfg)
    _check_wall_range(cfg)
    model = cfg["model"]
    if (case["geometry"] == "periodic_box" and model["turbulence"] == "mixing_length"
            and model["mixing_length_strain"] == "layer"):
        raise ConfigError("model.mixing_length_strain", "layer", "'particle' in a periodic box "
                          "(the layer-mean shear needs a bed: a non-periodic last axis)")
    if os.path.isdir(cfg["calibration"]["output"]):
        raise ConfigError("calibration.output", cfg["calibration"]["output"],
                          "is a directory; give a file path")
    available = _xla_cpu.cores()
    if cfg["run"]["cores"] > available:
        raise ConfigError("run.cores", cfg["run"]["cores"],
                          f"at most {available}, the cores this machine has (0: all)")
    output = cfg["run"]["output"]
    if os.path.isdir(output):
        raise ConfigError("run.output", output, "is a directory; give a file path")
    if cfg["model"]["viscosity"] in ("laminar", "artificial+laminar") and phys["kinematic_viscosity"] <= 0:
        raise ConfigError("physics.kinematic_viscosity", phys["kinematic_viscosity"],
                          "must be > 0 with a laminar viscosity model")


def _check_wall_range(cfg: dict) -> None:
    """The walls' range r0 must leave room for the fluid: at most half the smallest size."""
    r0 = cfg["physics"]["wall_range"]
    if r0 is None:
        return
    keys = GEOMETRY_KEYS[cfg["case"]["geometry"]]
    sizes = {f"geometry.{name}": value for name, value in cfg["geometry"].items()
             if value is not None and keys[name].allowed == "a number > 0"
             and keys[name].unit == "m" and (name != "breadth" or cfg["case"]["dimension"] == 3)}
    if not sizes:
        return
    name, smallest = min(sizes.items(), key=lambda item: item[1])
    if r0 > 0.5 * smallest:
        raise ConfigError("physics.wall_range", r0, f"at most half the domain's smallest size "
                          f"({name} = {smallest:g} m), {0.5 * smallest:g} m: a longer range "
                          "repels the fluid across the domain")


class PhysicsWarning(UserWarning):
    """A setting that runs but is physically doubtful (the CLI prints it as one line)."""


MACH_MARGIN = 10.0
"""Weakly-compressible SPH holds density errors near 1 % when c0 >= 10 U (Mach <= 0.1)."""


def check_speeds(cfg: dict, case) -> None:
    """The sound speed against the expected flow speed U (the channel's expected velocity,
    else the initial particles' rms speed): ``ConfigError`` when c0 <= U or c0 is not above
    the fastest initial particle (supersonic), a ``PhysicsWarning`` when c0 < 10 U."""
    import warnings

    c0 = float(case.params.sound_speed)
    speeds = np.linalg.norm(np.asarray(case.state.velocity), axis=1)
    fastest = float(np.max(speeds, initial=0.0))
    if 0 < c0 <= fastest:
        raise ConfigError("physics.sound_speed", c0, f"must be well above the fastest initial "
                          f"particle's speed, {fastest:g} m/s (about {MACH_MARGIN:g} x): at "
                          "or below it the flow is supersonic for the model")
    speed = float(np.sqrt(np.mean(speeds**2))) if speeds.size else 0.0
    source = "the initial particles' rms speed"
    geo = cfg["geometry"]
    if cfg["case"]["geometry"] == "channel":
        g = float(np.linalg.norm(np.asarray(case.params.gravity)))
        expected = geo["expected_velocity"] or max(geo["initial_velocity"],
                                                   2.0 * math.sqrt(g * geo["depth"]))
        if expected >= speed:
            speed, source = expected, "the expected velocity (geometry.expected_velocity)"
    if speed <= 0:
        return
    if c0 <= speed:
        raise ConfigError("physics.sound_speed", c0, f"must be well above {source}, "
                          f"{speed:g} m/s (about {MACH_MARGIN:g} x, {MACH_MARGIN * speed:g} "
                          "m/s): at or below it the flow is supersonic for the model")
    if c0 < MACH_MARGIN * speed * (1 - 1e-6):   # the float32 c0 of a default 10 U passes
        warnings.warn(f"physics.sound_speed = {c0:g} m/s is only {c0 / speed:.2g} x {source} "
                      f"({speed:g} m/s); below {MACH_MARGIN:g} x the density errors exceed "
                      "about 1 %", PhysicsWarning, stacklevel=2)


def _check_channel(cfg: dict) -> None:
    geo, case = cfg["geometry"], cfg["case"]
    dx = case["spacing"]
    hc = case["boundary_spacing"] or 0.5 * dx
    kind = geo["roughness"]
    given = [k for k in ("roughness_elevation", "roughness_spacing") if geo[k] is not None]
    if kind != "custom" and given:
        raise ConfigError(f"geometry.{given[0]}", geo[given[0]],
                          "only used with geometry.roughness = \"custom\"")
    if kind == "none":
        return
    if kind == "custom":
        for k in ("roughness_elevation", "roughness_spacing"):
            if geo[k] is None:
                raise ConfigError(f"geometry.{k}", None, "required with roughness = \"custom\"")
        elevation, spacing = geo["roughness_elevation"], geo["roughness_spacing"]
    else:
        elevation, spacing = PRESETS[kind]
    if not 0.0 <= elevation <= geo["depth"]:
        raise ConfigError("geometry.roughness_elevation", elevation,
                          f"a number in [0, depth = {geo['depth']:g}] m")
    if spacing < hc:
        raise ConfigError("geometry.roughness_spacing", spacing,
                          f"at least the boundary spacing h_c = {hc:g} m")
    length = round(geo["length"] / dx) * dx
    n = round(length / spacing)
    if n < 1 or abs(n * spacing - length) > 1e-6 * max(length, 1.0):
        raise ConfigError("geometry.roughness_spacing", spacing,
                          f"must divide the periodic length {length:g} m a whole number of times")


def load(path: str, overrides: list[str] = ()) -> tuple[dict, str]:
    """(validated config, TOML text) from a file plus ``section.key=value`` overrides."""
    try:
        with open(path, "rb") as f:
            text = f.read().decode()
    except OSError as err:
        raise ConfigError("<config file>", path, f"cannot be read ({err.strerror})") from None
    except UnicodeDecodeError as err:
        raise ConfigError("<config file>", path, f"is not UTF-8 text (byte 0x{err.object[err.start]:02x} "
                          f"at offset {err.start}); a config is a TOML text file") from None
    return loads(text, overrides, source=path), text


def loads(text: str, overrides: list[str] = (), source: str = "<config text>") -> dict:
    """The validated config of a TOML text plus ``section.key=value`` overrides (``source``
    names the text in errors)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError("<config file>", source, f"is not valid TOML ({err})") from None
    for item in overrides:
        apply_override(raw, item)
    return validate(raw)


def apply_override(raw: dict, item: str) -> None:
    """Apply ``section.key=value`` (value in TOML syntax; bare words are strings)."""
    if "=" not in item or "." not in item.split("=", 1)[0]:
        raise ConfigError("--set", item, "expected section.key=value")
    dotted, text = item.split("=", 1)
    section, name = dotted.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    raw.setdefault(section, {})
    if not isinstance(raw[section], dict):
        raise ConfigError(section, raw[section], "expected a table of keys")
    raw[section][name] = value


def calibration_settings(cfg: dict) -> Settings:
    """The calibrator's ``Settings`` from a validated config (checks what a calibration needs)."""
    cal, geo, case = cfg[CALIBRATION], cfg["geometry"], cfg["case"]
    if case["geometry"] != "channel":
        raise ConfigError("case.geometry", case["geometry"], "a calibration needs \"channel\"")
    if geo["roughness"] == "none":
        raise ConfigError("geometry.roughness", "none", "a calibration needs evenly spaced rows "
                          "to start from: a preset R1-R4 or \"custom\"")
    # the conditions' depths: calibration.depths, else geometry.depth alone
    depths = [float(h) for h in cal["depths"]] if cal["depths"] is not None else [geo["depth"]]
    if cal["target_ks"] is not None:
        # eq. 7 (the depth-averaged rough log law equated with Manning's) at each depth; with
        # a depth list target_n is the smallest (each condition gets its own:
        # Settings.conditions)
        targets = []
        for depth in depths:
            target = float(n_from_ks_loglaw(cal["target_ks"], depth))
            if not 0.0 < target < 1.0:
                where = ("geometry.depth" if cal["depths"] is None
                         else "the calibration.depths entry")
                raise ConfigError("calibration.target_ks", cal["target_ks"],
                                  f"gives n = {target:.3g} by eq. 7 at {where} = {depth:g} m, "
                                  f"not in (0, 1) (eq. 7 needs ks below "
                                  f"{depth * math.exp(LOG_LAW_CONSTANT * KARMAN - 1.0):.3g} m"
                                  " = 12 H)")
            targets.append(target)
        cal = dict(cal, target_n=min(targets))
    if cal["target_n"] is None:
        raise ConfigError("calibration.target_n", None, "required (or give --target-n or "
                          "--target-ks)")
    e0, s0 = ((geo["roughness_elevation"], geo["roughness_spacing"])
              if geo["roughness"] == "custom" else PRESETS[geo["roughness"]])
    e_bounds = tuple(cal["elevation_bounds"] or (0.0, max(0.1 * min(depths), e0)))
    s_bounds = tuple(cal["spacing_bounds"] or (0.75 * s0, 1.5 * s0))
    values = {name: cal[name] for name in keys_of(Settings, CALIBRATION)}
    values.update(elevation_bounds=e_bounds, spacing_bounds=s_bounds,
                  optimise=tuple(cal["optimise"]), steps_per_chunk=cfg["run"]["steps_per_chunk"],
                  slopes=None if cal["slopes"] is None else tuple(float(v) for v in cal["slopes"]),
                  depths=None if cal["depths"] is None else tuple(depths),
                  wall_roughness_bounds=tuple(cal["wall_roughness_bounds"]),
                  initial_gradient=None if cal["initial_gradient"] is None else
                  tuple(float(v) for v in cal["initial_gradient"]))
    settings = Settings(**values)
    problem = settings.bounds_problem((e0, s0), min(depths),   # the shallowest cell's
                                      case["boundary_spacing"] or 0.5 * case["spacing"])
    if problem is not None:
        raise ConfigError(*problem)
    if cal["window_steps"] % cal["checkpoint_steps"]:
        raise ConfigError("calibration.checkpoint_steps", cal["checkpoint_steps"],
                          f"must divide calibration.window_steps = {cal['window_steps']}")
    return settings


def atlas_settings(cfg: dict) -> AtlasSettings:
    """The ``AtlasSettings`` of a validated config (lists as tuples of floats; slope and
    depth default to the geometry's). The grid against the cell (spacings dividing the
    length, elevations below the depth) is checked by ``sphks.atlas.grid``."""
    section = cfg[ATLAS]
    for name in ("elevation", "spacing"):
        if section[name] is None:
            raise ConfigError(f"atlas.{name}", None, f"required: "
                              f"{declarations(AtlasSettings)[name].rule.allowed} (m)")
    values = {name: section[name] for name in keys_of(AtlasSettings, ATLAS)}
    values.setdefault("slope", None)
    values["slope"] = values["slope"] or [cfg["geometry"]["slope"]]
    values["depth"] = values["depth"] or [cfg["geometry"]["depth"]]
    return AtlasSettings(**{name: tuple(float(c) for c in v) if isinstance(v, list) else v
                            for name, v in values.items()})


def physics_options(cfg: dict) -> PhysicsOptions:
    """The ``PhysicsOptions`` of a validated config: each field from the section it is
    declared in (a list, the gravity, as a tuple of floats)."""
    values = {name: cfg[d.section][name] for name, d in declarations(PhysicsOptions).items()}
    return PhysicsOptions(**{name: tuple(float(c) for c in v) if isinstance(v, list) else v
                             for name, v in values.items()})


def build_case(cfg: dict, *, variable_box: bool = False):
    """The ``Case`` a validated config describes (``variable_box``: channel only, see
    ``sphks.channel``)."""
    import jax
    import jax.numpy as jnp

    case = cfg["case"]
    if case["dtype"] == "float64":
        jax.config.update("jax_enable_x64", True)
    dtype = jnp.float64 if case["dtype"] == "float64" else jnp.float32
    model = Model(dimension=case["dimension"], **cfg["model"])
    options = physics_options(cfg)
    kwargs = dict(cfg["geometry"])
    if case["boundary_spacing"] is not None and case["geometry"] in (
            "hydrostatic_tank", "falling_block", "dam_break", "channel"):
        kwargs["boundary_spacing"] = case["boundary_spacing"]
    if case["geometry"] == "channel":
        kind = kwargs.pop("roughness")
        e, s = kwargs.pop("roughness_elevation"), kwargs.pop("roughness_spacing")
        kwargs["roughness"] = (None if kind == "none" else preset(kind, dtype) if kind != "custom"
                               else RoughnessLayout(jnp.asarray(e, dtype), jnp.asarray(s, dtype)))
        kwargs["variable_box"] = variable_box
    built = BUILDERS[case["geometry"]](dimension=case["dimension"], spacing=case["spacing"],
                                       model=model, options=options, dtype=dtype, **kwargs)
    check_case(built)
    check_speeds(cfg, built)
    return built


def check_case(case) -> None:
    """Particles must lie inside the box; along non-periodic axes with room for the cutoff."""
    box = np.asarray(case.domain.box)
    for label, pos in (("fluid", case.state.position), ("boundary", case.params.boundary.position)):
        pos = np.asarray(pos)
        if pos.size == 0:
            continue
        if not np.all(np.isfinite(pos)):
            raise ConfigError(f"{label} positions", "non-finite", "finite coordinates")
        for d, periodic in enumerate(case.domain.periodic):
            lo, hi = pos[:, d].min(), pos[:, d].max()
            margin = 0.0 if periodic else case.cutoff
            if lo < margin or hi >= box[d] - margin:
                raise ConfigError(f"{label} positions (axis {d})", f"[{lo:g}, {hi:g}] m",
                                  f"particles must lie inside the domain [0, {box[d]:g}) m"
                                  + ("" if periodic else f" at least one cutoff ({margin:g} m) "
                                     "from its edge"))


def reference_markdown() -> str:
    """The config reference table (README), generated from ``SCHEMA``."""
    lines = []
    sections = dict(SCHEMA)
    for section, keys in sections.items():
        lines += [f"**[{section}]**", "", "| key | default | unit | allowed | meaning |",
                  "|---|---|---|---|---|"]
        for name, key in keys.items():
            lines.append(f"| `{name}` | {_fmt(key.default)} | {key.unit} | {key.allowed} | {key.doc} |")
        lines.append("")
    for geometry, keys in GEOMETRY_KEYS.items():
        lines += [f"**[geometry]** for `geometry = \"{geometry}\"`", "",
                  "| key | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
        for name, key in keys.items():
            lines.append(f"| `{name}` | {_fmt(key.default)} | {key.unit} | {key.allowed} | {key.doc} |")
        lines.append("")
    return "\n".join(lines)


def _fmt(value) -> str:
    return "automatic" if value is None else f"`{value!r}`".replace("'", '"')
