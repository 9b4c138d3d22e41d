"""The channel table of a run file: ``sphks analyze`` and ``sphks.analyze`` read it here.

A run file (``sphks.io``) holds the snapshots, the wall impulse, the fluid's masses and the
channel builder's description (the ``info`` attribute); ``analyze_run`` hands them to
``channel_run.analyze_channel``. A file that is missing, not a run file or unfinished
raises ``io.checks.BadFile``, one that is not a channel run ``ConfigError``, each naming the
file, as the command reports it.
"""

from __future__ import annotations

import json

import h5py
import numpy as np

from ..case import Model
from ..config import ConfigError, loads
from ..hydraulic_laws import DEPTH
from ..geometry.channel import ChannelInfo
from ..geometry.roughness import roughness_layer_top
from ..io import read_snapshots
from ..io.checks import BadFile
from .bed import effective_bed
from .channel_run import analyze_channel
from .verdict import wall_viscosity


def analyze_run(path: str, window: float | None = None, band=None, tolerance: float = 0.02,
                depth: str = DEPTH) -> tuple[dict, dict, dict]:
    """(snapshots, info, table) of the channel run file ``path``: the snapshots as
    ``io.read_snapshots`` gives them, the builder's info, and ``analyze_channel``'s table
    over the last ``window`` s (default: the last half); ``band``: (z_min, z_max) of the
    fits, m above the bed (default: from ``roughness_top`` to 0.9 H); ``depth``:
    "volume" (default: the calibration's) or "surface"."""
    data = read_snapshots(path)  # checks.BadFile for a missing, foreign or damaged file
    info = json.loads(data["attrs"]["info"])
    if info.get("geometry") != "channel":
        raise ConfigError("run", path, f"is a {info.get('geometry')!r} run; analyze needs a "
                          "channel run")
    channel = ChannelInfo.from_dict(info)
    offset = np.asarray(channel.origin_offset)
    if "mass" not in data:
        raise BadFile(path, "lacks /state/mass (the run did not finish; analyze a complete "
                      "run file or its STEM.unstable.h5)")
    model = Model(**json.loads(data["attrs"]["model"]))
    names = ("kinematic_viscosity", "alpha", "smoothing_length", "sound_speed", "wall_range",
             "wall_strength")
    with h5py.File(path, "r") as f:
        missing = [k for k in names if f"params/{k}" not in f]
        if missing:
            raise BadFile(path, f"lacks /params/{missing[0]} (not a complete run file)")
        params = {k: f["params"][k][()] for k in names}
    viscosity = wall_viscosity(model, params["kinematic_viscosity"], params["alpha"],
                               params["smoothing_length"], params["sound_speed"])
    bed_offset, bed_origin = effective_bed(model, spacing=channel.spacing,
                                           wall_range=params["wall_range"],
                                           wall_strength=params["wall_strength"],
                                           rough=info.get("n_roughness_particles", 0) > 0)
    duration = float(data["time"][-1] - data["time"][0]) if len(data["time"]) else 0.0
    if window is not None and window > duration:
        raise ConfigError("--window", window, f"at most the run's duration, {duration:g} s "
                          f"(snapshots from t = {data['time'][0]:g} to {data['time'][-1]:g} s)")
    if band is not None and not band[0] < band[1]:
        raise ConfigError("--band", list(band), "ZMIN < ZMAX, heights above the bed in m")
    n_rows = int(info.get("n_roughness_particles", 0))
    rows = (np.unique(np.round(data["boundary_position"][-n_rows:, 0] - offset[0], 9))
            if n_rows else np.zeros(0))
    try:
        result = analyze_channel(
            data["time"], data["position"] - offset, data["velocity"], data["mass"],
            data["wall_force"], slope=channel.slope, length=channel.length,
            spacing=channel.spacing, breadth=channel.breadth or None, window=window, band=band,
            tolerance=tolerance, wall_impulse=data.get("wall_impulse"), depth=depth,
            fit_from=roughness_top(channel, data["attrs"]), kinematic_viscosity=viscosity,
            bed_offset=bed_offset, bed_origin=bed_origin, rows=rows,
            shear_impulse=data.get("shear_impulse"))
    except ValueError as err:
        flag, value = ("--band", band) if band is not None and "band" in str(err) else (
            "--window", window)
        raise ConfigError(flag, value, str(err)) from None
    return data, info, result


def roughness_top(info: ChannelInfo, attrs) -> float:
    """The roughness layer's top above the bed, m: the channel builder's ``roughness_top``,
    or for files written before it existed, the layout's elevation plus the wall range of
    the file's own config (repulsive walls; 0 when the config cannot be read)."""
    if info.roughness_top is not None:
        return float(info.roughness_top)
    try:
        cfg = loads(str(attrs["config"]), [str(o) for o in attrs.get("overrides", [])])
    except (ConfigError, KeyError):
        return 0.0
    return roughness_layer_top(0.0 if info.layout is None else info.layout.elevation,
                               cfg["physics"]["wall_range"] or cfg["case"]["spacing"],
                               Model(**cfg["model"]).repulsive_wall)
